"""Speed of the views: ``BidderEnv.step`` and ``AuctionVecEnv.step`` against the engine and opponents they drive.

Prints, in one run, as Markdown tables for ``docs/benchmarks.md`` (section "Views"):

* a plain numpy-call baseline (the machine is shared and noisy: compare figures of one run, and across runs
  relative to this baseline);
* ``AuctionGame.step`` alone (us per step at ``n_games=1``, ns per game-step at 64 and 1024) and one
  ``RandomBidder.act`` call (the default paper opponents) alone;
* ``BidderEnv.step`` (paper FP with the default scripted opponents, and textbook FP with BNE opponents):
  us per decision, engine steps per decision, and two ratios:
  ``ratio`` = figure / (engine steps per decision x (engine step + opponent act), measured alone) and
  ``view/inner`` = figure / (time spent inside the engine and the opponents' ``act`` during the same run);
* ``AuctionVecEnv.step`` (paper FP, ``sync="decision"`` and ``sync="step"``) at ``n_games`` = 1, 64, 1024:
  us per game-decision, engine steps per ``VecEnv`` step (and the games they actually advanced, per game: the
  engine work a masked step would cost if it scaled with the active games), the ratio to the engine's own ns
  per game-step at the same ``n_games``, and ``view/inner``.

Method: actions are precomputed outside the timed loop, one warm-up pass, ``time.perf_counter``, median of the
repeats (the fastest repeat is shown too). The time inside the engine and the opponents is measured by wrapping
``game.step`` and each opponent's ``act`` of the timed view (two ``perf_counter`` calls per call).

Usage: ``python benchmarks/view_step.py [--repeats 5] [--scale 1.0]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_draco.envs import AuctionConfig, AuctionGame, BidderEnv, RandomBidder
from sb3_draco.envs.bidder_env import SeatRunner


def timed(run: Callable[[], None], repeats: int) -> tuple[float, float]:
    """(median, fastest) seconds of ``run`` over ``repeats`` after one warm-up call."""
    run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


class Meter:
    """Wraps a callable and accumulates the seconds spent inside it (and, for ``game.step``, the games stepped)."""

    def __init__(self, fn: Callable[..., Any], n_games: int = 1) -> None:
        self.fn = fn
        self.n_games = n_games
        self.seconds = 0.0
        self.calls = 0
        self.game_steps = 0.0  # games advanced, in units of n_games

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        active = kwargs.get("active")
        self.game_steps += 1.0 if active is None else np.count_nonzero(active) / self.n_games
        return out


def instrument(runner: SeatRunner) -> list[Meter]:
    """Meters on the runner's engine step and on every opponent object's ``act`` (instance attributes)."""
    meters = [Meter(runner.game.step, runner.n_games)]
    runner.game.step = meters[0]  # type: ignore[method-assign]
    for opp, _ in runner.opponents.groups:
        meter = Meter(opp.act)
        opp.act = meter  # type: ignore[method-assign]
        meters.append(meter)
    return meters


def numpy_baseline(repeats: int) -> float:
    """ns per ``np.add(x, y, out=z)`` on 16 float64: the cost unit of one small numpy call on this machine."""
    x, y, z = np.ones(16), np.ones(16), np.empty(16)
    add = np.add
    n = 20_000

    def run() -> None:
        for _ in range(n):
            add(x, y, out=z)

    return timed(run, repeats)[0] / n * 1e9


def engine_actions(cfg: AuctionConfig, n_games: int, pool: int, seed: int = 0) -> list[np.ndarray]:
    """Random engine actions (alpha, price, duration) in the engine's ranges."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(pool):
        a = np.empty((n_games, cfg.n_bidders, 3))
        a[..., 0] = rng.random(a.shape[:2])
        a[..., 1] = rng.uniform(cfg.min_price, cfg.max_price, a.shape[:2])
        a[..., 2] = rng.integers(1, cfg.max_duration + 1, a.shape[:2])
        out.append(a)
    return out


def engine_step_time(cfg: AuctionConfig, n_games: int, steps: int, repeats: int) -> float:
    """Seconds per ``AuctionGame.step`` of all games."""
    game = AuctionGame(cfg, n_games=n_games, seed=0)
    game.reset()
    pool = engine_actions(cfg, n_games, 32)
    step = game.step

    def run() -> None:
        for i in range(steps):
            step(pool[i % 32])

    return timed(run, repeats)[0] / steps


def act_time(cfg: AuctionConfig, bidder: Any, rows: int, repeats: int) -> float:
    """Seconds per ``act`` call of a scripted bidder on ``rows`` decision rows."""
    bidder.reset(cfg, seed=0)
    game = AuctionGame(cfg, n_games=1, seed=0)
    obs = np.repeat(game.reset()[0, :1], rows, axis=0)
    values = np.full(rows, 0.5 if cfg.textbook else np.nan)
    n = 3000

    def run() -> None:
        for _ in range(n):
            bidder.act(obs, values)

    return timed(run, repeats)[0] / n


