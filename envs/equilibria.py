"""Closed-form equilibria of the textbook auction modes (independent private values, risk-neutral bidders).

Numbering (G1 ...) follows ``/work/shared/reference/auction-theory-anchors.md`` section 2; the table with sources
is in ``docs/metrics.md``. Priors are uniform on ``[value_low, value_high]`` unless a function takes a ``cdf``.
Forward auctions sell to the highest bid, bidders hold values ``v``; reverse (procurement) auctions buy from
the lowest ask, bidders hold costs ``c``. Every reverse result is obtained from the forward one by the mirror
``v = value_high - c``, ``price' = value_high - price`` (G8, G9), which maps U[a, h] costs onto U[0, h - a]
values.

Nothing here simulates: Monte Carlo and numeric-integration cross-checks live in ``tests/test_equilibria.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "AuctionParams",
    "bne_bid",
    "entry_cutoff",
    "expected_bidder_surplus",
    "expected_buyer_payment",
    "expected_revenue",
    "expected_welfare",
    "fp_bne_generic",
    "fp_bne_uniform",
    "interim_utility",
    "params_from",
    "reverse_fp_bne_uniform",
    "truthful_bid",
]

Mechanism = Literal["fp", "sp"]


@dataclass(frozen=True)
class AuctionParams:
    """
    The facts about a textbook auction that its equilibrium depends on.

    :param n_bidders: number of bidders ``n >= 1``.
    :param mechanism: ``"fp"`` (first price: the winner pays / receives its own bid) or ``"sp"`` (second
        price: the best losing bid).
    :param reverse: procurement auction (lowest ask wins, bidders hold costs).
    :param value_low: lower bound of the uniform value (cost) prior.
    :param value_high: upper bound of the uniform value (cost) prior.
    :param reserve_price: forward: the lowest acceptable bid; reverse: the highest acceptable ask; ``None``
        for no reserve. A lone bidder pays (forward) / receives (reverse) this price in SP, or the prior's
        bound when ``None``.
    :param entry_cost: paid by every bidder that submits (G11).
    :param loser_cost: paid by every bidder that submits and loses (G11', DRACO2's joining cost).
    :param backoff_cost: paid by a bidder that stays out (it raises the incentive to enter).
    :param can_abstain: bidders may stay out of an auction. ``False`` (forced participation, e.g. every
        ``backoff_threshold`` 0): entry and backoff costs are sunk and a loser's cost ``L`` acts as a value
        ``v + L`` (forward) / cost ``c - L`` (reverse), so the no-cost formulas apply to shifted types.
    :param alone_price: second price paid (forward) / received (reverse) by a lone bidder; ``None``: the
        reserve, else ``value_low`` (forward) / ``value_high`` (reverse).
    """

    n_bidders: int
    mechanism: Mechanism = "fp"
    reverse: bool = False
    value_low: float = 0.0
    value_high: float = 1.0
    reserve_price: float | None = None
    entry_cost: float = 0.0
    loser_cost: float = 0.0
    backoff_cost: float = 0.0
    can_abstain: bool = True
    alone_price: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.n_bidders, bool) or not isinstance(self.n_bidders, (int, np.integer)):
            raise TypeError(f"n_bidders must be an int, got {type(self.n_bidders).__name__}")
        if self.n_bidders < 1:
            raise ValueError(f"n_bidders must be >= 1, got {self.n_bidders}")
        if self.mechanism not in ("fp", "sp"):
            raise ValueError(f"mechanism must be 'fp' or 'sp', got {self.mechanism!r}")
        lo, hi = float(self.value_low), float(self.value_high)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(
                f"value_low < value_high (finite) required, got [{self.value_low}, {self.value_high}]"
            )
        if self.reserve_price is not None:
            r = float(self.reserve_price)
            if not (np.isfinite(r) and lo <= r <= hi):
                raise ValueError(
                    f"reserve_price must lie in [value_low, value_high] = [{lo}, {hi}], got {self.reserve_price}"
                )
        for name in ("entry_cost", "loser_cost", "backoff_cost"):
            c = float(getattr(self, name))
            if not (np.isfinite(c) and c >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)}")
        if self.alone_price is not None and not np.isfinite(float(self.alone_price)):
            raise ValueError(f"alone_price must be None or finite, got {self.alone_price}")

    @property
    def lone_price(self) -> float:
        """The second price of a lone bidder (see ``alone_price``)."""
        if self.alone_price is not None:
            return float(self.alone_price)
        if self.reserve_price is not None:
            return float(self.reserve_price)
        return float(self.value_high if self.reverse else self.value_low)

    @property
    def has_participation_costs(self) -> bool:
        """Whether entering the auction has a cost or staying out a price (the G11/G11' cutoff setting)."""
        return self.entry_cost > 0 or self.loser_cost > 0 or self.backoff_cost > 0


def params_from(config_or_params: Any) -> AuctionParams:
    """
    The :class:`AuctionParams` of an ``AuctionConfig`` (textbook mode) or pass an :class:`AuctionParams`
    through.

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    :raises ValueError: for a paper-mode config (no private values, hence no BNE; the paper's FP with a
        common known cost is a Bertrand game whose equilibrium unit price is the cost, G15).
    """
    if isinstance(config_or_params, AuctionParams):
        return config_or_params
    cfg = config_or_params
    if not hasattr(cfg, "n_bidders"):
        raise TypeError(f"expected an AuctionConfig or AuctionParams, got {type(cfg).__name__}")
    return _params_from_config(cfg)


def _params_from_config(cfg: Any) -> AuctionParams:
    """Read the equilibrium-relevant fields of an ``AuctionConfig`` (textbook mode only).

    The admissible price range acts as a reserve where it cuts into the prior: forward, a ``min_price`` above
    ``value_low`` (bids are clipped up to it); reverse, a ``max_price`` below ``value_high``. The stricter of
    that and ``reserve_price`` is used.
    """
    if not getattr(cfg, "textbook", False):
        raise ValueError(
            f"config.mode={getattr(cfg, 'mode', None)!r} has no private values and hence no BNE; the paper's FP with "
            "a common known carrying cost is a Bertrand game whose equilibrium unit price is that cost (G15)"
        )
    if getattr(cfg, "value_distribution", "uniform") != "uniform":
        raise ValueError(
            f"config.value_distribution={cfg.value_distribution!r}: closed forms exist for 'uniform' only"
        )
    reverse = not bool(cfg.forward)
    lo, hi = float(cfg.value_low), float(cfg.value_high)
    reserve = cfg.reserve_price
    if reverse:
        ceiling = min(float(cfg.max_price), hi if reserve is None else float(reserve))
        reserve = None if ceiling >= hi else min(max(ceiling, lo), hi)
    else:
        floor = max(float(cfg.min_price), lo if reserve is None else float(reserve))
        reserve = None if floor <= lo else min(max(floor, lo), hi)
    mechanism: Mechanism = "fp" if cfg.mechanism == "first_price" else "sp"
    if cfg.reserve_price is not None:
        alone = float(cfg.reserve_price)
    else:
        alone = float(cfg.max_price) if reverse else 0.0  # the engine's lone-bidder second price
    return AuctionParams(
        n_bidders=int(cfg.n_bidders),
        mechanism=mechanism,
        reverse=reverse,
        value_low=lo,
        value_high=hi,
        reserve_price=reserve,
        entry_cost=float(cfg.entry_cost),
        loser_cost=float(cfg.joining_cost),
        backoff_cost=float(cfg.backoff_cost),
        can_abstain=bool((cfg.thresholds > 0).all()),
        alone_price=alone,
    )


# ----------------------------------------------------------------------------------------------------------
# bid functions
# ----------------------------------------------------------------------------------------------------------


def _values(v: npt.ArrayLike, name: str = "v") -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64)
    if np.isinf(arr).any():
        raise ValueError(f"{name} must be finite (NaN is passed through), got inf")
    return arr


