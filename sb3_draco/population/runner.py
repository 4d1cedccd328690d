"""``PopulationRunner``: one seed of a population, from the spec to ``games.csv``, checkpoints and saved models."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import shutil
import time
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from sb3_draco.envs.bidders import make_bidder
from sb3_draco.envs.lockstep import LockstepGame, LockstepStep
from sb3_draco.population.hub import LockstepHub
from sb3_draco.population.learners import algorithm_entry, build_learner, check_hyperparams
from sb3_draco.population.recorder import GameRows, truncate_csv
from sb3_draco.population.spec import LearnerSpec, PopulationSpec
from sb3_draco.population.train_log import TrainTable, learner_logger

__all__ = [
    "CHECKPOINT_DIR",
    "SAVE_FORM",
    "PopulationRunner",
    "SeedResult",
    "available_cores",
    "check_torch_threads",
    "default_torch_threads",
    "engine_seed",
    "load_frozen",
]


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS reports it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: torch's thread count when this module was first imported: a different count later was set by the user.
_THREADS_AT_IMPORT = th.get_num_threads()


def default_torch_threads() -> int:
    """
    The torch thread count of a run that does not give one: the user's choice when there is one
    (``OMP_NUM_THREADS``, or ``torch.set_num_threads`` called after ``sb3_draco`` was imported), otherwise every
    core this process may use.
    """
    current = th.get_num_threads()
    if os.environ.get("OMP_NUM_THREADS", "").strip() or current != _THREADS_AT_IMPORT:
        return current
    return available_cores()


def check_torch_threads(torch_threads: Any) -> None:
    """Raise a ``ValueError`` unless ``torch_threads`` is None (every core) or an integer >= 1."""
    if torch_threads is not None and (
        isinstance(torch_threads, bool) or not isinstance(torch_threads, int) or torch_threads < 1
    ):
        raise ValueError(
            f"torch_threads={torch_threads!r} is invalid: must be None (the default count) or an integer >= 1"
        )


CHECKPOINT_DIR = "checkpoint"
#: Every step's learner actions: a checkpoint rebuilds the games by replaying them (see LockstepGame.replay).
ACTION_LOG = "actions.bin"
_STATE_FILE = "state.pkl"
#: How checkpoints and final models are saved: ``model.save(path)`` with its defaults, which keep everything
#: ``load`` needs to continue training (DRACO2's FSP memory and credit replay included).
SAVE_FORM = "full"
MODELS_INDEX = "models.json"


@dataclasses.dataclass(frozen=True)
class SeedResult:
    """
    Outcome of one seed.

    :param seed: the seed
    :param steps: engine steps made (of every game)
    :param seconds: wall time of this invocation
    :param game_steps_per_second: ``steps_this_invocation * n_games / seconds``
    :param rows: rows in ``games.csv``
    :param out_dir: the seed's folder
    """

    seed: int
    steps: int
    seconds: float
    game_steps_per_second: float
    rows: int
    out_dir: Path


def _child_seeds(seed: int, n: int) -> list[int]:
    return [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(int(seed)).spawn(n)]


def engine_seed(seed: int, spec: PopulationSpec) -> int:
    """
    The seed of the games of run seed ``seed`` (the learners get the other child seeds).

    :param seed: the run seed
    :param spec: the population
    """
    return _child_seeds(seed, 1 + len(spec.learners))[0]


def load_frozen(algo: str) -> tuple[str, str]:
    """
    Split ``"frozen:<learner name>:<path>"`` into its learner name and path.

    :param algo: the ``algo`` field of a frozen player
    """
    parts = algo.split(":", 2)
    if len(parts) != 3 or not parts[2]:
        raise ValueError(
            f"algo={algo!r} is invalid for a frozen player: must be 'frozen:<learner name>:<path to model .zip>'"
        )
    algorithm_entry(parts[1])
    if not Path(parts[2]).is_file():
        raise ValueError(f"algo={algo!r}: the model file {parts[2]!r} does not exist")
    return parts[1], parts[2]


class PopulationRunner:
    """
    Runs one seed of a population: every learner learns in its own ``learn()`` loop, in lock-step.

    :param spec: the population
    :param seed: the seed of everything (engine, scripted players, learners)
    :param steps: engine steps to run (every game advances ``steps`` times: ``steps * n_games`` game-steps)
    :param out_dir: the seed's folder (``games.csv``, ``train.csv``, ``tb/``, ``checkpoint/``, ``models/``); None:
        nothing is written but the games CSV in a temporary folder is still needed, so a folder is required
    :param checkpoint_every: save a checkpoint every this many engine steps (None: never)
    :param progress: show a progress bar
    :param tensorboard: write TensorBoard logs under ``out_dir/tb``
    :param torch_threads: torch intra-op threads; None: :func:`default_torch_threads` (``OMP_NUM_THREADS`` or a
        count set with ``torch.set_num_threads``, else every core this process may use). The learners take turns
        (one runs while the others wait), so the one running gets all cores for its updates; runs with the same
        thread count are reproducible
    :param turn_timeout: seconds a learner may hold the turn before the run is stopped (None: no limit)
    :param callbacks: learner name -> extra SB3 callbacks of its ``learn()`` (also settable as ``.callbacks``)
    """

    def __init__(
        self,
        spec: PopulationSpec,
        seed: int = 0,
        steps: int = 3000,
        out_dir: str | Path = "runs/population",
        checkpoint_every: int | None = None,
        progress: bool = True,
        tensorboard: bool = True,
        torch_threads: int | None = None,
        turn_timeout: float | None = None,
        callbacks: dict[str, list[BaseCallback]] | None = None,
    ) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"PopulationRunner: steps={steps!r} is invalid: must be an integer >= 1")
        if checkpoint_every is not None and (
            isinstance(checkpoint_every, bool)
            or not isinstance(checkpoint_every, int)
            or checkpoint_every < 1
        ):
            raise ValueError(
                f"PopulationRunner: checkpoint_every={checkpoint_every!r} is invalid: must be None or an integer >= 1"
            )
        check_torch_threads(torch_threads)
        for ls in spec.learners:
            if ls.kind == "learner":
                check_hyperparams(ls.algo, ls.hyperparams)
            elif ls.kind == "frozen":
                load_frozen(ls.algo)
            else:
                make_bidder(ls.algo.split(":", 1)[1], **dict(ls.hyperparams))
        self.spec = spec
        self.seed = int(seed)
        self.steps = steps
        self.out_dir = Path(out_dir)
        self.checkpoint_every = checkpoint_every
        self.progress = progress
        self.tensorboard = tensorboard
        self.torch_threads = default_torch_threads() if torch_threads is None else torch_threads
        self.turn_timeout = turn_timeout
        self.models: dict[str, BaseAlgorithm] = {}
        self.callbacks: dict[str, list[BaseCallback]] = dict(callbacks or {})
        self._frozen_models: dict[int, Any] = {}
        self._hub: LockstepHub | None = None
        unknown = sorted(set(self.callbacks) - {ls.name for ls in spec.learning})
        if unknown:
            raise ValueError(
                f"PopulationRunner: callbacks for {unknown}, which are not learners of the population"
            )

    # ------------------------------------------------------------------ building
    def _build_game(self, engine_seed: int) -> LockstepGame:
        spec = self.spec
        fixed: dict[int, Any] = {}
        for ls in spec.learners:
            if ls.kind == "scripted":
                bidder = make_bidder(ls.algo.split(":", 1)[1], **dict(ls.hyperparams))
                for s in ls.seats:
                    fixed[s] = bidder  # one object on several seats: one batched call
        game = LockstepGame(
            spec.config,
            n_games=spec.n_games,
            fixed=fixed,
            history=spec.history,
            action_mode=spec.action_mode,
            seed=engine_seed,
        )
        game.reset()
        for ls in spec.learners:
            if ls.kind == "frozen":
                name, path = load_frozen(ls.algo)
                model = algorithm_entry(name).cls.load(path, device="cpu")
                game.freeze(list(ls.seats), model)
                for s in ls.seats:
                    self._frozen_models[s] = model
        return game

    def _curiosity_stats(self, model: BaseAlgorithm) -> Any:
        def stats() -> tuple[float, float]:
            s = getattr(model, "_rollout_stats", {})
            return float(s.get("intrinsic_reward", math.nan)), float(s.get("rollout_forward_loss", math.nan))

        return stats

    # ------------------------------------------------------------------ checkpoints
    def _save_checkpoint(
        self, step: int, game: LockstepGame, rows: GameRows, table: TrainTable, learners: list[LearnerSpec]
    ) -> None:
        final = self.out_dir / CHECKPOINT_DIR
        tmp = self.out_dir / f"{CHECKPOINT_DIR}.tmp"
        old = self.out_dir / f"{CHECKPOINT_DIR}.old"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for ls in learners:
            model = self.models[ls.name]
            model.save(tmp / f"{ls.name}.zip")
            if isinstance(model, OffPolicyAlgorithm):
                model.save_replay_buffer(tmp / f"{ls.name}_replay.pkl")
        state = {
            "step": step,
            "game": game.checkpoint(),
            "rows": rows.get_state(),
            "train_rows": table.rows_written,
            # SB3 samples from numpy's legacy global generator (replay buffers), so its state is saved too.
            "rng": {
                "torch": th.get_rng_state(),
                "numpy": np.random.get_state(),  # noqa: NPY002
                "python": random.getstate(),
            },
            "finished": sorted(
                name
                for name, m in self.models.items()
                if self._hub is None or not self._hub.is_learning(name)
            ),
            "num_timesteps": {ls.name: self.models[ls.name].num_timesteps for ls in learners},
        }
        with (tmp / _STATE_FILE).open("wb") as fh:
            cloudpickle.dump(state, fh)
        (tmp / "meta.json").write_text(
            json.dumps(
                {"step": step, "population": self.spec.name, "seed": self.seed, "save_form": SAVE_FORM}
            ),
            encoding="utf-8",
        )
        # Swap so that a kill at any moment leaves one complete checkpoint (checkpoint/ or checkpoint.old/).
        if final.exists():
            shutil.rmtree(old, ignore_errors=True)
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)

    def checkpoint_path(self) -> Path | None:
        """The complete checkpoint of this seed's folder, if any."""
        for name in (CHECKPOINT_DIR, f"{CHECKPOINT_DIR}.old"):
            path = self.out_dir / name
            if (path / _STATE_FILE).is_file():
                return path
        return None

    # ------------------------------------------------------------------ running
    def run(self, resume: bool = False) -> SeedResult:
        """
        Run the seed (or continue it from its checkpoint when ``resume`` and one exists).

        :param resume: continue from ``out_dir/checkpoint``: the games are rebuilt by replaying the action log up
            to the checkpoint, metric rows written after it are dropped and made again
        :return: the :class:`SeedResult`
        """
        previous = th.get_num_threads()
        th.set_num_threads(self.torch_threads)
        try:
            return self._run(resume)
        finally:  # the thread count is process-wide: give the caller back its own
            th.set_num_threads(previous)

    def _run(self, resume: bool) -> SeedResult:
        spec = self.spec
        self.out_dir.mkdir(parents=True, exist_ok=True)
        ckpt = self.checkpoint_path() if resume else None
        state: dict[str, Any] | None = None
        if ckpt is not None:
            with (ckpt / _STATE_FILE).open("rb") as fh:
                state = cloudpickle.load(fh)
            assert state is not None
            truncate_csv(self.out_dir / "games.csv", int(state["rows"]["rows"]))
            truncate_csv(self.out_dir / "train.csv", int(state["train_rows"]))
        else:
            for name in ("games.csv", "train.csv", "done.json"):
                (self.out_dir / name).unlink(missing_ok=True)
        start = 0 if state is None else int(state["step"])
        finished = set() if state is None else set(state["finished"])

        seeds = _child_seeds(self.seed, 1 + len(spec.learners))
        game = self._build_game(seeds[0])
        log_path = self.out_dir / ACTION_LOG
        learning = list(spec.learning)
        if state is None or ckpt is None:
            game.start_log(log_path)
        else:
            replay_models = dict(self._frozen_models)
            for ls in learning:
                if ls.name in finished:
                    model = algorithm_entry(ls.algo).cls.load(ckpt / f"{ls.name}.zip", device="cpu")
                    self.models[ls.name] = model
                    for seat in ls.seats:
                        replay_models[seat] = model
            game.replay(log_path, state["game"], models=replay_models)

        tb_root = self.out_dir / "tb" if self.tensorboard else None
        pop_writer = None
        if tb_root is not None:
            from torch.utils.tensorboard import SummaryWriter

            pop_writer = SummaryWriter(str(tb_root / "population"))
        hub_ref: dict[str, LockstepHub] = {}
        table = TrainTable(self.out_dir / "train.csv", self.seed, lambda: hub_ref["hub"].step_count)
        rows = GameRows(
            spec,
            self.seed,
            self.out_dir / "games.csv",
            scalar_sink=None if pop_writer is None else pop_writer.add_scalar,
        )
        if state is not None:
            rows.set_state(state["rows"])

        bar = None
        if self.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.steps, initial=start, desc=f"{spec.name} seed {self.seed}", unit="step")

        def on_step(step: int, result: LockstepStep) -> None:
            rows.on_step(step, result)
            if bar is not None:
                bar.update(1)

        def before_step(step: int) -> None:
            if self.checkpoint_every and step > start and step % self.checkpoint_every == 0:
                self._save_checkpoint(step, game, rows, table, learning)

        hub = LockstepHub(
            game,
            budget=self.steps,
            start_step=start,
            on_step=on_step,
            before_step=before_step,
            turn_timeout=self.turn_timeout,
        )
        hub_ref["hub"] = self._hub = hub
        for index, ls in enumerate(ls for ls in learning if ls.name not in finished):
            env = hub.add_learner(ls.name, list(ls.seats), ls.reward_mode)
            entry = algorithm_entry(ls.algo)
            tb_dir = None if tb_root is None else tb_root / ls.name
            if ckpt is not None:
                model = entry.cls.load(ckpt / f"{ls.name}.zip", env=env, device="cpu")
                replay = ckpt / f"{ls.name}_replay.pkl"
                if isinstance(model, OffPolicyAlgorithm) and replay.is_file():
                    model.load_replay_buffer(replay)
            else:
                model = build_learner(ls.algo, env, ls.hyperparams, seed=seeds[1 + spec.learners.index(ls)])
            model.set_logger(learner_logger(table, ls.name, ls.label, tb_dir))
            self.models[ls.name] = model
            if ls.label in ("CUR", "DRA"):
                rows.curiosity_stats[ls.name] = self._curiosity_stats(model)
            remaining = (self.steps - start) * env.num_envs
            extra: dict[str, Any] = {}
            if isinstance(model, OnPolicyAlgorithm):
                # train.csv gets every on-policy learner's statistics about every 64 engine steps, whatever its
                # rollout length (SB3's log_interval counts rollouts).
                extra["log_interval"] = max(1, 64 // model.n_steps)
            hub.attach(
                index,
                model,
                total_timesteps=remaining,
                reset_num_timesteps=state is None,
                callback=list(self.callbacks.get(ls.name, [])),
                **extra,
            )
        if state is not None:
            rng = state["rng"]
            th.set_rng_state(rng["torch"])
            np.random.set_state(rng["numpy"])  # noqa: NPY002
            random.setstate(rng["python"])

        t0 = time.perf_counter()
        try:
            end = hub.run() if start < self.steps else start
        finally:
            game.stop_log()
            if bar is not None:
                bar.close()
            rows.close()
            table.close()
            if pop_writer is not None:
                pop_writer.close()
        seconds = time.perf_counter() - t0
        models_dir = self.out_dir / "models"
        models_dir.mkdir(exist_ok=True)
        saved: dict[str, Any] = {}
        for name, model in self.models.items():
            path = models_dir / f"{name}.zip"
            model.save(path)
            saved[name] = {"file": path.name, "class": type(model).__name__, "bytes": path.stat().st_size}
        (models_dir / MODELS_INDEX).write_text(
            json.dumps(
                {
                    "save_form": SAVE_FORM,
                    "meaning": "model.save defaults: load() continues training (FSP memory, replay included)",
                    "models": saved,
                },
                indent=2,
            ),
            encoding="utf-8",
        )
        made = end - start
        fps = made * spec.n_games / seconds if seconds > 0 else math.inf
        (self.out_dir / "done.json").write_text(
            json.dumps(
                {
                    "steps": end,
                    "seconds": seconds,
                    "game_steps_per_second": fps,
                    "torch_threads": self.torch_threads,
                }
            ),
            encoding="utf-8",
        )
        return SeedResult(self.seed, end, seconds, fps, rows.rows_written, self.out_dir)
