"""
Read population run folders (layout of :mod:`sb3_draco.population.schema`) into tidy tables and compute the
figures reported over seeds.

Tables are plain ``dict[str, np.ndarray]`` (one array per column, one entry per row): text columns are
``str`` arrays, counts and identifiers ``int64``, everything else ``float64``.

*Final figures*: for every seed, the mean of a metric over the rows of its last :data:`FINAL_FRACTION` of
games (ordered by the ``step`` at which they ended; the same window for every label of the seed, so per-game
quantities such as the Jain index are compared on the same games), then, over seeds, the interquartile mean
with a 95 % percentile-bootstrap confidence interval (:mod:`sb3_draco.experiments.stats`). Seeds without
``done.json`` (still running or aborted) are included and flagged.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_draco.experiments.stats import bootstrap_ci, iqm
from sb3_draco.population.schema import GAME_COLUMNS, RUN_FILE, TRAIN_COLUMNS, seed_dir_name

__all__ = [
    "DONE_FILE",
    "FINAL_FRACTION",
    "GAMES_FILE",
    "METRICS",
    "MIN_CI_SEEDS",
    "RUN_KINDS",
    "TRAIN_FILE",
    "Aggregate",
    "CompareData",
    "Curve",
    "Difference",
    "RunData",
    "aggregate",
    "curve",
    "difference",
    "final_figures",
    "final_per_seed",
    "final_window",
    "format_number",
    "homogeneous_vs_mixed",
    "load_compare",
    "load_run",
    "population_roles",
    "read_games_table",
    "read_meta",
]

#: Share of each seed's games, at the end of training, that the final figures average over.
FINAL_FRACTION = 0.2
#: Fewest seeds for a confidence interval: from one or two values a percentile bootstrap only returns their
#: range, so below this the tables show every seed's value and the CIs are NaN.
MIN_CI_SEEDS = 3
#: Metrics of the final-figure tables (columns of ``games.csv``).
METRICS: tuple[str, ...] = (
    "game_payoff",
    "jain",
    "welfare",
    "bankruptcies",
    "wins",
    "mean_price",
    "backoff_rate",
    "intrinsic_reward",
    "forward_loss",
)
#: Metrics that may be taken from ``train.csv`` (key of the same name, bare or ``train/<name>``) when
#: ``games.csv`` has no value.
TRAIN_FALLBACK: tuple[str, ...] = ("intrinsic_reward", "forward_loss")
RUN_KINDS: tuple[str, ...] = ("train", "compare")
GAMES_FILE = "games.csv"
TRAIN_FILE = "train.csv"
DONE_FILE = "done.json"

_GAME_TEXT = ("learner", "algo", "label", "signal")
_GAME_INT = ("seed", "step", "slot", "game", "seat", "bankruptcies", "decisions", "bids", "wins", "backoffs")
#: Columns that must be finite in every row (NaN is allowed elsewhere: no bid, no curiosity module ...).
_GAME_FINITE = ("game_payoff", "welfare")
_TRAIN_TEXT = ("learner", "label", "key")
_TRAIN_INT = ("seed", "step")
_GROUPINGS = ("label", "learner", "all")


# ---------------------------------------------------------------------------------------------- loading
def read_meta(run_dir: str | Path) -> dict[str, Any]:
    """
    Read and check ``RUN_DIR/run.json``.

    :param run_dir: a run folder (kind ``"train"``) or a comparison folder (kind ``"compare"``)
    :return: the parsed mapping
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise ValueError(f"run folder {str(run)!r} does not exist or is not a folder")
    path = run / RUN_FILE
    if not path.is_file():
        raise ValueError(
            f"{str(run)!r} is not a run folder: it has no {RUN_FILE} (written by `sb3-draco train` / `compare`)"
        )
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read as JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    kind = meta.get("kind")
    if kind not in RUN_KINDS:
        raise ValueError(f"{path}: kind={kind!r} is invalid: must be one of {RUN_KINDS}")
    if kind == "train":
        seeds = meta.get("seeds")
        if (
            not isinstance(seeds, list)
            or not seeds
            or any(isinstance(s, bool) or not isinstance(s, int) for s in seeds)
        ):
            raise ValueError(f"{path}: seeds={seeds!r} is invalid: must be a non-empty list of integers")
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"{path}: seeds={seeds!r} lists a seed more than once")
    else:
        pops = meta.get("populations")
        if not isinstance(pops, list) or not pops or any(not isinstance(p, str) or not p for p in pops):
            raise ValueError(
                f"{path}: populations={pops!r} is invalid: must be a non-empty list of sub-folder names"
            )
    return meta


