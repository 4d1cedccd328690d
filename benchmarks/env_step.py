"""Speed of the auction engine and of the single-seat gymnasium view.

Prints, in one run: microseconds per joint step of one 6-bidder paper game (n_games=1), nanoseconds per
game-step at n_games = 1, 64, 1024, 16384 (paper FP and textbook SP), subset stepping (a random 70 % of the games
active per step), ``BidderEnv.step`` with scripted opponents, then the targets, as Markdown tables for
docs/benchmarks.md. A gymnasium CartPole-v1 step with ``action_space.sample()`` is timed in the single game's
repeats: the anchors (auction-theory-anchors.md, 3.1) measured it at 10.4 us on the machine the targets come
from, so its time here says how fast this host is against that machine, and roughly what the single game
would take there (roughly: Python-bound and numpy-call-bound code do not slow down alike on a loaded host).

Method: random actions (and masks) are precomputed outside the timed loop; one warm-up pass; every measurement
is repeated, and each repeat is interleaved with a *baseline*: the time of one plain numpy call,
``np.add(a, b, out=c)`` on 6 float64 elements. On a machine shared with other processes the absolute figures
move with the load; the baseline moves with it, so the normalised figure (time / baseline, i.e. "plain numpy
calls per step") is the comparable one. Figures are the fastest repeat ("best", the least disturbed) and the
median; the normalised figure uses the best step time and the best baseline of the same measurement.

``--compare REF`` also times a reference engine (the engine files of git revision REF, e.g. ``f48b7bb``, or of
a directory holding ``game.py``, ``mechanisms.py``, ``original_rules.py``, ``observation.py``), interleaved with
the current one in every repeat, and prints both and the speed-up. ``--instructions`` counts the instructions
per step of fixed workloads with ``valgrind --tool=callgrind`` (repeatable on a noisy machine; only the steps are
counted: the workload runs inside ``functools.reduce``, the one function callgrind collects), for the current
engine and, with ``--compare``, the reference.

``--clock cpu`` times with this thread's CPU time instead of the wall clock (the baseline too): on a machine with
more runnable processes than cores it leaves out the waits for a core (it still sees the caches and memory
bandwidth shared with the others).

Usage: ``python benchmarks/env_step.py [--repeats 9] [--scale 1.0] [--quick] [--compare REF] [--instructions]
[--instructions-only] [--clock wall|cpu]``
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import platform
import re
import shutil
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
from sb3_draco.envs.game import AuctionGame

TARGET_SINGLE_US = 20.0  # us per joint step, one 6-bidder paper game
TARGET_BATCH_NS = 300.0  # ns per game-step at n_games >= 1024
# The anchors' measured gymnasium CartPole-v1 step with action_space.sample() (auction-theory-anchors.md, 3.1):
# timed here alongside the single game, it says how fast this host is against the machine the targets came from.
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
    active_share: float | None = None,
) -> Callable[[], None]:
    """A closure running ``steps`` engine steps with precomputed random actions (and masks)."""
    game = engine(cfg, n_games=n_games, seed=0)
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

        return run
    mask_schedule = [masks[i % len(masks)] for i in range(steps)]

    def run_masked() -> None:
        for a, m in zip(schedule, mask_schedule):
            step(a, m)

    return run_masked


def time_engine(
    cfg: AuctionConfig, n_games: int, steps: int, repeats: int, active_share: float | None = None
) -> Figure:
    """Seconds per joint step (all games); with ``active_share``, a random mask with that share is passed."""
    return measure(engine_run(AuctionGame, cfg, n_games, steps, active_share), steps, repeats)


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


# ------------------------------------------------------------------ instruction counts (callgrind)
PRESETS: dict[str, Callable[[], AuctionConfig]] = {
    "paper_fp": AuctionConfig.paper_fp,
    "paper_sp": AuctionConfig.paper_sp,
    "textbook_sp": AuctionConfig.textbook_sp,
    "textbook_fp": AuctionConfig.textbook_fp,
    "original_fp": AuctionConfig.original_fp,
}
INSTRUCTION_CASES = (
    ("paper_fp", 1, 1000, None),
    ("textbook_sp", 1, 1000, None),
    ("paper_sp", 1, 1000, None),
    ("paper_fp", 64, 200, None),
    ("paper_fp", 64, 200, 0.7),
    ("paper_fp", 1024, 40, None),
    ("textbook_sp", 1024, 40, None),
    ("paper_fp", 16384, 4, None),
    ("textbook_sp", 16384, 4, None),
)


def run_workload(spec: str, ref: str | None) -> None:
    """The fixed workload ``preset:n_games:steps[:active_share]``: 20 warm-up steps, then the counted steps
    inside ``functools.reduce`` (what ``--toggle-collect=functools_reduce`` collects)."""
    parts = spec.split(":")
    preset, n_games, steps = parts[0], int(parts[1]), int(parts[2])
    share = float(parts[3]) if len(parts) > 3 else None
    engine = load_reference(ref).AuctionGame if ref else AuctionGame
    cfg = PRESETS[preset]()
    pool = engine_actions(cfg, n_games, 64)
    rng = np.random.default_rng(1)
    masks = [rng.random(n_games) < share if share is not None else None for _ in pool]
    game = engine(cfg, n_games=n_games, seed=0)
    game.reset()
    for i in range(20):
        game.step(pool[i % 64], masks[i % 64])
    step = game.step
    schedule = [(pool[i % 64], masks[i % 64]) for i in range(steps)]

    def one(acc: int, item: tuple[np.ndarray, np.ndarray | None]) -> int:
        step(item[0], item[1])
        return acc

    functools.reduce(one, schedule, 0)


def count_instructions(spec: str, ref: str | None) -> float | None:
    """Instructions per step of the workload ``spec`` under callgrind (None if valgrind is missing/failed)."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            valgrind,
            "--tool=callgrind",
            "--collect-atstart=no",
            "--toggle-collect=functools_reduce",
            f"--callgrind-out-file={tmp}/cg.out",
            sys.executable,
            str(Path(__file__).resolve()),
            "--workload",
            spec,
        ]
        if ref:
            cmd += ["--compare", ref]
        proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    found = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
    if proc.returncode != 0 or found is None:
        return None
    return int(found.group(1)) / int(spec.split(":")[2])


