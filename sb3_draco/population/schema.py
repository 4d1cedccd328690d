"""The files a population run writes: folder layout and the columns of its CSV tables.

A run folder (``sb3-draco train`` / ``run``)::

    RUN_DIR/run.json                 what was run: kind "train", scenario, population (spec.to_dict()), seeds,
                                     steps, command, package versions
    RUN_DIR/seed_<s>/games.csv       one row per bidder per game (GAME_COLUMNS)
    RUN_DIR/seed_<s>/train.csv       learner statistics per update (TRAIN_COLUMNS)
    RUN_DIR/seed_<s>/tb/<learner>/   TensorBoard logs of every learner
    RUN_DIR/seed_<s>/checkpoint/     the last checkpoint (``--checkpoint-every``)
    RUN_DIR/seed_<s>/done.json       written when the seed finished
    RUN_DIR/plots/*.png, RUN_DIR/report.md, RUN_DIR/summary.csv

A comparison folder (``sb3-draco compare``) has ``run.json`` with kind "compare" and ``populations``
(names), and one run folder per population: ``RUN_DIR/<population>/`` laid out as above.
"""

from __future__ import annotations

__all__ = ["GAME_COLUMNS", "RUN_FILE", "TRAIN_COLUMNS", "seed_dir_name"]

RUN_FILE = "run.json"

#: Columns of ``games.csv``. A *game* is one global game of ``game_length`` steps of one of the ``n_games``
#: parallel games (``slot``); a bidder that goes bankrupt rejoins within the same game, so ``bankruptcies``
#: counts and ``game_payoff`` sums over its re-entries.
GAME_COLUMNS: tuple[str, ...] = (
    "seed",  # run seed
    "step",  # engine step (of every game) at which the game ended, 1-based
    "slot",  # which of the n_games parallel games
    "game",  # game number within the slot, 0-based
    "seat",
    "learner",  # learner name (LearnerSpec.name)
    "algo",  # LearnerSpec.algo, e.g. draco2-dra, ppo, scripted:random
    "label",  # algorithm type for tables and plots: DRA, CUR, SHT, PPO, SAC, ..., random
    "signal",  # extrinsic signal of the game: payoff or fairness
    "game_payoff",  # cumulated immediate payoff of the bidder over the game
    "bankruptcies",  # reserve depletions of the bidder in the game
    "decisions",  # steps at which the bidder was free to decide
    "bids",  # bids submitted
    "wins",
    "backoffs",  # backoff decisions
    "mean_price",  # mean submitted price (NaN: no bid)
    "backoff_rate",  # backoffs / decisions
    "jain",  # Jain index of payments over the game (same for every bidder of the game)
    "welfare",  # social welfare of the game: sum of all bidders' game payoffs (same for every bidder)
    "intrinsic_reward",  # CUR/DRA: mean intrinsic (curiosity) reward of the learner's last rollout; else NaN
    "forward_loss",  # CUR/DRA: forward-model loss of the learner's last update; else NaN
)

#: Columns of ``train.csv`` (long format: one row per learner per logged key per update).
TRAIN_COLUMNS: tuple[str, ...] = ("seed", "step", "learner", "label", "key", "value")


def seed_dir_name(seed: int) -> str:
    """Folder of one seed inside a run folder."""
    return f"seed_{seed}"