def _parse_numbers(
    path: Path, column: str, raw: Sequence[str], lines: Sequence[int], integer: bool
) -> np.ndarray:
    cleaned = raw
    if "" in raw:  # an empty field is NaN (no bid, no curiosity module ...)
        cleaned = [x or "nan" for x in raw]
    try:
        values = np.array(cleaned, dtype=np.float64)
    except ValueError:
        for i, x in enumerate(cleaned):
            try:
                float(x)
            except ValueError:
                raise ValueError(
                    f"{path}, line {lines[i]}, column {column!r}: {raw[i]!r} is not a number"
                ) from None
        raise
    if integer:
        bad = np.flatnonzero(~np.isfinite(values) | (values != np.round(values)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{path}, line {lines[i]}, column {column!r}: {raw[i]!r} is not an integer")
        return values.astype(np.int64)
    return values


def _split_csv(
    path: Path, content: str
) -> tuple[list[str] | None, list[str] | list[list[str]], list[int], Sequence[int]]:
    """
    Header, records, the number of fields of every record and its file line (blank lines skipped).

    Without any quote character the records are the raw lines (split later in one go, see
    :func:`_columns`); otherwise the rows of the ``csv`` module.
    """
    if '"' not in content:
        body = content.splitlines()
        if not body:
            return None, [], [], []
        header = body[0].split(",")
        data = body[1:]
        lines: Sequence[int]
        if "" in data:
            kept = [(i, line) for i, line in enumerate(data, start=2) if line]
            data, lines = [line for _, line in kept], [i for i, _ in kept]
        else:
            lines = range(2, len(data) + 2)
        return header, data, [line.count(",") + 1 for line in data], lines
    rows: list[list[str]] = []
    row_lines: list[int] = []
    try:
        reader = csv.reader(io.StringIO(content, newline=""))
        first = next(reader, None)
        for r in reader:
            if r:
                rows.append(r)
                row_lines.append(reader.line_num)
    except csv.Error as exc:
        raise ValueError(f"{path}: cannot be read as CSV: {exc}") from None
    return first, rows, [len(r) for r in rows], row_lines


def _columns(records: list[str] | list[list[str]], width: int) -> list[Sequence[str]]:
    """The fields of every column (all records have ``width`` fields)."""
    if not records:
        return [() for _ in range(width)]
    if isinstance(records[0], str):
        # one flat split instead of a list per row: much less work for the allocator and the GC
        flat = ",".join(records).split(",")
        return [flat[j::width] for j in range(width)]
    return list(zip(*records))


def _read_table(
    path: Path,
    columns: Sequence[str],
    text: Collection[str],
    integer: Collection[str],
    warnings: list[str] | None = None,
) -> tuple[dict[str, np.ndarray], Sequence[int]]:
    """
    Parse a CSV table into columns, and the file line of every row (for messages).

    With ``warnings`` (a seed still running) a cut-off last row is dropped and reported.
    """
    try:
        content = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read as CSV: {exc}") from None
    header, records, widths, lines = _split_csv(path, content)
    if header is None:
        raise ValueError(f"{path} is empty: expected a header row with the columns {', '.join(columns)}")
    missing = [c for c in columns if c not in header]
    if missing:
        raise ValueError(
            f"{path}: the header lacks the column(s) {missing}; expected {', '.join(columns)}, "
            f"found {', '.join(header)}"
        )
    n = len(header)
    if warnings is not None and widths and widths[-1] != n:
        # the runner may be appending the last row right now
        warnings.append(f"{path}, line {lines[-1]}: incomplete last row of an unfinished seed, left out")
        records, widths, lines = records[:-1], widths[:-1], lines[:-1]
    if set(widths) - {n}:
        i = next(i for i, w in enumerate(widths) if w != n)
        raise ValueError(f"{path}, line {lines[i]}: {widths[i]} fields, but the header has {n} columns")
    by_column = _columns(records, n)
    table: dict[str, np.ndarray] = {}
    for c in columns:
        raw = by_column[header.index(c)]
        if c in text:
            table[c] = np.array(raw, dtype=str)
        else:
            table[c] = _parse_numbers(path, c, raw, lines, integer=c in integer)
    return table, lines


def _check_seed_column(path: Path, table: dict[str, np.ndarray], lines: Sequence[int], seed: int) -> None:
    wrong = np.flatnonzero(table["seed"] != seed)
    if wrong.size:
        i = int(wrong[0])
        raise ValueError(
            f"{path}, line {lines[i]}: column 'seed' is {int(table['seed'][i])}, but the file is in the folder "
            f"of seed {seed} ({seed_dir_name(seed)})"
        )


def read_games_table(path: str | Path, seed: int) -> dict[str, np.ndarray]:
    """
    One seed's ``games.csv`` as columns (strict: any malformed row raises ``ValueError``).

    :param path: the file
    :param seed: the seed its ``seed`` column must hold
    """
    return _read_games(Path(path), seed, None)


def _read_games(path: Path, seed: int, warnings: list[str] | None) -> dict[str, np.ndarray]:
    table, lines = _read_table(path, GAME_COLUMNS, _GAME_TEXT, _GAME_INT, warnings)
    _check_seed_column(path, table, lines, seed)
    for c in GAME_COLUMNS:
        if c in _GAME_TEXT or c in _GAME_INT:
            continue
        values = table[c]
        bad = np.flatnonzero(np.isinf(values) | (np.isnan(values) if c in _GAME_FINITE else False))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{path}, line {lines[i]}, column {c!r}: {values[i]} is not finite "
                f"({bad.size} such row(s)); NaN/inf in the recorded games points to a failed run"
            )
    bad = np.flatnonzero(table["step"] < 1)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{path}, line {lines[i]}, column 'step': {int(table['step'][i])} is invalid: must be >= 1"
        )
    return table


