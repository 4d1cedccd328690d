"""Opponents: whatever plays the seats a view does not expose.

An opponent is anything that maps observations to actions:

1. a scripted bidder (:class:`~sb3_draco.envs.bidders.ScriptedBidder`): fed the engine observation and the
   private values, it returns engine actions directly (no action mapping);
2. an object with an SB3-style ``predict(obs, deterministic=...) -> (action, state)`` (a trained SB3 model):
   its action is in the view's normalised action space and goes through the view's
   :class:`~sb3_draco.envs.actions.ActionMap`;
3. a plain callable ``obs -> action`` (view action space, called on a *batch* of observations);
4. a registry name of a scripted bidder (``"bne"``, ``"random"``, ... see ``bidders.SCRIPTED_BIDDERS``).

All of them are normalised into one internal interface, :class:`Opponent`, whose :meth:`Opponent.act` takes a
batch of ``k`` decision rows. An :class:`OpponentSet` groups the seats by opponent object so that every view
makes exactly one batched call per opponent object and engine step, whatever the number of seats and games
that object controls (one SB3 ``predict`` for 5 seats x 64 games instead of 320).
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.bidders import SCRIPTED_BIDDERS, BNEBidder, RandomBidder, ScriptedBidder, make_bidder
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.observation import N_FEATURES

__all__ = [
    "CallableOpponent",
    "Opponent",
    "OpponentSet",
    "PolicyOpponent",
    "ScriptedOpponent",
    "as_opponent",
    "default_opponent",
    "make_opponents",
]

OpponentSpec = Any  # ScriptedBidder | Opponent | SB3 model | Callable | str


class Opponent(ABC):
    """
    Internal interface of an opponent: engine actions for a batch of decision rows.

    A view calls :meth:`bind` once (with its action map and observation layout), :meth:`reset` when it is
    (re)seeded and :meth:`act` once per engine step with every row this opponent decides in.

    :param name: label used in error messages and ``info["opponents"]``
    """

    def __init__(self, name: str) -> None:
        self.name = name
        #: window length this opponent reads (``None``: the current feature vector only); set by :meth:`bind`
        self.history: int | None = None

    def bind(self, action_map: ActionMap, history: int | None) -> None:  # noqa: B027 (optional hook)
        """
        Attach the opponent to a view.

        :param action_map: the view's action map (normalised view actions -> engine actions)
        :param history: the view's history length (``None``: no history)
        """

    def reset(self, config: AuctionConfig, seed: int | None) -> None:  # noqa: B027 (optional hook)
        """
        Bind to a configuration and reseed (called by the view at construction and at ``reset(seed=...)``).

        :param config: the configuration of the view's engine
        :param seed: a seed derived from the view's seed (``None``: fresh entropy)
        """

    @abstractmethod
    def act(self, features: np.ndarray, windows: np.ndarray | None, values: np.ndarray) -> np.ndarray:
        """
        Engine actions for ``k`` rows (any mix of games and seats, all of them free).

        :param features: ``(k, N_FEATURES)`` float32 current engine observations
        :param windows: ``(k, nu, N_FEATURES)`` float32 decision windows when :attr:`history` is set, else ``None``
            (the last ``history`` rows are this opponent's observation)
        :param values: ``(k,)`` float64 private values/costs (NaN in paper mode)
        :return: ``(k, 3)`` float64 engine actions ``[alpha, price, duration]``
        """

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name})"


class ScriptedOpponent(Opponent):
    """
    A scripted bidder as an opponent. The bidder is copied, so one instance can be handed to several views
    (each binds and seeds its own copy).

    :param bidder: the scripted bidder
    """

    def __init__(self, bidder: ScriptedBidder) -> None:
        if not isinstance(bidder, ScriptedBidder):
            raise TypeError(f"ScriptedOpponent: bidder must be a ScriptedBidder, got {type(bidder).__name__}")
        super().__init__(repr(bidder))
        self.bidder = copy.deepcopy(bidder)

    def reset(self, config: AuctionConfig, seed: int | None) -> None:
        self.bidder.reset(config, seed)

    def act(self, features: np.ndarray, windows: np.ndarray | None, values: np.ndarray) -> np.ndarray:
        return self.bidder.act(features, values)


class _ViewSpaceOpponent(Opponent):
    """Shared part of the opponents that act in the view's normalised action space."""

    def __init__(
        self, name: str, history: int | str | None = "view", action_map: ActionMap | None = None
    ) -> None:
        super().__init__(name)
        valid_int = isinstance(history, int) and not isinstance(history, bool) and history >= 1
        if not (history == "view" or history is None or valid_int):
            raise ValueError(
                f"{type(self).__name__}: history={history!r} is invalid: must be 'view', None or an int >= 1"
            )
        self._history_spec = history
        self._own_map = action_map
        self.action_map: ActionMap | None = action_map

    def bind(self, action_map: ActionMap, history: int | None) -> None:
        self.action_map = self._own_map if self._own_map is not None else action_map
        self.history = history if self._history_spec == "view" else self._history_spec  # type: ignore[assignment]

    def _observation(self, features: np.ndarray, windows: np.ndarray | None) -> np.ndarray:
        if self.history is None:
            return features
        assert windows is not None and windows.shape[1] >= self.history
        return windows[:, -self.history :]

    def _to_engine(self, raw: Any, k: int, values: np.ndarray) -> np.ndarray:
        assert self.action_map is not None, "bind() was not called"
        space = self.action_map.action_space
        dim = int(np.prod(space.shape))
        try:
            a = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"opponent {self.name} returned an action of type {type(raw).__name__}: must be a numeric array of "
                f"shape ({k}, {dim})"
            ) from None
        if a.shape == (dim,):
            a = np.broadcast_to(a, (k, dim))
        elif a.shape != (k, dim):
            raise ValueError(
                f"opponent {self.name} returned actions of shape {a.shape}: expected ({k}, {dim}) for a batch of {k} "
                f"observations (or ({dim},) for one action used on every row)"
            )
        if not np.isfinite(a).all():
            raise ValueError(
                f"opponent {self.name} returned a non-finite action (NaN/inf): {a[~np.isfinite(a).all(1)][0]}"
            )
        clipped = np.clip(a, space.low, space.high)
        return self.action_map.to_engine(clipped, values)


