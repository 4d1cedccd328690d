"""PNG plots of a study, drawn with matplotlib directly (no plotly): history, importances, Pareto front, slices.

Every function draws something readable whatever the study holds: with too few trials for an importance
estimate, the figure says so instead of failing.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import optuna
from optuna.trial import FrozenTrial, TrialState

__all__ = [
    "MIN_TRIALS_FOR_IMPORTANCES",
    "metric_names",
    "plot_history",
    "plot_importances",
    "plot_intermediate",
    "plot_param_slice",
    "plot_pareto",
    "write_plots",
]

#: Fewer completed trials than this give a note instead of (meaningless) importances.
MIN_TRIALS_FOR_IMPORTANCES = 5

_LABELS = {"payoff": "mean cumulated payoff per game (seat 0)", "jain": "mean Jain index"}


def metric_names(study: optuna.Study) -> list[str]:
    """The objective names of a study (``payoff``, ``jain``), from its user attributes."""
    names = study.user_attrs.get("metrics")
    if isinstance(names, list) and len(names) == len(study.directions):
        return [str(n) for n in names]
    return [f"objective {i}" for i in range(len(study.directions))]


def _complete(study: optuna.Study) -> list[FrozenTrial]:
    return [
        t
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if t.values and all(math.isfinite(v) for v in t.values)
    ]


def _note(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


def _save(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_history(study: optuna.Study, path: str | Path) -> Path:
    """
    Optimisation history: every completed trial's value, pruned trials at their last reported value, and the
    best value so far (one panel per objective).
    """
    names = metric_names(study)
    fig, axes = plt.subplots(1, len(names), figsize=(6.4 * len(names), 4.2), squeeze=False)
    complete = _complete(study)
    pruned = [
        t for t in study.get_trials(deepcopy=False, states=(TrialState.PRUNED,)) if t.intermediate_values
    ]
    for i, (ax, name) in enumerate(zip(axes[0], names)):
        if not complete and not pruned:
            _note(ax, "no completed trial yet")
            continue
        xs = [t.number for t in complete]
        ys = [t.values[i] for t in complete]
        ax.scatter(xs, ys, s=22, color="tab:blue", label="complete", zorder=3)
        if pruned and len(names) == 1:
            px = [t.number for t in pruned]
            py = [t.intermediate_values[max(t.intermediate_values)] for t in pruned]
            ax.scatter(px, py, s=22, marker="x", color="tab:gray", label="pruned (last report)", zorder=2)
        if complete:
            order = sorted(zip(xs, ys))
            best, bx, by = -math.inf, [], []
            for x, y in order:
                best = max(best, y)
                bx.append(x)
                by.append(best)
            ax.step(bx, by, where="post", color="tab:red", label="best so far")
        ax.set_xlabel("trial")
        ax.set_ylabel(_LABELS.get(name, name))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"optimisation history: {study.study_name}", fontsize=10)
    return _save(fig, path)


def plot_importances(study: optuna.Study, path: str | Path) -> Path:
    """
    Parameter importances (Optuna's default evaluator, PED-ANOVA in Optuna 5: which parameters separate the
    best trials from the rest), one panel per objective; a note when there are too few completed trials or
    nothing varied.
    """
    names = metric_names(study)
    fig, axes = plt.subplots(1, len(names), figsize=(6.4 * len(names), 4.6), squeeze=False)
    complete = _complete(study)

    def target(i: int) -> Callable[[FrozenTrial], float] | None:
        # The default evaluator (PED-ANOVA) ranks by *low* target values: negate the maximised objectives.
        if len(names) == 1:
            return None  # the study's own direction is used
        return lambda t: -float(t.values[i])

    for i, (ax, name) in enumerate(zip(axes[0], names)):
        if len(complete) < MIN_TRIALS_FOR_IMPORTANCES:
            _note(
                ax,
                f"{len(complete)} completed trial(s): importances need at least {MIN_TRIALS_FOR_IMPORTANCES}",
            )
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                importances = optuna.importance.get_param_importances(study, target=target(i), normalize=True)
        except (RuntimeError, ValueError, ZeroDivisionError) as exc:
            _note(ax, f"importances not available: {exc}")
            continue
        if not importances:
            _note(ax, "no parameter varied across the completed trials")
            continue
        items = sorted(importances.items(), key=lambda kv: kv[1])
        ax.barh([k for k, _ in items], [v for _, v in items], color="tab:blue")
        ax.set_xlabel(f"importance for {_LABELS.get(name, name)}")
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"parameter importances ({len(complete)} completed trials)", fontsize=10)
    return _save(fig, path)


def plot_pareto(study: optuna.Study, path: str | Path) -> Path:
    """Payoff against fairness for every completed trial, the Pareto-optimal ones joined (two objectives)."""
    names = metric_names(study)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    complete = _complete(study)
    if len(names) != 2:
        _note(ax, "the Pareto front needs a two-objective study (--objective both)")
    elif not complete:
        _note(ax, "no completed trial yet")
    else:
        front = sorted(study.best_trials, key=lambda t: t.values[0])
        ids = {t.number for t in front}
        others = [t for t in complete if t.number not in ids]
        ax.scatter(
            [t.values[0] for t in others],
            [t.values[1] for t in others],
            s=22,
            color="tab:gray",
            label="dominated",
        )
        ax.plot(
            [t.values[0] for t in front],
            [t.values[1] for t in front],
            "o-",
            color="tab:red",
            label="Pareto front",
        )
        for t in front:
            ax.annotate(
                str(t.number),
                (t.values[0], t.values[1]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
        ax.set_xlabel(_LABELS.get(names[0], names[0]))
        ax.set_ylabel(_LABELS.get(names[1], names[1]))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax.set_title(f"payoff / fairness: {study.study_name}", fontsize=10)
    return _save(fig, path)


def plot_param_slice(
    study: optuna.Study,
    param: str,
    path: str | Path,
    reference: float | None = None,
    reference_label: str = "",
) -> Path:
    """
    The objective(s) against one parameter over the completed trials, with an optional reference value (e.g.
    the paper's threshold 0.1).
    """
    names = metric_names(study)
    fig, axes = plt.subplots(1, len(names), figsize=(6.4 * len(names), 4.2), squeeze=False)
    complete = [t for t in _complete(study) if param in t.params]
    for i, (ax, name) in enumerate(zip(axes[0], names)):
        if not complete:
            _note(ax, f"no completed trial sampled {param!r}")
            continue
        xs = [t.params[param] for t in complete]
        ys = [t.values[i] for t in complete]
        ax.scatter(xs, ys, s=24, c=[t.number for t in complete], cmap="viridis")
        best = max(complete, key=lambda t: t.values[i])
        ax.scatter(
            [best.params[param]],
            [best.values[i]],
            s=90,
            facecolors="none",
            edgecolors="tab:red",
            label="best",
        )
        if reference is not None:
            ax.axvline(
                reference,
                color="tab:orange",
                linestyle="--",
                label=reference_label or f"{param} = {reference:g}",
            )
        ax.set_xlabel(param)
        ax.set_ylabel(_LABELS.get(name, name))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{param} (colour: trial number)", fontsize=10)
    return _save(fig, path)


def plot_intermediate(study: optuna.Study, path: str | Path) -> Path:
    """The reported values of every trial against the training steps; pruned trials in grey."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    trials = [t for t in study.get_trials(deepcopy=False) if t.intermediate_values]
    if not trials:
        _note(ax, "no intermediate values (multi-objective studies do not report)")
    for t in trials:
        steps = sorted(t.intermediate_values)
        color = "tab:gray" if t.state == TrialState.PRUNED else "tab:blue"
        ax.plot(steps, [t.intermediate_values[s] for s in steps], "-o", ms=2.5, lw=1, color=color, alpha=0.7)
    if trials:
        ax.plot([], [], color="tab:blue", label="complete / running")
        ax.plot([], [], color="tab:gray", label="pruned")
        ax.legend(fontsize=8)
        ax.set_xlabel("training steps")
        ax.set_ylabel(_LABELS.get(metric_names(study)[0], "value"))
        ax.grid(alpha=0.3)
    ax.set_title("intermediate values", fontsize=10)
    return _save(fig, path)


def write_plots(
    study: optuna.Study, folder: str | Path, slices: Sequence[str] = ("backoff_threshold",)
) -> list[Path]:
    """
    Write every plot of a study into ``folder``: ``history.png``, ``importances.png``, ``intermediate.png``,
    ``pareto.png`` (two objectives) and ``slice_<param>.png``.

    :param study: the study
    :param folder: the output folder
    :param slices: parameters to draw slices of (the backoff threshold gets the paper's 0.1 as reference)
    :return: the files written
    """
    folder = Path(folder)
    out = [
        plot_history(study, folder / "history.png"),
        plot_importances(study, folder / "importances.png"),
        plot_intermediate(study, folder / "intermediate.png"),
    ]
    if len(study.directions) == 2:
        out.append(plot_pareto(study, folder / "pareto.png"))
    for param in slices:
        ref = 0.1 if param == "backoff_threshold" else None
        out.append(plot_param_slice(study, param, folder / f"slice_{param}.png", ref, "paper's fixed 0.1"))
    return out
