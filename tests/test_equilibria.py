"""Closed forms of ``envs/equilibria.py`` against numeric integration, exact best responses and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_draco.envs import equilibria as eq
from sb3_draco.envs.equilibria import AuctionParams

N_MC = 400_000


def uniform_cdf(a: float, h: float):  # type: ignore[no-untyped-def]
    return lambda x: np.clip((np.asarray(x) - a) / (h - a), 0.0, 1.0)


# ---------------------------------------------------------------- bid functions


def test_fp_uniform_textbook_values() -> None:
    v = np.linspace(0, 1, 11)
    np.testing.assert_allclose(eq.fp_bne_uniform(v, 6), 5 / 6 * v)
    np.testing.assert_allclose(eq.fp_bne_uniform(v, 2), v / 2)
    # G4: CRRA rho = 0.5, n = 6 -> slope 5/5.5
    assert eq.fp_bne_uniform(1.0, 6, risk=0.5) == pytest.approx(0.9091, abs=1e-4)
    # G10 table values
    b = eq.fp_bne_uniform(np.array([0.1, 0.5, 1.0]), 6, reserve_price=0.2)
    assert np.isnan(b[0])
    assert b[1] == pytest.approx(0.41701, abs=1e-5)
    assert b[2] == pytest.approx(0.83334, abs=1e-5)
    # at the reserve the bid is the reserve
    assert eq.fp_bne_uniform(0.2, 6, reserve_price=0.2) == pytest.approx(0.2)


@pytest.mark.parametrize(
    "n, a, h, r", [(6, 0.0, 1.0, None), (3, 0.2, 1.5, None), (6, 0.0, 1.0, 0.2), (4, 0.5, 2.0, 1.0)]
)
def test_fp_uniform_matches_generic_integral(n: int, a: float, h: float, r: float | None) -> None:
    v = np.linspace(max(a, r or a), h, 37)
    closed = eq.fp_bne_uniform(v, n, a, h, r)
    numeric = eq.fp_bne_generic(v, uniform_cdf(a, h), n, a, r)
    np.testing.assert_allclose(closed, numeric, atol=1e-10)


def test_fp_generic_nonuniform_prior() -> None:
    # F(v) = v^2 on [0, 1], n = 2: b(v) = v - (v^3/3)/v^2 = 2v/3
    v = np.linspace(0.01, 1.0, 50)
    np.testing.assert_allclose(eq.fp_bne_generic(v, lambda x: np.square(x), 2), 2 * v / 3, atol=1e-12)
    assert eq.fp_bne_generic(0.0, lambda x: x, 3) == 0.0


def _exact_best_response(v: float, opp_bid_cdf, grid: np.ndarray, n: int, reverse: bool = False) -> float:  # type: ignore[no-untyped-def]
    """argmax over the grid of (v - b) P(all n-1 opponents bid below b) (reverse: (b - c) P(all above))."""
    p = opp_bid_cdf(grid)
    win = (1.0 - p) ** (n - 1) if reverse else p ** (n - 1)
    u = (grid - v) * win if reverse else (v - grid) * win
    return float(grid[np.argmax(u)])


@pytest.mark.parametrize("v", [0.3, 0.6, 0.8, 1.0])
def test_fp_bne_is_exact_best_response(v: float) -> None:
    n = 6
    grid = np.linspace(0, 1, 100_001)
    # opponents bid 5/6 x, x ~ U[0,1]: P(bid < b) = min(1, 6b/5)
    br = _exact_best_response(v, lambda b: np.clip(6 * b / 5, 0, 1), grid, n)
    assert br == pytest.approx(eq.fp_bne_uniform(v, n), abs=2e-5)


@pytest.mark.parametrize("v", [0.35, 0.6, 1.0])
def test_fp_reserve_bne_is_exact_best_response(v: float) -> None:
    n, r = 4, 0.3
    values = np.linspace(r, 1, 200_001)
    bids = eq.fp_bne_uniform(values, n, reserve_price=r)

    def opp_cdf(b: np.ndarray) -> np.ndarray:
        # opponents below the reserve do not bid; above it their bid is increasing in their value
        return np.where(b < r, 0.0, np.interp(b, bids, values, left=r, right=1.0))

    grid = np.linspace(r, 1, 70_001)
    assert _exact_best_response(v, opp_cdf, grid, n) == pytest.approx(
        eq.fp_bne_uniform(v, n, reserve_price=r), abs=5e-5
    )


def test_reverse_fp_mirror() -> None:
    c = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(eq.reverse_fp_bne_uniform(c, 6), [1 / 6, 0.58333333, 1.0], atol=1e-8)
    np.testing.assert_allclose(eq.reverse_fp_bne_uniform(c, 6), (1 + 5 * c) / 6)
    # U[a, h]: c + (h - c)/n
    c2 = np.linspace(0.5, 2.0, 7)
    np.testing.assert_allclose(eq.reverse_fp_bne_uniform(c2, 3, 0.5, 2.0), c2 + (2.0 - c2) / 3)
    # a maximum acceptable ask R: sellers above R stay out, the seller at R asks R
    b = eq.reverse_fp_bne_uniform(np.array([0.9, 0.8, 0.0]), 6, reserve_price=0.8)
    assert np.isnan(b[0]) and b[1] == pytest.approx(0.8)
    assert b[2] == pytest.approx(1.0 - eq.fp_bne_uniform(1.0, 6, reserve_price=0.2))


@pytest.mark.parametrize("c", [0.0, 0.3, 0.7])
def test_reverse_fp_bne_is_exact_best_response(c: float) -> None:
    n = 6
    grid = np.linspace(0, 1, 100_001)
    # opponents ask (1 + 5x)/6: P(ask < b) = clip((6b - 1)/5, 0, 1)
    br = _exact_best_response(c, lambda b: np.clip((6 * b - 1) / 5, 0, 1), grid, n, reverse=True)
    assert br == pytest.approx((1 + 5 * c) / 6, abs=2e-5)


def test_bne_bid_dispatch() -> None:
    v = np.array([0.0, 0.4, 1.0])
    np.testing.assert_allclose(eq.bne_bid(AuctionParams(6, "fp"), v), 5 / 6 * v)
    np.testing.assert_allclose(eq.bne_bid(AuctionParams(6, "sp"), v), v)
    np.testing.assert_allclose(eq.bne_bid(AuctionParams(6, "fp", reverse=True), v), (1 + 5 * v) / 6)
    np.testing.assert_allclose(eq.bne_bid(AuctionParams(6, "sp", reverse=True), v), v)
    sp_res = eq.bne_bid(AuctionParams(6, "sp", reserve_price=0.5), v)
    assert np.isnan(sp_res[:2]).all() and sp_res[2] == 1.0
    # SP with loser cost: stay out below the cutoff, bid v + c above it
    p = AuctionParams(6, "sp", loser_cost=0.1)
    b = eq.bne_bid(p, np.array([0.5, 0.9]))
    assert np.isnan(b[0]) and b[1] == pytest.approx(1.0)
    pr = AuctionParams(6, "sp", reverse=True, loser_cost=0.1)
    br = eq.bne_bid(pr, np.array([0.5, 0.1]))
    assert np.isnan(br[0]) and br[1] == pytest.approx(0.0)
    assert np.isnan(eq.bne_bid(AuctionParams(6, "fp"), np.nan))
    with pytest.raises(ValueError, match="participation costs"):
        eq.bne_bid(AuctionParams(6, "fp", loser_cost=0.1), v)


def test_params_validation() -> None:
    with pytest.raises(ValueError, match="n_bidders"):
        AuctionParams(0)
    with pytest.raises(TypeError, match="n_bidders"):
        AuctionParams(2.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mechanism"):
        AuctionParams(2, "dutch")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="value_low"):
        AuctionParams(2, value_low=1.0, value_high=1.0)
    with pytest.raises(ValueError, match="reserve_price"):
        AuctionParams(2, reserve_price=2.0)
    with pytest.raises(ValueError, match="loser_cost"):
        AuctionParams(2, loser_cost=-1.0)
    with pytest.raises(ValueError, match="risk"):
        eq.fp_bne_uniform(0.5, 6, risk=0.0)
    with pytest.raises(TypeError, match="AuctionConfig"):
        eq.params_from(object())


# ---------------------------------------------------------------- expectations vs Monte Carlo


def _mc_forward(
    n: int, a: float, h: float, r: float | None, seed: int = 0
) -> tuple[float, float, float, float]:
    """Monte Carlo (SP revenue, FP revenue, welfare, P(trade)) with truthful SP and BNE FP bids."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(a, h, size=(N_MC, n))
    top2 = np.sort(v, axis=1)[:, -2:]
    second, first = top2[:, 0], top2[:, 1]
    floor = a if r is None else r
    trade = first >= floor
    sp = np.where(trade, np.maximum(second, floor), 0.0)
    fp = np.where(trade, np.nan_to_num(eq.fp_bne_uniform(first, n, a, h, r)), 0.0)
    welfare = np.where(trade, first, 0.0)
    return float(sp.mean()), float(fp.mean()), float(welfare.mean()), float(trade.mean())