def _empty(columns: Sequence[str], text: Collection[str], integer: Collection[str]) -> dict[str, np.ndarray]:
    return {
        c: np.array([], dtype=str if c in text else np.int64 if c in integer else np.float64) for c in columns
    }


def _concat(tables: list[dict[str, np.ndarray]], empty: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if not tables:
        return empty
    return {c: np.concatenate([t[c] for t in tables]) for c in empty}


@dataclasses.dataclass(frozen=True)
class RunData:
    """
    One loaded run folder (kind ``"train"``).

    :param path: the folder
    :param meta: its ``run.json``
    :param games: all seeds' ``games.csv`` rows (columns :data:`~sb3_draco.population.schema.GAME_COLUMNS`)
    :param train: all seeds' ``train.csv`` rows (columns :data:`~sb3_draco.population.schema.TRAIN_COLUMNS`)
    :param seeds: seeds with at least one recorded game, in ``run.json`` order
    :param incomplete: seeds of ``seeds`` without ``done.json`` (included, flagged)
    :param missing: seeds of ``run.json`` without any recorded game (not started, or no game ended yet)
    :param warnings: problems that did not stop the loading (shown in the report)
    """

    path: Path
    meta: Mapping[str, Any]
    games: Mapping[str, np.ndarray]
    train: Mapping[str, np.ndarray]
    seeds: tuple[int, ...]
    incomplete: tuple[int, ...] = ()
    missing: tuple[int, ...] = ()
    warnings: tuple[str, ...] = ()
    _windows: dict[float, np.ndarray] = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def final_rows(self, fraction: float = FINAL_FRACTION) -> np.ndarray:
        """The rows of :func:`final_window` of this run's games (computed once per ``fraction``; read-only)."""
        if fraction not in self._windows:
            window = final_window(self.games, fraction)
            window.flags.writeable = False
            self._windows[fraction] = window
        return self._windows[fraction]

    @property
    def scenario(self) -> str:
        """The scenario (or population) name of ``run.json`` (the folder name when absent)."""
        value = self.meta.get("scenario")
        if value:
            return str(value)
        pop = self.meta.get("population")
        if isinstance(pop, Mapping) and pop.get("name"):
            return str(pop["name"])
        return self.path.name

    @functools.cached_property
    def labels(self) -> tuple[str, ...]:
        """Algorithm types, ordered by their lowest seat."""
        return _ordered_by_seat(self.games, "label")

    @functools.cached_property
    def learners(self) -> tuple[str, ...]:
        """Learner names, ordered by their lowest seat."""
        return _ordered_by_seat(self.games, "learner")

    @functools.cached_property
    def signals(self) -> tuple[str, ...]:
        """The extrinsic signals found in ``games.csv`` (normally exactly one)."""
        return tuple(sorted(set(self.games["signal"].tolist())))

    def label_of(self, learner: str) -> str:
        """The label of one learner."""
        rows = np.flatnonzero(self.games["learner"] == learner)
        if not rows.size:
            raise ValueError(f"learner {learner!r} is not in {self.path}: learners are {list(self.learners)}")
        return str(self.games["label"][rows[0]])


def _ordered_by_seat(games: Mapping[str, np.ndarray], column: str) -> tuple[str, ...]:
    names, first = np.unique(games[column], return_index=True)
    if not names.size:
        return ()
    low = {str(n): int(games["seat"][games[column] == n].min()) for n in names}
    order = sorted(zip(names.tolist(), first.tolist()), key=lambda nf: (low[nf[0]], nf[1]))
    return tuple(str(n) for n, _ in order)


def load_run(run_dir: str | Path) -> RunData:
    """
    Load a run folder (kind ``"train"``): ``run.json`` and every seed's ``games.csv`` and ``train.csv``.

    A finished seed (``done.json``) must have ``games.csv``; an unfinished one without it is listed in
    :attr:`RunData.missing`. A missing ``train.csv`` is a warning (scripted-only populations log nothing).

    :param run_dir: the folder
    :return: the tables
    """
    run = Path(run_dir)
    meta = read_meta(run)
    if meta["kind"] != "train":
        raise ValueError(
            f"{run / RUN_FILE}: kind={meta['kind']!r}: a comparison folder holds one run folder per population "
            f"({', '.join(meta['populations'])}); load it with load_compare"
        )
    games: list[dict[str, np.ndarray]] = []
    train: list[dict[str, np.ndarray]] = []
    seeds: list[int] = []
    incomplete: list[int] = []
    missing: list[int] = []
    warnings: list[str] = []
    for seed in meta["seeds"]:
        folder = run / seed_dir_name(seed)
        done = (folder / DONE_FILE).is_file()
        games_path = folder / GAMES_FILE
        if not games_path.is_file():
            if done:
                raise ValueError(
                    f"{games_path} does not exist, but {folder / DONE_FILE} says the seed finished: "
                    f"the run folder is damaged"
                )
            missing.append(seed)
            continue
        live = None if done else warnings
        table = _read_games(games_path, seed, live)
        if not table["seed"].size:
            if done:
                raise ValueError(
                    f"{games_path} holds no games, but {folder / DONE_FILE} says the seed finished"
                )
            missing.append(seed)
            continue
        games.append(table)
        seeds.append(seed)
        if not done:
            incomplete.append(seed)
        train_path = folder / TRAIN_FILE
        if train_path.is_file():
            t, t_lines = _read_table(train_path, TRAIN_COLUMNS, _TRAIN_TEXT, _TRAIN_INT, live)
            _check_seed_column(train_path, t, t_lines, seed)
            inf = np.isinf(t["value"])
            if inf.any():
                keys = sorted(set(t["key"][inf].tolist()))
                warnings.append(
                    f"{train_path}: {int(inf.sum())} infinite value(s) (keys {', '.join(keys)}), left out of curves"
                )
                t["value"] = np.where(inf, np.nan, t["value"])
            train.append(t)
        else:
            warnings.append(f"{train_path} does not exist: no learner statistics for seed {seed}")
    if not seeds:
        raise ValueError(
            f"{run}: none of the seeds {meta['seeds']} has a recorded game yet "
            f"(no {seed_dir_name(meta['seeds'][0])}/{GAMES_FILE} with rows)"
        )
    known = {seed_dir_name(s) for s in meta["seeds"]}
    extra = sorted(p.name for p in run.glob("seed_*") if p.is_dir() and p.name not in known)
    if extra:
        warnings.append(f"{run}: folder(s) {', '.join(extra)} are not seeds of {RUN_FILE}; ignored")
    return RunData(
        path=run,
        meta=meta,
        games=_concat(games, _empty(GAME_COLUMNS, _GAME_TEXT, _GAME_INT)),
        train=_concat(train, _empty(TRAIN_COLUMNS, _TRAIN_TEXT, _TRAIN_INT)),
        seeds=tuple(seeds),
        incomplete=tuple(incomplete),
        missing=tuple(missing),
        warnings=tuple(warnings),
    )


@dataclasses.dataclass(frozen=True)
class CompareData:
    """
    A loaded comparison folder (kind ``"compare"``).

    :param path: the folder
    :param meta: its ``run.json``
    :param populations: the run folder of every population, by sub-folder name (``run.json`` order)
    :param missing: populations of ``run.json`` whose run folder does not exist yet (not started)
    """

    path: Path
    meta: Mapping[str, Any]
    populations: Mapping[str, RunData]
    missing: tuple[str, ...] = ()


def load_compare(run_dir: str | Path) -> CompareData:
    """
    Load a comparison folder: its ``run.json`` and the run folder of every population it lists.

    Populations are trained one after the other: one whose folder (or its ``run.json``) does not exist yet
    is listed in :attr:`CompareData.missing`; at least one must exist.

    :param run_dir: the folder
    """
    run = Path(run_dir)
    meta = read_meta(run)
    if meta["kind"] != "compare":
        raise ValueError(f"{run / RUN_FILE}: kind={meta['kind']!r}: not a comparison folder; use load_run")
    pops: dict[str, RunData] = {}
    missing: list[str] = []
    for name in meta["populations"]:
        sub = run / name
        if not (sub / RUN_FILE).is_file():
            missing.append(name)
            continue
        pops[name] = load_run(sub)
    if not pops:
        raise ValueError(
            f"{run / RUN_FILE} lists the population(s) {', '.join(map(repr, missing))}, but none of their run "
            f"folders ({run / missing[0]} ...) exists yet"
        )
    return CompareData(path=run, meta=meta, populations=pops, missing=tuple(missing))


def population_roles(compare: CompareData) -> dict[str, str]:
    """``"homogeneous"`` (one algorithm type) or ``"mixed"`` for every population of a comparison."""
    return {name: "homogeneous" if len(r.labels) == 1 else "mixed" for name, r in compare.populations.items()}


# ---------------------------------------------------------------------------------------------- final figures
def final_window(games: Mapping[str, np.ndarray], fraction: float = FINAL_FRACTION) -> np.ndarray:
    """
    Rows of the last ``fraction`` of every seed's games, by the step at which they ended.

    With ``n`` games in a seed (a game is a ``(slot, game)`` pair), the window is every game that ended at or
    after the step of the ``ceil(fraction * n)``-th last game (games ending at the same step are all in or
    all out).

    :param games: a ``games.csv`` table
    :param fraction: in (0, 1]
    :return: a boolean mask over the rows
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction={fraction} is invalid: must be in (0, 1]")
    seed, step = games["seed"], games["step"]
    mask = np.zeros(seed.shape, dtype=bool)
    key = games["slot"].astype(np.int64) * (int(games["game"].max(initial=0)) + 1) + games["game"]
    for s in np.unique(seed):
        rows = np.flatnonzero(seed == s)
        _, first = np.unique(key[rows], return_index=True)
        ends = np.sort(step[rows][first])
        k = max(1, math.ceil(fraction * ends.size))
        mask[rows] = step[rows] >= ends[-k]
    return mask


def _group_mask(run: RunData, table: Mapping[str, np.ndarray], by: str, group: str | None) -> np.ndarray:
    n = table["seed"].shape
    if by not in _GROUPINGS:
        raise ValueError(f"by={by!r} is invalid: must be one of {_GROUPINGS}")
    if group is None or by == "all":
        return np.ones(n, dtype=bool)
    column = "label" if by == "label" else "learner"
    known = run.labels if by == "label" else run.learners
    if group not in known:
        raise ValueError(f"{by}={group!r} is not in {run.path}: {by}s are {list(known)}")
    if column in table:
        return np.asarray(table[column] == group)
    return np.zeros(n, dtype=bool)


def _groups(run: RunData, by: str) -> tuple[str, ...]:
    if by not in _GROUPINGS:
        raise ValueError(f"by={by!r} is invalid: must be one of {_GROUPINGS}")
    return run.labels if by == "label" else run.learners if by == "learner" else ("all",)


def final_per_seed(
    run: RunData, metric: str, by: str = "label", fraction: float = FINAL_FRACTION
) -> dict[str, dict[int, float]]:
    """
    The final figure of ``metric`` for every seed and group: the mean over the group's rows in the final window.

    ``intrinsic_reward`` and ``forward_loss`` fall back on the ``train.csv`` key of the same name (bare or
    ``train/<name>``; mean over the last ``fraction`` of that key's updates) when ``games.csv`` has no finite
    value for the group.

    :param run: the loaded run
    :param metric: a ``games.csv`` column (see :data:`METRICS`)
    :param by: ``"label"`` (algorithm type), ``"learner"`` or ``"all"`` (every bidder; group name ``"all"``)
    :param fraction: share of the final games
    :return: ``{group: {seed: value}}``; a seed without a finite value is left out
    """
    if metric not in run.games or metric in _GAME_TEXT:
        numeric = [c for c in GAME_COLUMNS if c not in _GAME_TEXT]
        raise ValueError(f"metric={metric!r} is invalid: must be a numeric games.csv column: {numeric}")
    games = run.games
    window = run.final_rows(fraction)
    values = games[metric].astype(np.float64)
    out: dict[str, dict[int, float]] = {}
    for group in _groups(run, by):
        sel = window & _group_mask(run, games, by, group)
        per_seed: dict[int, float] = {}
        for s in run.seeds:
            v = values[sel & (games["seed"] == s)]
            v = v[np.isfinite(v)]
            if v.size:
                per_seed[s] = float(v.mean())
            elif metric in TRAIN_FALLBACK:
                fb = _final_train_value(run, metric, by, group, s, fraction)
                if fb is not None:
                    per_seed[s] = fb
        out[group] = per_seed
    return out


def _key_rows(train: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    """Rows of a ``train.csv`` key, logged bare or under SB3's ``train/`` prefix (``train/forward_loss``)."""
    return np.asarray((train["key"] == key) | (train["key"] == f"train/{key}"))


def _final_train_value(
    run: RunData, key: str, by: str, group: str, seed: int, fraction: float
) -> float | None:
    t = run.train
    sel = _key_rows(t, key) & (t["seed"] == seed) & _group_mask(run, t, by, group) & np.isfinite(t["value"])
    if not sel.any():
        return None
    steps = np.unique(t["step"][sel])
    k = max(1, math.ceil(fraction * steps.size))
    last = sel & (t["step"] >= steps[-k])
    return float(t["value"][last].mean())


@dataclasses.dataclass(frozen=True)
class Aggregate:
    """
    One figure over seeds.

    :param values: the per-seed values (finite only), by seed
    :param iqm: interquartile mean over seeds (NaN without values)
    :param ci: 95 % percentile-bootstrap CI of the IQM (NaN with fewer than :data:`MIN_CI_SEEDS` seeds)
    :param mean: plain mean over seeds
    :param flagged: seeds among ``values`` that did not finish
    """

    values: Mapping[int, float]
    iqm: float
    ci: tuple[float, float]
    mean: float
    flagged: tuple[int, ...] = ()

    @property
    def n_seeds(self) -> int:
        """Number of seeds with a value."""
        return len(self.values)


def aggregate(
    values: Mapping[int, float],
    incomplete: Collection[int] = (),
    level: float = 0.95,
    n_boot: int = 2000,
    seed: int = 0,
) -> Aggregate:
    """
    IQM and percentile-bootstrap CI (of the IQM) over per-seed values.

    :param values: ``{seed: value}``; non-finite values are dropped
    :param incomplete: seeds to flag
    :param level: confidence level
    :param n_boot: bootstrap resamples
    :param seed: seed of the bootstrap
    """
    kept = {int(s): float(v) for s, v in values.items() if np.isfinite(v)}
    if not kept:
        nan = float("nan")
        return Aggregate(values={}, iqm=nan, ci=(nan, nan), mean=nan)
    x = np.array(list(kept.values()))
    flagged = set(incomplete)
    # Same numbers, much faster: the IQM of fewer than 4 values is their mean (stats.iqm), and every resample
    # of constant values has the same IQM and mean.
    stat = "mean" if x.size < 4 or bool(np.all(x == x[0])) else "iqm"
    nan = float("nan")
    return Aggregate(
        values=kept,
        iqm=iqm(x),
        ci=bootstrap_ci(x, stat=stat, level=level, n_boot=n_boot, seed=seed)
        if x.size >= MIN_CI_SEEDS
        else (nan, nan),
        mean=float(x.mean()),
        flagged=tuple(s for s in kept if s in flagged),
    )


def final_figures(
    run: RunData, metrics: Sequence[str] = METRICS, by: str = "label", fraction: float = FINAL_FRACTION
) -> dict[str, dict[str, Aggregate]]:
    """
    The final-figure table of a run: ``{group: {metric: Aggregate}}`` (see :func:`final_per_seed`).

    :param run: the loaded run
    :param metrics: ``games.csv`` columns
    :param by: ``"label"``, ``"learner"`` or ``"all"``
    :param fraction: share of the final games
    """
    table: dict[str, dict[str, Aggregate]] = {g: {} for g in _groups(run, by)}
    for metric in metrics:
        for group, per_seed in final_per_seed(run, metric, by, fraction).items():
            table[group][metric] = aggregate(per_seed, incomplete=run.incomplete)
    return table


@dataclasses.dataclass(frozen=True)
class Difference:
    """
    ``a - b`` over seeds.

    :param mean: mean of the paired differences (paired) or difference of the means (unpaired)
    :param ci: percentile-bootstrap CI of ``mean`` (NaN with fewer than :data:`MIN_CI_SEEDS` values a side)
    :param n: number of pairs (paired) or the smaller sample size (unpaired)
    :param paired: whether the seeds were paired
    :param seeds: the paired seeds (empty when unpaired)
    """

    mean: float
    ci: tuple[float, float]
    n: int
    paired: bool
    seeds: tuple[int, ...] = ()


def difference(
    a: Mapping[int, float],
    b: Mapping[int, float],
    paired: bool | None = None,
    level: float = 0.95,
    n_boot: int = 2000,
    seed: int = 0,
) -> Difference:
    """
    The difference ``a - b`` of two sets of per-seed values with a percentile-bootstrap CI.

    Paired (the CI of the mean of the per-seed differences) when both have the same seeds; otherwise
    unpaired (both samples resampled independently, CI of the difference of the means).

    :param a: ``{seed: value}`` (non-finite values are dropped)
    :param b: ``{seed: value}``
    :param paired: force pairing (``True``, then on the common seeds) or not (``False``); ``None``: automatic
    :param level: confidence level
    :param n_boot: bootstrap resamples
    :param seed: seed of the bootstrap
    """
    fa = {s: float(v) for s, v in a.items() if np.isfinite(v)}
    fb = {s: float(v) for s, v in b.items() if np.isfinite(v)}
    nan = float("nan")
    if paired is None:
        paired = bool(fa) and set(fa) == set(fb)
    if paired:
        common = tuple(s for s in fa if s in fb)
        if not common:
            return Difference(mean=nan, ci=(nan, nan), n=0, paired=True)
        d = np.array([fa[s] - fb[s] for s in common])
        return Difference(
            mean=float(d.mean()),
            ci=bootstrap_ci(d, stat="mean", level=level, n_boot=n_boot, seed=seed)
            if d.size >= MIN_CI_SEEDS
            else (nan, nan),
            n=len(common),
            paired=True,
            seeds=common,
        )
    if not fa or not fb:
        return Difference(mean=nan, ci=(nan, nan), n=0, paired=False)
    if not 0.0 < level < 1.0:
        raise ValueError(f"difference: level={level} is invalid: must be in (0, 1)")
    xa, xb = np.array(list(fa.values())), np.array(list(fb.values()))
    if min(xa.size, xb.size) < MIN_CI_SEEDS:
        return Difference(
            mean=float(xa.mean() - xb.mean()), ci=(nan, nan), n=min(xa.size, xb.size), paired=False
        )
    rng = np.random.default_rng(seed)
    boot = xa[rng.integers(0, xa.size, size=(n_boot, xa.size))].mean(axis=1) - xb[
        rng.integers(0, xb.size, size=(n_boot, xb.size))
    ].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    return Difference(
        mean=float(xa.mean() - xb.mean()),
        ci=(float(np.quantile(boot, alpha)), float(np.quantile(boot, 1.0 - alpha))),
        n=min(xa.size, xb.size),
        paired=False,
    )


def format_number(x: float) -> str:
    """Compact text of a figure for tables (``n/a`` for NaN/inf)."""
    if not math.isfinite(x):
        return "n/a"
    if x != 0.0 and abs(x) < 0.01:
        return f"{x:.2e}"
    return f"{x:.3f}" if abs(x) < 10 else f"{x:.2f}"


# ---------------------------------------------------------------------------------------------- curves
@dataclasses.dataclass(frozen=True)
class Curve:
    """
    A metric over training time: per bin of ``step``, the mean over seeds of the per-seed bin means.

    :param step: bin centres (engine steps)
    :param mean: mean over seeds
    :param low: lower end of the 95 % bootstrap CI over seeds (NaN with fewer than :data:`MIN_CI_SEEDS` seeds)
    :param high: upper end
    :param n_seeds: seeds with a value in the bin
    """

    step: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n_seeds: np.ndarray

    def __len__(self) -> int:
        return int(self.step.size)


def _binned(
    seeds: np.ndarray, steps: np.ndarray, values: np.ndarray, run_seeds: Sequence[int], n_bins: int
) -> Curve:
    ok = np.isfinite(values)
    seeds, steps, values = seeds[ok], steps[ok], values[ok]
    if not values.size:
        e = np.array([], dtype=np.float64)
        return Curve(step=e, mean=e, low=e, high=e, n_seeds=np.array([], dtype=np.int64))
    distinct = np.unique(steps)
    if distinct.size <= n_bins:
        # few distinct game ends: one point per step, no averaging across steps
        idx = np.searchsorted(distinct, steps)
        centres = distinct.astype(np.float64)
    else:
        edges = np.linspace(float(distinct[0]), float(distinct[-1]), n_bins + 1)
        idx = np.clip(np.searchsorted(edges, steps, side="right") - 1, 0, n_bins - 1)
        centres = (edges[:-1] + edges[1:]) / 2.0
    nb = centres.size
    known = np.sort(np.asarray(run_seeds, dtype=np.int64))
    k = np.searchsorted(known, seeds)  # row of the seed (seed order does not matter for the statistics)
    flat = k * nb + idx
    sums = np.bincount(flat, weights=values, minlength=len(run_seeds) * nb).reshape(len(run_seeds), nb)
    counts = np.bincount(flat, minlength=len(run_seeds) * nb).reshape(len(run_seeds), nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_seed = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    mean, low, high, n = (np.full(nb, np.nan) for _ in range(4))
    for j in range(nb):
        col = per_seed[:, j]
        col = col[np.isfinite(col)]
        n[j] = col.size
        if col.size:
            mean[j] = col.mean()
            if col.size >= MIN_CI_SEEDS:
                low[j], high[j] = bootstrap_ci(col, stat="mean", seed=j)
    keep = n > 0
    return Curve(
        step=centres[keep], mean=mean[keep], low=low[keep], high=high[keep], n_seeds=n[keep].astype(np.int64)
    )


def curve(
    run: RunData,
    metric: str,
    group: str | None = None,
    by: str = "label",
    n_bins: int = 20,
    source: str = "auto",
) -> Curve:
    """
    ``metric`` over training time for one group (a label or learner; ``None``: every bidder).

    Rows are binned by ``step`` (``n_bins`` equal bins between the first and the last step, or one bin per
    step when there are fewer distinct steps); per seed the mean over the group's rows of the bin, then the mean
    over seeds with a 95 % percentile-bootstrap CI over seeds.

    :param run: the loaded run
    :param metric: a ``games.csv`` column, or a ``train.csv`` key (bare or under ``train/``) with
        ``source="train"``
    :param group: label / learner name, or ``None``
    :param by: ``"label"`` or ``"learner"`` (what ``group`` names)
    :param n_bins: number of bins
    :param source: ``"games"``, ``"train"`` or ``"auto"`` (``games.csv`` when it has a finite value for the
        group, else the ``train.csv`` key of the same name)
    """
    if isinstance(n_bins, bool) or not isinstance(n_bins, int) or n_bins < 1:
        raise ValueError(f"n_bins={n_bins!r} is invalid: must be an integer >= 1")
    if source not in ("games", "train", "auto"):
        raise ValueError(f"source={source!r} is invalid: must be 'games', 'train' or 'auto'")
    g = run.games
    if source in ("games", "auto") and metric in g and metric not in _GAME_TEXT:
        sel = _group_mask(run, g, by, group)
        values = g[metric][sel].astype(np.float64)
        if source == "games" or np.isfinite(values).any():
            return _binned(g["seed"][sel], g["step"][sel], values, run.seeds, n_bins)
    elif source == "games":
        raise ValueError(f"metric={metric!r} is not a numeric games.csv column")
    t = run.train
    sel = _key_rows(t, metric) & _group_mask(run, t, by, group)
    return _binned(t["seed"][sel], t["step"][sel], t["value"][sel], run.seeds, n_bins)


def homogeneous_vs_mixed(
    compare: CompareData, metric: str = "game_payoff"
) -> dict[str, dict[str, Aggregate]]:
    """
    The final figure of ``metric`` of every algorithm type in every population of a comparison where it plays.

    :param compare: the loaded comparison
    :param metric: a ``games.csv`` column
    :return: ``{label: {population: Aggregate}}``, labels in order of first appearance; see
        :func:`population_roles` for which population is homogeneous
    """
    out: dict[str, dict[str, Aggregate]] = {}
    for name, run in compare.populations.items():
        for label, per_seed in final_per_seed(run, metric, by="label").items():
            out.setdefault(label, {})[name] = aggregate(per_seed, incomplete=run.incomplete)
    return out
