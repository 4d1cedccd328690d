"""Unit and property tests of ``envs/metrics.py`` (B5: Jain index properties; regret, welfare, distances)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sb3_draco.envs import metrics as m

# Non-negative amounts spanning many orders of magnitude, including exact zeros.
amount = st.one_of(st.just(0.0), st.floats(min_value=1e-6, max_value=1e6, allow_nan=False))
payments = st.integers(min_value=1, max_value=12).flatmap(lambda n: arrays(np.float64, n, elements=amount))


# ---------------------------------------------------------------- Jain index


@settings(max_examples=300, deadline=None)
@given(payments)
def test_jain_bounds(x: np.ndarray) -> None:
    n = x.size
    j = m.jain_index(x)
    if not x.any():
        assert j == 1.0
    else:
        assert 1.0 / n - 1e-12 <= j <= 1.0 + 1e-12


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.floats(min_value=1e-6, max_value=1e6))
def test_jain_equal_is_one(n: int, a: float) -> None:
    assert m.jain_index(np.full(n, a)) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.data(), st.floats(min_value=1e-6, max_value=1e6))
def test_jain_k_equal_nonzero(n: int, data: st.DataObject, a: float) -> None:
    k = data.draw(st.integers(1, n))
    x = np.zeros(n)
    x[data.draw(st.permutations(range(n)))[:k]] = a
    assert m.jain_index(x) == pytest.approx(k / n, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(payments, st.floats(min_value=1e-3, max_value=1e3))
def test_jain_scale_invariant(x: np.ndarray, lam: float) -> None:
    assert m.jain_index(lam * x) == pytest.approx(m.jain_index(x), rel=1e-9)


def test_jain_single_nonzero_six_bidders() -> None:
    assert m.jain_index([0, 0, 3.0, 0, 0, 0]) == pytest.approx(1 / 6)


def test_jain_hand_example() -> None:
    # (1+2+3)^2 / (3 * 14) = 36/42
    assert m.jain_index([1.0, 2.0, 3.0]) == pytest.approx(36 / 42)


def test_jain_empty_value_convention() -> None:
    assert m.jain_index(np.zeros(6)) == 1.0
    assert m.jain_index(np.zeros(6), empty_value=0.5) == 0.5  # the original code's convention


def test_jain_vectorised_axis() -> None:
    x = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 5.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(m.jain_index(x, axis=1), [1.0, 1 / 3, 1.0])
    np.testing.assert_allclose(m.jain_index(x.T, axis=0), [1.0, 1 / 3, 1.0])
    np.testing.assert_allclose(m.jain_index(x, axis=1, empty_value=0.0), [1.0, 1 / 3, 0.0])


def test_jain_tiny_values_do_not_underflow() -> None:
    assert m.jain_index([1e-200, 1e-200]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "x, match",
    [
        ([1.0, -0.5], "non-negative"),
        ([1.0, np.nan], "NaN"),
        ([1.0, np.inf], "inf"),
        (np.zeros((3, 0)), "participant"),
    ],
)
def test_jain_rejects_bad_input(x: object, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        m.jain_index(x)  # type: ignore[arg-type]
    assert "x" in str(info.value)


# ---------------------------------------------------------------- welfare, revenue, payoffs


def test_social_welfare_forward_and_reverse() -> None:
    values = np.array([[0.2, 0.9, 0.5], [0.3, 0.1, 0.4]])
    won = np.array([[False, True, False], [False, False, False]])
    np.testing.assert_allclose(m.social_welfare(values, won), [0.9, 0.0])
    costs = np.array([[0.2, 0.9, 0.5]])
    won_r = np.array([[True, False, False]])
    assert m.social_welfare(costs, won_r, reverse=True, buyer_value=1.0) == pytest.approx([0.8])
    np.testing.assert_allclose(m.social_welfare(values, won, duration=np.full((2, 3), 3.0)), [2.7, 0.0])


def test_social_welfare_rejects_nan_winner_value() -> None:
    with pytest.raises(ValueError, match="values"):
        m.social_welfare([[np.nan, 0.3]], [[True, False]])
    # NaN values of non-winners are fine (paper-mode seats, or no winner at all)
    assert m.social_welfare([[np.nan, 0.3]], [[False, True]]) == pytest.approx([0.3])


def test_revenue_payment_payoff_counts() -> None:
    payment = np.array([[0.0, 0.7, 0.0], [0.4, 0.0, 0.0]])
    np.testing.assert_allclose(m.seller_revenue(payment), [0.7, 0.4])
    assert m.buyer_payment(payment, axis=None) == pytest.approx(1.1)
    payoff = np.array([[1.0, -1.0], [2.0, -1.0], [0.5, 0.0]])
    np.testing.assert_allclose(m.cumulated_payoff(payoff), [3.5, -2.0])
    won = np.array([[True, False], [False, False], [True, False]])
    part = np.array([[True, True], [True, False], [True, False]])
    np.testing.assert_allclose(m.win_rate(won), [2 / 3, 0.0])
    np.testing.assert_allclose(m.win_rate(won, part), [2 / 3, 0.0])
    rate = m.win_rate(won, np.array([[True, False], [True, False], [True, False]]))
    assert rate[0] == pytest.approx(2 / 3) and np.isnan(rate[1])
    assert m.bankruptcies(np.array([[True, False], [True, False]])).tolist() == [2, 0]
    with pytest.raises(ValueError, match="won must imply participated"):
        m.win_rate([[True]], [[False]])


def test_payment_nan_rejected() -> None:
    with pytest.raises(ValueError, match="payment"):
        m.seller_revenue([np.nan, 1.0])


# ---------------------------------------------------------------- regret


def test_best_competing_price_forward_reverse_and_ties() -> None:
    price = np.array([[0.5, 0.9, np.nan, 0.7], [0.3, 0.3, np.nan, np.nan], [np.nan, 0.2, np.nan, np.nan]])
    fwd = m.best_competing_price(price, fill=0.0)
    np.testing.assert_allclose(fwd[0], [0.9, 0.7, 0.9, 0.9])
    np.testing.assert_allclose(fwd[1], [0.3, 0.3, 0.3, 0.3])
    np.testing.assert_allclose(fwd[2], [0.2, 0.0, 0.2, 0.2])
    rev = m.best_competing_price(price, reverse=True, fill=10.0)
    np.testing.assert_allclose(rev[0], [0.7, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(rev[2], [0.2, 10.0, 0.2, 0.2])


def test_overbid_regret_fp_vs_sp() -> None:
    # FP forward: winner bid 0.9, best competitor 0.7 -> regret 0.2; in SP it pays 0.7 -> regret 0.
    price = np.array([[0.5, 0.9, 0.7]])
    won = np.array([[False, True, False]])
    comp = m.best_competing_price(price)
    np.testing.assert_allclose(m.overbid_regret(price, comp, won), [[0.0, 0.2, 0.0]])
    np.testing.assert_allclose(m.overbid_regret(np.full((1, 3), 0.7), comp, won), [[0.0, 0.0, 0.0]])
    # reverse FP: winner asks 0.5 while the next-lowest ask is 0.7 -> regret 0.2
    won_r = np.array([[True, False, False]])
    comp_r = m.best_competing_price(price, reverse=True)
    np.testing.assert_allclose(m.overbid_regret(price, comp_r, won_r, reverse=True), [[0.2, 0.0, 0.0]])
    with pytest.raises(ValueError, match="finite"):
        m.overbid_regret(price, np.full((1, 3), np.nan), won)


def test_underbid_regret_forward_and_reverse() -> None:
    bids = np.array([[0.5, 0.9, 0.6]])
    values = np.array([[0.95, 1.0, 0.6]])
    won = np.array([[False, True, False]])
    lost = ~won
    winning = np.array([[0.9]])
    # seat 0: value 0.95 > 0.9 winning price -> regret 0.9-0.5; seat 2: value 0.6 < 0.9 -> 0
    np.testing.assert_allclose(m.underbid_regret(bids, winning, values, lost), [[0.4, 0.0, 0.0]])
    costs = np.array([[0.1, 0.2, 0.7]])
    asks = np.array([[0.6, 0.3, 0.8]])
    lost_r = np.array([[True, False, True]])
    np.testing.assert_allclose(
        m.underbid_regret(asks, np.array([[0.3]]), costs, lost_r, reverse=True), [[0.3, 0.0, 0.0]]
    )


# ---------------------------------------------------------------- distance to equilibrium


def test_distances_and_utility_loss() -> None:
    rng = np.random.default_rng(0)
    v = rng.uniform(size=10_000)

    def bne(x: np.ndarray) -> np.ndarray:
        return 5 / 6 * x

    assert m.l2_distance(bne, bne, v) == 0.0
    assert m.linf_distance(bne, bne, v) == 0.0
    # constant offset d: L2 = Linf = d
    assert m.l2_distance(lambda x: bne(x) + 0.05, bne, v) == pytest.approx(0.05)
    assert m.linf_distance(lambda x: bne(x) - 0.05, bne, v) == pytest.approx(0.05)
    # truthful vs BNE: RMS of v/6 over U[0,1] is sqrt(1/3)/6
    assert m.l2_distance(lambda x: x, bne, v) == pytest.approx(np.sqrt(1 / 3) / 6, rel=0.02)
    assert m.l2_distance(bne(v), bne, v) == 0.0  # arrays instead of callables
    assert m.l2_distance(v, bne(v), v) == pytest.approx(m.l2_distance(lambda x: x, bne, v))
    assert m.relative_utility_loss(1 / 42, 1 / 42) == 0.0
    assert m.relative_utility_loss(0.5, 2.0) == pytest.approx(0.75)
    assert m.absolute_utility_loss(0.5, 2.0) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="u_bne"):
        m.relative_utility_loss(0.1, 0.0)
    with pytest.raises(ValueError, match="samples"):
        m.l2_distance(bne, bne, [])
    with pytest.raises(ValueError, match="bid_fn"):
        m.l2_distance(lambda x: np.nan * x, bne, v)


def test_bid_value_slope_and_fit() -> None:
    rng = np.random.default_rng(1)
    v = rng.uniform(size=1000)
    assert m.bid_value_slope(v, 5 / 6 * v) == pytest.approx(5 / 6)
    # through the origin vs with intercept differ for an affine strategy b = 0.1 + 0.5 v
    b = 0.1 + 0.5 * v
    assert m.bid_value_slope(v, b, fit_intercept=True) == pytest.approx(0.5)
    assert m.bid_value_slope(v, b) == pytest.approx(np.dot(v, b) / np.dot(v, v))
    fit = m.bid_value_fit(v, b)
    assert (fit.slope, fit.intercept, fit.r2) == pytest.approx((0.5, 0.1, 1.0))
    noisy = m.bid_value_fit(v, b + rng.normal(scale=0.1, size=v.size))
    assert 0.5 < noisy.r2 < 0.99
    with pytest.raises(ValueError, match="same size"):
        m.bid_value_slope(v, v[:-1])
    with pytest.raises(ValueError, match="all equal"):
        m.bid_value_fit(np.ones(3), np.ones(3))


# ---------------------------------------------------------------- EpisodeMetrics through the engine


def _run_paper(cfg, n_games: int, steps: int, seed: int = 0):  # type: ignore[no-untyped-def]
    from sb3_draco.envs.bidders import RandomBidder, joint_actions
    from sb3_draco.envs.game import AuctionGame

    game = AuctionGame(cfg, n_games=n_games, seed=seed)
    obs = game.reset()
    table = [RandomBidder() for _ in range(cfg.n_bidders)]
    for i, b in enumerate(table):
        b.reset(cfg, seed=i)
    acc = m.EpisodeMetrics.from_config(cfg, n_games)
    results = []
    for _ in range(steps):
        free = np.asarray(game.state.free).copy()
        res = game.step(joint_actions(table, obs, game.state.values))
        obs = res.obs
        acc.update(res)
        results.append((free, res))
    return acc, results


def test_episode_metrics_paper_fp_rows_match_step_results() -> None:
    from sb3_draco.envs.config import AuctionConfig

    cfg = AuctionConfig.paper_fp(game_length=40)
    acc, results = _run_paper(cfg, n_games=8, steps=100)
    rows = acc.rows
    assert len(rows) == 2 * 8 * 6  # two complete games per slot (steps 40 and 80); 20 steps in progress
    assert list(rows[0]) == list(m.EpisodeMetrics.FIELDS)
    first = results[:40]
    payoff = m.stack_field([r for _, r in first], "payoff")
    won = m.stack_field([r for _, r in first], "won")
    payment = m.stack_field([r for _, r in first], "payment")
    bankrupt = m.stack_field([r for _, r in first], "bankrupt")
    backed = m.stack_field([r for _, r in first], "backed_off")
    decided = np.stack([f for f, _ in first])
    clearing = m.stack_field([r for _, r in first], "clearing_price")
    ep0 = {(r["game"], r["seat"]): r for r in rows if r["episode"] == 0}
    for (g, i), r in ep0.items():
        assert r["steps"] == 40
        assert r["cumulated_payoff"] == pytest.approx(payoff[:, g, i].sum())
        assert r["bankruptcies"] == bankrupt[:, g, i].sum()
        assert r["wins"] == won[:, g, i].sum()
        assert r["decisions"] == decided[:, g, i].sum()
        assert r["backoff_rate"] == pytest.approx(backed[:, g, i].sum() / max(decided[:, g, i].sum(), 1))
        assert r["payments"] == pytest.approx(payment[:, g, i].sum())
        assert r["jain"] == pytest.approx(r["engine_jain"])
        assert r["jain"] == pytest.approx(m.jain_index(payment[:, g].sum(axis=0)))
        # reverse paper welfare: bidders' payoffs - buyer's payment + max_price per unit of service bought
        served = np.nansum(np.where(won[:, g].any(axis=1), payment[:, g].sum(axis=1) / clearing[:, g], 0.0))
        welfare = payoff[:, g].sum() - payment[:, g].sum() + cfg.max_price * served
        assert r["social_welfare"] == pytest.approx(welfare)
    assert any(r["bankruptcies"] > 0 for r in rows)  # random bidders go bankrupt in the paper's FP
    assert all(0.0 <= r["backoff_rate"] <= 1.0 for r in rows)
    assert {r["episode"] for r in rows} == {0, 1}
    partial = acc.flush()
    assert len(partial) == 8 * 6 and {r["steps"] for r in partial} == {20}
    assert all(np.isnan(r["engine_jain"]) for r in partial)
    acc.reset()
    assert acc.rows == [] and acc.flush() == []


def test_episode_metrics_paper_sp_welfare_and_validation() -> None:
    from sb3_draco.envs.config import AuctionConfig

    cfg = AuctionConfig.paper_sp(game_length=30)
    acc, results = _run_paper(cfg, n_games=4, steps=30)
    payoff = m.stack_field([r for _, r in results], "payoff")
    payment = m.stack_field([r for _, r in results], "payment")
    for r in acc.rows:
        g = r["game"]
        # forward paper welfare: bidders' payoffs + the seller's revenue
        assert r["social_welfare"] == pytest.approx(payoff[:, g].sum() + payment[:, g].sum())
    with pytest.raises(ValueError, match="shape"):
        m.EpisodeMetrics(3, 6).update(results[0][1])
    with pytest.raises(ValueError, match="n_games"):
        m.EpisodeMetrics(0, 6)
    with pytest.raises(ValueError, match="empty_value"):
        m.EpisodeMetrics(1, 6, empty_value=2.0)
    with pytest.raises(ValueError, match="results"):
        m.stack_field([], "payoff")