def truthful_bid(v: npt.ArrayLike) -> np.ndarray:
    """
    G1 / G9: in a second-price auction bidding one's value (forward) or cost (reverse) is weakly dominant.

    :param v: values or costs.
    """
    return _values(v).copy()


def fp_bne_uniform(
    v: npt.ArrayLike,
    n: int,
    value_low: float = 0.0,
    value_high: float = 1.0,
    reserve_price: float | None = None,
    risk: float = 1.0,
) -> np.ndarray:
    """
    Symmetric BNE of the forward first-price auction with values i.i.d. U[a, h].

    * G2: ``b(v) = a + (n-1)/n (v - a)``; on U[0, 1]: ``(n-1)/n v``.
    * G4 (``risk = rho``, CRRA utility ``(v - p)^rho``): ``b(v) = a + (n-1)/(n-1+rho) (v - a)``.
    * G10 (reserve ``r``): ``b(v) = v - (v-a)/n + (r-a)^n / (n (v-a)^(n-1))`` for ``v >= r``; on U[0, 1]:
      ``(n-1)/n v + r^n / (n v^(n-1))``. Types below the reserve do not bid: NaN.

    :param v: values.
    :param n: number of bidders.
    :param value_low: prior lower bound ``a``.
    :param value_high: prior upper bound ``h``.
    :param reserve_price: reserve ``r`` in ``[a, h]`` or ``None``.
    :param risk: CRRA coefficient ``rho`` in (0, 1]; only without a reserve.
    :return: the bids, NaN where the type does not bid (and where ``v`` is NaN).
    """
    AuctionParams(n, "fp", False, value_low, value_high, reserve_price)  # validates the arguments
    if not (0.0 < risk <= 1.0):
        raise ValueError(f"risk must lie in (0, 1], got {risk}")
    x = _values(v)
    a = float(value_low)
    if reserve_price is None or reserve_price <= a:
        return a + (n - 1) / (n - 1 + risk) * (x - a)
    if risk != 1.0:
        raise ValueError("risk aversion together with a reserve price has no closed form here; use risk=1.0")
    r = float(reserve_price)
    y = x - a
    with np.errstate(divide="ignore", invalid="ignore"):
        bid = x - y / n + (r - a) ** n / (n * y ** (n - 1))
    return np.where(x >= r, bid, np.nan)