@pytest.mark.parametrize(
    "n, a, h, r", [(6, 0.0, 1.0, None), (6, 0.0, 1.0, 0.3), (3, 0.2, 1.5, None), (4, 0.5, 2.0, 1.0)]
)
def test_expected_revenue_welfare_surplus_forward(n: int, a: float, h: float, r: float | None) -> None:
    p = AuctionParams(n, "fp", value_low=a, value_high=h, reserve_price=r)
    sp, fp, welfare, _ = _mc_forward(n, a, h, r)
    tol = 4e-3 * (h - a)
    assert eq.expected_revenue(p) == pytest.approx(sp, abs=tol)
    assert eq.expected_revenue(p) == pytest.approx(fp, abs=tol)  # revenue equivalence incl. reserve
    assert eq.expected_welfare(p) == pytest.approx(welfare, abs=tol)
    assert eq.expected_bidder_surplus(p) == pytest.approx((welfare - sp) / n, abs=tol)


def test_textbook_numbers_n6() -> None:
    p = AuctionParams(6, "fp")
    assert eq.expected_revenue(p) == pytest.approx(5 / 7)
    assert eq.expected_welfare(p) == pytest.approx(6 / 7)
    assert eq.expected_bidder_surplus(p) == pytest.approx(1 / 42)
    pr = AuctionParams(6, "fp", reverse=True)
    assert eq.expected_buyer_payment(pr) == pytest.approx(2 / 7)
    assert eq.expected_welfare(pr) == pytest.approx(6 / 7)
    assert eq.expected_bidder_surplus(pr) == pytest.approx(1 / 42)
    np.testing.assert_allclose(eq.interim_utility(p, [0.0, 0.5, 1.0]), [0.0, 0.5**6 / 6, 1 / 6])
    with pytest.raises(ValueError, match="expected_buyer_payment"):
        eq.expected_revenue(pr)
    with pytest.raises(ValueError, match="expected_revenue"):
        eq.expected_buyer_payment(p)


