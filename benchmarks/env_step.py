"""Speed of the auction engine and of the single-seat gymnasium view.

Prints, in one run: microseconds per joint step of one 6-bidder paper game (n_games=1), nanoseconds per
game-step at n_games = 1, 64, 1024, 16384 (paper FP and textbook SP), ``BidderEnv.step`` with scripted
opponents, then the targets and the figure / target ratios, as a Markdown table for docs/benchmarks.md.

Method: random actions are precomputed outside the timed loop, one warm-up pass, ``time.perf_counter`` and the
median of several repeats. Run it on a quiet machine: numbers from a shared CPU are upper bounds.

Usage: ``python benchmarks/env_step.py [--repeats 7] [--scale 1.0]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame

TARGET_SINGLE_US = 20.0  # us per joint step, one 6-bidder paper game
TARGET_BATCH_NS = 300.0  # ns per game-step at n_games >= 1024


def engine_actions(cfg: AuctionConfig, n_games: int, pool: int, seed: int = 0) -> list[np.ndarray]:
    """A pool of random engine actions (alpha, price, duration) in the engine's ranges."""
    rng = np.random.default_rng(seed)
    n = cfg.n_bidders
    out = []
    for _ in range(pool):
        a = np.empty((n_games, n, 3))
        a[..., 0] = rng.random((n_games, n))
        a[..., 1] = cfg.min_price + (cfg.max_price - cfg.min_price) * rng.random((n_games, n))
        a[..., 2] = rng.integers(1, cfg.max_duration + 1, (n_games, n))
        out.append(a)
    return out


#: Fastest repeat of every measurement (less sensitive to other load on a shared machine than the median).
BEST: dict[str, float] = {}


def median_time(run: Callable[[], None], repeats: int, key: str = "") -> float:
    run()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    BEST[key] = min(times)
    return statistics.median(times)


def time_engine(cfg: AuctionConfig, n_games: int, steps: int, repeats: int) -> float:
    """Seconds per joint step (all games)."""
    game = AuctionGame(cfg, n_games=n_games, seed=0)
    game.reset()
    pool = engine_actions(cfg, n_games, min(steps, 64))
    step = game.step
    schedule = [pool[i % len(pool)] for i in range(steps)]

    def run() -> None:
        for a in schedule:
            step(a)

    return median_time(run, repeats, f"{cfg.mode}-{cfg.mechanism}-{n_games}") / steps


def time_bidder_env(steps: int, repeats: int) -> float | str:
    """Seconds per ``BidderEnv.step`` (paper FP, seat 0, default scripted opponents), or why it could not run."""
    try:
        from sb3_draco.envs.bidder_env import BidderEnv
    except ImportError as exc:  # written by another module; may not exist yet
        return f"n/a (sb3_draco.envs.bidder_env.BidderEnv not importable: {exc})"
    env = BidderEnv(config=AuctionConfig.paper_fp(), seat=0)
    env.reset(seed=0)
    env.action_space.seed(0)
    pool = [env.action_space.sample() for _ in range(min(steps, 256))]
    schedule = [pool[i % len(pool)] for i in range(steps)]

    def run() -> None:
        for a in schedule:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    return median_time(run, repeats, "bidder_env") / steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats (median reported)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplier of the number of timed steps")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.scale > 0:
        parser.error("--repeats must be >= 1 and --scale > 0")

    def steps_for(n_games: int) -> int:
        return max(10, int(args.scale * min(3000, 400_000 // n_games)))

    print(
        f"# env_step benchmark: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
    )
    rows: list[tuple[str, str, float, str]] = []
    single = time_engine(AuctionConfig.paper_fp(), 1, steps_for(1), args.repeats)
    best = BEST["paper-first_price-1"] / steps_for(1)
    rows.append(
        (
            "AuctionGame.step, paper FP, 6 bidders, n_games=1",
            "us / joint step",
            single * 1e6,
            f"best {best * 1e6:.3g}",
        )
    )
    batch_results: dict[tuple[str, int], float] = {}
    for label, cfg in (("paper FP", AuctionConfig.paper_fp()), ("textbook SP", AuctionConfig.textbook_sp())):
        for n_games in (1, 64, 1024, 16384):
            sec = time_engine(cfg, n_games, steps_for(n_games), args.repeats)
            batch_results[(label, n_games)] = sec / n_games * 1e9
            best = BEST[f"{cfg.mode}-{cfg.mechanism}-{n_games}"] / steps_for(n_games) / n_games * 1e9
            rows.append(
                (
                    f"AuctionGame.step, {label}, n_games={n_games}",
                    "ns / game-step",
                    sec / n_games * 1e9,
                    f"best {best:.3g}",
                )
            )
    env_sec = time_bidder_env(steps_for(1), args.repeats)
    if isinstance(env_sec, str):
        rows.append(("BidderEnv.step, paper FP, scripted opponents", "us / step", float("nan"), env_sec))
    else:
        best = BEST["bidder_env"] / steps_for(1)
        rows.append(
            (
                "BidderEnv.step, paper FP, scripted opponents",
                "us / step",
                env_sec * 1e6,
                f"best {best * 1e6:.3g}",
            )
        )

    print()
    print("Figures are medians of the repeats; 'best' is the fastest repeat.")
    print()
    print("| measurement | unit | figure | note |")
    print("|---|---|---:|---|")
    for name, unit, value, note in rows:
        print(f"| {name} | {unit} | {value:.3g} | {note} |")
    print()
    print("| target (median figure) | figure | target | ratio (figure / target) | pass |")
    print("|---|---:|---:|---:|---|")
    checks = [("us per joint step, one 6-bidder paper game", single * 1e6, TARGET_SINGLE_US)]
    for label in ("paper FP", "textbook SP"):
        for n_games in (1024, 16384):
            checks.append(
                (
                    f"ns per game-step, {label}, n_games={n_games}",
                    batch_results[(label, n_games)],
                    TARGET_BATCH_NS,
                )
            )
    for name, value, target in checks:
        ratio = value / target
        print(f"| {name} | {value:.3g} | {target:g} | {ratio:.2f} | {'yes' if ratio <= 1 else 'no'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
