"""
Markdown reports and ``summary.csv`` of population runs (``sb3-draco report RUN_DIR``).

:func:`write_report` dispatches on the folder's kind: a run folder (``"train"``) gets its figures, the table
of final figures and its plots; a comparison folder (``"compare"``) gets a report for every population and
the homogeneous-vs-mixed comparison. :func:`compare_signals` sets two run folders side by side (payoff signal
vs fairness signal).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_draco.population.plots import (
    PLOT_DIR,
    plot_compare,
    plot_run,
    plot_signal_curves,
    plot_signals,
    signal_groups,
)
from sb3_draco.population.reference import field_description, reference_per_seed
from sb3_draco.population.results import (
    FINAL_FRACTION,
    METRICS,
    MIN_CI_SEEDS,
    Aggregate,
    CompareData,
    RunData,
    aggregate,
    difference,
    final_figures,
    final_per_seed,
    format_number,
    homogeneous_vs_mixed,
    load_compare,
    load_run,
    population_roles,
    read_meta,
)

__all__ = ["REPORT_FILE", "SUMMARY_COLUMNS", "SUMMARY_FILE", "compare_signals", "write_report"]

REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.csv"
#: Columns of ``summary.csv``: one row per population, group (label) and metric; ``per_seed`` is
#: ``seed:value`` pairs joined by ``;``, ``unfinished`` the unfinished seeds among them.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "population",
    "label",
    "metric",
    "n_seeds",
    "iqm",
    "ci_low",
    "ci_high",
    "mean",
    "per_seed",
    "unfinished",
)

#: Metrics of the two tables of a report (the first holds the paper's performance measures).
_MAIN = ("game_payoff", "jain", "welfare", "bankruptcies", "wins")
_BEHAVIOUR = ("mean_price", "backoff_rate", "intrinsic_reward", "forward_loss")
_TITLES = {
    "game_payoff": "payoff per game",
    "jain": "Jain index",
    "welfare": "welfare",
    "bankruptcies": "bankruptcies per game",
    "wins": "wins per game",
    "mean_price": "mean bid price",
    "backoff_rate": "backoff rate",
    "intrinsic_reward": "intrinsic reward",
    "forward_loss": "forward loss",
}
_PLOT_CAPTIONS = {
    "payoff": "Payoff per agent, by algorithm type",
    "payoff_per_learner": "Payoff per learner",
    "jain": "Fairness performance (Jain index)",
    "welfare": "Social welfare",
    "curiosity": "Intrinsic reward and forward-model loss",
}


# ---------------------------------------------------------------------------------------------- formatting
_num = format_number


def _seed_values(values: Mapping[int, float]) -> str:
    return ", ".join(f"{_num(v)} (seed {s})" for s, v in values.items())


def _cell(a: Aggregate, n_expected: int) -> str:
    if not a.n_seeds:
        return "n/a"
    if a.n_seeds < MIN_CI_SEEDS:
        return _seed_values(a.values)
    text = f"{_num(a.iqm)} [{_num(a.ci[0])}, {_num(a.ci[1])}]"
    if a.n_seeds != n_expected:
        text += f" (n={a.n_seeds})"
    return text


#: Row name of the scripted field's figures in the same games.
REFERENCE_ROW = "reference: scripted field"


def _table(rows: Mapping[str, Mapping[str, Aggregate]], metrics: Sequence[str], n_seeds: int) -> list[str]:
    head = "| type | " + " | ".join(_TITLES.get(m, m) for m in metrics) + " |"
    out = [head, "|---" * (len(metrics) + 1) + "|"]
    for group, figs in rows.items():
        name = "all agents" if group == "all" else f"*{group}*" if group == REFERENCE_ROW else group
        out.append(
            f"| {name} | "
            + " | ".join(_cell(figs[m], n_seeds) if m in figs else "n/a" for m in metrics)
            + " |"
        )
    return out


_REFERENCE_CACHE: dict[str, dict[str, Aggregate]] = {}


def _reference(run: RunData) -> dict[str, Aggregate]:
    """The scripted field's final figures in ``run``'s games (cached: the populations of a comparison share them)."""
    import json

    key = json.dumps(
        {k: run.meta.get(k) for k in ("population", "steps")} | {"seeds": list(run.seeds)},
        sort_keys=True,
        default=str,
    )
    if key not in _REFERENCE_CACHE:
        per = reference_per_seed(run.meta, run.seeds, _MAIN)
        _REFERENCE_CACHE[key] = {m: aggregate(v) for m, v in per.items()}
    return _REFERENCE_CACHE[key]


def _reference_note(run: RunData) -> str:
    pop = _mapping(run.meta.get("population"))
    n = _mapping(pop.get("config")).get("n_bidders", "?")
    field = field_description(int(n)) if isinstance(n, int) else "see sb3_draco.population.reference"
    return (
        f"*{REFERENCE_ROW}*: every seat played by scripted bidders ({field}) in the same games (game, parallel "
        "games, steps and engine seed of each seed), reduced the same way: read a payoff against it."
    )


def _summary_rows(population: str, table: Mapping[str, Mapping[str, Aggregate]]) -> list[dict[str, Any]]:
    rows = []
    for group, figs in table.items():
        for metric, a in figs.items():
            rows.append(
                {
                    "population": population,
                    "label": group,
                    "metric": metric,
                    "n_seeds": a.n_seeds,
                    "iqm": repr(a.iqm),
                    "ci_low": repr(a.ci[0]),
                    "ci_high": repr(a.ci[1]),
                    "mean": repr(a.mean),
                    "per_seed": ";".join(f"{s}:{v!r}" for s, v in a.values.items()),
                    "unfinished": ";".join(str(s) for s in a.flagged),
                }
            )
    return rows


def _write_summary(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    with path.open("w", encoding="utf-8", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def _run_table(run: RunData) -> dict[str, dict[str, Aggregate]]:
    table = final_figures(run, METRICS)
    if len(run.labels) > 1:
        table.update(final_figures(run, METRICS, by="all"))
    reference = _reference(run)
    if reference:
        table[REFERENCE_ROW] = reference
    return table


def _final_note(n_seeds: int | None = None) -> str:
    few = (
        f" **With {n_seeds} seed(s) the cells list each seed's value: a confidence interval needs at least "
        f"{MIN_CI_SEEDS} seeds** (from fewer, a bootstrap CI is only the range of the values)."
        if n_seeds is not None and n_seeds < MIN_CI_SEEDS
        else ""
    )
    return (
        f"Final figures: per seed, the mean over the last {round(FINAL_FRACTION * 100)} % of its games (by the step "
        "at which they ended) of the type's bidders; over seeds, the interquartile mean (IQM) with the 95 % "
        "percentile-bootstrap confidence interval of the IQM in brackets (rliable-style), or each seed's value "
        f"when fewer than {MIN_CI_SEEDS} seeds have one. `(n=k)`: only k seeds have a value; n/a: no value (e.g. "
        "no curiosity module). The Jain index and the welfare are figures of a whole game, the same for every "
        "bidder of the game." + few
    )


def _mapping(value: Any) -> Mapping[str, Any]:
    return value if isinstance(value, Mapping) else {}


def _describe(run: RunData, heading: str = "##") -> list[str]:
    meta = run.meta
    pop = _mapping(meta.get("population"))
    config = _mapping(pop.get("config"))
    lines = [f"{heading} What was run", ""]
    lines.append(f"- scenario: `{run.scenario}`; extrinsic signal: {', '.join(run.signals) or 'n/a'}")
    if config:
        game = ", ".join(
            f"{k}={config[k]}"
            for k in (
                "mechanism",
                "direction",
                "mode",
                "rules",
                "n_bidders",
                "game_length",
                "extrinsic_signal",
            )
            if k in config
        )
        lines.append(f"- game: {game}")
    if pop:
        lines.append(
            f"- population: n_games={pop.get('n_games', '?')}, history={pop.get('history', '?')}, "
            f"action_mode={pop.get('action_mode', '?')}"
        )
    lines.append(f"- steps per seed: {meta.get('steps', '?')}")
    status = [f"{s}" + (" (unfinished)" if s in run.incomplete else "") for s in run.seeds]
    lines.append(f"- seeds with data: {', '.join(status)}")
    if run.missing:
        lines.append(f"- seeds without any recorded game (left out): {', '.join(map(str, run.missing))}")
    if meta.get("command"):
        cmd = meta["command"]
        lines.append(f"- command: `{' '.join(map(str, cmd)) if isinstance(cmd, list) else cmd}`")
    versions = meta.get("versions")
    if isinstance(versions, Mapping) and versions:
        lines.append("- versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    learners = pop.get("learners") if isinstance(pop.get("learners"), list) else []
    if learners:
        lines += ["", "| learner | algo | type | seats | reward mode |", "|---|---|---|---|---|"]
        labels = {name: run.label_of(name) for name in run.learners}
        for ls in learners:
            if not isinstance(ls, Mapping):
                continue
            name = str(ls.get("name", "?"))
            seats = ", ".join(map(str, ls.get("seats", [])))
            lines.append(
                f"| {name} | {ls.get('algo', '?')} | {labels.get(name, '?')} | {seats} | "
                f"{ls.get('reward_mode', '?')} |"
            )
    if run.incomplete:
        lines += [
            "",
            f"**Unfinished seeds** (no `done.json`): {', '.join(map(str, run.incomplete))}. They are included; "
            "their final window is the last part of what they recorded so far.",
        ]
    if run.warnings:
        lines += ["", "Warnings:", *[f"- {w}" for w in run.warnings]]
    return lines


def _per_seed_payoff(run: RunData) -> list[str]:
    per = final_per_seed(run, "game_payoff")
    head = "| type | " + " | ".join(f"seed {s}" + ("*" if s in run.incomplete else "") for s in run.seeds)
    lines = [head + " |", "|---" * (len(run.seeds) + 1) + "|"]
    for group, values in per.items():
        lines.append(
            f"| {group} | " + " | ".join(_num(values[s]) if s in values else "n/a" for s in run.seeds) + " |"
        )
    if run.incomplete:
        lines += ["", "\\* unfinished seed"]
    return lines


def _train_report(
    run: RunData, title: str
) -> tuple[list[str], list[dict[str, Any]], dict[str, dict[str, Aggregate]]]:
    table = _run_table(run)
    plots = plot_run(run, run.path / PLOT_DIR)
    n = len(run.seeds)
    lines = [f"# {title}", "", *_describe(run), "", "## Final figures", "", _final_note(n), ""]
    behaviour = {g: figs for g, figs in table.items() if g != REFERENCE_ROW}
    lines += ["Performance:", "", *_table(table, _MAIN, n), ""]
    if REFERENCE_ROW in table:
        lines += [_reference_note(run), ""]
    lines += ["Behaviour and learning:", "", *_table(behaviour, _BEHAVIOUR, n), ""]
    lines += ["Final payoff per game, per seed:", "", *_per_seed_payoff(run), "", "## Plots", ""]
    for name, path in plots.items():
        lines += [f"![{_PLOT_CAPTIONS.get(name, name)}]({PLOT_DIR}/{path.name})", ""]
    if "curiosity" not in plots:
        lines += ["(No learner logged intrinsic reward or forward loss: no curiosity plot.)", ""]
    return lines, _summary_rows(run.scenario, table), table


def write_report(run_dir: str | Path) -> Path:
    """
    Write ``RUN_DIR/report.md``, ``RUN_DIR/summary.csv`` and the PNGs in ``RUN_DIR/plots/``.

    A comparison folder also gets a report in every population's sub-folder.

    :param run_dir: a run folder (kind ``"train"``) or a comparison folder (kind ``"compare"``)
    :return: the path of ``report.md``
    """
    root = Path(run_dir)
    meta = read_meta(root)
    if meta["kind"] == "compare":
        return _write_compare_report(load_compare(root))
    run = load_run(root)
    lines, rows, _ = _train_report(run, f"Population run report: {root.name}")
    _write_summary(root / SUMMARY_FILE, rows)
    path = root / REPORT_FILE
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _write_compare_report(compare: CompareData) -> Path:
    root = compare.path
    roles = population_roles(compare)
    rows: list[dict[str, Any]] = []
    sections: list[str] = []
    for name, run in compare.populations.items():
        lines, sub_rows, table = _train_report(run, f"Population run report: {root.name}/{name}")
        _write_summary(run.path / SUMMARY_FILE, sub_rows)
        (run.path / REPORT_FILE).write_text("\n".join(lines), encoding="utf-8")
        for r in sub_rows:
            rows.append({**r, "population": name})
        sections += [
            f"### {name} ({roles[name]}; [full report]({name}/{REPORT_FILE}))",
            "",
            *_table(table, _MAIN, len(run.seeds)),
            "",
        ]
    plot = plot_compare(compare, root / PLOT_DIR / "compare.png")
    lines = [f"# Comparison report: {root.name}", ""]
    if compare.meta.get("scenario"):
        lines.append(f"- base scenario: `{compare.meta['scenario']}`")
    lines.append(
        f"- steps per seed: {compare.meta.get('steps', '?')}; seeds: {compare.meta.get('seeds', '?')}"
    )
    if compare.meta.get("command"):
        cmd = compare.meta["command"]
        lines.append(f"- command: `{' '.join(map(str, cmd)) if isinstance(cmd, list) else cmd}`")
    lines.append(
        "- populations: "
        + ", ".join(f"`{n}` ({roles[n]}, {len(r.seeds)} seeds)" for n, r in compare.populations.items())
    )
    if compare.missing:
        lines.append(f"- **not started yet** (left out): {', '.join(f'`{n}`' for n in compare.missing)}")
    unfinished = [
        f"{n}: {', '.join(map(str, r.incomplete))}" for n, r in compare.populations.items() if r.incomplete
    ]
    if unfinished:
        lines.append(f"- **unfinished seeds** (included): {'; '.join(unfinished)}")
    fewest = min(len(r.seeds) for r in compare.populations.values())
    lines += ["", "## Homogeneous vs mixed population", "", _final_note(fewest), ""]
    lines += _homo_vs_mixed_table(compare, roles)
    first = next(iter(compare.populations.values()))
    reference = _reference(first)
    if reference:
        lines += [
            "",
            f"*{REFERENCE_ROW}*, payoff per game: {_cell(reference['game_payoff'], len(first.seeds))}. ",
        ]
        lines[-1] += _reference_note(first)
    lines += ["", f"![Homogeneous vs mixed]({PLOT_DIR}/{plot.name})", "", "## Populations", "", *sections]
    _write_summary(root / SUMMARY_FILE, rows)
    path = root / REPORT_FILE
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _homo_vs_mixed_table(compare: CompareData, roles: Mapping[str, str]) -> list[str]:
    table = homogeneous_vs_mixed(compare, "game_payoff")
    mixed = [p for p, r in roles.items() if r == "mixed"]
    head = ["type", "homogeneous: payoff"] + [
        c for p in mixed for c in (f"{p}: payoff", f"{p} - homogeneous")
    ]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for label, per_pop in table.items():
        homo = [p for p in per_pop if roles[p] == "homogeneous"]
        h = per_pop[homo[0]] if homo else None
        n_h = len(compare.populations[homo[0]].seeds) if homo else 0
        cells = [_cell(h, n_h) if h is not None else "n/a"]
        for p in mixed:
            m = per_pop.get(p)
            if m is None:
                cells += ["n/a", "n/a"]
                continue
            cells.append(_cell(m, len(compare.populations[p].seeds)))
            cells.append(_diff_cell(m, h) if h is not None else "n/a")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Differences: mean [95 % bootstrap CI], paired by seed when the seeds match (the CI needs {MIN_CI_SEEDS} "
        "seeds or more).",
    ]
    return lines


def _diff_cell(a: Aggregate, b: Aggregate) -> str:
    d = difference(a.values, b.values)
    if not d.n:
        return "n/a"
    kind = "paired" if d.paired else "unpaired"
    if d.n < MIN_CI_SEEDS:
        per = f"; per seed {_seed_values({s: a.values[s] - b.values[s] for s in d.seeds})}" if d.seeds else ""
        return f"{_num(d.mean)} ({kind}, n={d.n}{per}; no CI under {MIN_CI_SEEDS} seeds)"
    return f"{_num(d.mean)} [{_num(d.ci[0])}, {_num(d.ci[1])}] ({kind}, n={d.n})"


def compare_signals(payoff_run: str | Path, fairness_run: str | Path, out_dir: str | Path) -> Path:
    """
    Payoff signal vs fairness signal: the two runs' final payoff, Jain index and welfare side by side, with the
    difference (fairness - payoff) and its CI, plus ``plots/signals.png`` (final figures) and
    ``plots/signal_curves.png`` (over training).

    :param payoff_run: run folder with the payoff signal (e.g. ``fp-all-dra-payoff``)
    :param fairness_run: run folder with the fairness signal (e.g. ``fp-all-dra-fairness``)
    :param out_dir: folder for ``signals.md``, ``signals.csv`` and ``plots/`` (created)
    :return: the path of ``signals.md``
    """
    pay, fair = load_run(payoff_run), load_run(fairness_run)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    groups = signal_groups(pay, fair)
    if not groups:
        raise ValueError(
            f"compare_signals: the runs share no algorithm type: {pay.path} has {list(pay.labels)}, "
            f"{fair.path} has {list(fair.labels)}"
        )
    points = plot_signals(pay, fair, out / PLOT_DIR / "signals.png")
    curves = plot_signal_curves(pay, fair, out / PLOT_DIR / "signal_curves.png")
    metrics = ("game_payoff", "jain", "welfare")
    tables = []
    for run in (pay, fair):
        t = final_figures(run, metrics)
        if "all" in groups:
            t.update(final_figures(run, metrics, by="all"))
        tables.append(t)
    lines = [
        "# Payoff signal vs fairness signal",
        "",
        f"- payoff signal: `{pay.path}` (scenario `{pay.scenario}`, signal {', '.join(pay.signals)}, "
        f"{len(pay.seeds)} seeds)",
        f"- fairness signal: `{fair.path}` (scenario `{fair.scenario}`, signal {', '.join(fair.signals)}, "
        f"{len(fair.seeds)} seeds)",
    ]
    for run, want in ((pay, "payoff"), (fair, "fairness")):
        if run.signals != (want,):
            lines.append(
                f"- **note**: `{run.path}` was expected to use the {want} signal, its games say {run.signals}"
            )
        if run.incomplete:
            lines.append(
                f"- **unfinished seeds** in `{run.path}` (included): {', '.join(map(str, run.incomplete))}"
            )
    lines += [
        "",
        _final_note(min(len(pay.seeds), len(fair.seeds))),
        "Difference: fairness - payoff signal, mean [95 % bootstrap CI], paired by seed when the seeds match.",
        "",
        "| type | metric | payoff signal | fairness signal | fairness - payoff |",
        "|---|---|---|---|---|",
    ]
    rows: list[dict[str, Any]] = []
    for g in groups:
        for m in metrics:
            a, b = tables[0][g][m], tables[1][g][m]
            name = "all agents" if g == "all" else g
            lines.append(
                f"| {name} | {_TITLES[m]} | {_cell(a, len(pay.seeds))} | {_cell(b, len(fair.seeds))} | "
                f"{_diff_cell(b, a)} |"
            )
    rows += _summary_rows(f"payoff:{pay.scenario}", {g: tables[0][g] for g in groups})
    rows += _summary_rows(f"fairness:{fair.scenario}", {g: tables[1][g] for g in groups})
    lines += [
        "",
        f"![Final payoff and Jain index]({PLOT_DIR}/{points.name})",
        "",
        f"![Over training]({PLOT_DIR}/{curves.name})",
        "",
    ]
    _write_summary(out / "signals.csv", rows)
    path = out / "signals.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