@pytest.mark.parametrize("n, a, h, R", [(6, 0.0, 1.0, None), (6, 0.0, 1.0, 0.7), (3, 0.5, 2.0, None)])
def test_expected_buyer_payment_reverse_mc(n: int, a: float, h: float, R: float | None) -> None:
    rng = np.random.default_rng(1)
    c = rng.uniform(a, h, size=(N_MC, n))
    low2 = np.sort(c, axis=1)[:, :2]
    ceiling = h if R is None else R
    trade = low2[:, 0] <= ceiling
    sp_pay = np.where(trade, np.minimum(low2[:, 1], ceiling), 0.0)
    fp_pay = np.where(trade, np.nan_to_num(eq.reverse_fp_bne_uniform(low2[:, 0], n, a, h, R)), 0.0)
    p = AuctionParams(n, "fp", reverse=True, value_low=a, value_high=h, reserve_price=R)
    tol = 4e-3 * (h - a)
    assert eq.expected_buyer_payment(p) == pytest.approx(sp_pay.mean(), abs=tol)
    assert eq.expected_buyer_payment(p) == pytest.approx(fp_pay.mean(), abs=tol)
    assert eq.expected_welfare(p) == pytest.approx(np.where(trade, h - low2[:, 0], 0.0).mean(), abs=tol)


def test_interim_utility_mc() -> None:
    # a bidder of type v bidding the BNE against 5 BNE opponents
    rng = np.random.default_rng(2)
    opp = 5 / 6 * rng.uniform(size=(N_MC, 5)).max(axis=1)
    p = AuctionParams(6, "fp")
    for v in (0.5, 0.9):
        mc = ((v - 5 / 6 * v) * (5 / 6 * v > opp)).mean()
        assert eq.interim_utility(p, v) == pytest.approx(mc, abs=3e-3 * v**6 + 1e-4)
    pr = AuctionParams(6, "fp", reverse=True)
    assert eq.interim_utility(pr, 0.2) == pytest.approx(eq.interim_utility(p, 0.8))


# ---------------------------------------------------------------- entry cutoffs


@pytest.mark.parametrize(
    "entry, loser, expected",
    [(0.05, 0.0, 0.6070), (0.1, 0.0, 0.6813), (0.0, 0.05, 0.5989), (0.0, 0.1, 0.6656)],
)
def test_entry_cutoff_table(entry: float, loser: float, expected: float) -> None:
    cut = eq.entry_cutoff(AuctionParams(6, "sp", entry_cost=entry, loser_cost=loser))
    assert cut == pytest.approx(expected, abs=1e-4)
    if loser == 0.0:
        assert cut == pytest.approx(entry ** (1 / 6), abs=1e-12)  # G11 closed form on U[0,1]
    else:
        g = cut**5
        assert cut * g == pytest.approx(loser * (1 - g), abs=1e-12)  # G11' (derived)


