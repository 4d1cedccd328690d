"""Run folders of population experiments: ``train`` (one population over seeds) and ``compare`` (algorithms in
homogeneous populations and in one mixed population, same budget, same seeds). See
:mod:`sb3_draco.population.schema` for the layout."""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from sb3_draco.population.runner import PopulationRunner, SeedResult, check_torch_threads
from sb3_draco.population.scenarios import homogeneous_population, mixed_population
from sb3_draco.population.schema import RUN_FILE, seed_dir_name
from sb3_draco.population.spec import PopulationSpec, population_from_dict
from sb3_draco.population.validation import check_population

__all__ = [
    "check_out_dir",
    "check_steps",
    "compare_algorithms",
    "kept_progress",
    "read_run",
    "train_population",
    "versions",
]


def versions() -> dict[str, str]:
    """Versions of Python and of the packages that decide the results."""
    out = {"python": platform.python_version()}
    for pkg in ("sb3-draco", "stable-baselines3", "sb3-contrib", "torch", "numpy", "gymnasium"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def read_run(run_dir: str | Path) -> dict[str, Any]:
    """
    The ``run.json`` of a run folder.

    :param run_dir: the folder
    """
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise ValueError(f"{str(run_dir)!r} is not a run folder: it has no {RUN_FILE}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") not in ("train", "compare"):
        raise ValueError(f"{path} is not a run description (kind must be 'train' or 'compare')")
    return data


def _prepare(out_dir: Path, resume: bool, record: dict[str, Any]) -> None:
    """Create a new run folder, or check that a resumed one holds the same experiment (nothing is overwritten)."""
    if resume:
        old = read_run(out_dir)
        for key in ("kind", "steps", "population", "populations"):
            if key in record and old.get(key) != record[key]:
                what = record.get("scenario", "?") if key == "population" else record.get(key)
                was = old.get("scenario", "?") if key == "population" else old.get(key)
                raise ValueError(
                    f"--resume {str(out_dir)!r}: that folder holds another experiment ({key} {was!r}, not {what!r}); "
                    "nothing was changed"
                )
        missing = sorted(set(record["seeds"]) - set(old["seeds"]))
        if missing:
            raise ValueError(
                f"--resume {str(out_dir)!r}: seeds {missing} are not part of that run (it has {old['seeds']}); "
                "nothing was changed"
            )
        return
    check_out_dir(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ValueError(
            f"output folder {str(out_dir)!r} exists and is not empty: pass --resume to continue it, or choose "
            "another --out (nothing was overwritten)"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / RUN_FILE).write_text(json.dumps(record, indent=2, default=str) + "\n", encoding="utf-8")


def check_out_dir(out_dir: str | Path) -> None:
    """
    Raise a ``ValueError`` if ``out_dir`` cannot become a run folder: it is a file, it lies under a file, or its
    nearest existing folder is not writable.

    :param out_dir: the folder to be created (or an empty one)
    """
    path = Path(out_dir)
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {str(path)!r} is a file: give a folder (nothing was written)")
    parent = path
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise ValueError(
            f"--out {str(path)!r} lies under the file {str(parent)!r}: give a folder (nothing was written)"
        )
    if parent.is_dir() and not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(
            f"--out {str(path)!r}: the folder {str(parent)!r} is not writable (nothing was written)"
        )


def _check_seeds(seeds: Sequence[int]) -> list[int]:
    out = [int(s) for s in seeds]
    if not out or any(s < 0 for s in out) or len(set(out)) != len(out):
        raise ValueError(
            f"seeds={list(seeds)!r} is invalid: must be a non-empty list of distinct integers >= 0"
        )
    return out


def check_steps(steps: Any, spec: PopulationSpec) -> int:
    """
    Reject a budget that is not a positive integer or that ends no game (the report would have nothing to show).

    :param steps: engine steps per seed
    :param spec: the population (gives the game length)
    :return: ``steps``
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"--steps {steps!r} is invalid: must be an integer >= 1")
    length = spec.config.game_length
    if steps < length:
        raise ValueError(
            f"--steps {steps} is shorter than one game (game_length={length}): no game would end and the "
            f"report would be empty; use --steps >= {length} (e.g. {10 * length} for 10 games per parallel game)"
        )
    return steps


def _seed_progress(seed_dir: Path) -> str:
    if (seed_dir / "done.json").is_file():
        return "done"
    for name in ("checkpoint", "checkpoint.old"):
        meta = seed_dir / name / "meta.json"
        if meta.is_file():
            try:
                return f"checkpoint at step {int(json.loads(meta.read_text(encoding='utf-8'))['step'])}"
            except (ValueError, KeyError, TypeError, OSError):
                continue
    return "no checkpoint (restarts from step 0)" if seed_dir.is_dir() else "not started"


def kept_progress(run_dir: str | Path) -> str:
    """
    What an interrupted run folder keeps, seed by seed (``"seed 0 done, seed 1 checkpoint at step 600"``).

    :param run_dir: a ``train`` or ``compare`` folder
    """
    root = Path(run_dir)
    try:
        data = read_run(root)
    except ValueError:
        return "nothing (no run.json was written)"
    if data["kind"] == "compare":
        parts = []
        for name in data.get("populations", []):
            sub = root / name
            inner = kept_progress(sub) if (sub / RUN_FILE).is_file() else "not started"
            parts.append(f"{name}: {inner}")
        return "; ".join(parts)
    return ", ".join(f"seed {s} {_seed_progress(root / seed_dir_name(s))}" for s in data.get("seeds", []))


def train_population(
    spec: PopulationSpec,
    seeds: Sequence[int] = (0,),
    steps: int = 3000,
    out_dir: str | Path = "runs/train",
    checkpoint_every: int | None = None,
    resume: bool = False,
    progress: bool = True,
    tensorboard: bool = True,
    command: str | None = None,
    torch_threads: int | None = None,
) -> list[SeedResult]:
    """
    Train a population over several seeds (one after the other) into a run folder.

    :param spec: the population
    :param seeds: the seeds
    :param steps: engine steps per seed
    :param out_dir: the run folder (must be new or empty unless ``resume``)
    :param checkpoint_every: checkpoint every this many engine steps
    :param resume: continue the run in ``out_dir`` (finished seeds are kept, the others resume from their checkpoint)
    :param progress: progress bars
    :param tensorboard: TensorBoard logs
    :param command: the command line recorded in ``run.json``
    :param torch_threads: torch intra-op threads (None: the user's OMP_NUM_THREADS or torch count, else every
        available core); see :class:`PopulationRunner`
    :return: one result per seed run in this call
    """
    out = Path(out_dir)
    seeds = _check_seeds(seeds)
    check_torch_threads(torch_threads)
    record = {
        "kind": "train",
        "scenario": spec.name,
        "population": json.loads(json.dumps(spec.to_dict(), default=str)),
        "seeds": seeds,
        "steps": steps,
        "checkpoint_every": checkpoint_every,
        "command": command or " ".join(sys.argv),
        "versions": versions(),
    }
    if resume:
        # The stored population is authoritative for a resumed run (same learners, same hyperparameters).
        stored = read_run(out).get("population")
        if stored is not None and stored != record["population"]:
            raise ValueError(
                f"--resume {str(out)!r}: that folder holds population {read_run(out).get('scenario')!r}, not "
                f"{spec.name!r} (or with other settings); nothing was changed"
            )
    check_steps(steps, spec)
    check_population(spec)
    # The runner checks the rest (checkpoint interval, scripted and frozen players) and writes nothing.
    PopulationRunner(spec, seed=seeds[0], steps=steps, out_dir=out, checkpoint_every=checkpoint_every)
    _prepare(out, resume, record)
    results = []
    for seed in seeds:
        seed_dir = out / seed_dir_name(seed)
        if resume and (seed_dir / "done.json").is_file():
            continue
        runner = PopulationRunner(
            spec,
            seed=seed,
            steps=steps,
            out_dir=seed_dir,
            checkpoint_every=checkpoint_every,
            progress=progress,
            tensorboard=tensorboard,
            torch_threads=torch_threads,
        )
        results.append(runner.run(resume=resume))
    return results


def spec_of_run(run_dir: str | Path) -> PopulationSpec:
    """The population stored in a ``train`` run folder."""
    data = read_run(run_dir)
    if data["kind"] != "train":
        raise ValueError(f"{str(run_dir)!r} is a {data['kind']!r} folder, not a train run")
    return population_from_dict(data["population"], name=str(data.get("scenario", "custom")))


def compare_algorithms(
    base: PopulationSpec,
    algos: Sequence[str],
    seeds: Sequence[int] = (0,),
    steps: int = 3000,
    out_dir: str | Path = "runs/compare",
    checkpoint_every: int | None = None,
    resume: bool = False,
    progress: bool = True,
    tensorboard: bool = True,
    command: str | None = None,
    torch_threads: int | None = None,
) -> dict[str, list[SeedResult]]:
    """
    Every algorithm in its homogeneous population (all seats) and all of them in one mixed population, on
    ``base``'s game, with the same budget and seeds.

    :param base: gives the game, ``n_games`` and ``history``
    :param algos: learner names
    :param seeds: the seeds
    :param steps: engine steps per population and seed
    :param out_dir: the comparison folder
    :param checkpoint_every: checkpoint interval of every run
    :param resume: continue an interrupted comparison
    :param progress: progress bars
    :param tensorboard: TensorBoard logs
    :param command: the command line recorded in ``run.json``
    :param torch_threads: torch intra-op threads (None: the user's OMP_NUM_THREADS or torch count, else every
        available core); see :class:`PopulationRunner`
    :return: population folder name -> results of its seeds
    """
    algos = list(dict.fromkeys(algos))
    if not algos:
        raise ValueError("compare: algos is empty: give at least one algorithm")
    pops = {f"all-{a}": homogeneous_population(base, a) for a in algos}
    if len(algos) > 1:
        pops["mixed"] = mixed_population(base, algos)
    out = Path(out_dir)
    seeds = _check_seeds(seeds)
    check_torch_threads(torch_threads)
    check_steps(steps, base)
    for spec in pops.values():
        check_population(spec)
    record = {
        "kind": "compare",
        "scenario": base.name,
        "n_games": base.n_games,
        "history": base.history,
        "rules": base.config.rules,
        "algos": algos,
        "populations": list(pops),
        "seeds": seeds,
        "steps": steps,
        "command": command or " ".join(sys.argv),
        "versions": versions(),
    }
    _prepare(out, resume, record)
    results = {}
    for name, spec in pops.items():
        sub = out / name
        results[name] = train_population(
            spec,
            seeds=seeds,
            steps=steps,
            out_dir=sub,
            checkpoint_every=checkpoint_every,
            resume=resume and (sub / RUN_FILE).is_file(),
            progress=progress,
            tensorboard=tensorboard,
            command=command,
            torch_threads=torch_threads,
        )
    return results
