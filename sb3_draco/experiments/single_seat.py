"""One learning seat against scripted opponents: DRACO2's variants and stock SB3 algorithms, same budget, same seeds."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm.auto import tqdm

from sb3_draco.draco2 import DRACO2
from sb3_draco.envs import AuctionConfig, BidderEnv
from sb3_draco.experiments.recorder import GAME_FIELDS, GameRecorder

AlgoFactory = Callable[[DummyVecEnv, int], BaseAlgorithm]


def _draco2(variant: str) -> AlgoFactory:
    def make(env: DummyVecEnv, seed: int) -> BaseAlgorithm:
        return DRACO2("DracoPolicy", env, variant=variant, seed=seed, device="cpu")

    return make


#: Learners a single-seat experiment can train, by name.
ALGORITHMS: dict[str, AlgoFactory] = {
    "draco2-sht": _draco2("sht"),
    "draco2-cur": _draco2("cur"),
    "draco2-dra": _draco2("dra"),
    # Short rollouts so that every learner updates about as often within the small default budget.
    "ppo": lambda env, seed: PPO("MlpPolicy", env, n_steps=256, batch_size=256, seed=seed, device="cpu"),
    "a2c": lambda env, seed: A2C("MlpPolicy", env, seed=seed, device="cpu"),
}


class _ProgressCallback(BaseCallback):
    def __init__(self, bar: tqdm, steps: int) -> None:
        super().__init__()
        self.bar = bar
        self.steps = steps
        self._last = 0

    def _on_step(self) -> bool:
        # SB3 finishes its last rollout past total_timesteps; the bar counts the budget only.
        done = min(self.num_timesteps, self.steps)
        self.bar.update(done - self._last)
        self._last = done
        return True


@dataclass
class SingleSeatExperiment:
    """
    Train each algorithm on seat ``seat`` of the game for ``steps`` decisions per seed and record every game.

    :param config: the auction (default: the paper's first-price reverse game)
    :param algos: names from :data:`ALGORITHMS`
    :param seeds: one run per algorithm and seed
    :param steps: training decisions per run
    :param n_envs: parallel ``BidderEnv`` copies per run
    :param history: history window ``nu`` of the observations
    :param seat: the learning seat; the others play the view's default scripted opponents
    """

    config: AuctionConfig = field(default_factory=AuctionConfig.paper_fp)
    algos: Sequence[str] = ("draco2-dra", "draco2-sht", "ppo", "a2c")
    seeds: Sequence[int] = (0, 1)
    steps: int = 8_000
    n_envs: int = 4
    history: int = 16
    seat: int = 0

    def __post_init__(self) -> None:
        unknown = [a for a in self.algos if a not in ALGORITHMS]
        if unknown:
            raise ValueError(f"algos={unknown} are unknown: allowed are {sorted(ALGORITHMS)}")
        if not self.algos:
            raise ValueError("algos is empty: name at least one of " + ", ".join(sorted(ALGORITHMS)))
        if not self.seeds:
            raise ValueError("seeds is empty: give at least one seed")
        for name, value, low in (
            ("steps", self.steps, 1),
            ("n_envs", self.n_envs, 1),
            ("history", self.history, 1),
        ):
            if not isinstance(value, int) or value < low:
                raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")

    def make_env(self, seed: int) -> DummyVecEnv:
        """The training VecEnv of one run (``n_envs`` monitored ``BidderEnv`` copies, seeded)."""

        def factory(i: int) -> Callable[[], Monitor]:
            return lambda: Monitor(
                BidderEnv(self.config, seat=self.seat, history=self.history, seed=seed * 1000 + i)
            )

        return DummyVecEnv([factory(i) for i in range(self.n_envs)])

    def run(self, out_dir: str | Path, progress: bool = True) -> Path:
        """
        Train every algorithm for every seed and write ``games.csv``, ``runs.json`` and ``config.yaml`` into
        ``out_dir``.

        :return: the run folder
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.config.save(out / "config.yaml")
        total = self.steps * len(self.algos) * len(self.seeds)
        rows: list[dict[str, Any]] = []
        runs: list[dict[str, Any]] = []
        with tqdm(total=total, desc="training", unit="step", mininterval=1.0, disable=not progress) as bar:
            for algo in self.algos:
                for seed in self.seeds:
                    bar.set_postfix_str(f"{algo} seed {seed}")
                    env = self.make_env(seed)
                    model = ALGORITHMS[algo](env, seed)
                    recorder = GameRecorder(algo, seed)
                    start = time.perf_counter()
                    model.learn(
                        self.steps, callback=CallbackList([recorder, _ProgressCallback(bar, self.steps)])
                    )
                    seconds = time.perf_counter() - start
                    rows.extend(recorder.rows)
                    runs.append(
                        {"algo": algo, "seed": seed, "steps": self.steps, "seconds": round(seconds, 2)}
                    )
                    env.close()
        with (out / "games.csv").open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=GAME_FIELDS)
            writer.writeheader()
            writer.writerows(rows)
        meta = {k: v for k, v in asdict(self).items() if k != "config"}
        (out / "runs.json").write_text(
            json.dumps({"experiment": meta, "runs": runs}, indent=2), encoding="utf-8"
        )
        return out


def load_games(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Read ``games.csv`` of a run folder into columns (numeric columns as float arrays)."""
    path = Path(run_dir) / "games.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: not a run folder written by `sb3-draco run`")
    with path.open(encoding="utf-8") as fh:
        records = list(csv.DictReader(fh))
    if not records:
        raise ValueError(f"{path} holds no games: the runs were too short to finish a game")
    cols: dict[str, np.ndarray] = {}
    for name in GAME_FIELDS:
        raw = [r[name] for r in records]
        cols[name] = np.array(raw) if name == "algo" else np.array(raw, dtype=np.float64)
    return cols
