"""Training throughput of DRACO2 (sht, cur, dra) against SB3's A2C and PPO on the same auction env.

All learners train on the same env: one seat of the paper's first-price reverse game with a history window
of 16 decisions, ``AuctionVecEnv`` (``n_envs`` games of one vectorised engine). Each learner first runs a
short warm-up (not timed); then ``--steps`` env steps are timed. Torch uses one thread. Every algorithm uses
its default hyperparameters (A2C: 5 steps per env per update; PPO: 2048 steps, 10 epochs; DRACO2: 64 steps,
one pass). The output is a Markdown table with steps/s and the ratio to A2C with the same features extractor
(flatten + MLP, or with ``--draco-policy`` also the CNN-highway history extractor).

Run: ``python benchmarks/train_fps.py [--steps 20000] [--n-envs 8] [--repeats 3] [--draco-policy]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sb3_draco import DRACO2
from sb3_draco.common.torch_layers import HistoryCNNHighway
from sb3_draco.envs import AuctionConfig, AuctionVecEnv

HISTORY = 16


def make_env(n_envs: int, seed: int) -> VecEnv:
    """The paper's FP game, one learning seat, scripted opponents, ``(16, F)`` history observations."""
    return VecMonitor(AuctionVecEnv(AuctionConfig(), n_games=n_envs, history=HISTORY, seed=seed))


def _draco2(policy: str, variant: str) -> Callable[[VecEnv], BaseAlgorithm]:
    def build(env: VecEnv) -> BaseAlgorithm:
        return DRACO2(policy, env, variant=variant, seed=0, device="cpu")

    return build


def _a2c_cnn(env: VecEnv) -> BaseAlgorithm:
    # Stock A2C on the same CNN-highway extractor as DracoPolicy, for a like-for-like ratio.
    return A2C(
        "MlpPolicy", env, policy_kwargs={"features_extractor_class": HistoryCNNHighway}, seed=0, device="cpu"
    )


def learners(draco_policy: bool) -> dict[str, Callable[[VecEnv], BaseAlgorithm]]:
    """Constructors of the compared learners (name -> env -> model)."""
    table: dict[str, Callable[[VecEnv], BaseAlgorithm]] = {
        "A2C (MlpPolicy)": lambda env: A2C("MlpPolicy", env, seed=0, device="cpu"),
        "PPO (MlpPolicy)": lambda env: PPO("MlpPolicy", env, seed=0, device="cpu"),
    }
    for variant in ("sht", "cur", "dra"):
        table[f"DRACO2-{variant} (MlpPolicy)"] = _draco2("MlpPolicy", variant)
    if draco_policy:
        table["A2C (HistoryCNNHighway)"] = _a2c_cnn
        for variant in ("sht", "dra"):
            table[f"DRACO2-{variant} (DracoPolicy)"] = _draco2("DracoPolicy", variant)
    return table


def measure(build: Callable[[VecEnv], BaseAlgorithm], steps: int, n_envs: int, warmup: int) -> float:
    """:return: training env steps per second (all envs counted), after a warm-up."""
    model = build(make_env(n_envs, seed=0))
    model.learn(warmup)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    return float(steps) / elapsed


def median(values: list[float]) -> float:
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """
    Run the benchmark and print a Markdown table.

    :param argv: command-line arguments (default: ``sys.argv``)
    :return: ``{name: steps_per_second}`` and the ratios, for programmatic use
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="timed env steps per learner")
    parser.add_argument("--warmup", type=int, default=2_048, help="untimed warm-up steps per learner")
    parser.add_argument("--n-envs", type=int, default=8, help="parallel games (AuctionVecEnv n_games)")
    parser.add_argument(
        "--draco-policy", action="store_true", help="also time DRACO2 with the CNN DracoPolicy"
    )
    parser.add_argument(
        "--repeats", type=int, default=1, help="rounds over all learners; the median per learner is reported"
    )
    args = parser.parse_args(argv)
    th.set_num_threads(1)

    table = learners(args.draco_policy)
    samples: dict[str, list[float]] = {name: [] for name in table}
    # Rounds over all learners (rather than repeats of one) spread a change in machine load over all of them.
    for round_index in range(args.repeats):
        for name, build in table.items():
            samples[name].append(measure(build, args.steps, args.n_envs, args.warmup))
            print(f"  round {round_index + 1}, {name}: {samples[name][-1]:.0f} steps/s", flush=True)
    fps = {name: median(values) for name, values in samples.items()}

    def baseline(name: str) -> float:
        # Compare like with like: the CNN-extractor rows against A2C on the same extractor.
        cnn = "DracoPolicy" in name or "HistoryCNNHighway" in name
        return fps["A2C (HistoryCNNHighway)"] if cnn else fps["A2C (MlpPolicy)"]

    print(
        f"\nTraining throughput, paper FP game, history {HISTORY}, n_envs={args.n_envs}, "
        f"{args.steps} timed steps, median of {args.repeats} round(s), torch threads=1\n"
    )
    print("| learner | steps/s | ratio to A2C (same extractor) |")
    print("|---|---:|---:|")
    for name, value in fps.items():
        print(f"| {name} | {value:.0f} | {value / baseline(name):.2f} |")
    return {"fps": fps, "ratio_to_a2c": {k: v / baseline(k) for k, v in fps.items()}}


if __name__ == "__main__":
    main()