def bidder_env_time(
    cfg: AuctionConfig, steps: int, repeats: int, **kwargs: Any
) -> tuple[float, float, float, float]:
    """(median s, fastest s, engine steps, inner s) per decision of ``BidderEnv.step`` with random actions."""
    env = BidderEnv(cfg, seed=0, **kwargs)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.random((steps, *env.action_space.shape))
    meters = instrument(env._runner)
    counts = [0]

    def run() -> None:
        for a in actions:
            _, _, _, truncated, info = env.step(a)
            counts[0] += info["engine_steps"]
            if truncated:
                env.reset()

    med, best = timed(run, repeats)
    n = steps * (repeats + 1)
    inner = sum(m.seconds for m in meters) / n
    return med / steps, best / steps, counts[0] / n, inner


def vec_env_time(
    cfg: AuctionConfig, n_games: int, steps: int, repeats: int, sync: str
) -> tuple[float, float, float, float, float]:
    """
    Per ``AuctionVecEnv`` step with random actions: (median s, fastest s, engine steps, active game-steps per
    game, inner s).
    """
    from sb3_draco.envs import AuctionVecEnv

    venv = AuctionVecEnv(cfg, n_games=n_games, seed=0, sync=sync)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.random((16, n_games, venv.action_space.shape[0])).astype(np.float32)
    meters = instrument(venv._runner)

    def run() -> None:
        for i in range(steps):
            venv.step(actions[i % 16])

    med, best = timed(run, repeats)
    n = steps * (repeats + 1)
    inner = sum(m.seconds for m in meters) / n
    return med / steps, best / steps, meters[0].calls / n, meters[0].game_steps / n, inner


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median reported)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplier of the number of timed steps")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.scale > 0:
        parser.error("--repeats must be >= 1 and --scale > 0")
    reps = args.repeats

    def steps(n: int) -> int:
        return max(5, int(args.scale * n))

    print(
        f"# view_step benchmark: {platform.processor() or platform.machine()}, python "
        f"{platform.python_version()}, numpy {np.__version__}, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, load {os.getloadavg()[0]:.1f}"
    )
    fp, tb = AuctionConfig.paper_fp(), AuctionConfig.textbook_fp()
    base_ns = numpy_baseline(reps)
    eng = {n: engine_step_time(fp, n, steps(max(20, 3000 // max(1, n // 8))), reps) for n in (1, 64, 1024)}
    eng_tb = engine_step_time(tb, 1, steps(3000), reps)
    act_fp = act_time(fp, RandomBidder(), fp.n_bidders - 1, reps)
    from sb3_draco.envs import BNEBidder

    act_tb = act_time(tb, BNEBidder(), tb.n_bidders - 1, reps)

    print()
    print(f"numpy baseline: {base_ns:.0f} ns per np.add on 16 float64 (the machine's current speed)")
    print()
    print("| component (alone) | figure | unit |")
    print("|---|---:|---|")
    print(f"| AuctionGame.step, paper FP, n_games=1 | {eng[1] * 1e6:.1f} | us / step |")
    for n in (64, 1024):
        print(f"| AuctionGame.step, paper FP, n_games={n} | {eng[n] / n * 1e9:.0f} | ns / game-step |")
    print(f"| AuctionGame.step, textbook FP, n_games=1 | {eng_tb * 1e6:.1f} | us / step |")
    print(f"| RandomBidder.act, 5 rows | {act_fp * 1e6:.1f} | us / call |")
    print(f"| BNEBidder.act, 5 rows | {act_tb * 1e6:.1f} | us / call |")

    print()
    print("| view | us / decision (median) | fastest | engine steps / decision | ratio | view/inner |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, cfg, kwargs, e1, a1 in (
        ("BidderEnv, paper FP, RandomBidder opponents", fp, {}, eng[1], act_fp),
        ("BidderEnv, paper FP, history 30", fp, {"history": 30}, eng[1], act_fp),
        ("BidderEnv, textbook FP (shading), BNE opponents", tb, {"action_mode": "shading"}, eng_tb, act_tb),
    ):
        med, best, per, inner = bidder_env_time(cfg, steps(2000), reps, **kwargs)
        ratio = med / (per * (e1 + a1))
        print(
            f"| {label} | {med * 1e6:.0f} | {best * 1e6:.0f} | {per:.2f} | {ratio:.2f} | "
            f"{med / max(inner, 1e-12):.2f} |"
        )

    print()
    print(
        "| AuctionVecEnv, paper FP | n_games | us / game-decision (median) | fastest | engine steps / VecEnv step "
        "| of which active (game-steps / game) | engine ns / game-step | ratio to engine | view/inner |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for sync in ("decision", "step"):
        for n in (1, 64, 1024):
            med, best, per, active, inner = vec_env_time(
                fp, n, steps(max(10, 2000 // max(1, n // 8))), reps, sync
            )
            engine_ns = eng[n] / n * 1e9
            print(
                f"| sync={sync!r} | {n} | {med / n * 1e6:.2f} | {best / n * 1e6:.2f} | {per:.2f} | {active:.2f} | "
                f"{engine_ns:.0f} | {med / n * 1e9 / engine_ns:.2f} | {med / max(inner, 1e-12):.2f} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
