"""``LockstepHub``: runs every learner's own ``learn()`` loop against the shared games, in lock-step.

Each learner runs its unmodified SB3 ``learn()`` in its own thread, on a
:class:`~sb3_draco.population.seat_env.SeatGroupVecEnv`. The threads take turns, in a fixed order, passing one
token: a learner runs (samples actions, trains when its rollout is full, ...) only while it holds the token, and
hands it back when its ``step_wait`` submits actions. When every learner has submitted, the hub steps the games
once and delivers each learner its part of the result. Why turns instead of free-running threads: torch's and
numpy's global random generators are shared by all threads, so only a fixed order of who runs when makes a
seeded run reproducible; with the GIL and small networks, free-running threads would not be faster anyway.

Robustness:

* a learner whose ``learn()`` returns early (its own budget, a callback) is *frozen*: its seats are played from
  then on by its deterministic policy, and the others go on;
* a learner that raises ends the run: every other learner is unwound (its ``step_wait`` raises
  :class:`PopulationAborted`) and :meth:`LockstepHub.run` raises :class:`PopulationError` naming the learner;
* a learner that trains for a long time just holds the token: the others wait, nothing times out unless
  ``turn_timeout`` is set; a learner thread that dies without handing back the token is detected.
"""

from __future__ import annotations

import dataclasses
import threading
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_draco.envs.lockstep import LockstepGame, LockstepStep
from sb3_draco.population.seat_env import SeatGroupVecEnv

__all__ = ["LockstepHub", "PopulationAborted", "PopulationError", "StopAtBudget"]


class PopulationError(RuntimeError):
    """A learner of the population failed; the run was stopped."""


class PopulationAborted(BaseException):
    """Raised inside a learner's ``step_wait`` to unwind its ``learn()`` when the run is stopped."""


class StopAtBudget(BaseCallback):
    """Ends a learner's ``learn()`` once the hub has run its budget of steps."""

    def __init__(self, hub: LockstepHub) -> None:
        super().__init__(0)
        self.hub = hub

    def _on_step(self) -> bool:
        return not self.hub.budget_reached


@dataclasses.dataclass
class _Slot:
    name: str
    env: SeatGroupVecEnv
    model: BaseAlgorithm | None = None
    learn_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    thread: threading.Thread | None = None
    status: str = "new"  # new -> submitted <-> running -> finished | failed | aborted
    error: BaseException | None = None
    trace: str = ""
    frozen: bool = False
    go: threading.Event = dataclasses.field(default_factory=threading.Event)


