"""Plots (PNG) and a Markdown table of final figures for a run folder."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import itertools

import matplotlib.pyplot as plt
import numpy as np

from sb3_draco.experiments.single_seat import load_games
from sb3_draco.experiments.stats import bootstrap_ci, iqm

#: Share of each run's games, at the end of training, that the final figures average over.
FINAL_FRACTION = 0.2


def _final_per_seed(cols: dict[str, np.ndarray], algo: str, metric: str) -> np.ndarray:
    values = []
    for seed in np.unique(cols["seed"][cols["algo"] == algo]):
        sel = (cols["algo"] == algo) & (cols["seed"] == seed)
        order = np.argsort(cols["timesteps"][sel], kind="stable")
        series = cols[metric][sel][order]
        series = series[~np.isnan(series)]
        if series.size:
            k = max(1, int(np.ceil(FINAL_FRACTION * series.size)))
            values.append(series[-k:].mean())
    return np.array(values)


def _curve(ax: plt.Axes, cols: dict[str, np.ndarray], algo: str, metric: str, n_bins: int = 20) -> None:
    sel = cols["algo"] == algo
    t = cols["timesteps"][sel]
    edges = np.linspace(0.0, t.max() + 1.0, n_bins + 1)
    centers, means, lows, highs = [], [], [], []
    for lo, hi in itertools.pairwise(edges):
        per_seed = []
        for seed in np.unique(cols["seed"][sel]):
            m = sel & (cols["seed"] == seed) & (cols["timesteps"] >= lo) & (cols["timesteps"] < hi)
            if m.any():
                per_seed.append(np.nanmean(cols[metric][m]))
        if per_seed:
            centers.append((lo + hi) / 2.0)
            means.append(float(np.mean(per_seed)))
            low, high = bootstrap_ci(np.array(per_seed))
            lows.append(low)
            highs.append(high)
    (line,) = ax.plot(centers, means, label=algo)
    ax.fill_between(centers, lows, highs, alpha=0.2, color=line.get_color())


def write_report(run_dir: str | Path) -> Path:
    """
    (Re)draw ``game_payoff.png`` and ``win_rate.png`` and write ``report.md`` in ``run_dir``.

    :return: the path of ``report.md``
    """
    run = Path(run_dir)
    cols = load_games(run)
    with np.errstate(invalid="ignore", divide="ignore"):
        cols["win_rate"] = np.where(cols["decisions"] > 0, cols["wins"] / cols["decisions"], np.nan)
    algos = list(dict.fromkeys(cols["algo"].tolist()))
    for metric, ylabel in (("game_payoff", "cumulated payoff per game"), ("win_rate", "wins per decision")):
        fig, ax = plt.subplots(figsize=(7, 4))
        for algo in algos:
            _curve(ax, cols, algo, metric)
        ax.set_xlabel("training decisions")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{ylabel} (mean over seeds, 95% bootstrap CI)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(run / f"{metric}.png", dpi=110)
        plt.close(fig)

    meta_path = run / "runs.json"
    meta = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.is_file() else {}
    lines = [
        f"# Run report: {run.name}",
        "",
        f"Final figures: mean of the last {int(FINAL_FRACTION * 100)}% of each run's games, then IQM and 95%",
        "percentile-bootstrap CI over seeds.",
        "",
        "| learner | seeds | games | payoff per game (IQM) | 95% CI | wins per decision (IQM) | bankruptcies per game |",
        "|---|---|---|---|---|---|---|",
    ]
    for algo in algos:
        pay = _final_per_seed(cols, algo, "game_payoff")
        win = _final_per_seed(cols, algo, "win_rate")
        bank = _final_per_seed(cols, algo, "bankruptcies")
        low, high = bootstrap_ci(pay, stat="iqm")
        n_games = int((cols["algo"] == algo).sum())
        lines.append(
            f"| {algo} | {pay.size} | {n_games} | {iqm(pay):.2f} | [{low:.2f}, {high:.2f}] | {iqm(win):.3f} | "
            f"{iqm(bank):.2f} |"
        )
    lines += ["", "![payoff](game_payoff.png)", "", "![win rate](win_rate.png)", ""]
    if meta.get("runs"):
        lines += ["| learner | seed | steps | seconds |", "|---|---|---|---|"]
        lines += [f"| {r['algo']} | {r['seed']} | {r['steps']} | {r['seconds']} |" for r in meta["runs"]]
        lines.append("")
    path = run / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
