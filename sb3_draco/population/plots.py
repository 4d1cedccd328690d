"""
PNG figures of population runs, after the paper's evaluation figures.

Every function draws on its own :class:`~matplotlib.figure.Figure` with the Agg canvas (no pyplot state, no
global backend switch), writes one PNG and returns its path. Curves are the mean over seeds of the per-seed
means of a ``step`` bin, with a 95 % bootstrap band over seeds (:func:`~sb3_draco.population.results.curve`);
points are final figures, IQM with the 95 % bootstrap CI over seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sb3_draco.population.results import (
    MIN_CI_SEEDS,
    Aggregate,
    CompareData,
    Curve,
    RunData,
    curve,
    final_figures,
    homogeneous_vs_mixed,
    population_roles,
)

__all__ = [
    "PLOT_DIR",
    "plot_compare",
    "plot_curiosity",
    "plot_jain",
    "plot_payoff",
    "plot_run",
    "plot_signal_curves",
    "plot_signals",
    "plot_welfare",
    "signal_groups",
]

#: Sub-folder of a run folder that holds the PNGs.
PLOT_DIR = "plots"

_FIXED_COLORS = {"DRA": "tab:blue", "CUR": "tab:orange", "SHT": "tab:green"}
_PALETTE = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan")
_STEP_LABEL = "engine step (game end)"
_METRIC_LABELS = {
    "game_payoff": "final payoff per game",
    "jain": "final Jain index",
    "welfare": "final social welfare per game",
}


def _color(name: str, index: int) -> str:
    return _FIXED_COLORS.get(name, _PALETTE[index % len(_PALETTE)])


def _figure(ncols: int = 1, width: float = 6.5, height: float = 4.0) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width * ncols, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110, format="png")
    return out


def _draw(ax: Axes, c: Curve, label: str, color: str | None = None, linestyle: str = "-") -> bool:
    if not len(c):
        return False
    (line,) = ax.plot(
        c.step, c.mean, label=label, color=color, linestyle=linestyle, marker="." if len(c) < 3 else ""
    )
    ax.fill_between(c.step, c.low, c.high, alpha=0.2, color=line.get_color(), linewidth=0)
    return True


def _finish(ax: Axes, drawn: bool, ylabel: str, title: str) -> None:
    ax.set_xlabel(_STEP_LABEL)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    if drawn:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)


def _seeds_note(run: RunData) -> str:
    n = len(run.seeds)
    note = f"{n} seed{'s' if n != 1 else ''}"
    if run.incomplete:
        note += f", {len(run.incomplete)} unfinished"
    return note


def plot_payoff(run: RunData, path: str | Path, by: str = "label") -> Path:
    """
    Cumulated payoff per game over training, one curve per algorithm type (``by="label"``: mean over the
    type's bidders) or per learner (``by="learner"``).

    :param run: the loaded run
    :param path: the PNG to write
    :param by: ``"label"`` or ``"learner"``
    """
    fig, (ax,) = _figure()
    groups = run.labels if by == "label" else run.learners
    drawn = False
    for i, g in enumerate(groups):
        color = _color(g, i) if by == "label" else None
        drawn |= _draw(ax, curve(run, "game_payoff", g, by=by), g, color)
    what = "algorithm type" if by == "label" else "learner"
    _finish(ax, drawn, "cumulated payoff per game", f"{run.scenario}: payoff per {what} ({_seeds_note(run)})")
    return _save(fig, path)


def _plot_game_metric(run: RunData, metric: str, path: str | Path, ylabel: str, what: str) -> Path:
    fig, (ax,) = _figure()
    drawn = _draw(ax, curve(run, metric), run.scenario, "tab:blue")
    _finish(ax, drawn, ylabel, f"{run.scenario}: {what} ({_seeds_note(run)})")
    return _save(fig, path)


def plot_jain(run: RunData, path: str | Path) -> Path:
    """
    Fairness performance: Jain index of payments per game over training.

    :param run: the loaded run
    :param path: the PNG to write
    """
    return _plot_game_metric(run, "jain", path, "Jain index of payments", "fairness performance")


def plot_welfare(run: RunData, path: str | Path) -> Path:
    """
    Social welfare (sum of the bidders' game payoffs) per game over training.

    :param run: the loaded run
    :param path: the PNG to write
    """
    return _plot_game_metric(run, "welfare", path, "social welfare per game", "social welfare")


def plot_curiosity(run: RunData, path: str | Path) -> Path | None:
    """
    Intrinsic reward and forward-model loss over training, one curve per algorithm type that has them (DRA,
    CUR), from ``games.csv`` or else from the ``train.csv`` keys of the same name.

    :param run: the loaded run
    :param path: the PNG to write
    :return: the path, or ``None`` (nothing written) when no learner has curiosity statistics
    """
    curves = {
        key: {g: curve(run, key, g) for g in run.labels} for key in ("intrinsic_reward", "forward_loss")
    }
    if not any(len(c) for per in curves.values() for c in per.values()):
        return None
    fig, axes = _figure(ncols=2)
    titles = {"intrinsic_reward": "intrinsic reward", "forward_loss": "forward-model loss"}
    for ax, (key, per) in zip(axes, curves.items()):
        drawn = False
        for i, (g, c) in enumerate(per.items()):
            drawn |= _draw(ax, c, g, _color(g, i))
        _finish(ax, drawn, titles[key], f"{run.scenario}: {titles[key]} ({_seeds_note(run)})")
    return _save(fig, path)


def signal_groups(payoff_run: RunData, fairness_run: RunData) -> tuple[str, ...]:
    """The groups compared between two runs: their common labels, plus ``"all"`` when either is mixed."""
    common = tuple(g for g in payoff_run.labels if g in fairness_run.labels)
    if len(payoff_run.labels) > 1 or len(fairness_run.labels) > 1:
        common += ("all",)
    return common


def _figures_for(
    run: RunData, groups: Sequence[str], metrics: Sequence[str]
) -> dict[str, dict[str, Aggregate]]:
    table = final_figures(run, metrics)
    if "all" in groups:
        table.update(final_figures(run, metrics, by="all"))
    return {g: table[g] for g in groups}


def _points(ax: Axes, x: np.ndarray, aggs: Sequence[Aggregate], label: str, color: str, marker: str) -> None:
    y = np.array([a.iqm for a in aggs])
    lo = np.array([a.ci[0] for a in aggs])
    hi = np.array([a.ci[1] for a in aggs])
    ok = np.isfinite(y)
    if not ok.any():
        return
    # No bar where a CI needs more seeds (NaN ends): the seeds' own values are drawn instead.
    yerr = np.nan_to_num(np.vstack([np.maximum(y - lo, 0.0), np.maximum(hi - y, 0.0)])[:, ok], nan=0.0)
    ax.errorbar(x[ok], y[ok], yerr=yerr, fmt=marker, color=color, capsize=4, label=label, linestyle="none")
    for xi, a in zip(x, aggs):
        if 0 < a.n_seeds < MIN_CI_SEEDS:
            ax.scatter([xi] * a.n_seeds, list(a.values.values()), s=12, color=color, alpha=0.5, marker=marker)


def plot_signals(payoff_run: RunData, fairness_run: RunData, path: str | Path) -> Path:
    """
    Payoff signal vs fairness signal: final payoff and Jain index (IQM, 95 % CI over seeds) per algorithm type
    in two runs of the same population.

    :param payoff_run: the run with the payoff signal
    :param fairness_run: the run with the fairness signal
    :param path: the PNG to write
    """
    groups = signal_groups(payoff_run, fairness_run)
    metrics = ("game_payoff", "jain")
    tables = [_figures_for(r, groups, metrics) for r in (payoff_run, fairness_run)]
    fig, axes = _figure(ncols=2, width=5.0)
    x = np.arange(len(groups), dtype=np.float64)
    styles = (("payoff signal", "tab:orange", "s", -0.12), ("fairness signal", "tab:blue", "o", 0.12))
    titles = _METRIC_LABELS
    for ax, metric in zip(axes, metrics):
        for (name, color, marker, dx), table, run in zip(styles, tables, (payoff_run, fairness_run)):
            aggs = [table[g][metric] for g in groups]
            _points(ax, x + dx, aggs, f"{name}: {run.scenario}", color, marker)
        ax.set_xticks(x, [("all agents" if g == "all" else g) for g in groups])
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_ylabel(titles[metric])
        ax.set_title(f"{titles[metric]} (IQM, 95% CI over seeds)", fontsize=10)
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_signal_curves(payoff_run: RunData, fairness_run: RunData, path: str | Path) -> Path:
    """
    Payoff signal (dotted) vs fairness signal (solid) over training: payoff per agent and Jain index.

    :param payoff_run: the run with the payoff signal
    :param fairness_run: the run with the fairness signal
    :param path: the PNG to write
    """
    fig, axes = _figure(ncols=2)
    for ax, metric, ylabel in (
        (axes[0], "game_payoff", "cumulated payoff per game (all agents)"),
        (axes[1], "jain", "Jain index of payments"),
    ):
        drawn = _draw(
            ax, curve(payoff_run, metric), f"payoff signal: {payoff_run.scenario}", "tab:orange", ":"
        )
        drawn |= _draw(
            ax, curve(fairness_run, metric), f"fairness signal: {fairness_run.scenario}", "tab:blue"
        )
        _finish(ax, drawn, ylabel, f"{ylabel}: payoff vs fairness signal")
    return _save(fig, path)


def plot_compare(compare: CompareData, path: str | Path, metric: str = "game_payoff") -> Path:
    """
    Every algorithm type's final figure in its homogeneous population vs in the mixed population(s).

    :param compare: the loaded comparison
    :param path: the PNG to write
    :param metric: a ``games.csv`` column
    """
    table = homogeneous_vs_mixed(compare, metric)
    roles = population_roles(compare)
    labels = tuple(table)
    mixed = [p for p, r in roles.items() if r == "mixed"]
    fig, (ax,) = _figure(width=max(6.5, 1.2 * len(labels) + 3.0))
    x = np.arange(len(labels), dtype=np.float64)
    nan_agg = Aggregate(values={}, iqm=float("nan"), ci=(float("nan"), float("nan")), mean=float("nan"))
    homo = []
    for lab in labels:
        own = [table[lab][p] for p in table[lab] if roles[p] == "homogeneous"]
        homo.append(own[0] if own else nan_agg)
    offsets = np.linspace(-0.15, 0.15, len(mixed) + 1) if mixed else np.zeros(1)
    _points(ax, x + offsets[0], homo, "homogeneous population", "tab:gray", "s")
    for j, pop in enumerate(mixed):
        aggs = [table[lab].get(pop, nan_agg) for lab in labels]
        _points(ax, x + offsets[j + 1], aggs, f"mixed: {pop}", _PALETTE[j % len(_PALETTE)], "o")
    ax.set_xticks(x, list(labels))
    ax.set_xlim(-0.6, len(labels) - 0.4)
    ax.set_ylabel(_METRIC_LABELS.get(metric, f"final {metric}"))
    ax.set_title(f"{compare.path.name}: homogeneous vs mixed (IQM, 95% CI over seeds)", fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_run(run: RunData, out_dir: str | Path) -> dict[str, Path]:
    """
    Every figure of a run folder (kind ``"train"``).

    :param run: the loaded run
    :param out_dir: folder of the PNGs (normally ``RUN_DIR/plots``)
    :return: ``{name: path}`` of the PNGs written (``curiosity`` only when a learner has curiosity statistics)
    """
    out = Path(out_dir)
    written = {
        "payoff": plot_payoff(run, out / "payoff.png"),
        "payoff_per_learner": plot_payoff(run, out / "payoff_per_learner.png", by="learner"),
        "jain": plot_jain(run, out / "jain.png"),
        "welfare": plot_welfare(run, out / "welfare.png"),
    }
    cur = plot_curiosity(run, out / "curiosity.png")
    if cur is not None:
        written["curiosity"] = cur
    else:
        stale = out / "curiosity.png"
        if stale.is_file():
            stale.unlink()
    return written