def test_entry_cutoff_edges_and_mirror() -> None:
    assert eq.entry_cutoff(AuctionParams(6, "sp")) == 0.0  # no costs: everybody enters
    assert eq.entry_cutoff(AuctionParams(6, "sp", entry_cost=5.0)) == 1.0  # nobody enters
    # a waiting cost as large as the entry cost removes the incentive to stay out
    assert eq.entry_cutoff(AuctionParams(6, "sp", entry_cost=0.1, backoff_cost=0.1)) == 0.0
    fwd = eq.entry_cutoff(AuctionParams(6, "sp", loser_cost=0.1))
    rev = eq.entry_cutoff(AuctionParams(6, "sp", reverse=True, loser_cost=0.1))
    assert rev == pytest.approx(1.0 - fwd)


def test_entry_cutoff_indifference_mc() -> None:
    """The cutoff type earns ~0 from entering when the others use the cutoff and bid v + c (G11')."""
    n, c = 6, 0.1
    p = AuctionParams(n, "sp", loser_cost=c)
    cut = eq.entry_cutoff(p)
    rng = np.random.default_rng(3)
    others = rng.uniform(size=(N_MC, n - 1))
    bids = np.where(others >= cut, others + c, -np.inf)
    best = bids.max(axis=1)
    for v, sign in ((cut, 0), (cut + 0.05, 1), (cut - 0.05, -1)):
        own = v + c
        win = own > best
        price = np.where(np.isinf(best), 0.0, best)
        u = np.where(win, v - price, -c).mean()
        if sign == 0:
            assert abs(u) < 2e-3
        else:
            assert np.sign(u) == sign


@pytest.mark.parametrize("v", [0.3, 0.8])
def test_forced_entry_loser_cost_is_a_value_shift(v: float) -> None:
    """Everybody must bid, losers pay L: FP BNE L + (n-1)/n v, verified as an exact best response."""
    n, L = 6, 0.1
    p = AuctionParams(n, "fp", loser_cost=L, can_abstain=False)
    assert eq.bne_bid(p, v) == pytest.approx(L + 5 / 6 * v)
    grid = np.linspace(0.0, 1.2, 120_001)
    win = np.clip((grid - L) * 6 / 5, 0.0, 1.0) ** (n - 1)
    u = (v - grid) * win - L * (1 - win)
    assert grid[np.argmax(u)] == pytest.approx(L + 5 / 6 * v, abs=2e-5)
    # SP: bid v + L for every type; reverse: ask c - L; no entry cutoff
    assert eq.bne_bid(AuctionParams(n, "sp", loser_cost=L, can_abstain=False), v) == pytest.approx(v + L)
    pr = AuctionParams(n, "fp", reverse=True, loser_cost=L, can_abstain=False)
    assert eq.bne_bid(pr, v) == pytest.approx((v - L) + (1 - v) / n)
    assert eq.entry_cutoff(AuctionParams(n, "sp", loser_cost=L, can_abstain=False)) == 0.0


def test_params_from_config() -> None:
    from sb3_draco.envs.config import AuctionConfig

    p = eq.params_from(AuctionConfig.textbook_fp(6))
    assert (p.n_bidders, p.mechanism, p.reverse, p.reserve_price, p.can_abstain) == (
        6,
        "fp",
        False,
        None,
        False,
    )
    assert p.lone_price == 0.0
    pr = eq.params_from(AuctionConfig.textbook_sp_reverse(4, joining_cost=0.2, backoff_threshold=0.3))
    assert (pr.mechanism, pr.reverse, pr.loser_cost, pr.can_abstain, pr.lone_price) == (
        "sp",
        True,
        0.2,
        True,
        1.0,
    )
    # a min_price above value_low acts as a reserve (bids are clipped up to it)
    assert eq.params_from(AuctionConfig.textbook_fp(6, min_price=0.2)).reserve_price == 0.2
    assert eq.params_from(AuctionConfig.textbook_fp(6, reserve_price=0.3)).reserve_price == 0.3
    assert eq.params_from(AuctionConfig.textbook_fp_reverse(6, max_price=0.9)).reserve_price == 0.9
    np.testing.assert_allclose(eq.bne_bid(AuctionConfig.textbook_fp(6), [0.6]), [0.5])
    assert eq.expected_revenue(AuctionConfig.textbook_sp(6)) == pytest.approx(5 / 7)
    with pytest.raises(ValueError, match="mode='paper'"):
        eq.params_from(AuctionConfig.paper_fp())
