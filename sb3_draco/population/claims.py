"""
The paper's evaluation claims as checks over population run folders.

Claims (section "Evaluation" of the DRACO2 paper):

* **C1** in FP-HETERO with the payoff signal, DRA agents earn more than CUR agents (C1a) and CUR agents more
  than SHT agents (C1b): run ``fp-hetero-payoff``;
* **C2** this costs fairness: the Jain index of ``fp-hetero-payoff`` is lower than that of the all-DRA
  population with the fairness signal (``fp-all-dra-fairness``);
* **C3** with the fairness signal, all-DRA agents get both a higher payoff (C3a) and a higher Jain index (C3b)
  than with the payoff signal (``fp-all-dra-fairness`` vs ``fp-all-dra-payoff``);
* **C4** the same pattern in SP: C1-C3 on ``sp-hetero-payoff``, ``sp-all-dra-payoff``, ``sp-all-dra-fairness``.

The figures compared are the final figures of :mod:`sb3_draco.population.results` (per seed, the mean over
its last 20 % of games). See :data:`VERDICT_RULE` for how a comparison becomes a verdict.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_draco.population.results import (
    Aggregate,
    Difference,
    RunData,
    aggregate,
    difference,
    final_per_seed,
    format_number,
    load_run,
    read_meta,
)
from sb3_draco.population.scenarios import SCENARIOS
from sb3_draco.population.schema import RUN_FILE

__all__ = [
    "CLAIM_RUNS",
    "MIN_SEEDS",
    "VERDICTS",
    "VERDICT_RULE",
    "ClaimResult",
    "claim_c1",
    "claim_c2",
    "claim_c3",
    "claim_c4",
    "claims_json",
    "combine_claims",
    "directional_claim",
    "evaluate_claims",
    "find_runs",
    "write_claims_markdown",
]

RunLike = str | Path | RunData

MIN_SEEDS = 3
VERDICTS: tuple[str, ...] = ("supported", "not supported", "inconclusive")
#: The scenarios (run folders) each claim reads.
CLAIM_RUNS: dict[str, tuple[str, ...]] = {
    "C1": ("fp-hetero-payoff",),
    "C2": ("fp-hetero-payoff", "fp-all-dra-fairness"),
    "C3": ("fp-all-dra-payoff", "fp-all-dra-fairness"),
    "C4": ("sp-hetero-payoff", "sp-all-dra-payoff", "sp-all-dra-fairness"),
}
VERDICT_RULE = (
    "Every comparison states A > B. Per seed the final figure is the mean over the last 20 % of that seed's "
    "games; the difference A - B is paired by seed when both sides have the same seeds (always within one run), "
    "unpaired otherwise, with a 95 % percentile bootstrap CI (2000 resamples; paired: of the mean per-seed "
    "difference; unpaired: of the difference of the means, both samples resampled). The comparison is "
    "**supported** if the CI lies entirely above 0, **not supported** if it lies entirely below 0 and "
    f"**inconclusive** if it contains 0 or fewer than {MIN_SEEDS} seeds (pairs) are available. A claim made of "
    "several comparisons is supported if all of them are, not supported if any of them is not, and "
    "inconclusive otherwise."
)


@dataclasses.dataclass(frozen=True)
class ClaimResult:
    """
    The verdict on one claim or one comparison of a claim.

    :param claim: id (``"C1"``, ``"C1a"``, ``"C4/C1b"`` ...)
    :param statement: what is claimed
    :param verdict: one of :data:`VERDICTS`
    :param reason: one line explaining the verdict
    :param n_seeds: seeds (pairs) the comparison rests on (composite: the smallest of its parts)
    :param a_name: the side claimed larger
    :param b_name: the other side
    :param a: per-seed values, IQM and CI of A (comparisons only)
    :param b: the same for B
    :param difference: ``A - B`` with its CI (comparisons only)
    :param parts: the comparisons of a composite claim
    """

    claim: str
    statement: str
    verdict: str
    reason: str
    n_seeds: int = 0
    a_name: str = ""
    b_name: str = ""
    a: Aggregate | None = None
    b: Aggregate | None = None
    difference: Difference | None = None
    parts: tuple[ClaimResult, ...] = ()

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(
                f"ClaimResult {self.claim}: verdict={self.verdict!r} is invalid: must be one of {VERDICTS}"
            )

    @property
    def leaves(self) -> tuple[ClaimResult, ...]:
        """The single comparisons (the claim itself when it has no parts)."""
        if not self.parts:
            return (self,)
        return tuple(leaf for p in self.parts for leaf in p.leaves)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (JSON-serialisable; NaN stays a float)."""
        out: dict[str, Any] = {
            "claim": self.claim,
            "statement": self.statement,
            "verdict": self.verdict,
            "reason": self.reason,
            "n_seeds": self.n_seeds,
        }
        if self.difference is not None:
            out.update(
                a_name=self.a_name,
                b_name=self.b_name,
                paired=self.difference.paired,
                difference=self.difference.mean,
                ci=list(self.difference.ci),
            )
        for side, agg in (("a", self.a), ("b", self.b)):
            if agg is not None:
                out[side] = {
                    "per_seed": {str(s): v for s, v in agg.values.items()},
                    "iqm": agg.iqm,
                    "mean": agg.mean,
                    "ci": list(agg.ci),
                }
        if self.parts:
            out["parts"] = [p.to_dict() for p in self.parts]
        return out