def reverse_fp_bne_uniform(
    c: npt.ArrayLike,
    n: int,
    value_low: float = 0.0,
    value_high: float = 1.0,
    reserve_price: float | None = None,
) -> np.ndarray:
    """
    G8: symmetric BNE of the reverse (procurement) first-price auction with costs i.i.d. U[a, h]:
    ``b(c) = c + (h - c)/n``; on U[0, 1]: ``(1 + (n-1) c)/n``. With a maximum acceptable ask ``R`` it is the
    mirror of G10; types with ``c > R`` do not bid (NaN).

    :param c: costs.
    :param n: number of bidders.
    :param value_low: prior lower bound ``a``.
    :param value_high: prior upper bound ``h``.
    :param reserve_price: the buyer's maximum acceptable ask ``R`` in ``[a, h]`` or ``None``.
    """
    AuctionParams(n, "fp", True, value_low, value_high, reserve_price)
    h = float(value_high)
    x = _values(c, "c")
    mirrored_reserve = None if reserve_price is None else h - float(reserve_price)
    return h - fp_bne_uniform(h - x, n, 0.0, h - float(value_low), mirrored_reserve)


def fp_bne_generic(
    v: npt.ArrayLike,
    cdf: Callable[[np.ndarray], npt.ArrayLike],
    n: int,
    value_low: float = 0.0,
    reserve_price: float | None = None,
    n_nodes: int = 64,
) -> np.ndarray:
    """
    G3: symmetric BNE of the forward first-price auction for a general continuous prior ``F`` on
    ``[value_low, ...]``: ``b(v) = v - int_r^v F(x)^(n-1) dx / F(v)^(n-1)`` with ``r = max(value_low,
    reserve)``, by Gauss-Legendre quadrature (``n_nodes`` nodes per value; exact for polynomial ``F^(n-1)`` of
    degree < ``2 n_nodes``). Types below ``r`` do not bid (NaN).

    :param v: values.
    :param cdf: the prior's cumulative distribution function, vectorised.
    :param n: number of bidders.
    :param value_low: lower end of the prior's support.
    :param reserve_price: reserve price or ``None``.
    :param n_nodes: quadrature nodes.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if n_nodes < 2:
        raise ValueError(f"n_nodes must be >= 2, got {n_nodes}")
    x = _values(v)
    r = float(value_low) if reserve_price is None else max(float(value_low), float(reserve_price))
    nodes, weights = np.polynomial.legendre.leggauss(n_nodes)
    half = (x - r)[..., None] / 2.0
    grid = r + half * (nodes + 1.0)
    g = np.asarray(cdf(grid), dtype=np.float64) ** (n - 1)
    integral = (half[..., 0]) * (g * weights).sum(axis=-1)
    gv = np.asarray(cdf(x), dtype=np.float64) ** (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        bid = x - integral / gv
    # At the bottom of the support F(v)^(n-1) = 0 and the bid tends to v (the limit of the quotient is 0).
    bid = np.where(gv > 0, bid, x)
    return np.where(x >= r, bid, np.nan)


def entry_cutoff(config_or_params: Any) -> float:
    """
    G11 / G11': the symmetric cutoff type of a second-price auction with participation costs. Types beyond the
    cutoff enter, the others stay out.

    Forward: the cutoff type ``v*`` wins only if nobody else enters (probability ``G = F(v*)^(n-1)``), and then
    pays the reserve ``p0`` (``value_low`` without reserve). Indifference between entering and staying out:
    ``(v* - p0) G - entry_cost - loser_cost (1 - G) = -backoff_cost``. With ``loser_cost = 0`` this is
    Tan and Yilankaya's ``v* F^(n-1) = c`` (G11; on U[0, 1] ``v* = c^(1/n)``); with only the losers paying it
    is ``v* F^(n-1) = c (1 - F^(n-1))`` (**G11', derived by us from the same argument**, not from the
    literature). Reverse: the mirror (``c*`` such that sellers with cost below it enter).

    Solved by bisection (the left side is increasing in ``v*``) to machine precision. Returns the prior's
    lower bound if everybody enters (always so when bidders cannot abstain), its upper bound if nobody does.

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    """
    p = params_from(config_or_params)
    if p.reverse:
        return float(p.value_high - entry_cutoff(_mirror(p)))
    a, h, n = p.value_low, p.value_high, p.n_bidders
    if not p.can_abstain:
        return float(a)
    p0 = p.lone_price
    need = p.entry_cost + p.loser_cost - p.backoff_cost

    def excess(v: float) -> float:
        g = ((v - a) / (h - a)) ** (n - 1)
        return (v - p0 + p.loser_cost) * g - need

    lo = max(a, p0)
    if excess(lo) >= 0.0:
        return float(lo)
    if excess(h) <= 0.0:
        return float(h)
    hi = h
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if excess(mid) < 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 4 * np.finfo(float).eps * max(1.0, abs(hi)):
            break
    return float(0.5 * (lo + hi))


def _mirror(p: AuctionParams) -> AuctionParams:
    """The forward auction with values ``h - c`` on U[0, h - a] that mirrors a reverse one."""
    h = p.value_high
    reserve = None if p.reserve_price is None else h - p.reserve_price
    return replace(
        p,
        reverse=False,
        value_low=0.0,
        value_high=h - p.value_low,
        reserve_price=reserve,
        alone_price=h - p.lone_price,
    )


def _forced_entry_shift(p: AuctionParams) -> tuple[AuctionParams, float]:
    """Forced participation: the equivalent cost-free auction and the type shift (``+L`` forward, ``-L`` reverse)."""
    shift = -p.loser_cost if p.reverse else p.loser_cost
    lo, hi = p.value_low + shift, p.value_high + shift
    reserve = p.reserve_price
    if reserve is not None and ((p.reverse and reserve >= hi) or (not p.reverse and reserve <= lo)):
        reserve = None
    shifted = replace(
        p,
        value_low=lo,
        value_high=hi,
        reserve_price=reserve,
        entry_cost=0.0,
        loser_cost=0.0,
        backoff_cost=0.0,
        alone_price=p.lone_price,
    )
    return shifted, shift


def bne_bid(config_or_params: Any, v: npt.ArrayLike) -> np.ndarray:
    """
    The symmetric equilibrium bid (forward) or ask (reverse) of a textbook auction at value/cost ``v``.

    * FP forward: G2, with reserve G10; reverse FP: G8 (and its reserve mirror).
    * SP forward/reverse: truthful (G1, G9). With participation costs (G11/G11'): NaN (stay out) on the wrong
      side of :func:`entry_cutoff`, and beyond it the dominant bid given entry, ``v + loser_cost``
      (forward) / ``c - loser_cost`` (reverse): a loser pays ``loser_cost``, so winning at any price up to
      ``v + loser_cost`` beats losing. Without a loser cost this is truthful.
    * SP with a reserve price: truthful for types that can trade, NaN for the others.

    * Forced participation (``can_abstain=False``) with a loser cost ``L``: the cost-free equilibrium of the
      shifted type ``v + L`` (forward) / ``c - L`` (reverse), since ``(v - b) win - L (1 - win) = (v + L - b)
      win - L``; entry and backoff costs are then sunk.

    NaN in the result means "do not bid". NaN values pass through as NaN.

    :param config_or_params: an ``AuctionConfig`` (textbook mode) or :class:`AuctionParams`.
    :param v: values (forward) or costs (reverse).
    :raises ValueError: for FP with participation costs and abstention allowed (no closed form implemented).
    """
    p = params_from(config_or_params)
    x = _values(v)
    if p.has_participation_costs and not p.can_abstain:
        shifted, shift = _forced_entry_shift(p)
        return bne_bid(shifted, x + shift)
    if p.mechanism == "fp":
        if p.has_participation_costs:
            raise ValueError(
                "no closed-form BNE for a first-price auction with participation costs "
                f"(entry_cost={p.entry_cost}, loser_cost={p.loser_cost}, backoff_cost={p.backoff_cost})"
            )
        if p.reverse:
            return reverse_fp_bne_uniform(x, p.n_bidders, p.value_low, p.value_high, p.reserve_price)
        return fp_bne_uniform(x, p.n_bidders, p.value_low, p.value_high, p.reserve_price)
    sign = -1.0 if p.reverse else 1.0
    bid = x + sign * p.loser_cost if p.has_participation_costs else truthful_bid(x)
    if p.has_participation_costs:
        cut = entry_cutoff(p)
        enters = (x <= cut) if p.reverse else (x >= cut)
    elif p.reserve_price is not None:
        enters = (x <= p.reserve_price) if p.reverse else (x >= p.reserve_price)
    else:
        return bid
    return np.where(enters, bid, np.nan)


# ----------------------------------------------------------------------------------------------------------
# expectations (per auction, risk-neutral BNE, no participation costs)
# ----------------------------------------------------------------------------------------------------------


def _forward_moments(p: AuctionParams) -> tuple[float, float, float]:
    """(E[revenue], E[welfare], P(trade)) of a forward auction with a U[a, h] prior and optional reserve."""
    if p.has_participation_costs:
        raise ValueError("expected values with participation costs are not implemented (no closed form here)")
    a, h, n = p.value_low, p.value_high, p.n_bidders
    xr = 0.0 if p.reserve_price is None else (p.reserve_price - a) / (h - a)
    span = h - a
    # Myerson: E[revenue] = n E[phi(v) 1{v wins}], phi(v) = 2v - h on U[a, h]; in x = (v-a)/(h-a) units.
    revenue = span * ((n - 1) / (n + 1) + xr**n - 2 * n * xr ** (n + 1) / (n + 1)) + a * (1 - xr**n)
    welfare = a * (1 - xr**n) + span * n / (n + 1) * (1 - xr ** (n + 1))
    trade = 1.0 - xr**n
    return float(revenue), float(welfare), float(trade)


def expected_revenue(config_or_params: Any) -> float:
    """
    G5 (revenue equivalence): expected seller revenue per forward auction, identical in FP (BNE) and SP
    (truthful): the expected second-highest value ``a + (h-a)(n-1)/(n+1)``; on U[0, 1] ``(n-1)/(n+1)``.
    With a reserve ``r`` (Myerson): on U[0, 1] ``(n-1)/(n+1) + r^n - 2n r^(n+1)/(n+1)``.

    For a reverse auction use :func:`expected_buyer_payment`.

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    """
    p = params_from(config_or_params)
    if p.reverse:
        raise ValueError(
            "expected_revenue is for forward auctions; use expected_buyer_payment for reverse ones"
        )
    return _forward_moments(p)[0]


def expected_buyer_payment(config_or_params: Any) -> float:
    """
    G8: expected payment of the buyer per reverse auction (FP at the BNE, SP truthful): the expected
    second-lowest cost ``a + 2 (h-a)/(n+1)``; on U[0, 1] ``2/(n+1)``. With a maximum ask ``R``: 0 when no seller
    trades, the mirror of the forward reserve revenue otherwise.

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    """
    p = params_from(config_or_params)
    if not p.reverse:
        raise ValueError(
            "expected_buyer_payment is for reverse auctions; use expected_revenue for forward ones"
        )
    revenue, _, trade = _forward_moments(_mirror(p))
    return float(p.value_high * trade - revenue)


def expected_welfare(config_or_params: Any) -> float:
    """
    G6: expected social welfare per auction; both formats are efficient. Forward: ``E[max v]`` (trading
    types only) ``= a + (h-a) n/(n+1)``, on U[0, 1] ``n/(n+1)``. Reverse: ``E[h - min c]`` (the buyer's
    value taken as ``value_high``, as in :func:`envs.metrics.social_welfare`), also ``n/(n+1)`` on U[0, 1].

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    """
    p = params_from(config_or_params)
    if p.reverse:
        return _forward_moments(_mirror(p))[1]
    return _forward_moments(p)[1]


def expected_bidder_surplus(config_or_params: Any) -> float:
    """
    G7: ex-ante expected utility of one bidder at the equilibrium, ``(welfare - revenue)/n``; on U[0, 1]
    without reserve ``1/(n(n+1))`` (1/42 for n = 6), forward and reverse alike.

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    """
    p = params_from(config_or_params)
    revenue, welfare, _ = _forward_moments(_mirror(p) if p.reverse else p)
    return float((welfare - revenue) / p.n_bidders)


def interim_utility(config_or_params: Any, v: npt.ArrayLike) -> np.ndarray:
    """
    G7 (interim): expected utility of a bidder of type ``v`` at the equilibrium, ``int_r^v F(x)^(n-1) dx``;
    on U[0, 1] without reserve ``v^n/n``. Reverse: the mirror at ``h - c``. Zero for types that do not trade.

    :param config_or_params: an ``AuctionConfig`` or :class:`AuctionParams`.
    :param v: values (forward) or costs (reverse).
    """
    p = params_from(config_or_params)
    if p.has_participation_costs:
        raise ValueError("interim utility with participation costs is not implemented (no closed form here)")
    x = _values(v)
    if p.reverse:
        return interim_utility(_mirror(p), p.value_high - x)
    a, h, n = p.value_low, p.value_high, p.n_bidders
    r = a if p.reserve_price is None else p.reserve_price
    y = np.clip(x, a, h) - a
    u = (y**n - (r - a) ** n) / (n * (h - a) ** (n - 1))
    return np.where(x >= r, u, 0.0)
