"""Throughput of lock-step population training: game-steps per second with every seat learning.

Measured side by side in one run, alternating, for each ``--n-games``:

* ``hetero``: the paper's heterogeneous population ``fp-hetero-payoff`` (2 SHT, 2 CUR, 2 DRA DRACO2 learners,
  one per seat), default hyperparameters;
* ``hetero-paper``: the same with ``preset="paper"`` (one update per 64 steps instead of 8);
* ``hetero-small-cnn``: the defaults with a smaller CNN-highway history extractor (widths 1, 2, 4 with 8
  filters each, 64 features: 4 k parameters instead of 79 k); it keeps the single-seat and mixed-population
  payoffs but not those of the SP populations (``docs/benchmarks.md``, "Population");
* ``hetero-1-thread``: the defaults with torch restricted to one intra-op thread (the learners take turns, so
  with one thread the second core idles; the default gives the learner that holds the turn every core);
* ``all-A2C``: the same game with six stock SB3 A2C learners.

A game-step is one step of one of the ``n_games`` parallel games (one engine step advances all of them). Each
measurement runs ``--steps`` engine steps after the learners were built (model construction not timed; the
first rollouts, which include torch's warm-up, are). The projection is the time for 1,000,000 game steps.
For scale: the authors' code takes 1-2 s per step of one game here, about six weeks for 1,000,000 steps
(``auction-theory-anchors.md`` §3.1). The target line is HETERO at >= 0.4x all-A2C.

Run: ``python benchmarks/population_fps.py [--steps 400] [--n-games 64 256] [--repeats 2] [--kinds hetero ...]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
from pathlib import Path

from sb3_draco.population import get_scenario, homogeneous_population
from sb3_draco.population.runner import PopulationRunner, available_cores

KINDS = ("hetero", "hetero-paper", "hetero-small-cnn", "hetero-1-thread", "all-a2c")
#: The smaller extractor of ``hetero-small-cnn``.
SMALL_CNN = {"features_extractor_kwargs": {"filter_widths": (1, 2, 4), "n_filters": 8, "features_dim": 64}}


def measure(kind: str, n_games: int, steps: int, seed: int) -> float:
    """Game-steps per second of one population run (no TensorBoard, no progress bar)."""
    base = get_scenario("fp-hetero-payoff", n_games=n_games)
    spec = homogeneous_population(base, "a2c") if kind == "all-a2c" else base
    extra = {"hetero-paper": {"preset": "paper"}, "hetero-small-cnn": {"policy_kwargs": SMALL_CNN}}.get(kind)
    if extra is not None:
        learners = tuple(
            dataclasses.replace(ls, hyperparams={**ls.hyperparams, **extra}) for ls in spec.learners
        )
        spec = spec.replace(learners=learners)
    threads = 1 if kind == "hetero-1-thread" else None
    with tempfile.TemporaryDirectory() as tmp:
        runner = PopulationRunner(
            spec,
            seed=seed,
            steps=steps,
            out_dir=Path(tmp),
            progress=False,
            tensorboard=False,
            torch_threads=threads,
        )
        # result.seconds times the lock-step loop only (not model construction and the final saves).
        result = runner.run()
    return result.game_steps_per_second


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="engine steps per measurement")
    parser.add_argument("--n-games", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS), help="populations to time")
    args = parser.parse_args()
    kinds = tuple(dict.fromkeys([*args.kinds, "all-a2c"]))  # all-A2C is the reference of every ratio
    print(f"cores available: {available_cores()} (default torch threads)", flush=True)
    results: dict[tuple[str, int], list[float]] = {}
    for rep in range(args.repeats):
        for n_games in args.n_games:
            for kind in kinds:  # alternated, so machine load hits all alike
                fps = measure(kind, n_games, args.steps, seed=rep)
                results.setdefault((kind, n_games), []).append(fps)
                print(f"  repeat {rep}: {kind:15s} n_games={n_games:4d}: {fps:8.0f} game-steps/s", flush=True)
    print()
    print(
        "| population | n_games | game-steps/s (median) | vs all-A2C | 1M game-steps | target >= 0.4x all-A2C |"
    )
    print("|---|---:|---:|---:|---:|---|")
    for n_games in args.n_games:
        a2c = statistics.median(results[("all-a2c", n_games)])
        for kind in kinds:
            fps = statistics.median(results[(kind, n_games)])
            hours = 1e6 / fps / 3600
            target = ("met" if fps >= 0.4 * a2c else "not met") if kind.startswith("hetero") else "-"
            print(f"| {kind} | {n_games} | {fps:.0f} | {fps / a2c:.2f}x | {hours:.2f} h | {target} |")


if __name__ == "__main__":
    main()