def directional_claim(
    claim: str,
    statement: str,
    a: Mapping[int, float],
    b: Mapping[int, float],
    a_name: str = "A",
    b_name: str = "B",
    paired: bool | None = None,
    min_seeds: int = MIN_SEEDS,
    level: float = 0.95,
    n_boot: int = 2000,
    seed: int = 0,
    a_unfinished: Collection[int] = (),
    b_unfinished: Collection[int] = (),
) -> ClaimResult:
    """
    Judge the claim ``A > B`` from per-seed values (see :data:`VERDICT_RULE`).

    :param claim: id
    :param statement: what is claimed
    :param a: ``{seed: value}`` of the side claimed larger
    :param b: ``{seed: value}`` of the other side
    :param a_name: description of A
    :param b_name: description of B
    :param paired: pair by seed (``None``: when both have the same seeds)
    :param min_seeds: fewest seeds (pairs) for a verdict other than inconclusive
    :param level: confidence level
    :param n_boot: bootstrap resamples
    :param seed: bootstrap seed
    :param a_unfinished: seeds of A that did not finish (flagged in :attr:`ClaimResult.a`)
    :param b_unfinished: the same for B
    """
    d = difference(a, b, paired=paired, level=level, n_boot=n_boot, seed=seed)
    agg_a = aggregate(a, incomplete=a_unfinished, level=level, n_boot=n_boot, seed=seed)
    agg_b = aggregate(b, incomplete=b_unfinished, level=level, n_boot=n_boot, seed=seed)
    kind = "paired" if d.paired else "unpaired"
    lo, hi = d.ci
    span = f"A - B = {format_number(d.mean)}, 95 % CI [{format_number(lo)}, {format_number(hi)}] ({kind}, n={d.n})"
    if d.n < min_seeds:
        verdict, reason = "inconclusive", f"only {d.n} seed(s) ({kind}), at least {min_seeds} needed"
    elif lo > 0.0:
        verdict, reason = "supported", f"{span} lies above 0"
    elif hi < 0.0:
        verdict, reason = "not supported", f"{span} lies below 0: the opposite holds"
    else:
        verdict, reason = "inconclusive", f"{span} contains 0"
    return ClaimResult(
        claim=claim,
        statement=statement,
        verdict=verdict,
        reason=reason,
        n_seeds=d.n,
        a_name=a_name,
        b_name=b_name,
        a=agg_a,
        b=agg_b,
        difference=d,
    )


def combine_claims(claim: str, statement: str, parts: Sequence[ClaimResult]) -> ClaimResult:
    """
    A claim made of several comparisons: supported if all are, not supported if any is not, else inconclusive.

    :param claim: id
    :param statement: what is claimed
    :param parts: the comparisons (or sub-claims)
    """
    if not parts:
        raise ValueError(f"combine_claims {claim}: parts is empty: need at least one comparison")
    failed = [p.claim for p in parts if p.verdict == "not supported"]
    open_ = [p.claim for p in parts if p.verdict == "inconclusive"]
    if failed:
        verdict, reason = "not supported", f"not supported: {', '.join(failed)}"
    elif open_:
        verdict, reason = "inconclusive", f"inconclusive: {', '.join(open_)}"
    else:
        verdict, reason = "supported", f"all {len(parts)} parts supported"
    if verdict != "supported":
        first = next(p for p in parts if p.claim in (failed or open_))
        reason += f" ({first.claim}: {first.reason})"
    return ClaimResult(
        claim=claim,
        statement=statement,
        verdict=verdict,
        reason=reason,
        n_seeds=min(p.n_seeds for p in parts),
        parts=tuple(parts),
    )