class PolicyOpponent(_ViewSpaceOpponent):
    """
    An object with an SB3-style ``predict(obs, deterministic=...) -> (action, state)``, e.g. a trained SB3 model.

    Its actions are normalised view actions: they are clipped to the view's action Box and mapped to engine
    actions by the view's action map (or ``action_map`` if given, for a model trained on another view).

    :param model: the model
    :param deterministic: passed to ``predict`` (``True`` keeps seeded runs reproducible without torch seeding)
    :param history: window length the model reads: ``"view"`` (infer it from ``model.observation_space`` when
        present, else the view's history), ``None`` (current features) or an int
    :param action_map: action map of the view the model was trained on (default: the hosting view's)
    """

    def __init__(
        self,
        model: Any,
        deterministic: bool = True,
        history: int | str | None = "view",
        action_map: ActionMap | None = None,
    ) -> None:
        if not callable(getattr(model, "predict", None)):
            raise TypeError(f"PolicyOpponent: model of type {type(model).__name__} has no predict() method")
        super().__init__(type(model).__name__, history, action_map)
        self.model = model
        self.deterministic = bool(deterministic)

    def bind(self, action_map: ActionMap, history: int | None) -> None:
        super().bind(action_map, history)
        space = getattr(self.model, "observation_space", None)
        if self._history_spec == "view" and isinstance(space, spaces.Box):
            shape = tuple(space.shape)
            if shape == (N_FEATURES,):
                self.history = None
            elif len(shape) == 2 and shape[1] == N_FEATURES:
                self.history = int(shape[0])
            else:
                raise ValueError(
                    f"opponent {self.name}: its observation_space has shape {shape}; a view can only feed "
                    f"({N_FEATURES},) (no history) or (nu, {N_FEATURES}) (history nu)"
                )
        assert self.action_map is not None
        a_space = getattr(self.model, "action_space", None)
        if isinstance(a_space, spaces.Box) and a_space.shape != self.action_map.action_space.shape:
            raise ValueError(
                f"opponent {self.name}: its action_space has shape {a_space.shape} but the view's action space has "
                f"shape {self.action_map.action_space.shape}; pass action_map= for a model trained on another view"
            )

    def act(self, features: np.ndarray, windows: np.ndarray | None, values: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(self._observation(features, windows), deterministic=self.deterministic)
        return self._to_engine(action, features.shape[0], values)


class CallableOpponent(_ViewSpaceOpponent):
    """
    A plain callable ``obs_batch -> actions`` in the view's normalised action space.

    It is called once per engine step with the batch of all rows it decides in: ``(k, N_FEATURES)`` (or
    ``(k, nu, N_FEATURES)`` with history) and must return ``(k, action_dim)`` actions, or one ``(action_dim,)``
    action used for every row.

    :param fn: the callable
    :param history: ``"view"`` (the view's history), ``None`` or an int
    :param action_map: action map the actions are meant for (default: the hosting view's)
    :param name: label (default: the callable's name)
    """

    def __init__(
        self,
        fn: Callable[[np.ndarray], Any],
        history: int | str | None = "view",
        action_map: ActionMap | None = None,
        name: str | None = None,
    ) -> None:
        if not callable(fn):
            raise TypeError(f"CallableOpponent: fn of type {type(fn).__name__} is not callable")
        label = name if name is not None else str(getattr(fn, "__name__", type(fn).__name__))
        super().__init__(label, history, action_map)
        self.fn = fn

    def act(self, features: np.ndarray, windows: np.ndarray | None, values: np.ndarray) -> np.ndarray:
        return self._to_engine(self.fn(self._observation(features, windows)), features.shape[0], values)


def default_opponent(config: AuctionConfig) -> ScriptedBidder:
    """
    The scripted bidder used for seats without an explicit opponent.

    Paper mode: :class:`~sb3_draco.envs.bidders.RandomBidder` (uniform alpha, price and duration: a
    non-trivial, exploitable field). Textbook mode: :class:`~sb3_draco.envs.bidders.BNEBidder`, the symmetric
    equilibrium for the configured ``n_bidders`` (a learner facing it should learn the BNE best response, which
    is the BNE itself).

    :param config: the game configuration
    """
    if config.textbook:
        return BNEBidder()
    return RandomBidder()


def as_opponent(spec: OpponentSpec) -> Opponent:
    """
    Normalise one opponent specification into an :class:`Opponent`.

    :param spec: an :class:`Opponent`, a :class:`~sb3_draco.envs.bidders.ScriptedBidder`, a registry name of a
        scripted bidder, an object with ``predict`` (SB3 model) or a callable
    """
    if isinstance(spec, Opponent):
        return spec
    if isinstance(spec, ScriptedBidder):
        return ScriptedOpponent(spec)
    if isinstance(spec, str):
        if spec not in SCRIPTED_BIDDERS:
            raise ValueError(
                f"opponent name {spec!r} is invalid: must be one of {sorted(SCRIPTED_BIDDERS)} (scripted bidders)"
            )
        return ScriptedOpponent(make_bidder(spec))
    if callable(getattr(spec, "predict", None)):
        return PolicyOpponent(spec)
    if callable(spec):
        return CallableOpponent(spec)
    raise TypeError(
        f"opponent of type {type(spec).__name__} is invalid: must be a ScriptedBidder, a scripted bidder name, an "
        "object with predict(obs, deterministic=...) (e.g. an SB3 model), a callable obs -> action, or an Opponent"
    )


class OpponentSet:
    """
    The opponents of a view, one per seat, grouped by object for batched calls.

    :param seats: the seats played by opponents
    :param opponents: one :class:`Opponent` per seat (the same object may appear on several seats)
    """

    def __init__(self, seats: Sequence[int], opponents: Sequence[Opponent]) -> None:
        if len(seats) != len(opponents):
            raise ValueError(f"OpponentSet: {len(seats)} seats but {len(opponents)} opponents")
        self.seats = np.asarray(seats, dtype=np.int64)
        self.opponents = list(opponents)
        groups: dict[int, tuple[Opponent, list[int]]] = {}
        for seat, opp in zip(self.seats.tolist(), self.opponents):
            groups.setdefault(id(opp), (opp, []))[1].append(seat)
        #: (opponent, its seats) pairs, one per distinct object
        self.groups: list[tuple[Opponent, np.ndarray]] = [
            (opp, np.asarray(s, dtype=np.int64)) for opp, s in groups.values()
        ]
        self._layouts: dict[int, list[tuple[Opponent, np.ndarray, np.ndarray, np.ndarray]]] = {}
        self._nan_values = np.full(0, np.nan)

    def __len__(self) -> int:
        return len(self.opponents)

    @property
    def names(self) -> dict[int, str]:
        """Seat -> opponent label."""
        return {int(s): o.name for s, o in zip(self.seats, self.opponents)}

    @property
    def max_history(self) -> int | None:
        """Longest window any opponent reads (``None`` if none reads a window)."""
        lengths = [o.history for o, _ in self.groups if o.history is not None]
        return max(lengths) if lengths else None

    def bind(self, action_map: ActionMap, history: int | None) -> None:
        """Bind every opponent to the view (see :meth:`Opponent.bind`)."""
        for opp, _ in self.groups:
            opp.bind(action_map, history)

    def reset(self, config: AuctionConfig, seed: int | None) -> None:
        """
        Reseed every opponent object from one view seed (independent streams per object).

        :param config: the view's configuration
        :param seed: the view's seed (``None``: fresh entropy)
        """
        seeds: list[int | None]
        if seed is None:
            seeds = [None] * len(self.groups)
        else:
            children = np.random.SeedSequence(seed).spawn(len(self.groups))
            seeds = [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]
        for (opp, _), s in zip(self.groups, seeds):
            opp.reset(config, s)

    def fill_actions(
        self,
        out: np.ndarray,
        obs: np.ndarray,
        values: np.ndarray | None,
        deciding: np.ndarray,
        windows: np.ndarray | None = None,
    ) -> None:
        """
        Write the opponents' engine actions into ``out`` for every deciding (game, seat) row, one call per object.

        :param out: ``(B, n, 3)`` engine action array, written in place
        :param obs: ``(B, n, F)`` current observations
        :param values: ``(B, n)`` private values, or ``None`` when the game has none (paper mode: the opponents
            get NaN)
        :param deciding: ``(B, n)`` bool, the rows that decide now (free seats of games being stepped); False
            outside the opponents' seats
        :param windows: ``(B, n, nu, F)`` decision windows (needed when some opponent reads history)
        """
        B = deciding.shape[0]
        layout = self._layout(B)
        single = len(layout) == 1
        for opp, seats, all_games, all_cols in layout:
            # np.count_nonzero with axis=None is a direct C call, cheaper than .all()/.any() on small arrays.
            if single:  # one object plays every opponent seat: its rows are all the deciding rows
                k = int(np.count_nonzero(deciding))
                if k == all_games.size:
                    games, cols = all_games, all_cols
                elif k == 0:
                    continue
                else:
                    games, cols = np.nonzero(deciding)
            else:
                sub = deciding[:, seats]
                k = int(np.count_nonzero(sub))
                if k == all_games.size:  # every row of the object decides, in (game, seat) order
                    games, cols = all_games, all_cols
                elif k == 0:
                    continue
                else:
                    games, idx = np.nonzero(sub)
                    cols = seats[idx]
            win = None
            if opp.history is not None:
                if windows is None:
                    raise RuntimeError(f"opponent {opp.name} reads history but the view keeps no windows")
                win = windows[games, cols]
            vals = self._no_values(k) if values is None else values[games, cols]
            act = opp.act(obs[games, cols], win, vals)
            if type(act) is not np.ndarray or act.dtype != np.float64:
                act = np.asarray(act, dtype=np.float64)
            if act.shape != (k, 3):
                raise ValueError(
                    f"opponent {opp.name} (seats {seats.tolist()}) returned engine actions of shape {act.shape}: "
                    f"expected ({k}, 3)"
                )
            # One reduction detects any NaN/inf; the exact check (alpha and price only: an unread duration may
            # be anything) sorts out the rest.
            if not math.isfinite(np.add.reduce(act, axis=None)) and not np.isfinite(act[:, :2]).all():
                row = int(np.nonzero(~np.isfinite(act[:, :2]).all(axis=1))[0][0])
                raise ValueError(
                    f"opponent {opp.name} at seat {int(cols[row])} of game {int(games[row])} returned the non-finite "
                    f"engine action {act[row].tolist()}"
                )
            out[games, cols] = act

    def _layout(self, n_games: int) -> list[tuple[Opponent, np.ndarray, np.ndarray, np.ndarray]]:
        """Per object: its seats and the (game, seat) index arrays of all its rows (cached per ``n_games``)."""
        cached = self._layouts.get(n_games)
        if cached is None:
            games = np.arange(n_games)
            cached = self._layouts[n_games] = [
                (opp, seats, np.repeat(games, seats.size), np.tile(seats, n_games))
                for opp, seats in self.groups
            ]
        return cached

    def _no_values(self, k: int) -> np.ndarray:
        """A read-only NaN ``(k,)`` array (the values of a game without private values)."""
        if self._nan_values.size < k:
            self._nan_values = np.full(max(k, 2 * self._nan_values.size), np.nan)
            self._nan_values.flags.writeable = False
        return self._nan_values[:k]


def make_opponents(
    spec: OpponentSpec | Sequence[OpponentSpec] | Mapping[int, OpponentSpec] | None,
    config: AuctionConfig,
    n_opponents: int | None = None,
    seed: int | None = None,
    *,
    seats: Sequence[int] | None = None,
    action_map: ActionMap | None = None,
    history: int | None = None,
) -> OpponentSet:
    """
    Build the opponents of a view.

    :param spec: ``None`` (the :func:`default_opponent` on every seat), one opponent (used on every seat, one
        batched call), a list/tuple (one per seat, in seat order) or a dict ``seat -> opponent`` (seats left
        out get the default opponent)
    :param config: the game configuration
    :param n_opponents: number of opponent seats (default: ``len(seats)``, or ``config.n_bidders - 1``)
    :param seed: seed of the opponents' generators (see :meth:`OpponentSet.reset`)
    :param seats: the seat numbers played by opponents (default: ``0 .. n_opponents - 1``); dict keys refer to these
    :param action_map: the view's action map; when given the opponents are bound to it (needed to act)
    :param history: the view's history length (for models and callables that read the view's history)
    :return: the bound and seeded :class:`OpponentSet`
    """
    if seats is None:
        if n_opponents is None:
            n_opponents = config.n_bidders - 1
        seats = list(range(n_opponents))
    seats = [int(s) for s in seats]
    if n_opponents is None:
        n_opponents = len(seats)
    if n_opponents != len(seats):
        raise ValueError(
            f"make_opponents: n_opponents={n_opponents} does not match the {len(seats)} seats {seats}"
        )
    default: Opponent | None = None

    def get_default() -> Opponent:
        nonlocal default
        if default is None:
            default = ScriptedOpponent(default_opponent(config))
        return default

    opponents: list[Opponent]
    if spec is None:
        opponents = [get_default() for _ in seats]
    elif isinstance(spec, Mapping):
        unknown = sorted(set(spec) - set(seats), key=str)
        if unknown:
            raise ValueError(f"opponents: dict keys {unknown} are invalid: must be opponent seats {seats}")
        converted = {k: as_opponent(v) for k, v in spec.items()}
        opponents = [converted[s] if s in converted else get_default() for s in seats]
    elif isinstance(spec, (list, tuple)):
        if len(spec) != len(seats):
            raise ValueError(
                f"opponents: a list of length {len(spec)} is invalid: must have one entry per opponent seat "
                f"({len(seats)}: seats {seats})"
            )
        # The same object (or bidder name) given twice stays one Opponent, so its seats are still batched.
        cache: dict[int, Opponent] = {}
        opponents = []
        for item in spec:
            if id(item) not in cache:
                cache[id(item)] = as_opponent(item)
            opponents.append(cache[id(item)])
    else:
        one = as_opponent(spec)
        opponents = [one for _ in seats]
    out = OpponentSet(seats, opponents)
    if action_map is not None:
        out.bind(action_map, history)
    out.reset(config, seed)
    return out
