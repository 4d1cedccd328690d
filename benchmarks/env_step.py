"""Speed of the auction engine against a plain-numpy formulation of the same step, and of the views.

Prints, in one run, as Markdown tables for docs/benchmarks.md:

* the engine's step and the straightforward vectorised numpy step of ``benchmarks/numpy_step.py`` (one numpy
  operation per rule, no tricks), timed in the same repeats: one 6-bidder paper FP game (us per joint step) and
  1,024 and 16,384 games (ns per game-step), with the ratio engine / numpy (first checked to give the same
  numbers on the timed actions);
* masked steps (``active=``) at 1,024 games: one active game and a random 70 %, against the full step;
* the first call in a fresh process: the import, then the first step, with an empty numba cache (compilation)
  and again with the cache it left (loading);
* the views per decision next to the engine: ``BidderEnv.step`` (one game), ``AuctionVecEnv.step`` (1,024
  games, ``sync="decision"`` and ``"step"``, per game-decision), ``LockstepGame.step`` and
  ``AuctionParallelEnv.step`` (per seat-decision);
* a gymnasium CartPole-v1 step (host speed: 10.4 us on the anchors' machine, auction-theory-anchors.md 3.1).

Method: random actions (and masks) are precomputed outside the timed loop; one warm-up pass; every measurement
is repeated, each repeat interleaved with a baseline (one ``np.add`` on 6 float64) and with the other runs of
its table, so that they see the same machine load; the figures are the fastest repeat ("best") and the median.
``--compare REF`` also times the engine of git revision REF (or a directory with its files) in the same repeats.

Usage: ``python benchmarks/env_step.py [--repeats 9] [--scale 1.0] [--compare REF]``
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame

sys.path.insert(0, str(Path(__file__).resolve().parent))
from numpy_step import NumpyStep

ANCHOR_CARTPOLE_US = 10.4
ROOT = Path(__file__).resolve().parents[1]
ENGINE_FILES = ("game.py", "mechanisms.py", "original_rules.py", "observation.py")
REF_PACKAGE = "engine_ref"

_A, _B, _C = np.random.default_rng(0).random((3, 6))

# The clock of every measurement: wall time (default) or, with --clock cpu, this thread's CPU time, which leaves
# out the time the thread waits for a core on a machine with more runnable processes than cores.
CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.thread_time}
_clock: list[Callable[[], float]] = [time.perf_counter]


def baseline_call(calls: int = 2000) -> float:
    """Seconds per ``np.add(a, b, out=c)`` on 6 float64 elements (the plain numpy call)."""
    add, a, b, c, clock = np.add, _A, _B, _C, _clock[0]
    start = clock()
    for _ in range(calls):
        add(a, b, c)
    return (clock() - start) / calls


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


def measure_many(runs: Sequence[Callable[[], None]], units: int, repeats: int) -> list[Figure]:
    """Time each of ``runs`` (``units`` timed units per call); every repeat runs a baseline measurement and then
    each run once, so that the runs see the same machine load."""
    for run in runs:
        run()  # warm-up
    times: list[list[float]] = [[] for _ in runs]
    baselines = []
    clock = _clock[0]
    for _ in range(repeats):
        baselines.append(baseline_call())
        for i, run in enumerate(runs):
            start = clock()
            run()
            times[i].append((clock() - start) / units)
    return [Figure(min(t), statistics.median(t), min(baselines)) for t in times]


def measure(run: Callable[[], None], units: int, repeats: int) -> Figure:
    """Time ``run`` (``units`` timed units per call), each repeat interleaved with a baseline measurement."""
    return measure_many([run], units, repeats)[0]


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


def load_reference(ref: str) -> ModuleType:
    """The ``game`` module of a reference engine: git revision ``ref`` or a directory with the engine files,
    copied into a temporary package whose intra-engine imports point at the copies."""
    tmp = Path(tempfile.mkdtemp(prefix="engine_ref_"))
    pkg = tmp / REF_PACKAGE
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    source = Path(ref)
    for name in ENGINE_FILES:
        if source.is_dir():
            text = (source / name).read_text()
        else:  # read-only: the file as it was at that revision
            text = subprocess.run(
                ["git", "-C", str(ROOT), "show", f"{ref}:envs/{name}"],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
        for module in ENGINE_FILES:
            stem = module[:-3]
            text = text.replace(f"sb3_draco.envs.{stem} import", f"{REF_PACKAGE}.{stem} import")
        (pkg / name).write_text(text)
    sys.path.insert(0, str(tmp))
    return importlib.import_module(f"{REF_PACKAGE}.game")


def engine_run(
    engine: Any,
    cfg: AuctionConfig,
    n_games: int,
    steps: int,
    active: float | int | None = None,
) -> Callable[[], None]:
    """A closure running ``steps`` engine steps with precomputed random actions and, with ``active``, masks: a
    random share of the games (a float) or that many random games (an int)."""
    game = engine(cfg, n_games=n_games, seed=0)
    game.reset()
    pool = engine_actions(cfg, n_games, min(steps, 64))
    rng = np.random.default_rng(1)
    masks = None
    if isinstance(active, float):
        masks = [rng.random(n_games) < active for _ in pool]
    elif isinstance(active, int):
        masks = [np.isin(np.arange(n_games), rng.choice(n_games, active, replace=False)) for _ in pool]
    step = game.step
    schedule = [pool[i % len(pool)] for i in range(steps)]
    if masks is None:

        def run() -> None:
            for a in schedule:
                step(a)

        return run
    mask_schedule = [masks[i % len(masks)] for i in range(steps)]

    def run_masked() -> None:
        for a, m in zip(schedule, mask_schedule):
            step(a, m)

    return run_masked


def cartpole_run(steps: int) -> Callable[[], None]:
    """``steps`` gymnasium CartPole-v1 steps with ``action_space.sample()`` (the anchors' host-speed workload)."""
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    env.action_space.seed(0)

    def run() -> None:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    return run


def check_same_step(cfg: AuctionConfig, n_games: int, steps: int = 200) -> None:
    """The engine and the numpy step give the same numbers on the benchmark's actions (else: exit)."""
    game, ref = AuctionGame(cfg, n_games=n_games, seed=0), NumpyStep(cfg, n_games, seed=0)
    for t, a in enumerate(engine_actions(cfg, n_games, steps, seed=7)):
        r, expected = game.step(a), ref.step(a)
        for name in STEP_RESULT_FIELDS:
            got = np.asarray(getattr(r, name), dtype=np.float64)
            want = np.asarray(expected[name], dtype=np.float64)
            # The formulas agree up to rounding (a float32 observation may round a last bit differently).
            if not np.allclose(got, want, rtol=1e-6, atol=1e-9, equal_nan=True):
                raise SystemExit(
                    f"numpy step differs from the engine: {cfg} n_games={n_games} step {t} {name}"
                )


def numpy_run(cfg: AuctionConfig, n_games: int, steps: int) -> Callable[[], None]:
    """A closure running ``steps`` numpy steps with the engine's precomputed actions."""
    ref = NumpyStep(cfg, n_games, seed=0)
    pool = engine_actions(cfg, n_games, min(steps, 64))
    schedule = [pool[i % len(pool)] for i in range(steps)]

    def run() -> None:
        for a in schedule:
            ref.step(a)

    return run


FIRST_CALL = """
import time
start = time.perf_counter()
import numpy as np
from sb3_draco.envs import AuctionConfig, AuctionGame
imported = time.perf_counter()
for cfg in (AuctionConfig.paper_fp(), AuctionConfig.textbook_sp()):
    AuctionGame(cfg, n_games=1, seed=0).step(np.tile([1.0, 5.0, 2.0], (1, cfg.n_bidders, 1)))
print(imported - start, time.perf_counter() - imported)
"""


def first_call() -> list[tuple[str, float, float]]:
    """(case, import seconds, first steps seconds) in fresh processes: empty numba cache, then that cache."""
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for case in ("empty cache (compilation)", "cache of the previous run (loading)"):
            proc = subprocess.run(
                [sys.executable, "-c", FIRST_CALL], capture_output=True, text=True, env=env, check=True
            )
            imported, first = (float(x) for x in proc.stdout.split())
            out.append((case, imported, first))
    return out


def view_runs(steps: int, reference: Any = None) -> list[tuple[str, str, float, Callable[[], None]]]:
    """(name, unit, decisions per timed unit, run) of every view: ``steps`` view steps per run; with
    ``reference``, ``AuctionVecEnv`` also on that engine (built in its place by the seat runner)."""
    import sb3_draco.envs.bidder_env as bidder_env
    from sb3_draco.envs import AuctionParallelEnv, AuctionVecEnv, BidderEnv
    from sb3_draco.envs.lockstep import LockstepGame

    cfg = AuctionConfig.paper_fp()
    runs: list[tuple[str, str, float, Callable[[], None]]] = []
    env = BidderEnv(config=cfg, seat=0)
    env.reset(seed=0)
    env.action_space.seed(0)
    pool = [env.action_space.sample() for _ in range(64)]

    def bidder() -> None:
        for i in range(steps):
            _, _, terminated, truncated, _ = env.step(pool[i % 64])
            if terminated or truncated:
                env.reset()

    runs.append(("BidderEnv.step, paper FP, scripted opponents, 1 game", "us / decision", 1.0, bidder))
    engines = [("", AuctionGame)] + ([(", reference engine", reference)] if reference is not None else [])
    for (label, engine), sync in [(e, sync) for e in engines for sync in ("decision", "step")]:
        bidder_env.AuctionGame = engine  # type: ignore[attr-defined]
        venv = AuctionVecEnv(config=cfg, n_games=1024, sync=sync, seed=0)
        bidder_env.AuctionGame = AuctionGame  # type: ignore[attr-defined]
        venv.reset()
        acts = [np.random.default_rng(i).random((1024, venv.action_space.shape[0])) for i in range(8)]

        def vec(venv: Any = venv, acts: list[np.ndarray] = acts) -> None:
            for i in range(max(1, steps // 100)):
                venv.step(acts[i % 8])

        runs.append(
            (f'AuctionVecEnv.step, sync="{sync}", 1,024 games{label}', "ns / game-decision", 1024.0, vec)
        )
    lock = LockstepGame(cfg, n_games=1024, seed=0)
    lock.reset()
    lock_acts = [
        np.random.default_rng(i).random((1024, cfg.n_bidders, lock.action_map.size)) for i in range(8)
    ]

    def lockstep() -> None:
        for i in range(max(1, steps // 100)):
            lock.step(lock_acts[i % 8])

    runs.append(
        ("LockstepGame.step, 1,024 games x 6 seats", "ns / seat-decision", 1024.0 * cfg.n_bidders, lockstep)
    )
    par = AuctionParallelEnv(config=cfg, seed=0)
    par.reset(seed=0)
    par_acts = [{agent: par.action_space(agent).sample() for agent in par.possible_agents} for _ in range(64)]

    def parallel() -> None:
        for i in range(steps):
            par.step(par_acts[i % 64])
            if not par.agents:
                par.reset()

    runs.append(
        ("AuctionParallelEnv.step, 1 game x 6 seats", "us / seat-decision", float(cfg.n_bidders), parallel)
    )
    return runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--repeats", type=int, default=9, help="timed repeats (best and median reported)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplier of the number of timed steps")
    parser.add_argument("--compare", metavar="REF", help="also time the engine of git revision/directory REF")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.scale > 0:
        parser.error("--repeats must be >= 1 and --scale > 0")
    reference = load_reference(args.compare).AuctionGame if args.compare else None

    def steps_for(n_games: int) -> int:
        return max(10, int(args.scale * min(3000, 400_000 // n_games)))

    print(
        f"# env_step benchmark: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"numpy {np.__version__}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
        + (f", reference engine {args.compare}" if args.compare else "")
    )
    cfg = AuctionConfig.paper_fp()
    print()
    print(
        "Engine against the numpy step (same repeats; ratio = engine best / numpy best, and of the medians):"
    )
    print()
    header = (
        "| n_games | unit | numpy best | numpy median | engine best | engine median | engine / numpy (best) |"
    )
    header += " engine / numpy (median) |"
    if reference is not None:
        header += f" {args.compare} best | engine / {args.compare} (best) |"
    print(header)
    print("|" + "---:|" * (header.count("|") - 1))
    cart: Figure | None = None
    for n_games in (1, 1024, 16384):
        check_same_step(cfg, n_games, steps=50 if n_games > 1 else 300)
        steps = steps_for(n_games)
        runs = [numpy_run(cfg, n_games, steps), engine_run(AuctionGame, cfg, n_games, steps)]
        if reference is not None:
            runs.append(engine_run(reference, cfg, n_games, steps))
        if n_games == 1:
            runs.append(cartpole_run(steps))
        figs = measure_many(runs, steps, args.repeats)
        if n_games == 1:
            cart = figs.pop()
        scale, unit = (1e6, "us / joint step") if n_games == 1 else (1e9 / n_games, "ns / game-step")
        numpy_fig, engine_fig = figs[0], figs[1]
        row = (
            f"| {n_games} | {unit} | {numpy_fig.best * scale:.3g} | {numpy_fig.median * scale:.3g} | "
            f"{engine_fig.best * scale:.3g} | {engine_fig.median * scale:.3g} | "
            f"{engine_fig.best / numpy_fig.best:.3f} | {engine_fig.median / numpy_fig.median:.3f} |"
        )
        if reference is not None:
            row += f" {figs[2].best * scale:.3g} | {engine_fig.best / figs[2].best:.3f} |"
        print(row)

    print()
    print(
        "Masked steps, 1,024 games (ns per game-step of all games; ratio to the full step of the same repeats):"
    )
    print()
    print("| active games | best | median | best / full best |")
    print("|---|---:|---:|---:|")
    steps = steps_for(1024)
    figs = measure_many(
        [engine_run(AuctionGame, cfg, 1024, steps, active) for active in (None, 1, 0.7)], steps, args.repeats
    )
    for label, fig in zip(("all (no mask)", "one (at random)", "a random 70 %"), figs):
        print(
            f"| {label} | {fig.best * 1e9 / 1024:.3g} | {fig.median * 1e9 / 1024:.3g} | {fig.best / figs[0].best:.3f} |"
        )

    print()
    print("First call in a fresh process (two presets, paper FP then textbook SP; seconds):")
    print()
    print("| numba cache | import | first steps |")
    print("|---|---:|---:|")
    for case, imported, first in first_call():
        print(f"| {case} | {imported:.2f} | {first:.2f} |")

    print()
    print(
        "Views, paper FP, per decision (engine per game-step measured above; best and median of the repeats):"
    )
    print()
    print("| view | unit | best | median |")
    print("|---|---|---:|---:|")
    steps = steps_for(1)
    views = view_runs(steps, reference)
    for (name, unit, per, _), fig in zip(views, measure_many([run for *_, run in views], 1, args.repeats)):
        units = (steps if "1,024" not in name else max(1, steps // 100)) * per
        scale = 1e6 if unit.startswith("us") else 1e9
        print(f"| {name} | {unit} | {fig.best / units * scale:.3g} | {fig.median / units * scale:.3g} |")
    assert cart is not None
    print()
    print(
        f"Host speed: CartPole-v1 takes {cart.best * 1e6:.3g} us per step here (best repeat, timed with the single "
        f"game) against {ANCHOR_CARTPOLE_US:g} us on the anchors' machine ({cart.best * 1e6 / ANCHOR_CARTPOLE_US:.2f}x)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
