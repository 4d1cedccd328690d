"""Per-bidder, per-game metrics of a population run: ``games.csv`` rows and TensorBoard scalars."""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_draco.envs.lockstep import LockstepStep
from sb3_draco.population.schema import GAME_COLUMNS
from sb3_draco.population.spec import PopulationSpec

__all__ = ["GameRows", "count_csv_rows", "truncate_csv"]

# Per (game, seat) accumulators, in this order.
_DECISIONS, _BIDS, _WINS, _BACKOFFS, _BANKRUPT, _PAYOFF, _PRICE = range(7)


class GameRows:
    """
    Accumulates what every bidder does over each game and writes one row per bidder per ended game.

    :param spec: the population
    :param seed: the run seed (a column)
    :param path: ``games.csv`` (appended to; the header is written when the file is new)
    :param curiosity_stats: learner name -> callable returning ``(intrinsic_reward, forward_loss)`` of its last
        rollout/update (NaN when it has none)
    :param scalar_sink: called with ``(tag, value, step)`` for the TensorBoard summary of each ended game
    """

    def __init__(
        self,
        spec: PopulationSpec,
        seed: int,
        path: str | Path,
        curiosity_stats: dict[str, Callable[[], tuple[float, float]]] | None = None,
        scalar_sink: Callable[[str, float, int], None] | None = None,
    ) -> None:
        self.spec = spec
        self.seed = int(seed)
        self.path = Path(path)
        B, n = spec.n_games, spec.config.n_bidders
        self._acc = np.zeros((7, B, n))
        self._games = np.zeros(B, dtype=np.int64)
        owners = spec.seat_owner()
        self._learner = [o.name for o in owners]
        self._algo = [o.algo for o in owners]
        self._label = [o.label for o in owners]
        self._signal = spec.config.extrinsic_signal
        self.curiosity_stats = curiosity_stats or {}
        self.scalar_sink = scalar_sink
        self.rows_written = count_csv_rows(self.path) if self.path.exists() else 0
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._file = self.path.open("a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(GAME_COLUMNS)
            self._file.flush()

    # ------------------------------------------------------------------ state (checkpoints)
    def get_state(self) -> dict[str, Any]:
        """Accumulators of the running games and the rows written so far."""
        return {"acc": self._acc.copy(), "games": self._games.copy(), "rows": self.rows_written}

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`get_state` (the CSV must have been truncated to ``state["rows"]`` rows)."""
        self._acc = np.array(state["acc"])
        self._games = np.array(state["games"])
        self.rows_written = int(state["rows"])

    # ------------------------------------------------------------------ recording
    def on_step(self, step: int, result: LockstepStep) -> None:
        """
        Account one engine step; write the rows of the games that ended in it.

        :param step: engine steps made so far (this step included)
        :param result: the step's result
        """
        eng = result.engine
        acc = self._acc
        acc[_DECISIONS] += result.acted
        participated = np.asarray(eng.participated)
        acc[_BIDS] += participated
        acc[_WINS] += eng.won
        acc[_BACKOFFS] += eng.backed_off
        acc[_BANKRUPT] += eng.bankrupt
        acc[_PAYOFF] += result.payoff
        if np.count_nonzero(participated):
            acc[_PRICE] += np.where(participated, np.nan_to_num(np.asarray(eng.price)), 0.0)
        ended = np.flatnonzero(np.asarray(eng.game_end)).tolist()
        if ended:
            self._write(step, ended, np.asarray(eng.jain))

    def _write(self, step: int, games: Sequence[int], jain: np.ndarray) -> None:
        acc = self._acc
        stats = {name: fn() for name, fn in self.curiosity_stats.items()}
        nan = (math.nan, math.nan)
        payoffs_by_label: dict[str, list[float]] = {}
        for g in games:
            welfare = float(acc[_PAYOFF, g].sum())
            for s in range(self.spec.config.n_bidders):
                decisions, bids = acc[_DECISIONS, g, s], acc[_BIDS, g, s]
                intrinsic, forward = stats.get(self._learner[s], nan)
                payoff = float(acc[_PAYOFF, g, s])
                self._writer.writerow(
                    (
                        self.seed,
                        step,
                        g,
                        int(self._games[g]),
                        s,
                        self._learner[s],
                        self._algo[s],
                        self._label[s],
                        self._signal,
                        repr(payoff),
                        int(acc[_BANKRUPT, g, s]),
                        int(decisions),
                        int(bids),
                        int(acc[_WINS, g, s]),
                        int(acc[_BACKOFFS, g, s]),
                        repr(float(acc[_PRICE, g, s] / bids)) if bids else "nan",
                        repr(float(acc[_BACKOFFS, g, s] / decisions)) if decisions else "nan",
                        repr(float(jain[g])),
                        repr(welfare),
                        repr(float(intrinsic)),
                        repr(float(forward)),
                    )
                )
                payoffs_by_label.setdefault(self._label[s], []).append(payoff)
                self.rows_written += 1
            acc[:, g] = 0.0
            self._games[g] += 1
        self._file.flush()
        if self.scalar_sink is not None:
            for label, values in payoffs_by_label.items():
                self.scalar_sink(f"population/game_payoff/{label}", float(np.mean(values)), step)
            self.scalar_sink("population/jain", float(np.mean(jain[list(games)])), step)

    def close(self) -> None:
        """Flush and close the CSV file."""
        if not self._file.closed:
            self._file.close()


def count_csv_rows(path: str | Path) -> int:
    """Data rows of a CSV file with a header (0 if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return 0
    with path.open(newline="", encoding="utf-8") as fh:
        return max(0, sum(1 for _ in csv.reader(fh)) - 1)


def truncate_csv(path: str | Path, rows: int) -> None:
    """
    Keep the header and the first ``rows`` data rows (drops rows written after a checkpoint).

    :param path: the CSV file
    :param rows: data rows to keep
    """
    path = Path(path)
    if not path.exists():
        if rows:
            raise ValueError(f"{path} does not exist but the checkpoint expects {rows} rows in it")
        return
    with path.open(newline="", encoding="utf-8") as fh:
        kept = [row for _, row in zip(range(rows + 1), csv.reader(fh))]
    if len(kept) < rows + 1:
        raise ValueError(f"{path} has {len(kept) - 1} data rows but the checkpoint expects at least {rows}")
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows(kept)
    tmp.replace(path)