def _missing(claim: str, statement: str, what: Sequence[str]) -> ClaimResult:
    return ClaimResult(
        claim=claim,
        statement=statement,
        verdict="inconclusive",
        reason=f"run(s) not given: {', '.join(what)}",
    )


def _load(run: RunLike) -> RunData:
    return run if isinstance(run, RunData) else load_run(run)


def _check(
    run: RunData, claim: str, role: str, signal: str, labels: Sequence[str], only: bool = False
) -> None:
    if run.signals != (signal,):
        raise ValueError(
            f"{claim}: the {role} run {run.path} must use the {signal} signal, but its games.csv has signal(s) "
            f"{list(run.signals)}"
        )
    lacking = [lab for lab in labels if lab not in run.labels]
    if lacking or (only and set(run.labels) != set(labels)):
        need = f"exactly {list(labels)}" if only else f"at least {list(labels)}"
        raise ValueError(
            f"{claim}: the {role} run {run.path} must hold the algorithm type(s) {need}, it has {list(run.labels)}"
        )


def claim_c1(hetero_payoff: RunLike | None, claim: str = "C1", game: str = "FP") -> ClaimResult:
    """
    C1: with heterogeneous agents and the payoff signal, DRA earns more than CUR and CUR more than SHT.

    :param hetero_payoff: the ``<game>-hetero-payoff`` run (``None``: not available)
    :param claim: id
    :param game: ``"FP"`` or ``"SP"`` (for the statement)
    """
    statement = (
        f"In {game}-HETERO with the payoff signal, DRA agents earn a higher payoff than CUR agents, "
        "and CUR agents a higher one than SHT agents"
    )
    if hetero_payoff is None:
        return _missing(claim, statement, [f"{game.lower()}-hetero-payoff"])
    run = _load(hetero_payoff)
    _check(run, claim, f"{game}-HETERO payoff-signal", "payoff", ("DRA", "CUR", "SHT"))
    pay = final_per_seed(run, "game_payoff")
    name = run.scenario
    parts = [
        directional_claim(
            f"{claim}a",
            f"{game}-HETERO, payoff signal: DRA payoff > CUR payoff",
            pay["DRA"],
            pay["CUR"],
            f"DRA payoff in {name}",
            f"CUR payoff in {name}",
            paired=True,
            a_unfinished=run.incomplete,
            b_unfinished=run.incomplete,
        ),
        directional_claim(
            f"{claim}b",
            f"{game}-HETERO, payoff signal: CUR payoff > SHT payoff",
            pay["CUR"],
            pay["SHT"],
            f"CUR payoff in {name}",
            f"SHT payoff in {name}",
            paired=True,
            a_unfinished=run.incomplete,
            b_unfinished=run.incomplete,
        ),
    ]
    return combine_claims(claim, statement, parts)


def claim_c2(
    hetero_payoff: RunLike | None, all_dra_fairness: RunLike | None, claim: str = "C2", game: str = "FP"
) -> ClaimResult:
    """
    C2: the payoff-driven heterogeneous population is less fair than all-DRA agents with the fairness signal.

    :param hetero_payoff: the ``<game>-hetero-payoff`` run
    :param all_dra_fairness: the ``<game>-all-dra-fairness`` run
    :param claim: id
    :param game: ``"FP"`` or ``"SP"``
    """
    statement = (
        f"The payoff ranking costs fairness: the Jain index of {game}-HETERO with the payoff signal is lower than "
        f"that of all-DRA agents with the fairness signal"
    )
    g = game.lower()
    absent = [
        n
        for n, r in ((f"{g}-hetero-payoff", hetero_payoff), (f"{g}-all-dra-fairness", all_dra_fairness))
        if r is None
    ]
    if absent:
        return _missing(claim, statement, absent)
    assert hetero_payoff is not None and all_dra_fairness is not None
    het, fair = _load(hetero_payoff), _load(all_dra_fairness)
    _check(het, claim, f"{game}-HETERO payoff-signal", "payoff", ("DRA", "CUR", "SHT"))
    _check(fair, claim, f"{game} all-DRA fairness-signal", "fairness", ("DRA",), only=True)
    part = directional_claim(
        claim,
        statement,
        final_per_seed(fair, "jain", by="all")["all"],
        final_per_seed(het, "jain", by="all")["all"],
        f"Jain index in {fair.scenario}",
        f"Jain index in {het.scenario}",
        a_unfinished=fair.incomplete,
        b_unfinished=het.incomplete,
    )
    return part


