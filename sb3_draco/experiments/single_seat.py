"""One learning seat against a fixed scripted field: how well a learner's defaults play a game.

The setting is the tuning objective's (:mod:`sb3_draco.tuning`): the learner owns seat 0 of a scenario's game,
the other seats are the study's default scripted opponents (for ``fp-hetero-payoff``: two random bidders,
linear shading 0.5 and 0.8, one truthful), ``n_games`` parallel games, a history of ``history`` decisions. The
figure of merit is what the learner *actually played* during training: the payoff per full game over the last
20 % of the training steps, i.e. the summed payoff of every episode that ended there (bankruptcies included)
divided by the number of games that reached their end. For DRACO2 this is the FSP mixture's payoff, not the best
response's alone.

Run::

    python -m sb3_draco.experiments.single_seat --algos a2c,draco2-dra --seeds 3 --steps 40000 --out runs/single

Each run writes ``<out>/<name>_s<seed>.json``; a run whose file exists is skipped (so ``--out`` of an interrupted
sweep resumes it). ``--hyperparams NAME='{"n_steps": 8}'`` adds a learner variant called NAME.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LAST_FRACTION", "played_payoff", "run_single_seat", "summarise"]

#: Share of the training steps at the end over which the played payoff is measured.
LAST_FRACTION = 0.2


def played_payoff(episodes: np.ndarray, steps: int, lo: float = 1.0 - LAST_FRACTION, hi: float = 1.0) -> dict:
    """
    Payoff per full game of the episodes that ended in ``(lo * steps, hi * steps]``.

    :param episodes: ``(n, 3)`` rows ``(timestep, episode payoff, 1 if the game reached its end else 0)``
    :param steps: training steps
    :param lo: start of the window, as a share of ``steps``
    :param hi: end of the window, as a share of ``steps``
    :return: ``payoff_per_game`` and ``bankrupt_per_game`` (None when no game ended there) and ``n_games``
    """
    rows = np.asarray(episodes, dtype=np.float64).reshape(-1, 3)
    sel = rows[(rows[:, 0] > lo * steps) & (rows[:, 0] <= hi * steps)]
    full = int(sel[:, 2].sum())
    return {
        "payoff_per_game": float(sel[:, 1].sum() / full) if full else None,
        "bankrupt_per_game": float((1 - sel[:, 2]).sum() / full) if full else None,
        "n_games": full,
    }


def run_single_seat(
    algo: str,
    seed: int,
    steps: int = 40_000,
    hyperparams: Mapping[str, Any] | None = None,
    scenario: str = "fp-hetero-payoff",
    n_games: int = 8,
    history: int = 16,
) -> dict[str, Any]:
    """
    Train ``algo`` on seat 0 against the scenario's default scripted field and measure what it played.

    :param algo: learner name of :data:`~sb3_draco.population.learners.ALGORITHMS` (or an alias)
    :param seed: seed of the learner and of the training games
    :param steps: training steps, summed over the parallel games (as SB3 counts)
    :param hyperparams: constructor arguments on top of the population defaults
    :param scenario: scenario whose game is played
    :param n_games: parallel games
    :param history: decisions in the observation history
    :return: the played payoff over the last 20 % (``last20``), per fifth of training (``curve``), wall time
    """
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_draco.envs import AuctionVecEnv
    from sb3_draco.population.learners import build_learner
    from sb3_draco.tuning.evaluation import build_opponents
    from sb3_draco.tuning.objective import TuneSettings

    settings = TuneSettings(scenario=scenario, algo=algo, steps=steps, n_games=n_games, history=history)
    env = AuctionVecEnv(
        settings.config(),
        n_games=n_games,
        opponents=build_opponents(settings.opponents),
        history=history,
        seed=seed,
    )
    model = build_learner(settings.algo, env, dict(hyperparams or {}), seed=seed)

    class _Episodes(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rows: list[tuple[int, float, int]] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if info.get("game_over"):
                    self.rows.append((self.num_timesteps, float(info["game_payoff"]), int("jain" in info)))
            return True

    episodes = _Episodes()
    start = time.perf_counter()
    model.learn(steps, callback=episodes)
    wall = time.perf_counter() - start
    rows = np.asarray(episodes.rows, dtype=np.float64).reshape(-1, 3)
    out: dict[str, Any] = {
        "algo": settings.algo,
        "seed": seed,
        "steps": steps,
        "hyperparams": dict(hyperparams or {}),
        "wall_seconds": wall,
        "torch_threads": th.get_num_threads(),
        "last20": played_payoff(rows, steps),
        "curve": [played_payoff(rows, steps, k / 5, (k + 1) / 5)["payoff_per_game"] for k in range(5)],
    }
    mixer = getattr(model, "fsp_mixer", None)
    if mixer is not None:
        out["final_eta"] = mixer.current_eta
        out["best_response_share"] = mixer.num_best_responses / max(mixer.num_decisions, 1)
    return out


def _job(args: tuple[str, str, int, int, dict[str, Any], str, int, int, str]) -> str:
    name, algo, seed, steps, hp, scenario, n_games, history, out_dir = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch as th

    th.set_num_threads(1)
    result = {"name": name, **run_single_seat(algo, seed, steps, hp, scenario, n_games, history)}
    path = Path(out_dir) / f"{name}_s{seed}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(path)  # a killed run leaves no half-written result behind
    return str(path)


def summarise(out_dir: str | Path, reference: str | None = None) -> list[dict[str, Any]]:
    """
    One row per learner variant found in ``out_dir``: the seeds' played payoffs, their mean, and the ratio of
    the mean to ``reference``'s mean.

    :param out_dir: folder of ``<name>_s<seed>.json`` results
    :param reference: variant name the ratio is taken against
    """
    by_name: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(Path(out_dir).glob("*_s*.json")):
        result = json.loads(path.read_text())
        by_name.setdefault(result["name"], []).append(result)
    rows: list[dict[str, Any]] = []
    for name, results in by_name.items():
        results.sort(key=lambda r: r["seed"])
        values = [r["last20"]["payoff_per_game"] for r in results]
        finite = [v for v in values if v is not None]
        rows.append(
            {
                "name": name,
                "seeds": [r["seed"] for r in results],
                "values": values,
                "mean": float(np.mean(finite)) if finite else None,
                "bankrupt": float(np.mean([r["last20"]["bankrupt_per_game"] or 0.0 for r in results])),
                "wall": float(np.mean([r["wall_seconds"] for r in results])),
            }
        )
    ref = next((r["mean"] for r in rows if r["name"] == reference), None)
    for row in rows:
        row["ratio"] = row["mean"] / ref if ref and row["mean"] is not None else None
    return rows


def _parse_variants(algos: str, extra: Sequence[str]) -> list[tuple[str, str, dict[str, Any]]]:
    variants: list[tuple[str, str, dict[str, Any]]] = [(a, a, {}) for a in algos.split(",") if a]
    for item in extra:
        name, sep, rest = item.partition("=")
        algo, sep2, hp_text = rest.partition(":")
        if not sep or not sep2:
            raise ValueError(
                f"--hyperparams {item!r}: expected NAME=ALGO:JSON, e.g. short=draco2-dra:'{{\"n_steps\": 8}}'"
            )
        hp = json.loads(hp_text)
        if not isinstance(hp, dict):
            raise ValueError(f"--hyperparams {item!r}: the JSON must be an object")
        variants.append((name, algo, hp))
    return variants


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="a2c,draco2-dra", help="comma-separated learners (defaults)")
    parser.add_argument("--hyperparams", nargs="*", default=[], help="NAME=ALGO:JSON variants")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--scenario", default="fp-hetero-payoff")
    parser.add_argument("--n-games", type=int, default=8)
    parser.add_argument("--history", type=int, default=16)
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel, one torch thread each")
    parser.add_argument("--reference", default="a2c", help="variant the ratio is taken against")
    parser.add_argument("--out", default="runs/single-seat")
    args = parser.parse_args(argv)
    try:
        variants = _parse_variants(args.algos, args.hyperparams)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (name, algo, seed, args.steps, hp, args.scenario, args.n_games, args.history, str(out))
        for seed in range(args.first_seed, args.first_seed + args.seeds)
        for name, algo, hp in variants
        if not (out / f"{name}_s{seed}.json").exists()
    ]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for path in pool.map(_job, jobs):
            print(f"wrote {path}", flush=True)
    print(f"{'learner':<28} {'mean':>8} {'ratio':>6} {'bankr.':>6} {'wall s':>7}  per seed")
    for row in summarise(out, args.reference):
        values = ", ".join("-" if v is None else f"{v:.0f}" for v in row["values"])
        mean = "-" if row["mean"] is None else f"{row['mean']:.1f}"
        ratio = "-" if row["ratio"] is None else f"{row['ratio']:.2f}"
        print(f"{row['name']:<28} {mean:>8} {ratio:>6} {row['bankrupt']:>6.2f} {row['wall']:>7.0f}  {values}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
