"""Paper rules (rules="paper", mode="paper"): hand-built bid sets with exact payoffs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame, StepResult
from sb3_draco.envs.observation import FEATURE_INDEX


def actions(alpha, price, duration=1.0, n_games: int = 1) -> np.ndarray:
    """(n_games, n, 3) engine actions from per-seat lists (broadcast)."""
    alpha, price, duration = np.broadcast_arrays(
        np.asarray(alpha, float), np.asarray(price, float), np.asarray(duration, float)
    )
    one = np.stack([alpha, price, duration], axis=-1)
    return np.repeat(one[None], n_games, axis=0)


def game(cfg: AuctionConfig, n_games: int = 1, seed: int = 0) -> AuctionGame:
    g = AuctionGame(cfg, n_games=n_games, seed=seed)
    g.reset()
    return g


def conserved(g: AuctionGame, a: np.ndarray) -> StepResult:
    """Step and assert reserve_after == reserve_before + payoff + refill exactly."""
    before = g.state.reserve.copy()
    r = g.step(a)
    np.testing.assert_array_equal(g.state.reserve, before + r.payoff + r.refill)
    return r


FP = AuctionConfig.paper_fp
SP = AuctionConfig.paper_sp


# ---------------------------------------------------------------------------------------------- winners, payoffs
def test_fp_reverse_single_bidder_wins_price_times_duration() -> None:
    g = game(FP(n_bidders=1))
    r = conserved(g, actions([1.0], [3.0], [2.0]))
    assert r.winner.tolist() == [0] and r.won.tolist() == [[True]]
    assert r.payment[0, 0] == 6.0  # received b * d
    assert r.payoff[0, 0] == 6.0 - 1.0  # minus the carrying cost
    assert r.clearing_price[0] == 3.0 and r.price[0, 0] == 3.0
    assert g.state.reserve[0, 0] == 25.0


def test_fp_reverse_scores_service_per_price() -> None:
    g = game(FP(n_bidders=3))
    # d / p: 1/4, 1/2, 3/6 -> seat 1 (0.5) and seat 2 (0.5) tie; make seat 2 slightly better
    r = conserved(g, actions([1, 1, 1], [4.0, 2.0, 5.9], [1, 1, 3]))
    assert r.winner[0] == 2
    np.testing.assert_allclose(r.payoff[0], [-6.0, -6.0, 5.9 * 3 - 1.0])
    assert r.payment[0].tolist() == [0.0, 0.0, pytest.approx(17.7)]


def test_fp_reverse_price_scoring_rule_ignores_duration() -> None:
    g = game(FP(n_bidders=3, scoring="price"))
    r = conserved(g, actions([1, 1, 1], [4.0, 2.0, 5.9], [1, 1, 5]))
    assert r.winner[0] == 1
    assert r.payoff[0, 1] == 2.0 * 1 - 1.0


def test_sp_forward_winner_pays_second_highest() -> None:
    g = game(SP(n_bidders=3))
    r = conserved(g, actions([1, 1, 1], [5.0, 7.0, 3.0]))
    assert r.winner[0] == 1 and r.clearing_price[0] == 5.0
    assert r.payment[0].tolist() == [0.0, 25.0, 0.0]  # p * d, d = 5
    np.testing.assert_array_equal(r.payoff[0], [-6.0, (7.0 - 5.0) * 5 - 1.0, -6.0])


def test_sp_forward_lone_bidder_pays_reserve_price_or_zero() -> None:
    r = conserved(game(SP(n_bidders=2)), actions([1, 0], [4.0, 9.0]))
    assert r.winner[0] == 0 and r.clearing_price[0] == 0.0
    assert r.payoff[0, 0] == 4.0 * 5 - 1.0
    r = conserved(game(SP(n_bidders=2, reserve_price=2.5)), actions([1, 0], [4.0, 9.0]))
    assert r.clearing_price[0] == 2.5 and r.payoff[0, 0] == (4.0 - 2.5) * 5 - 1.0


def test_sp_reverse_winner_receives_second_lowest_ask() -> None:
    cfg = SP(n_bidders=3, direction="reverse")
    r = conserved(game(cfg), actions([1, 1, 1], [5.0, 7.0, 3.0]))
    assert r.winner[0] == 2 and r.clearing_price[0] == 5.0
    assert r.payoff[0, 2] == 5.0 * 5 - 1.0
    alone = conserved(game(cfg), actions([1, 0, 0], [5.0, 7.0, 3.0]))
    assert alone.clearing_price[0] == cfg.max_price  # alone: paid max_price (no reserve price)


def test_sp_reverse_with_duration_scoring_pays_the_critical_price() -> None:
    cfg = AuctionConfig(n_bidders=2, mechanism="second_price")  # reverse, duration by action
    r = conserved(game(cfg), actions([1, 1], [2.0, 5.0], [4, 5]))
    # scores 4/2 = 2 and 5/5 = 1: seat 0 wins; critical price p with 4 / p = 1 -> 4
    assert r.winner[0] == 0 and r.clearing_price[0] == 4.0
    assert r.payoff[0, 0] == 4.0 * 4 - 1.0


def test_fp_forward_paper_payoff_is_zero_bid_is_the_value() -> None:
    r = conserved(game(FP(n_bidders=2, direction="forward")), actions([1, 1], [5.0, 7.0], [2, 2]))
    assert r.winner[0] == 1 and r.payment[0, 1] == 14.0
    assert r.payoff[0, 1] == -1.0  # (b - b) * d - carrying cost


def test_losers_pay_joining_cost_and_everybody_entry_cost() -> None:
    cfg = FP(n_bidders=3, entry_cost=0.5, backoff_cost=0.25)
    r = conserved(game(cfg), actions([1, 1, 0.0], [2.0, 3.0, 1.0], [1, 1, 1]))
    assert r.winner[0] == 0
    np.testing.assert_allclose(r.payoff[0], [2.0 - 1.0 - 0.5, -1.0 - 5.0 - 0.5, -1.0 - 0.25])
    assert r.participated[0].tolist() == [True, True, False]
    assert r.backed_off[0].tolist() == [False, False, True]
    assert math.isnan(r.price[0, 2])


@pytest.mark.parametrize("mechanism", ["first_price", "second_price"])
@pytest.mark.parametrize("direction", ["forward", "reverse"])
def test_ties_are_broken_uniformly(mechanism: str, direction: str) -> None:
    n, B = 4, 8000
    cfg = AuctionConfig(n_bidders=n, mechanism=mechanism, direction=direction)
    g = game(cfg, n_games=B, seed=123)
    r = g.step(actions([1] * n, [3.0] * n, [2] * n, n_games=B))
    assert (r.won.sum(axis=1) == 1).all()
    counts = np.bincount(r.winner, minlength=n)
    sd = math.sqrt(B * (1 / n) * (1 - 1 / n))
    assert np.all(np.abs(counts - B / n) < 5 * sd), counts
    # The winner is occupied next step: the tie is among the three others.
    first = r.winner.copy()
    r = g.step(actions([1] * n, [3.0] * n, [2] * n, n_games=B))
    assert (r.winner != first).all() and (r.won.sum(axis=1) == 1).all()


def test_ties_only_among_the_best() -> None:
    B = 2000
    g = game(SP(n_bidders=4), n_games=B, seed=5)
    r = g.step(actions([1, 1, 1, 1], [6.0, 6.0, 2.0, 6.0], n_games=B))
    assert set(np.unique(r.winner)) == {0, 1, 3}
    assert (r.clearing_price == 6.0).all()  # the second-highest price equals the tied top price


# ---------------------------------------------------------------------------------------------- backoff, occupancy
def test_all_back_off() -> None:
    g = game(FP(n_bidders=3))
    r = conserved(g, actions([0.0, 0.05, 0.09], [1, 1, 1]))
    assert (r.winner == -1).all() and math.isnan(r.clearing_price[0])
    assert r.backed_off.all() and not r.participated.any()
    np.testing.assert_array_equal(r.payoff, -1.0)
    # k = max(1, ceil(5 * (0.1 - alpha) / 0.1)): 5, 3 and 1 steps (this one included)
    assert g.state.backoff_left[0].tolist() == [4, 2, 0]
    assert r.free[0].tolist() == [False, False, True]


def test_backoff_duration_skips_decisions() -> None:
    g = game(FP(n_bidders=2))
    free_seen = []
    r = conserved(g, actions([0.0, 1.0], [1.0, 9.0], [1, 1]))  # seat 0 backs off 5 steps
    for _ in range(5):
        free_seen.append(bool(r.free[0, 0]))
        a = actions([np.nan, 0.0], [np.nan, 1.0], [np.nan, 1])  # NaN is fine for a seat that is not free
        if r.free[0, 0]:
            a[0, 0] = [1.0, 1.0, 1.0]
        r = conserved(g, a)
    assert free_seen == [False, False, False, False, True]


def test_backoff_threshold_per_seat() -> None:
    g = game(FP(n_bidders=3, backoff_threshold=(0.0, 0.5, 1.0)))
    r = g.step(actions([0.0, 0.5, 0.99], [5, 5, 5], [1, 1, 1]))
    assert r.participated[0].tolist() == [True, True, False]


def test_winner_is_occupied_for_its_duration() -> None:
    g = game(FP(n_bidders=2))
    r = conserved(g, actions([1, 1], [2.0, 9.0], [3, 1]))  # seat 0 wins with d = 3
    assert r.winner[0] == 0 and g.state.occupied_left[0].tolist() == [3, 0]
    free0 = []
    for _ in range(4):
        free0.append(bool(r.free[0, 0]))
        r = conserved(g, actions([1, 0], [2.0, 9.0], [3, 1]))
        if not free0[-1]:
            assert not r.participated[0, 0]
    assert free0 == [False, False, False, True]  # misses the decisions of t+1..t+3, decides at t+4


def test_duration_is_rounded_and_clipped() -> None:
    g = game(FP(n_bidders=1))
    g.step(actions([1], [2.0], [2.6]))
    assert g.state.occupied_left[0, 0] == 3
    g = game(FP(n_bidders=1))
    g.step(actions([1], [2.0], [77.0]))
    assert g.state.occupied_left[0, 0] == 5
    g = game(FP(n_bidders=1))
    g.step(actions([1], [2.0], [-3.0]))
    assert g.state.occupied_left[0, 0] == 1


def test_price_is_clipped_and_capped_by_the_reserve() -> None:
    g = game(FP(n_bidders=2, initial_reserve=4.0))
    r = g.step(actions([1, 1], [8.0, 0.0], [1, 1]))
    assert r.price[0].tolist() == [4.0, 0.1]  # reserve cap, min_price
    g = game(FP(n_bidders=1))
    r = g.step(actions([1], [80.0], [1]))
    assert r.price[0, 0] == 10.0  # max_price (reserve 20 is not binding)


# ---------------------------------------------------------------------------------------------- bankruptcy, game end
def test_bankruptcy_penalty_refill_and_game_payoff() -> None:
    cfg = FP(n_bidders=2, initial_reserve=6.0)
    g = game(cfg)
    r = conserved(g, actions([1, 1], [2.0, 3.0], [1, 1]))  # seat 1 loses: 6 - 6 = 0 -> bankrupt
    assert r.bankrupt[0].tolist() == [False, True]
    assert r.game_over[0].tolist() == [False, True]
    assert r.payoff[0, 1] == -6.0 - 10.0
    assert r.game_payoff[0, 1] == -16.0 and math.isnan(r.game_payoff[0, 0])
    assert r.extrinsic[0, 1] == -16.0 and math.isnan(r.extrinsic[0, 0])
    assert r.refill[0].tolist() == [0.0, 16.0]
    assert g.state.reserve[0].tolist() == [7.0, 6.0]
    assert r.free[0, 1] and not r.game_end[0]
    # The next game of seat 1 starts from 0.
    r = conserved(g, actions([np.nan, 0.0], [np.nan, 1.0], [np.nan, 1]))
    assert not r.game_over[0, 1]


def test_bankrupt_winner_in_service_is_released() -> None:
    cfg = SP(n_bidders=1, initial_reserve=1.0, joining_cost=0.0)
    g = game(cfg)
    r = conserved(g, actions([1], [0.1]))  # wins alone: payoff 0.1*5 - 1 = -0.5, reserve 0.5
    assert r.won[0, 0] and not r.free[0, 0]
    r = conserved(g, actions([np.nan], [np.nan]))  # reserve 0.5 - 1 <= 0 while in service
    assert r.bankrupt[0, 0] and r.free[0, 0]


def test_game_end_restarts_everybody() -> None:
    cfg = FP(n_bidders=3, game_length=3)
    g = game(cfg)
    payoffs = []
    for t in range(3):
        r = conserved(g, actions([1, 1, 1], [2.0, 3.0, 4.0], [1, 1, 1]))
        payoffs.append(r.payoff.copy())
        assert r.game_end[0] == (t == 2)
    assert r.game_over.all()
    np.testing.assert_allclose(r.game_payoff, np.sum(payoffs, axis=0))
    np.testing.assert_array_equal(r.extrinsic, r.game_payoff)
    np.testing.assert_array_equal(g.state.reserve, 20.0)
    np.testing.assert_array_equal(r.refill, 20.0 - (20.0 + np.sum(payoffs, axis=0)))
    assert g.state.step_in_game.tolist() == [0] and g.state.free.all()
    np.testing.assert_array_equal(g.state.occupied_left, 0)
    assert r.obs[0, 0, FEATURE_INDEX["time_left"]] == 1.0
    # seat 0 won (payments 2, 2... it is occupied for 1 step after each win): Jain over the game's payments
    pay = np.zeros(3)
    g2 = game(cfg)
    for _ in range(3):
        pay += g2.step(actions([1, 1, 1], [2.0, 3.0, 4.0], [1, 1, 1])).payment[0]
    assert r.jain[0] == pytest.approx(pay.sum() ** 2 / (3 * (pay**2).sum()))


def test_fairness_signal_is_the_jain_index_of_payments_at_game_end() -> None:
    cfg = FP(n_bidders=2, game_length=4, extrinsic_signal="fairness", initial_reserve=7.0)
    g = game(cfg)
    paid = np.zeros(2)
    for _t in range(4):
        r = conserved(g, actions([1, 1], [2.0, 3.0], [1, 1]))
        paid += r.payment[0]
        if r.bankrupt.any():
            assert np.isnan(r.extrinsic).all()  # fairness mode: no signal at a bankruptcy
    assert r.game_end[0]
    expected = paid.sum() ** 2 / (2 * (paid**2).sum())
    np.testing.assert_allclose(r.extrinsic[0], [expected, expected])
    assert r.jain[0] == pytest.approx(expected)


def test_jain_empty_value_when_nobody_is_paid() -> None:
    cfg = FP(n_bidders=2, game_length=2, extrinsic_signal="fairness", jain_empty_value=0.25)
    g = game(cfg)
    g.step(actions([0, 0], [1, 1]))
    r = g.step(actions([np.nan, np.nan], [1, 1]))
    assert r.jain[0] == 0.25 and (r.extrinsic == 0.25).all()


def test_unlimited_reserve_never_goes_bankrupt() -> None:
    g = game(FP(n_bidders=2, initial_reserve=math.inf, game_length=1000))
    for _ in range(50):
        r = g.step(actions([1, 1], [5.0, 5.5], [1, 1]))
        assert not r.bankrupt.any() and (r.refill == 0).all()
    assert np.isinf(g.state.reserve).all()
    assert (r.obs[..., FEATURE_INDEX["reserve"]] == 0).all()


# ---------------------------------------------------------------------------------------------- observation
def test_observation_features_after_a_step() -> None:
    cfg = FP(n_bidders=3)
    g = game(cfg)
    obs0 = g.reset()
    assert obs0.shape == (1, 3, 11) and obs0.dtype == np.float32
    assert obs0[0, 0, FEATURE_INDEX["reserve"]] == 1.0 and obs0[0, 0, FEATURE_INDEX["time_left"]] == 1.0
    r = g.step(actions([1, 1, 0], [2.0, 3.0, 1.0], [2, 1, 1]))  # seat 0 wins d = 2, seat 2 backs off 5 steps
    o = r.obs[0]
    f = FEATURE_INDEX
    np.testing.assert_allclose(o[:, f["reserve"]], np.array([23.0, 14.0, 19.0]) / 20.0, rtol=1e-6)
    np.testing.assert_allclose(o[:, f["own_cost"]], 0.1)
    np.testing.assert_allclose(o[:, f["n_bidders"]], 1 / 3)
    np.testing.assert_allclose(o[:, f["active_bids"]], 2 / 3)
    np.testing.assert_allclose(o[:, f["occupied_bidders"]], 2 / 3)
    np.testing.assert_allclose(o[:, f["last_price"]], 0.2)
    np.testing.assert_allclose(o[:, f["last_duration"]], 2 / 5)
    np.testing.assert_allclose(o[:, f["last_payoff"]], np.array([3.0, -6.0, -1.0]) / 50.0, rtol=1e-6)
    np.testing.assert_array_equal(o[:, f["occupied"]], [1.0, 0.0, 1.0])
    np.testing.assert_allclose(o[:, f["time_left"]], 149 / 150)
    assert (o[:, f["private_value"]] == 0).all()
    # An occupied seat sees the payoff accumulated since its previous decision.
    r = g.step(actions([np.nan, 0.0, np.nan], [np.nan, 1.0, np.nan], [np.nan, 1, np.nan]))
    r = g.step(actions([np.nan, 0.0, np.nan], [np.nan, 1.0, np.nan], [np.nan, 1, np.nan]))
    assert r.free[0, 0]
    assert r.obs[0, 0, f["last_payoff"]] == pytest.approx((3.0 - 1.0 - 1.0) / 50.0)
    last = r.obs[0, 0, f["last_price"]]
    assert last == pytest.approx(0.2)  # persists while nobody wins


def test_values_are_nan_in_paper_mode() -> None:
    g = game(FP(n_bidders=2))
    assert np.isnan(g.state.values).all()
    assert np.isnan(g.step(actions([1, 1], [2, 3], [1, 1])).values).all()


@pytest.mark.parametrize("preset", ["paper_fp", "paper_sp"])
def test_money_conservation_under_random_play(preset: str) -> None:
    cfg = getattr(AuctionConfig, preset)(game_length=40)
    g = game(cfg, n_games=16, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(120):
        a = rng.random((16, 6, 3)) * [1.0, 12.0, 6.0]
        conserved(g, a)


# ---------------------------------------------------------------------------------------------- mechanisms
def test_select_winner_is_stateless_and_axis_aware() -> None:
    from sb3_draco.envs.mechanisms import runner_up_score, select_winner

    rng = np.random.default_rng(0)
    scores = np.array([[1.0, 3.0, 2.0], [5.0, 4.0, np.nan], [0.0, 0.0, 0.0]])
    eligible = np.array([[True, True, True], [True, True, False], [False, False, False]])
    won, winner, masked = select_winner(scores, eligible, rng)
    assert winner.tolist() == [1, 0, -1]
    assert won.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
    assert runner_up_score(masked, won).tolist() == [2.0, 4.0, -np.inf]
    won_t, winner_t, _ = select_winner(scores.T, eligible.T, rng, axis=0)
    assert winner_t.tolist() == [1, 0, -1] and (won == won_t.T).all()


def test_critical_payment_alone_and_reserve() -> None:
    from sb3_draco.envs.mechanisms import SCORING_RULES, critical_payment

    rule = SCORING_RULES["price"]
    second = np.array([3.0, -np.inf])
    d = np.ones(2)
    np.testing.assert_array_equal(critical_payment(rule, second, d, True, 0.0, None), [3.0, 0.0])
    np.testing.assert_array_equal(critical_payment(rule, second, d, True, 0.0, 4.0), [4.0, 4.0])
    reverse_second = np.array([-3.0, -np.inf])  # price scoring, reverse: score = -ask
    np.testing.assert_array_equal(critical_payment(rule, reverse_second, d, False, 10.0, None), [3.0, 10.0])
    np.testing.assert_array_equal(critical_payment(rule, reverse_second, d, False, 10.0, 2.0), [2.0, 2.0])


def test_a_registered_scoring_rule_is_used_by_the_engine() -> None:
    from sb3_draco.envs.mechanisms import SCORING_RULES, register_scoring_rule

    # "longest duration wins, then the lowest price": score = d - price / 1000
    register_scoring_rule(
        "test_longest",
        lambda p, d, fwd: d - p / 1000.0,
        lambda s, d, fwd: (d - s) * 1000.0,
        "longest duration first",
        overwrite=True,
    )
    try:
        cfg = FP(n_bidders=3, scoring="test_longest")
        r = game(cfg).step(actions([1, 1, 1], [9.0, 1.0, 8.0], [3, 1, 3]))
        assert r.winner[0] == 2  # duration 3 ties seat 0 and 2; lower price breaks it
        cfg_sp = SP(n_bidders=2, direction="reverse", duration_rule="action", scoring="test_longest")
        r = game(cfg_sp).step(actions([1, 1], [9.0, 1.0], [4, 2]))
        assert r.winner[0] == 0 and r.clearing_price[0] == pytest.approx((4 - (2 - 1 / 1000)) * 1000.0)
    finally:
        SCORING_RULES.pop("test_longest")


@pytest.mark.parametrize("preset", ["paper_fp", "paper_sp", "textbook_sp", "original_fp"])
def test_observations_lie_in_the_feature_bounds(preset: str) -> None:
    from sb3_draco.envs.observation import N_FEATURES, feature_bounds

    cfg = (
        getattr(AuctionConfig, preset)(carrying_cost=25.0)
        if preset != "textbook_sp"
        else AuctionConfig.textbook_sp()
    )
    low, high = feature_bounds(cfg)
    assert low.shape == high.shape == (N_FEATURES,) and low.dtype == np.float32
    assert (low < high).all()
    g = game(cfg, n_games=8, seed=1)
    rng = np.random.default_rng(0)
    obs = g.reset()
    for _ in range(60):
        assert ((obs >= low) & (obs <= high)).all()
        obs = g.step(rng.random((8, cfg.n_bidders, 3)) * [1.0, 10.0, 5.0]).obs


def test_large_batches_use_equivalent_primitives() -> None:
    """From 64 games on, winner index and NaN fills use other numpy primitives: results must be identical."""
    from sb3_draco.envs.game import STEP_RESULT_FIELDS

    B = 80
    cfg = FP(n_bidders=4, initial_reserve=12.0, game_length=6)
    rng = np.random.default_rng(0)
    big = game(cfg, n_games=B)
    small = [game(cfg) for _ in range(B)]
    for _ in range(14):
        a = np.empty((B, 4, 3))
        a[..., 0] = rng.integers(0, 2, (B, 4))
        a[..., 1] = (
            np.stack([rng.permutation(4) for _ in range(B)]) * 0.7 + 0.3
        )  # distinct, below the reserve
        a[..., 2] = rng.integers(1, 4, (B, 4))
        rb = big.step(a)
        assert (np.isnan(rb.price) == ~rb.participated).all()
        for b in range(B):
            rs = small[b].step(a[b : b + 1])
            for name in STEP_RESULT_FIELDS:
                np.testing.assert_array_equal(getattr(rb, name)[b : b + 1], getattr(rs, name), err_msg=name)


def test_tiny_backoff_threshold() -> None:
    g = game(FP(n_bidders=1, backoff_threshold=5e-324))
    r = g.step(actions([0.0], [1.0], [1]))
    assert r.backed_off[0, 0] and g.state.backoff_left[0, 0] == 4
    for _ in range(4):
        r = g.step(actions([np.nan], [np.nan], [np.nan]))
    assert r.free[0, 0]