class LockstepHub:
    """
    Lock-step scheduler of a population.

    :param game: the shared games (reset already)
    :param budget: engine steps to run (the hub stops every learner when ``step`` reaches it)
    :param start_step: engine steps already done (a resumed run)
    :param on_step: called after every engine step with ``(step, result)``
    :param before_step: called before every engine step with the step number about to be made, once every
        learner has submitted its actions (all learner threads are parked: a safe point for checkpoints)
    :param turn_timeout: seconds a learner may hold the token before the run is stopped (None: no limit)
    """

    def __init__(
        self,
        game: LockstepGame,
        budget: int,
        start_step: int = 0,
        on_step: Callable[[int, LockstepStep], None] | None = None,
        before_step: Callable[[int], None] | None = None,
        turn_timeout: float | None = None,
    ) -> None:
        self.game = game
        self.budget = int(budget)
        self.step_count = int(start_step)
        self.on_step = on_step
        self.before_step = before_step
        self.turn_timeout = turn_timeout
        self._slots: list[_Slot] = []
        # One event per learner (set: its turn) and one for the hub (set: the turn came back), so that a hand-over
        # wakes exactly one thread: a shared Condition woke every waiting learner at every hand-over.
        self._back = threading.Event()
        self._abort = False
        self._obs: np.ndarray | None = None

    # ------------------------------------------------------------------ construction
    @property
    def names(self) -> list[str]:
        """Learner names, in turn order."""
        return [s.name for s in self._slots]

    def add_learner(self, name: str, seats: list[int], reward_mode: str = "payoff") -> SeatGroupVecEnv:
        """
        Register a learner and make its VecEnv (build the model on it, then :meth:`attach` it).

        :param name: learner name
        :param seats: its seats (learner seats of the game)
        :param reward_mode: what its reward is
        :return: its VecEnv
        """
        free = set(self.game.learner_seats)
        taken = {s for slot in self._slots for s in slot.env.seats}
        bad = sorted(s for s in seats if s not in free or s in taken)
        if bad:
            raise ValueError(
                f"LockstepHub: learner {name!r}: seats {bad} are not free learner seats of the game"
            )
        env = SeatGroupVecEnv(
            self,
            len(self._slots),
            seats,
            self.game.n_games,
            self.game.observation_space,
            self.game.action_space,
            reward_mode,
        )
        self._slots.append(_Slot(name=name, env=env))
        return env

    def attach(self, index: int, model: BaseAlgorithm, **learn_kwargs: Any) -> None:
        """
        The model that learns on learner ``index``'s env, and the arguments of its ``learn()``.

        :param index: learner index (order of :meth:`add_learner`)
        :param model: the SB3 model (built on that env)
        :param learn_kwargs: ``learn()`` arguments (``total_timesteps`` required; a :class:`StopAtBudget` is
            added to its callbacks)
        """
        slot = self._slots[index]
        slot.model = model
        callbacks = learn_kwargs.pop("callback", None)
        extra = [] if callbacks is None else list(callbacks) if isinstance(callbacks, list) else [callbacks]
        slot.learn_kwargs = {**learn_kwargs, "callback": [StopAtBudget(self), *extra]}

    def is_learning(self, name: str) -> bool:
        """The learner ``name`` is registered and its ``learn()`` has not ended."""
        return any(s.name == name and s.status in ("new", "submitted", "running") for s in self._slots)

    # ------------------------------------------------------------------ learner side
    @property
    def budget_reached(self) -> bool:
        """The hub has made its budget of steps."""
        return self.step_count >= self.budget

    def current_observation(self) -> np.ndarray:
        """Every seat's current observation ``(B, n, *obs_shape)``."""
        if self._obs is None:
            self._obs = self.game.observe()
        return self._obs

    def _wait_turn(self, index: int) -> None:
        go = self._slots[index].go
        go.wait()
        go.clear()
        if self._abort:
            raise PopulationAborted(
                f"the population run was stopped while {self._slots[index].name!r} waited"
            )

    def _hand_back(self) -> None:
        self._back.set()

    def submit(self, index: int) -> None:
        """Called by learner ``index``'s ``step_wait``: hand the token back and wait for the next step's result."""
        self._slots[index].status = "submitted"
        self._hand_back()
        self._wait_turn(index)
        self._slots[index].status = "running"

    def _thread_main(self, index: int) -> None:
        slot = self._slots[index]
        try:
            self._wait_turn(index)
            slot.status = "running"
            assert slot.model is not None
            slot.model.learn(**slot.learn_kwargs)
            slot.status = "finished"
        except PopulationAborted:
            slot.status = "aborted"
        except BaseException as exc:  # reported by the hub thread, which raises PopulationError
            slot.status = "failed"
            slot.error = exc
            slot.trace = traceback.format_exc()
        finally:
            self._hand_back()

    # ------------------------------------------------------------------ hub side
    def _give(self, index: int) -> None:
        """Let learner ``index`` run until it submits, finishes or fails."""
        slot = self._slots[index]
        self._back.clear()
        slot.go.set()
        waited = 0.0
        while not self._back.wait(timeout=1.0):
            waited += 1.0
            assert slot.thread is not None
            if not slot.thread.is_alive():
                slot.status = "failed"
                slot.error = slot.error or RuntimeError("its thread ended without handing back the turn")
                return
            if self.turn_timeout is not None and waited >= self.turn_timeout:
                slot.status = "failed"
                slot.error = TimeoutError(f"it held its turn for more than {self.turn_timeout} s")
                return

    def _stop_all(self) -> None:
        """Unwind every learner thread that is still waiting."""
        self._abort = True
        for slot in self._slots:
            if slot.thread is not None and slot.thread.is_alive():
                slot.go.set()
                slot.thread.join(timeout=30.0)

    def _fail(self, slot: _Slot) -> None:
        self._stop_all()
        err = slot.error
        detail = f"{type(err).__name__}: {err}" if err is not None else "unknown error"
        raise PopulationError(
            f"learner {slot.name!r} failed at engine step {self.step_count}: {detail}; the run was stopped "
            f"(every other learner was stopped too)\n{slot.trace}"
        ) from err

    def run(self) -> int:
        """
        Run every learner until the budget of engine steps is reached (or every learner stopped and the games
        reached the budget with frozen players).

        :return: the engine step count at the end
        """
        missing = [s.name for s in self._slots if s.model is None]
        if missing:
            raise RuntimeError(f"LockstepHub: learners {missing} have no model: call attach() first")
        self._obs = self.game.observe()
        for i, slot in enumerate(self._slots):
            slot.thread = threading.Thread(
                target=self._thread_main, args=(i,), name=f"learner-{slot.name}", daemon=True
            )
            slot.thread.start()
        B, n = self.game.n_games, self.game.n_bidders
        actions = np.zeros((B, n, self.game.action_space.shape[0]))
        try:
            while True:
                for i, slot in enumerate(self._slots):
                    if slot.status in ("new", "submitted"):
                        self._give(i)
                    if slot.status == "failed":
                        self._fail(slot)
                    if slot.status == "finished" and not slot.frozen and not self.budget_reached:
                        assert slot.model is not None
                        self.game.freeze(slot.env.seats, slot.model)
                        slot.frozen = True
                if self.budget_reached:
                    break
                if self.before_step is not None:
                    self.before_step(self.step_count)
                active = [slot for slot in self._slots if slot.status == "submitted"]
                for slot in active:
                    part = slot.env.pending_actions()
                    if not np.isfinite(part).all():
                        g, j = (int(x) for x in np.argwhere(~np.isfinite(part))[0][:2])
                        slot.error = ValueError(
                            f"its action for seat {slot.env.seats[j]} in game {g} is not finite "
                            f"({part[g, j].tolist()}): NaN/inf actions are reported, never clipped"
                        )
                        slot.status = "failed"
                        self._fail(slot)
                    actions[:, slot.env.seats] = part
                result = self.game.step(actions)
                self.step_count += 1
                self._obs = result.obs
                for slot in active:
                    slot.env.deliver(result)
                if self.on_step is not None:
                    self.on_step(self.step_count, result)
        except BaseException:
            if not self._abort:
                self._stop_all()
            raise
        for slot in self._slots:
            if slot.thread is not None:
                slot.thread.join(timeout=60.0)
        return self.step_count
