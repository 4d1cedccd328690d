"""The reference row of a report: what a field of scripted bidders earns in the same games.

A payoff per game means little on its own (the paper's FP game pays negative amounts to most bidders). The
reference plays the run's game, with its ``n_games``, budget and engine seed, with every seat taken by the
scripted field :data:`SCRIPTED_FIELD` (the tuning's evaluation field), and reduces it with the report's rules
(the mean over the final games of every bidder, then over seeds).
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_draco.population.spec import LearnerSpec, PopulationSpec, population_from_dict

__all__ = ["SCRIPTED_FIELD", "field_description", "reference_per_seed", "scripted_field_spec"]

#: The scripted field, cycled over the seats: a noisy exploitable field, two fixed markups and the dominant bid.
SCRIPTED_FIELD: tuple[str, ...] = (
    "random",
    "random",
    "linear_shading:k=0.5",
    "linear_shading:k=0.8",
    "truthful",
)


def field_description(n_bidders: int) -> str:
    """The field on ``n_bidders`` seats, in words (``random x3, linear_shading:k=0.5, ...``)."""
    entries = [SCRIPTED_FIELD[s % len(SCRIPTED_FIELD)] for s in range(n_bidders)]
    counts = {e: entries.count(e) for e in dict.fromkeys(entries)}
    return ", ".join(f"{e} x{c}" if c > 1 else e for e, c in counts.items())


def scripted_field_spec(spec: PopulationSpec) -> PopulationSpec:
    """
    ``spec``'s game with every seat played by the scripted field.

    :param spec: the population
    """
    n = spec.config.n_bidders
    learners = tuple(
        LearnerSpec(f"ref{s}", f"scripted:{SCRIPTED_FIELD[s % len(SCRIPTED_FIELD)]}", (s,)) for s in range(n)
    )
    return spec.replace(learners=learners, name=f"{spec.name}:scripted-field")


def _play(spec: PopulationSpec, engine_seed: int, steps: int, seed: int, folder: Path) -> Path:
    from sb3_draco.envs.lockstep import LockstepGame
    from sb3_draco.population.recorder import GameRows
    from sb3_draco.tuning.evaluation import build_opponents

    field = scripted_field_spec(spec)
    entries = [ls.algo.split(":", 1)[1] for ls in field.learners]
    players = dict(enumerate(build_opponents(entries)))
    game = LockstepGame(spec.config, n_games=spec.n_games, fixed=players, history=None, seed=engine_seed)
    game.reset()
    path = folder / f"reference_{seed}.csv"
    rows = GameRows(field, seed, path)
    idle = np.zeros((spec.n_games, spec.config.n_bidders, game.action_space.shape[0]))
    try:
        for step in range(1, steps + 1):
            rows.on_step(step, game.step(idle))
    finally:
        rows.close()
    return path


def reference_per_seed(
    meta: Mapping[str, Any], seeds: Sequence[int], metrics: Sequence[str]
) -> dict[str, dict[int, float]]:
    """
    The scripted field's final figures in a run's games, per seed.

    :param meta: the run's ``run.json`` (its population and steps)
    :param seeds: the seeds
    :param metrics: ``games.csv`` columns
    :return: ``{metric: {seed: value}}`` (empty when ``meta`` lacks the population or the steps)
    """
    from sb3_draco.population.results import final_window, read_games_table
    from sb3_draco.population.runner import engine_seed

    pop, steps = meta.get("population"), meta.get("steps")
    if not isinstance(pop, Mapping) or isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        return {}
    spec = population_from_dict(pop, name=str(pop.get("name", "run")))
    out: dict[str, dict[int, float]] = {m: {} for m in metrics}
    with tempfile.TemporaryDirectory(prefix="sb3-draco-reference-") as tmp:
        for seed in seeds:
            table = read_games_table(_play(spec, engine_seed(seed, spec), steps, seed, Path(tmp)), seed)
            window = final_window(table)
            for m in metrics:
                v = table[m][window].astype(np.float64)
                v = v[np.isfinite(v)]
                if v.size:
                    out[m][seed] = float(v.mean())
    return out