def claim_c3(
    all_dra_payoff: RunLike | None, all_dra_fairness: RunLike | None, claim: str = "C3", game: str = "FP"
) -> ClaimResult:
    """
    C3: with the fairness signal all-DRA agents get a higher payoff and a higher Jain index than with the
    payoff signal.

    :param all_dra_payoff: the ``<game>-all-dra-payoff`` run
    :param all_dra_fairness: the ``<game>-all-dra-fairness`` run
    :param claim: id
    :param game: ``"FP"`` or ``"SP"``
    """
    statement = (
        f"In {game} with all-DRA agents, the fairness signal gives both a higher payoff per agent and a higher "
        "Jain index than the payoff signal"
    )
    g = game.lower()
    absent = [
        n
        for n, r in ((f"{g}-all-dra-payoff", all_dra_payoff), (f"{g}-all-dra-fairness", all_dra_fairness))
        if r is None
    ]
    if absent:
        return _missing(claim, statement, absent)
    assert all_dra_payoff is not None and all_dra_fairness is not None
    pay, fair = _load(all_dra_payoff), _load(all_dra_fairness)
    _check(pay, claim, f"{game} all-DRA payoff-signal", "payoff", ("DRA",), only=True)
    _check(fair, claim, f"{game} all-DRA fairness-signal", "fairness", ("DRA",), only=True)
    parts = []
    for suffix, metric, what in (("a", "game_payoff", "payoff per agent"), ("b", "jain", "Jain index")):
        parts.append(
            directional_claim(
                f"{claim}{suffix}",
                f"{game} all-DRA: {what} with fairness signal > with payoff signal",
                final_per_seed(fair, metric, by="all")["all"],
                final_per_seed(pay, metric, by="all")["all"],
                f"{what} in {fair.scenario}",
                f"{what} in {pay.scenario}",
                a_unfinished=fair.incomplete,
                b_unfinished=pay.incomplete,
            )
        )
    return combine_claims(claim, statement, parts)


def claim_c4(
    sp_hetero_payoff: RunLike | None,
    sp_all_dra_payoff: RunLike | None,
    sp_all_dra_fairness: RunLike | None,
    claim: str = "C4",
) -> ClaimResult:
    """
    C4: the pattern of C1-C3 holds in the second-price forward auction (SP).

    :param sp_hetero_payoff: the ``sp-hetero-payoff`` run
    :param sp_all_dra_payoff: the ``sp-all-dra-payoff`` run
    :param sp_all_dra_fairness: the ``sp-all-dra-fairness`` run
    :param claim: id
    """
    loaded = [
        None if r is None else _load(r) for r in (sp_hetero_payoff, sp_all_dra_payoff, sp_all_dra_fairness)
    ]
    het, pay, fair = loaded
    parts = [
        claim_c1(het, f"{claim}/C1", "SP"),
        claim_c2(het, fair, f"{claim}/C2", "SP"),
        claim_c3(pay, fair, f"{claim}/C3", "SP"),
    ]
    return combine_claims(claim, "The same pattern holds in SP: C1, C2 and C3 on the sp-* runs", parts)


