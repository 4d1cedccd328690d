"""Scripted bidders: fixed strategies used as opponents, baselines and equilibrium references.

A scripted bidder is a stateless, vectorised function of ``(obs, values)`` plus its own random generator. It is
bound to an :class:`~sb3_draco.envs.config.AuctionConfig` by :meth:`ScriptedBidder.reset` and maps ``k`` rows
(any mix of games and seats) to ``k`` engine actions ``[alpha, price, duration]`` in semantic units (see
``docs/architecture.md``): ``alpha`` in [0, 1] (1 = submit, 0 = back off), ``price`` in
``[min_price, max_price]`` money per unit duration, ``duration`` an integer in ``1..max_duration``.

Private values. In textbook mode ``values`` holds each row's value (forward) or cost (reverse). Paper mode
has no private values (``values`` is NaN); every bidder then uses the *effective value* of
:meth:`ScriptedBidder.effective_values`: forward (the paper's SP, where the payoff ``(bid - clearing) * d``
uses the bid as the value) the top of the price range ``max_price``; reverse (the paper's FP, where the
winner receives ``P * d`` and pays the carrying cost every step) the break-even unit price, the carrying
cost. So "truthful" in paper FP asks the carrying cost (the Bertrand price, G15) and in paper SP bids the
maximum price (weakly dominant there).

The bidders are documented in ``docs/metrics.md`` (section "Scripted bidders").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.equilibria import bne_bid, params_from
from sb3_draco.envs.observation import FEATURE_INDEX, N_FEATURES

__all__ = [
    "SCRIPTED_BIDDERS",
    "AlwaysBackoffBidder",
    "BNEBidder",
    "BudgetPacingBidder",
    "ConstantBidder",
    "LinearShadingBidder",
    "RandomBidder",
    "ScriptedBidder",
    "TruthfulBidder",
    "joint_actions",
    "make_bidder",
]

_RESERVE = FEATURE_INDEX["reserve"]
_TIME_LEFT = FEATURE_INDEX["time_left"]


def _check_number(name: str, value: Any, low: float, high: float, *, cls: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{cls}: {name}={value!r} is invalid: must be a number in [{low:g}, {high:g}]")
    v = float(value)
    if not (np.isfinite(v) and low <= v <= high):
        raise ValueError(
            f"{cls}: {name}={value!r} is invalid: must be a finite number in [{low:g}, {high:g}]"
        )
    return v


def _check_duration(value: Any, cls: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{cls}: duration={value!r} is invalid: must be None or an integer >= 1")
    return int(value)


class ScriptedBidder:
    """
    Base class of the scripted bidders.

    Subclasses implement :meth:`_act`. Every bidder submits (``alpha = 1``) unless it backs off
    (``alpha = 0``); backing off is only possible for seats with ``backoff_threshold > 0``.

    :param duration: the requested service duration (``None``: ``max_duration``, the longest, which the
        paper's FP scoring favours); only read by the engine when ``duration_rule == "action"``.
    """

    name: ClassVar[str] = "scripted"

    def __init__(self, duration: int | None = None) -> None:
        self.duration = _check_duration(duration, type(self).__name__)
        self._config: AuctionConfig | None = None
        self.rng: np.random.Generator = np.random.default_rng()

    # ------------------------------------------------------------------ binding
    @property
    def config(self) -> AuctionConfig:
        """The bound configuration (after :meth:`reset`)."""
        if self._config is None:
            raise RuntimeError(f"{type(self).__name__}: call reset(config) before act()")
        return self._config

    def reset(self, config: AuctionConfig, seed: int | None = None) -> None:
        """
        Bind the bidder to a game configuration and (re)seed its own generator.

        :param config: the configuration of the engine the actions are for.
        :param seed: seed of the bidder's ``np.random.Generator`` (``None``: fresh entropy).
        :raises ValueError: if the bidder cannot play this configuration.
        """
        if not isinstance(config, AuctionConfig):
            raise TypeError(
                f"{type(self).__name__}.reset: config must be an AuctionConfig, got {type(config).__name__}"
            )
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(
                f"{type(self).__name__}.reset: seed={seed!r} is invalid: must be None or an integer >= 0"
            )
        if self.duration is not None and self.duration > config.max_duration:
            raise ValueError(
                f"{type(self).__name__}: duration={self.duration} is invalid for this config: must be in "
                f"[1, max_duration={config.max_duration}]"
            )
        self._config = config
        self.rng = np.random.default_rng(seed)
        self._on_reset(config)

    def _on_reset(self, config: AuctionConfig) -> None:
        """Hook for subclasses: validate and precompute for the bound config."""

    # ------------------------------------------------------------------ acting
    def act(self, obs: npt.ArrayLike, values: npt.ArrayLike | None = None) -> np.ndarray:
        """
        Engine actions for ``k`` rows.

        :param obs: observations ``(k, N_FEATURES)`` (float32 from the engine).
        :param values: private values/costs ``(k,)``; NaN in paper mode. ``None``: read from the
            observation's ``private_value`` feature (float32 precision) in textbook mode, NaN in paper mode.
        :return: ``(k, 3)`` float64 ``[alpha, price, duration]``. Textbook rows whose value is NaN (e.g. a seat
            that is not free) get a NaN price; the engine ignores them unless the seat is free.
        """
        cfg = self.config
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != N_FEATURES:
            raise ValueError(
                f"{type(self).__name__}.act: obs.shape={o.shape} is invalid: expected (k, N_FEATURES={N_FEATURES})"
            )
        k = o.shape[0]
        if values is None:
            v = o[:, FEATURE_INDEX["private_value"]] * cfg.value_high if cfg.textbook else np.full(k, np.nan)
        else:
            v = np.asarray(values, dtype=np.float64)
            if v.shape != (k,):
                raise ValueError(
                    f"{type(self).__name__}.act: values.shape={v.shape} is invalid: expected ({k},)"
                )
            if np.isinf(v).any():
                raise ValueError(f"{type(self).__name__}.act: values must not contain inf")
        out = np.empty((k, 3), dtype=np.float64)
        out[:, 0] = 1.0
        out[:, 2] = float(self.duration if self.duration is not None else cfg.max_duration)
        self._act(o, v, out)
        np.clip(out[:, 1], cfg.min_price, cfg.max_price, out=out[:, 1])
        return out

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        """Fill ``out`` (prefilled with alpha 1 and the duration) in place; prices are clipped afterwards."""
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers for subclasses
    def effective_values(self, values: np.ndarray) -> np.ndarray:
        """
        The value (forward) or cost (reverse) each row bids from: ``values`` in textbook mode; in paper mode
        ``max_price`` (forward) or the carrying cost clipped to the price range (reverse).

        :param values: the ``values`` given to :meth:`act`.
        """
        cfg = self.config
        if cfg.textbook:
            return values
        if cfg.forward:
            return np.full(values.shape, float(cfg.max_price))
        return np.full(values.shape, float(np.clip(cfg.carrying_cost, cfg.min_price, cfg.max_price)))

    @property
    def value_ceiling(self) -> float:
        """Upper end of the value (cost) range: ``value_high`` (textbook) or ``max_price`` (paper)."""
        cfg = self.config
        return float(cfg.value_high if cfg.textbook else cfg.max_price)

    @property
    def can_back_off(self) -> bool:
        """Whether some seat of the bound config can back off (``backoff_threshold > 0``)."""
        return bool((self.config.thresholds > 0).any())

    def _abstain(self, out: np.ndarray, mask: np.ndarray) -> None:
        """
        Do not compete on ``mask`` rows: back off for one step if possible, otherwise submit the least
        competitive price (it loses unless nobody else bids).

        The engine backs a seat off for ``max(1, ceil(mbd (thr - alpha) / thr))`` steps, so ``alpha = thr (1 -
        0.5 / mbd)`` skips exactly this auction (for the smallest positive threshold; seats with a larger
        threshold may skip a few more).
        """
        cfg = self.config
        thr = cfg.thresholds
        if (thr > 0).any():
            out[mask, 0] = float(thr[thr > 0].min()) * (1.0 - 0.5 / cfg.max_backoff_duration)
        out[mask, 1] = cfg.min_price if cfg.forward else cfg.max_price

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class TruthfulBidder(ScriptedBidder):
    """
    Bids its value (forward) or asks its cost (reverse): the weakly dominant strategy of second-price
    auctions (G1, G9). Paper mode: the effective value (``max_price`` forward, the carrying cost reverse).
    """

    name = "truthful"

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        out[:, 1] = self.effective_values(values)


class LinearShadingBidder(ScriptedBidder):
    """
    Linear shading with factor ``k``: forward ``b = k v``; reverse, the mirror ``b = c + (1 - k)(h - c)``
    with ``h = value_high`` (paper: ``max_price``), i.e. ``h - b = k (h - c)``. ``k = 1`` is truthful in both
    directions and ``k = (n-1)/n`` is the first-price BNE on U[0, h] in both directions (G2, G8).

    :param k: the shading factor in [0, 2].
    :param duration: see :class:`ScriptedBidder`.
    """

    name = "linear_shading"

    def __init__(self, k: float = 1.0, duration: int | None = None) -> None:
        super().__init__(duration)
        self.k = _check_number("k", k, 0.0, 2.0, cls=type(self).__name__)

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        v = self.effective_values(values)
        if self.config.forward:
            out[:, 1] = self.k * v
        else:
            out[:, 1] = v + (1.0 - self.k) * (self.value_ceiling - v)

    def __repr__(self) -> str:
        return f"LinearShadingBidder(k={self.k:g})"


class BNEBidder(ScriptedBidder):
    """
    The symmetric Bayes-Nash equilibrium strategy of the bound textbook config (:func:`equilibria.bne_bid`):
    FP forward ``(n-1)/n v`` (with a reserve: G10, abstaining below it), SP truthful, reverse FP
    ``(1 + (n-1) c)/n`` (G8), SP with participation costs: the G11/G11' entry cutoff and ``v + loser_cost``
    above it; with forced participation (every ``backoff_threshold`` 0) and a loser cost, the shifted
    equilibrium of :func:`equilibria.bne_bid`. Types that should not bid back off for one step if the config
    allows it, else they submit the least competitive price.

    Paper mode has no BNE in values; the paper's FP (common known carrying cost) is a Bertrand game whose
    equilibrium is to ask the cost (G15), and in the paper's SP the maximum price is weakly dominant, so this
    bidder plays :class:`TruthfulBidder` there.

    :param duration: see :class:`ScriptedBidder`.
    """

    name = "bne"

    def _on_reset(self, config: AuctionConfig) -> None:
        if config.textbook:
            self._params = params_from(config)
            bne_bid(self._params, np.array([config.value_low]))  # raises if there is no closed form

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        if not self.config.textbook:
            out[:, 1] = self.effective_values(values)
            return
        bid = bne_bid(self._params, values)
        out[:, 1] = bid
        self._abstain(out, np.isnan(bid) & ~np.isnan(values))


class ConstantBidder(ScriptedBidder):
    """
    Always the same action ``[alpha, price, duration]``.

    :param price: the unit price (>= 0; clipped to ``[min_price, max_price]`` like every bid).
    :param alpha: the backoff decision in [0, 1].
    :param duration: see :class:`ScriptedBidder`.
    """

    name = "constant"

    def __init__(self, price: float = 0.5, alpha: float = 1.0, duration: int | None = None) -> None:
        super().__init__(duration)
        self.price = _check_number("price", price, 0.0, np.finfo(float).max, cls=type(self).__name__)
        self.alpha = _check_number("alpha", alpha, 0.0, 1.0, cls=type(self).__name__)

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        out[:, 0] = self.alpha
        out[:, 1] = self.price

    def __repr__(self) -> str:
        return f"ConstantBidder(price={self.price:g}, alpha={self.alpha:g})"


class RandomBidder(ScriptedBidder):
    """
    Uniform random actions: ``alpha ~ U[0, 1]``, ``price ~ U[min_price, max_price]``, ``duration`` uniform on
    ``1..max_duration`` (or the fixed ``duration`` if given). Draws come from the bidder's own generator.

    :param duration: see :class:`ScriptedBidder` (``None`` here means random).
    """

    name = "random"

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        cfg = self.config
        k = out.shape[0]
        out[:, 0] = self.rng.random(k)
        out[:, 1] = self.rng.uniform(cfg.min_price, cfg.max_price, k)
        if self.duration is None:
            out[:, 2] = self.rng.integers(1, cfg.max_duration, endpoint=True, size=k)


class AlwaysBackoffBidder(ScriptedBidder):
    """
    Never bids: ``alpha = 0`` (the longest backoff), the least competitive price, duration 1.

    :raises ValueError: at :meth:`reset` if no seat can back off (every ``backoff_threshold`` is 0, as in the
        textbook presets: then ``alpha = 0`` submits).
    """

    name = "always_backoff"

    def __init__(self) -> None:
        super().__init__(duration=1)

    def _on_reset(self, config: AuctionConfig) -> None:
        if not (config.thresholds > 0).any():
            raise ValueError(
                f"AlwaysBackoffBidder: config.backoff_threshold={config.backoff_threshold!r} is invalid for this "
                "bidder: must be > 0 for some seat (with threshold 0 every alpha submits)"
            )

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        out[:, 0] = 0.0
        out[:, 1] = self.config.min_price if self.config.forward else self.config.max_price


class BudgetPacingBidder(ScriptedBidder):
    """
    Adaptive budget pacing in the style of Balseiro and Gur (2019): bid ``b*(v) / (1 + mu)``, where ``b*`` is
    the equilibrium bid of the bound config (truthful ``v`` in SP, so exactly their ``v / (1 + mu)``; the
    effective value in paper mode) and the multiplier ``mu >= 0`` is set from the observation alone.

    The plan spends ``target_spend_rate`` money per step, so that after a fraction ``e = 1 - time_left`` of
    the game the planned reserve is ``1 - rho e`` (in units of the initial reserve, ``rho =
    target_spend_rate * game_length / initial_reserve``). The pacing error is the overspend ``err = planned -
    reserve`` (observation features ``reserve`` and ``time_left``) and ``mu = clip(gain * err, 0, max_mu)``:
    a proportional controller that bids truthfully while on or under plan and shades more the further it
    runs ahead of the plan. Being a function of ``(obs, values)`` only, it needs no memory across steps.

    :param target_spend_rate: money to spend per step; ``None``: ``initial_reserve / game_length`` (spend the
        whole reserve evenly over the game).
    :param gain: controller gain (> 0), ``mu`` per unit of overspend in units of the initial reserve.
    :param max_mu: cap of ``mu`` (>= 0); the smallest bid is ``b* / (1 + max_mu)``.
    :param duration: see :class:`ScriptedBidder`.
    :raises ValueError: at :meth:`reset` for reverse auctions (sellers are paid; there is no spend to pace).
        With an unlimited reserve there is nothing to pace and the bidder bids ``b*``.

    The controller assumes the reserve is a spend budget (it falls by the payments). The engine's textbook mode
    books the quasi-linear payoff ``v - p`` into the reserve, so there the reserve rarely falls below plan
    and the bidder mostly bids ``b*``; see ``docs/metrics.md``.
    """

    name = "budget_pacing"

    def __init__(
        self,
        target_spend_rate: float | None = None,
        gain: float = 50.0,
        max_mu: float = 100.0,
        duration: int | None = None,
    ) -> None:
        super().__init__(duration)
        cls = type(self).__name__
        self.target_spend_rate = (
            None
            if target_spend_rate is None
            else _check_number("target_spend_rate", target_spend_rate, 0.0, np.finfo(float).max, cls=cls)
        )
        self.gain = _check_number("gain", gain, 0.0, 1e9, cls=cls)
        if self.gain == 0.0:
            raise ValueError(f"{cls}: gain={gain!r} is invalid: must be a finite number in (0, 1e9]")
        self.max_mu = _check_number("max_mu", max_mu, 0.0, 1e12, cls=cls)

    def _on_reset(self, config: AuctionConfig) -> None:
        if not config.forward:
            raise ValueError(
                f"BudgetPacingBidder: config.direction={config.direction!r} is invalid for this bidder: must be "
                "'forward' (a reverse-auction seller is paid and has no spending to pace)"
            )
        self._base = BNEBidder() if config.textbook else TruthfulBidder()
        self._base.reset(config)
        if config.unlimited_reserve:
            self._rho = 0.0
        else:
            rate = (
                config.initial_reserve / config.game_length
                if self.target_spend_rate is None
                else self.target_spend_rate
            )
            self._rho = rate * config.game_length / config.initial_reserve

    def multiplier(self, obs: np.ndarray) -> np.ndarray:
        """
        The pacing multiplier ``mu`` of each observation row (0 with an unlimited reserve).

        :param obs: observations ``(k, N_FEATURES)``.
        """
        o = np.asarray(obs, dtype=np.float64)
        if self.config.unlimited_reserve:
            return np.zeros(o.shape[0])
        planned = 1.0 - self._rho * (1.0 - o[:, _TIME_LEFT])
        return np.clip(self.gain * (planned - o[:, _RESERVE]), 0.0, self.max_mu)

    def _act(self, obs: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
        base = self._base.act(obs, values)
        out[:, 0] = base[:, 0]
        out[:, 1] = base[:, 1] / (1.0 + self.multiplier(obs))

    def __repr__(self) -> str:
        return f"BudgetPacingBidder(target_spend_rate={self.target_spend_rate}, gain={self.gain:g})"


SCRIPTED_BIDDERS: dict[str, type[ScriptedBidder]] = {
    cls.name: cls
    for cls in (
        TruthfulBidder,
        LinearShadingBidder,
        BNEBidder,
        ConstantBidder,
        RandomBidder,
        AlwaysBackoffBidder,
        BudgetPacingBidder,
    )
}


def make_bidder(name: str, **kwargs: Any) -> ScriptedBidder:
    """
    Build a scripted bidder by registry name (see :data:`SCRIPTED_BIDDERS`).

    :param name: ``"truthful"``, ``"linear_shading"``, ``"bne"``, ``"constant"``, ``"random"``,
        ``"always_backoff"`` or ``"budget_pacing"``.
    :param kwargs: constructor arguments of that bidder.
    """
    try:
        cls = SCRIPTED_BIDDERS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"make_bidder: name={name!r} is invalid: must be one of {sorted(SCRIPTED_BIDDERS)}"
        ) from None
    return cls(**kwargs)


def joint_actions(
    bidders: Sequence[ScriptedBidder], obs: npt.ArrayLike, values: npt.ArrayLike | None = None
) -> np.ndarray:
    """
    The engine action array of a table of scripted bidders, one bidder per seat (the same bidder object may
    sit on several seats: its rows are batched into one call).

    :param bidders: one bound bidder per seat, ``len == n_bidders``.
    :param obs: ``(n_games, n_bidders, N_FEATURES)`` observations.
    :param values: ``(n_games, n_bidders)`` private values (``game.state.values``) or ``None``.
    :return: ``(n_games, n_bidders, 3)`` float64 engine actions.
    """
    o = np.asarray(obs)
    if o.ndim != 3 or o.shape[1] != len(bidders):
        raise ValueError(
            f"joint_actions: obs.shape={o.shape} is invalid: expected (n_games, {len(bidders)}, F)"
        )
    v = None if values is None else np.asarray(values, dtype=np.float64)
    if v is not None and v.shape != o.shape[:2]:
        raise ValueError(f"joint_actions: values.shape={v.shape} is invalid: expected {o.shape[:2]}")
    out = np.empty((*o.shape[:2], 3), dtype=np.float64)
    seats_of: dict[int, list[int]] = {}
    for seat, bidder in enumerate(bidders):
        seats_of.setdefault(id(bidder), []).append(seat)
    for seats in seats_of.values():
        bidder = bidders[seats[0]]
        rows = o[:, seats].reshape(-1, o.shape[2])
        vals = None if v is None else v[:, seats].reshape(-1)
        out[:, seats] = bidder.act(rows, vals).reshape(o.shape[0], len(seats), 3)
    return out