def print_instructions(ref: str | None) -> None:
    print()
    print("Instructions per engine step (valgrind --tool=callgrind, only the steps counted; repeatable):")
    print()
    if ref:
        print(
            f"| workload (preset:n_games:steps[:active share]) | reference {ref} | current | current / reference |"
        )
        print("|---|---:|---:|---:|")
    else:
        print("| workload (preset:n_games:steps[:active share]) | current |")
        print("|---|---:|")
    for preset, n_games, steps, share in INSTRUCTION_CASES:
        spec = f"{preset}:{n_games}:{steps}" + ("" if share is None else f":{share}")
        now = count_instructions(spec, None)
        if now is None:
            print(f"| {spec} | n/a (valgrind missing or failed) |")
            continue
        if ref:
            old = count_instructions(spec, ref)
            ratio = f"{now / old:.2f}" if old else "n/a"
            print(f"| {spec} | {old or float('nan'):,.0f} | {now:,.0f} | {ratio} |")
        else:
            print(f"| {spec} | {now:,.0f} |")


# ------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--repeats", type=int, default=9, help="timed repeats (best and median reported)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplier of the number of timed steps")
    parser.add_argument("--quick", action="store_true", help="skip n_games=16384 and the BidderEnv figure")
    parser.add_argument("--compare", metavar="REF", help="also time the engine of git revision/directory REF")
    parser.add_argument("--instructions", action="store_true", help="count instructions per step (valgrind)")
    parser.add_argument(
        "--clock",
        choices=sorted(CLOCKS),
        default="wall",
        help="wall time, or this thread's CPU time (less sensitive to other processes waiting for the cores)",
    )
    parser.add_argument(
        "--instructions-only",
        action="store_true",
        help="only count instructions per step (valgrind; no timing, a few minutes on a loaded machine)",
    )
    parser.add_argument("--workload", metavar="SPEC", help=argparse.SUPPRESS)  # internal: the callgrind run
    args = parser.parse_args(argv)
    if args.workload:
        run_workload(args.workload, args.compare)
        return 0
    if args.instructions_only:
        print_instructions(args.compare)
        return 0
    if args.repeats < 1 or not args.scale > 0:
        parser.error("--repeats must be >= 1 and --scale > 0")
    _clock[0] = CLOCKS[args.clock]
    reference = load_reference(args.compare).AuctionGame if args.compare else None

    def steps_for(n_games: int) -> int:
        return max(10, int(args.scale * min(3000, 400_000 // n_games)))

    print(
        f"# env_step benchmark: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, clock {args.clock}"
        + (f", reference engine {args.compare}" if args.compare else "")
    )
    sizes = (1, 64, 1024) if args.quick else (1, 64, 1024, 16384)
    rows: list[
        tuple[str, str, float, float, float, float]
    ] = []  # name, unit, best, median, baseline ns, norm
    compared: list[tuple[str, str, Figure, Figure, float]] = []  # name, unit, reference, current, scale

    host: list[Figure] = []  # CartPole-v1, timed in the single game's repeats

    def timed(
        name: str,
        unit: str,
        cfg: AuctionConfig,
        n_games: int,
        scale: float,
        share: float | None,
        with_host: bool = False,
    ) -> Figure:
        steps = steps_for(n_games)
        runs = [engine_run(AuctionGame, cfg, n_games, steps, share)]
        if reference is not None:
            runs.append(engine_run(reference, cfg, n_games, steps, share))
        if with_host:
            runs.append(cartpole_run(steps))
        figs = measure_many(runs, steps, args.repeats)
        fig = figs[0]
        rows.append((name, unit, fig.best * scale, fig.median * scale, fig.baseline * 1e9, fig.normalised))
        if reference is not None:
            compared.append((name, unit, figs[1], fig, scale))
        if with_host:
            cart = figs[-1]
            host.append(cart)
            rows.append(
                (
                    "gymnasium CartPole-v1 step + action_space.sample() (host speed)",
                    "us / step",
                    cart.best * 1e6,
                    cart.median * 1e6,
                    cart.baseline * 1e9,
                    cart.normalised,
                )
            )
        return fig

    single = timed(
        "AuctionGame.step, paper FP, 6 bidders, n_games=1",
        "us / joint step",
        AuctionConfig.paper_fp(),
        1,
        1e6,
        None,
        with_host=True,
    )
    batch: dict[tuple[str, int], Figure] = {}
    for label, cfg in (("paper FP", AuctionConfig.paper_fp()), ("textbook SP", AuctionConfig.textbook_sp())):
        for n_games in sizes:
            batch[(label, n_games)] = timed(
                f"AuctionGame.step, {label}, n_games={n_games}",
                "ns / game-step",
                cfg,
                n_games,
                1e9 / n_games,
                None,
            )
    for n_games in (64, 1024):
        timed(
            f"AuctionGame.step(active=70 % mask), paper FP, n_games={n_games}",
            "ns / game-step (all games)",
            AuctionConfig.paper_fp(),
            n_games,
            1e9 / n_games,
            0.7,
        )
    if not args.quick:
        env_fig = time_bidder_env(steps_for(1), args.repeats)
        if isinstance(env_fig, str):
            print(f"BidderEnv.step: {env_fig}")
        else:
            rows.append(
                (
                    "BidderEnv.step, paper FP, scripted opponents",
                    "us / step",
                    env_fig.best * 1e6,
                    env_fig.median * 1e6,
                    env_fig.baseline * 1e9,
                    env_fig.normalised,
                )
            )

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
    if compared:
        print()
        print(
            f"Against the reference engine {args.compare} (timed in the same repeats; speed-up = reference best /"
        )
        print("current best, and of the medians):")
        print()
        print("| measurement | unit | reference best | current best | speed-up (best) | speed-up (median) |")
        print("|---|---|---:|---:|---:|---:|")
        for name, unit, old, new, scale in compared:
            print(
                f"| {name} | {unit} | {old.best * scale:.3g} | {new.best * scale:.3g} | "
                f"{old.best / new.best:.2f} | {old.median / new.median:.2f} |"
            )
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
    factor = host[0].best * 1e6 / ANCHOR_CARTPOLE_US
    print()
    print(
        f"Host speed: CartPole-v1 takes {host[0].best * 1e6:.3g} us per step here (best repeat, timed alongside the"
    )
    print(
        f"single game) against {ANCHOR_CARTPOLE_US:g} us on the anchors' machine: this host is {factor:.2f}x that "
        f"machine's time, so the single game would take about {single.best * 1e6 / factor:.3g} us there."
    )
    if args.instructions:
        print_instructions(args.compare)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