def find_runs(root: str | Path) -> dict[str, Path]:
    """
    The run folders (kind ``"train"``) directly under ``root``, by the scenario named in their ``run.json``.

    :param root: a folder holding run folders
    :return: ``{scenario: folder}``
    """
    base = Path(root)
    if not base.is_dir():
        raise ValueError(f"find_runs: {str(base)!r} does not exist or is not a folder")
    found: dict[str, Path] = {}
    for sub in sorted(p for p in base.iterdir() if (p / RUN_FILE).is_file()):
        meta = read_meta(sub)
        if meta["kind"] != "train":
            continue
        name = str(meta.get("scenario") or sub.name)
        if name in found:
            raise ValueError(
                f"find_runs: {found[name]} and {sub} are both runs of the scenario {name!r}: pass the run folders "
                "to evaluate_claims explicitly"
            )
        found[name] = sub
    return found


def evaluate_claims(runs: Mapping[str, RunLike]) -> list[ClaimResult]:
    """
    C1-C4 over the given runs; a claim whose runs are missing is inconclusive (reason names them).

    :param runs: run folders (or loaded runs) by scenario name, e.g. ``find_runs("runs/")``
    :return: ``[C1, C2, C3, C4]``
    """
    wanted = {n for names in CLAIM_RUNS.values() for n in names}
    loaded: dict[str, RunData] = {}
    for name, run in runs.items():
        if name not in wanted:
            continue
        data = _load(run)
        if data.scenario in SCENARIOS and data.scenario != name:
            raise ValueError(
                f"evaluate_claims: the run given as {name!r} ({data.path}) is a run of the scenario "
                f"{data.scenario!r} ({RUN_FILE})"
            )
        loaded[name] = data
    get = loaded.get
    return [
        claim_c1(get("fp-hetero-payoff")),
        claim_c2(get("fp-hetero-payoff"), get("fp-all-dra-fairness")),
        claim_c3(get("fp-all-dra-payoff"), get("fp-all-dra-fairness")),
        claim_c4(get("sp-hetero-payoff"), get("sp-all-dra-payoff"), get("sp-all-dra-fairness")),
    ]


def _agg_cell(a: Aggregate | None) -> str:
    if a is None or not a.n_seeds:
        return "n/a"
    return f"{format_number(a.iqm)} [{format_number(a.ci[0])}, {format_number(a.ci[1])}]"


def _per_seed(a: Aggregate | None) -> str:
    if a is None or not a.n_seeds:
        return "none"
    return ", ".join(f"{s}{'*' if s in a.flagged else ''}: {format_number(v)}" for s, v in a.values.items())


def write_claims_markdown(results: Sequence[ClaimResult]) -> str:
    """
    Markdown of claim verdicts: a summary table (claim, statement, verdict, reason), a table of every comparison
    (A and B with IQM [95 % CI] over seeds, A - B with its CI, seeds, verdict), the per-seed values and the
    verdict rule.

    :param results: e.g. :func:`evaluate_claims`
    :return: the Markdown text
    """
    lines = ["| claim | statement | verdict | reason |", "|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.claim} | {r.statement} | **{r.verdict}** | {r.reason} |")
    lines += [
        "",
        "| comparison | A (claimed larger) | B | A: IQM [95% CI] | B: IQM [95% CI] | A - B: mean [95% CI] | seeds | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    leaves = [leaf for r in results for leaf in r.leaves]
    details = []
    for leaf in leaves:
        d = leaf.difference
        if d is None:
            lines.append(
                f"| {leaf.claim} | n/a | n/a | n/a | n/a | n/a | 0 | {leaf.verdict} ({leaf.reason}) |"
            )
            continue
        diff = (
            f"{format_number(d.mean)} [{format_number(d.ci[0])}, {format_number(d.ci[1])}]" if d.n else "n/a"
        )
        kind = "paired" if d.paired else "unpaired"
        lines.append(
            f"| {leaf.claim} | {leaf.a_name} | {leaf.b_name} | {_agg_cell(leaf.a)} | {_agg_cell(leaf.b)} | {diff} | "
            f"{d.n} ({kind}) | {leaf.verdict} |"
        )
        details.append(f"- {leaf.claim}: A = {{{_per_seed(leaf.a)}}}; B = {{{_per_seed(leaf.b)}}}")
    if details:
        lines += ["", "Per-seed final figures (seed: value; * unfinished seed):", "", *details]
    lines += ["", f"Verdict rule: {VERDICT_RULE}", ""]
    return "\n".join(lines)


def claims_json(results: Sequence[ClaimResult]) -> str:
    """The results as JSON text (for archiving next to the Markdown)."""
    return json.dumps([r.to_dict() for r in results], indent=2)
