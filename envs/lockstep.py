"""``LockstepGame``: every seat of ``n_games`` games of one engine, stepped together (the population view).

One :meth:`LockstepGame.step` is one engine step of every game: it takes a normalised action for every seat
played by a learner, fills the seats of *fixed* players (scripted bidders, frozen models) itself, and returns
every seat's next observation, its payoff, its extrinsic signal and its game over. This is the ``sync="step"``
semantics of :class:`~sb3_draco.envs.vec_env.AuctionVecEnv` for all seats at once: a seat that is occupied
(in service, backing off) still gets an observation and its action has no effect (``acted`` is False). Several
learners with several seats over many games can therefore advance together without waiting for each other's
decisions (a per-decision view would deadlock: a learner that waits for one of its seats to be free in one game
cannot act for its free seats in the others).

Layer: this module knows nothing about learners; :mod:`sb3_draco.population` builds on it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.bidder_env import _EngineActionWriter
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame, StepResult
from sb3_draco.envs.history import HistoryBuffer, history_space, validate_history
from sb3_draco.envs.observation import N_FEATURES, feature_bounds
from sb3_draco.envs.opponents import PolicyOpponent, make_opponents

__all__ = ["LockstepGame", "LockstepStep"]


@dataclasses.dataclass(frozen=True)
class LockstepStep:
    """
    What one lock-step step returns (``(B, n)`` arrays unless noted).

    :param obs: every seat's next observation ``(B, n, *obs_shape)`` float32 (after a game over: the first
        observation of its next game)
    :param closing_obs: the last observation of the ended game where ``game_over`` (zeros elsewhere)
    :param payoff: immediate payoff booked this step
    :param extrinsic: the extrinsic signal where delivered (NaN elsewhere)
    :param game_over: the seat's game ended (bankruptcy or global game end)
    :param acted: the seat was free, so its action was played
    :param clipped: number of action components clipped into the action Box (learner seats)
    :param engine: the engine's :class:`~sb3_draco.envs.game.StepResult`
    """

    obs: np.ndarray
    closing_obs: np.ndarray
    payoff: np.ndarray
    extrinsic: np.ndarray
    game_over: np.ndarray
    acted: np.ndarray
    clipped: np.ndarray
    engine: StepResult


class LockstepGame:
    """
    All seats of ``n_games`` parallel games, stepped together.

    Actions of learner seats are normalised view actions (the action Box of :attr:`action_space`, the same
    layout as ``BidderEnv``); out-of-box values are clipped into the Box (and counted in ``clipped``), NaN/inf
    raise ``ValueError`` naming the seat and the game. Seats listed in ``fixed`` are played by those players.

    :param config: the game
    :param n_games: parallel games
    :param fixed: seat -> fixed player (a scripted bidder, its registry name, an SB3 model or a callable, see
        :func:`~sb3_draco.envs.opponents.make_opponents`); the other seats are learner seats
    :param history: ``None`` or ``nu``: observations are ``(nu, n_features)`` windows of the seat's last decisions
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook only)
    :param backoff_action: include the backoff decision in the action (default: paper yes, textbook no)
    :param shading_max: largest shading factor
    :param reverse_shading: ``"cost"`` or ``"mirror"``
    :param seed: seed of the engine and the fixed players
    """

    def __init__(
        self,
        config: AuctionConfig,
        n_games: int = 16,
        fixed: Mapping[int, Any] | None = None,
        history: int | None = None,
        action_mode: str = "absolute",
        backoff_action: bool | None = None,
        shading_max: float | None = None,
        reverse_shading: str = "cost",
        seed: int | None = None,
    ) -> None:
        if not isinstance(config, AuctionConfig):
            raise TypeError(f"LockstepGame: config must be an AuctionConfig, got {type(config).__name__}")
        if isinstance(n_games, bool) or not isinstance(n_games, (int, np.integer)) or n_games < 1:
            raise ValueError(f"LockstepGame: n_games={n_games!r} is invalid: must be an integer >= 1")
        try:
            self.history = validate_history(history)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"LockstepGame: {exc}") from None
        if action_mode == "shading" and not config.textbook:
            raise ValueError(
                f"LockstepGame: action_mode='shading' is invalid with mode={config.mode!r}: must be 'absolute'"
            )
        self.config = config
        self.n_games = B = int(n_games)
        self.n_bidders = n = config.n_bidders
        fixed = dict(fixed or {})
        bad = sorted(s for s in fixed if not (isinstance(s, int) and 0 <= s < n))
        if bad:
            raise ValueError(f"LockstepGame: fixed seats {bad} are invalid: must be seats in [0, {n - 1}]")
        self.action_map = ActionMap(
            config,
            action_mode=action_mode,
            backoff=None if backoff_action is None else bool(backoff_action),
            shading_max=shading_max,
            reverse_shading=reverse_shading,
        )
        self.action_space: spaces.Box = self.action_map.action_space
        low, high = feature_bounds(config)
        self.feature_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.observation_space: spaces.Box = (
            self.feature_space if self.history is None else history_space(self.feature_space, self.history)
        )
        self._writer = _EngineActionWriter(self.action_map)
        self.seed = seed
        self.game = AuctionGame(config, n_games=B)
        self._fixed_spec = fixed
        self._frozen: dict[int, Any] = {}
        self._build_fixed(None)
        self._started = False
        self._action_dim = self.action_map.size
        self._log: Any = None
        self._steps = 0
        self._logged_bytes = 0
        self._freezes: list[tuple[int, list[int]]] = []

    # ------------------------------------------------------------------ seats
    @property
    def fixed_seats(self) -> list[int]:
        """Seats played by fixed players (scripted from the start, or frozen since :meth:`freeze`)."""
        return sorted({*self._fixed_spec, *self._frozen})

    @property
    def learner_seats(self) -> list[int]:
        """Seats whose actions :meth:`step` reads."""
        fixed = set(self.fixed_seats)
        return [s for s in range(self.n_bidders) if s not in fixed]

    def _build_fixed(self, seed: int | None) -> None:
        spec = {**self._fixed_spec, **self._frozen}
        seats = sorted(spec)
        self._fixed_mask = np.zeros((self.n_games, self.n_bidders), dtype=bool)
        self._fixed_mask[:, seats] = True
        self._fixed = (
            make_opponents(
                [spec[s] for s in seats],
                self.config,
                seed=seed,
                seats=seats,
                action_map=self.action_map,
                history=self.history,
            )
            if seats
            else None
        )
        lengths = [x for x in (self.history, None if self._fixed is None else self._fixed.max_history) if x]
        nu = max(lengths) if lengths else 0
        old = getattr(self, "_hist", None)
        if old is None or old.nu != nu:
            self._hist = HistoryBuffer(self.n_games * self.n_bidders, nu, N_FEATURES) if nu > 0 else None

    def freeze(self, seats: list[int], model: Any) -> None:
        """
        From the next step on, play ``seats`` with ``model``'s deterministic policy (a learner that finished or
        a frozen model). The model reads the same observations as the learner seats.

        :param seats: the seats
        :param model: an object with SB3's ``predict``
        """
        opp = PolicyOpponent(model, deterministic=True)
        if self._started:
            self._freezes.append((self._steps, [int(s) for s in seats]))
        for s in seats:
            self._frozen[int(s)] = opp
        fixed_seed = None if self.seed is None else int(self.seed) + 7919 * (len(self._frozen) + 1)
        self._build_fixed(fixed_seed)

    # ------------------------------------------------------------------ reset / step
    def reset(self, seed: int | None = None) -> np.ndarray:
        """
        Restart every game.

        :param seed: seed of the engine and the fixed players (default: the constructor's)
        :return: every seat's observation ``(B, n, *obs_shape)``
        """
        if seed is not None:
            self.seed = seed
        engine_seed, fixed_seed = (
            (None, None)
            if self.seed is None
            else (int(c.generate_state(1)[0]) for c in np.random.SeedSequence(int(self.seed)).spawn(2))
        )
        self._obs = self.game.reset(seed=engine_seed)
        if self._fixed is not None:
            self._fixed.reset(self.config, fixed_seed)
        self._free = np.array(self.game.state.free, dtype=bool)
        self._values = np.array(self.game.state.values, dtype=np.float64)
        self._actions = np.zeros((self.n_games, self.n_bidders, 3))
        self._writer.init_rows(self._actions.reshape(-1, 3))
        if self._hist is not None:
            self._hist.reset()
            self._hist.push(self._obs.reshape(-1, N_FEATURES), self._free.reshape(-1))
        self._started = True
        self._steps = 0
        self._logged_bytes = 0
        self._freezes = []
        return self._observation()

    def observe(self) -> np.ndarray:
        """Every seat's current observation ``(B, n, *obs_shape)`` (no step)."""
        if not self._started:
            raise RuntimeError("LockstepGame: call reset() before observe()")
        return self._observation()

    @property
    def free(self) -> np.ndarray:
        """``(B, n)`` copy: the seats whose action the next step plays."""
        return self._free.copy()

    def _windows(self) -> np.ndarray | None:
        if self._hist is None:
            return None
        return self._hist.windows.reshape(self.n_games, self.n_bidders, self._hist.nu, N_FEATURES)

    def _observation(self) -> np.ndarray:
        feats = self._obs
        if self.history is None:
            return np.array(feats, dtype=np.float32)
        assert self._hist is not None
        win = self._hist.get()[:, -self.history :]
        busy = ~self._free.reshape(-1)
        if np.count_nonzero(busy):
            # An occupied seat sees its last nu-1 decisions and its current (occupied) features.
            flat = feats.reshape(-1, N_FEATURES)
            win[busy] = np.concatenate([win[busy, 1:], flat[busy, None, :]], axis=1)
        return win.reshape(self.n_games, self.n_bidders, self.history, N_FEATURES)

    def step(self, actions: np.ndarray) -> LockstepStep:
        """
        One engine step of every game.

        :param actions: ``(B, n, action_dim)`` normalised actions; only the learner seats' entries are read
        :return: the :class:`LockstepStep`
        """
        if not self._started:
            raise RuntimeError("LockstepGame: call reset() before step()")
        B, n, k = self.n_games, self.n_bidders, self._action_dim
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"LockstepGame: actions of type {type(actions).__name__} are invalid: must be a numeric array"
            ) from None
        if a.shape != (B, n, k):
            raise ValueError(
                f"LockstepGame: actions of shape {a.shape} are invalid: expected {(B, n, k)} "
                f"(n_games, n_bidders, components {self.action_map.components})"
            )
        seats = self.learner_seats
        clipped_count = np.zeros((B, n), dtype=np.int64)
        values = self._values
        for s in seats:
            col = a[:, s]
            if not math.isfinite(np.add.reduce(col, axis=None)):
                bad = np.argwhere(~np.isfinite(col))
                if bad.size:
                    g, j = (int(i) for i in bad[0])
                    raise ValueError(
                        f"LockstepGame: action component {self.action_map.components[j]!r} of seat {s} in game {g} "
                        f"is {col[g, j]}: actions must be finite (NaN/inf are reported, never clipped)"
                    )
            clipped = np.minimum(np.maximum(col, 0.0), 1.0)
            clipped_count[:, s] = np.count_nonzero(clipped != col, axis=1)
            self._writer.write(self._actions[:, s], clipped, values[:, s])
        acted = self._free
        if self._fixed is not None:
            deciding = self._free & self._fixed_mask
            self._fixed.fill_actions(self._actions, self._obs, values, deciding, self._windows())
        res = self.game.step(self._actions)
        self._write_log(a[:, seats])
        self._logged_bytes += B * len(seats) * k * 8
        self._steps += 1
        return self._advance(res, acted, clipped_count)

    def _advance(self, res: StepResult, acted: np.ndarray, clipped: np.ndarray) -> LockstepStep:
        over = res.game_over
        shape = (self.n_games, self.n_bidders, *self.observation_space.shape)
        closing = np.zeros(shape, dtype=np.float32)
        any_over = bool(np.count_nonzero(over))
        hist = self._hist
        if any_over:
            if self.history is None:
                closing[over] = res.obs[over]
            else:
                assert hist is not None
                windows = hist.windows.reshape(self.n_games, self.n_bidders, hist.nu, N_FEATURES)
                last = windows[over][:, -self.history :]
                closing[over] = np.concatenate([last[:, 1:], res.obs[over][:, None, :]], axis=1)
        self._obs = res.obs
        self._free = np.array(res.free, dtype=bool)
        if self.config.textbook:
            self._values = np.array(self.game.state.values, dtype=np.float64)
        if hist is not None:
            if any_over:
                hist.reset(over.reshape(-1))
            hist.push(res.obs.reshape(-1, N_FEATURES), self._free.reshape(-1))
        obs = self._observation()
        payoff = np.array(res.payoff, dtype=np.float64)
        if not math.isfinite(np.add.reduce(payoff, axis=None)):
            g, s = (int(i) for i in np.argwhere(~np.isfinite(payoff))[0])
            raise FloatingPointError(
                f"LockstepGame: non-finite payoff {payoff[g, s]} for seat {s} of game {g}"
            )
        return LockstepStep(
            obs=obs,
            closing_obs=closing,
            payoff=payoff,
            extrinsic=np.array(res.extrinsic, dtype=np.float64),
            game_over=np.array(over, dtype=bool),
            acted=acted,
            clipped=clipped,
            engine=res,
        )

    # ------------------------------------------------------------------ checkpoints (replay log)
    def start_log(self, path: str | Path) -> None:
        """
        Append every step's learner actions to ``path`` (binary float64), so that the games can be rebuilt
        exactly by :meth:`replay` (the engine, the scripted players and the windows are deterministic given the
        seed and the actions). Call right after :meth:`reset`.

        :param path: the log file (truncated)
        """
        self.stop_log()
        self._log = Path(path).open("wb")  # noqa: SIM115 (open for the whole run, closed by stop_log)

    def stop_log(self) -> None:
        """Close the action log."""
        log = getattr(self, "_log", None)
        if log is not None and not log.closed:
            log.close()
        self._log = None

    def _write_log(self, actions: np.ndarray) -> None:
        log = self._log
        if log is not None:
            log.write(np.ascontiguousarray(actions, dtype=np.float64).tobytes())
            log.flush()

    @property
    def steps_done(self) -> int:
        """Steps made since :meth:`reset`."""
        return self._steps

    def _fingerprint(self) -> str:
        digest = hashlib.sha256(np.ascontiguousarray(self._observation()).tobytes())
        digest.update(np.ascontiguousarray(self.game.state.reserve, dtype=np.float64).tobytes())
        return digest.hexdigest()

    def checkpoint(self) -> dict[str, Any]:
        """
        What :meth:`replay` needs besides the log: seed, steps, when seats were frozen, and a fingerprint of the
        current observations to verify the replay.
        """
        return {
            "seed": self.seed,
            "steps": self._steps,
            "freezes": [(step, list(seats)) for step, seats in self._freezes],
            "fingerprint": self._fingerprint(),
            "log_bytes": self._logged_bytes,
        }

    def replay(
        self, path: str | Path, state: Mapping[str, Any], models: Mapping[int, Any] | None = None
    ) -> None:
        """
        Rebuild the games of a checkpoint: restart with its seed and play its first ``state["steps"]`` logged
        steps again (seats frozen at the same steps, with ``models[seat]``); the log is then cut there and
        continued.

        :param path: the action log written by :meth:`start_log`
        :param state: :meth:`checkpoint`'s result
        :param models: seat -> model for the seats frozen during those steps
        """
        steps = int(state["steps"])
        path = Path(path)
        need = int(state["log_bytes"])
        if not path.is_file() or path.stat().st_size < need:
            raise ValueError(
                f"LockstepGame.replay: the action log {path} holds fewer than the {steps} logged steps"
            )
        freezes: dict[int, list[int]] = {}
        for step, seats in state["freezes"]:
            freezes.setdefault(int(step), []).extend(int(x) for x in seats)
        models = dict(models or {})
        missing = sorted({s for seats in freezes.values() for s in seats} - set(models))
        if missing:
            raise ValueError(
                f"LockstepGame.replay: seats {missing} were frozen in the run: pass their models"
            )
        self.stop_log()
        self.reset(state["seed"])
        shape = (self.n_games, len(self.learner_seats), self._action_dim)
        full = np.zeros((self.n_games, self.n_bidders, self._action_dim))
        with path.open("rb") as fh:
            for t in range(steps):
                for seat in freezes.get(t, []):
                    self.freeze([seat], models[seat])
                    shape = (self.n_games, len(self.learner_seats), self._action_dim)
                raw = fh.read(int(np.prod(shape)) * 8)
                full[:, self.learner_seats] = np.frombuffer(raw, dtype=np.float64).reshape(shape)
                self.step(full)
        got = self._fingerprint()
        if got != state["fingerprint"] or self._logged_bytes != need:
            raise RuntimeError(
                "LockstepGame.replay: the replayed games differ from the checkpoint (observation fingerprint "
                f"{got} != {state['fingerprint']}): the log or the code changed since the checkpoint"
            )
        with path.open("r+b") as fh:
            fh.truncate(self._logged_bytes)
        self._log = path.open("ab")
