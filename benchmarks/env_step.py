"""Speed of the auction engine and of the single-seat gymnasium view.

Prints, in one run: microseconds per joint step of one 6-bidder paper game (n_games=1), nanoseconds per
game-step at n_games = 1, 64, 1024, 16384 (paper FP and textbook SP), subset stepping (a random 70 % of the games
active per step), ``BidderEnv.step`` with scripted opponents, then the targets, as Markdown tables for
docs/benchmarks.md.

Method: random actions (and masks) are precomputed outside the timed loop; one warm-up pass; every measurement
is repeated, and each repeat is interleaved with a *baseline*: the time of one plain numpy call,
``np.add(a, b, out=c)`` on 6 float64 elements. On a machine shared with other processes the absolute figures
move with the load; the baseline moves with it, so the normalised figure (time / baseline, i.e. "plain numpy
calls per step") is the comparable one. Figures are the fastest repeat ("best", the least disturbed) and the
median; the normalised figure uses the best step time and the best baseline of the same measurement.

Usage: ``python benchmarks/env_step.py [--repeats 9] [--scale 1.0] [--quick]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame

TARGET_SINGLE_US = 20.0  # us per joint step, one 6-bidder paper game
TARGET_BATCH_NS = 300.0  # ns per game-step at n_games >= 1024

_A, _B, _C = np.random.default_rng(0).random((3, 6))


def baseline_call(calls: int = 2000) -> float:
    """Seconds per ``np.add(a, b, out=c)`` on 6 float64 elements (the plain numpy call)."""
    add, a, b, c = np.add, _A, _B, _C
    start = time.perf_counter()
    for _ in range(calls):
        add(a, b, c)
    return (time.perf_counter() - start) / calls


@dataclass
class Figure:
    """One measurement: seconds per call of the timed unit (best and median repeat) and the baseline."""

    best: float
    median: float
    baseline: float

    @property
    def normalised(self) -> float:
        """Best time in units of the best baseline call measured alongside."""
        return self.best / self.baseline


def measure(run: Callable[[], None], units: int, repeats: int) -> Figure:
    """Time ``run`` (``units`` timed units per call), each repeat interleaved with a baseline measurement."""
    run()  # warm-up
    times, baselines = [], []
    for _ in range(repeats):
        baselines.append(baseline_call())
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) / units)
    return Figure(min(times), statistics.median(times), min(baselines))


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


def time_engine(
    cfg: AuctionConfig, n_games: int, steps: int, repeats: int, active_share: float | None = None
) -> Figure:
    """Seconds per joint step (all games); with ``active_share``, a random mask with that share is passed."""
    game = AuctionGame(cfg, n_games=n_games, seed=0)
    game.reset()
    pool = engine_actions(cfg, n_games, min(steps, 64))
    rng = np.random.default_rng(1)
    masks = [rng.random(n_games) < active_share for _ in pool] if active_share is not None else None
    step = game.step
    schedule = [pool[i % len(pool)] for i in range(steps)]
    if masks is None:

        def run() -> None:
            for a in schedule:
                step(a)

    else:
        mask_schedule = [masks[i % len(masks)] for i in range(steps)]

        def run() -> None:
            for a, m in zip(schedule, mask_schedule):
                step(a, m)

    return measure(run, steps, repeats)


def time_bidder_env(steps: int, repeats: int) -> Figure | str:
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

    return measure(run, steps, repeats)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--repeats", type=int, default=9, help="timed repeats (best and median reported)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplier of the number of timed steps")
    parser.add_argument("--quick", action="store_true", help="skip n_games=16384 and the BidderEnv figure")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.scale > 0:
        parser.error("--repeats must be >= 1 and --scale > 0")

    def steps_for(n_games: int) -> int:
        return max(10, int(args.scale * min(3000, 400_000 // n_games)))

    print(
        f"# env_step benchmark: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    sizes = (1, 64, 1024) if args.quick else (1, 64, 1024, 16384)
    rows: list[
        tuple[str, str, float, float, float, float]
    ] = []  # name, unit, best, median, baseline ns, norm

    def add_row(name: str, unit: str, fig: Figure, scale: float) -> None:
        rows.append((name, unit, fig.best * scale, fig.median * scale, fig.baseline * 1e9, fig.normalised))

    single = time_engine(AuctionConfig.paper_fp(), 1, steps_for(1), args.repeats)
    add_row("AuctionGame.step, paper FP, 6 bidders, n_games=1", "us / joint step", single, 1e6)
    batch: dict[tuple[str, int], Figure] = {}
    for label, cfg in (("paper FP", AuctionConfig.paper_fp()), ("textbook SP", AuctionConfig.textbook_sp())):
        for n_games in sizes:
            fig = time_engine(cfg, n_games, steps_for(n_games), args.repeats)
            batch[(label, n_games)] = fig
            add_row(f"AuctionGame.step, {label}, n_games={n_games}", "ns / game-step", fig, 1e9 / n_games)
    for n_games in (64, 1024):
        fig = time_engine(AuctionConfig.paper_fp(), n_games, steps_for(n_games), args.repeats, 0.7)
        add_row(
            f"AuctionGame.step(active=70 % mask), paper FP, n_games={n_games}",
            "ns / game-step (all games)",
            fig,
            1e9 / n_games,
        )
    if not args.quick:
        env_fig = time_bidder_env(steps_for(1), args.repeats)
        if isinstance(env_fig, str):
            print(f"BidderEnv.step: {env_fig}")
        else:
            add_row("BidderEnv.step, paper FP, scripted opponents", "us / step", env_fig, 1e6)

    print()
    print("Best = fastest repeat, median = median repeat; baseline = one np.add(a, b, out=c) on 6 float64")
    print(
        "elements, measured between the repeats; normalised = best time / best baseline (plain numpy calls)."
    )
    print()
    print("| measurement | unit | best | median | baseline (ns) | normalised (calls) |")
    print("|---|---|---:|---:|---:|---:|")
    for name, unit, best, median, base_ns, norm in rows:
        print(f"| {name} | {unit} | {best:.3g} | {median:.3g} | {base_ns:.0f} | {norm:.0f} |")
    print()
    print(
        "Targets (absolute times, compared with the best repeat; 'target in calls' = target / baseline of this"
    )
    print("run, i.e. the budget in plain numpy calls on this machine at this load):")
    print()
    print("| target | best | median | target | best / target | target in calls | pass |")
    print("|---|---:|---:|---:|---:|---:|---|")
    checks = [("us per joint step, one 6-bidder paper game", single, 1e6, TARGET_SINGLE_US, 1e-6)]
    for label in ("paper FP", "textbook SP"):
        for n_games in sizes:
            if n_games >= 1024:
                checks.append(
                    (
                        f"ns per game-step, {label}, n_games={n_games}",
                        batch[(label, n_games)],
                        1e9 / n_games,
                        TARGET_BATCH_NS,
                        1e-9 * n_games,
                    )
                )
    for name, fig, scale, target, to_seconds in checks:
        ratio = fig.best * scale / target
        in_calls = target * to_seconds / fig.baseline
        print(
            f"| {name} | {fig.best * scale:.3g} | {fig.median * scale:.3g} | {target:g} | {ratio:.2f} | "
            f"{in_calls:.0f} | {'yes' if ratio <= 1 else 'no'} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
