"""rules="original": the original code's resolution quirks, checked on hand-built bid lists and statistically."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame
from sb3_draco.envs.original_rules import (
    fp_challenger_wins,
    fp_champion,
    original_jain_index,
    sp_champion,
    truncated_normal,
)


def actions(alpha, price, n_games: int = 1) -> np.ndarray:
    alpha, price = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(price, float))
    out = np.zeros((n_games, alpha.shape[-1], 3))
    out[..., 0] = alpha
    out[..., 1] = price
    return out


def conserved(g: AuctionGame, a: np.ndarray):
    before = g.state.reserve.copy()
    r = g.step(a)
    np.testing.assert_array_equal(g.state.reserve, before + r.payoff + r.refill)
    return r


# ---------------------------------------------------------------------------------------------- FP pairwise rule
def test_fp_order_dependent_triple() -> None:
    bids = [(2.47, 4), (8.07, 5), (0.52, 3)]
    winners = set()
    for order in itertools.permutations(range(3)):
        prices = np.array([bids[i][0] for i in order])
        durations = np.array([bids[i][1] for i in order], dtype=float)
        winners.add(order[int(fp_champion(prices, durations, 3))])
    assert winners == {0, 1, 2}  # each of the three wins under some order


def test_fp_pairwise_rule_cases() -> None:
    # exact tie: the earlier bid keeps winning
    assert not fp_challenger_wins(np.array(5.0), np.array(3.0), np.array(5.0), np.array(3.0))
    # weak domination
    assert fp_challenger_wins(np.array(5.0), np.array(3.0), np.array(4.0), np.array(3.0))
    assert fp_challenger_wins(np.array(5.0), np.array(3.0), np.array(5.0), np.array(4.0))
    # duration dominates: 3 vs 4, the cheaper wins only below 23 % of the other's price
    assert fp_challenger_wins(np.array(10.0), np.array(4.0), np.array(2.2), np.array(3.0))
    assert not fp_challenger_wins(np.array(10.0), np.array(4.0), np.array(2.4), np.array(3.0))
    # d = 0 loses to any longer bid
    assert fp_challenger_wins(np.array(0.1), np.array(0.0), np.array(10.0), np.array(1.0))
    assert fp_champion(np.array([9.0, 9.0]), np.array([2.0, 2.0]), 2) == 0
    assert fp_champion(np.zeros(3), np.zeros(3), 0) == -1


def test_sp_rule_lone_bid_and_tie_bug() -> None:
    rng = np.random.default_rng(0)
    pos, second = sp_champion(np.array([4.0, 0.0]), 1, rng)
    assert (pos, second) == (0, 4.0)  # lone bid: second = own price -> payoff 0
    pos, second = sp_champion(np.array([3.0, 7.0, 5.0]), 3, rng)
    assert (pos, second) == (1, 5.0)
    B = 4000
    pos, second = sp_champion(np.full((2, B), 6.0), np.full(B, 2), rng)
    kept = pos == 0
    assert 0.45 < kept.mean() < 0.55
    assert (second[kept] == 6.0).all() and (
        second[~kept] == -1.0
    ).all()  # not updated when the later bid wins
    # a lower bid seen before the tie leaves an inflated positive margin
    pos, second = sp_champion(np.tile([[6.0], [2.0], [6.0]], (1, B)), np.full(B, 3), rng)
    assert set(np.unique(second)) == {2.0, 6.0} and set(np.unique(pos)) == {0, 2}


def test_truncated_normal_threshold() -> None:
    x = truncated_normal(np.random.default_rng(1), np.full(200_000, 0.1), 0.45)
    assert x.min() >= 0.0 and x.max() <= 1.0
    a, b = (0.0 - 0.1) / 0.45, (1.0 - 0.1) / 0.45
    pdf = [math.exp(-z * z / 2) / math.sqrt(2 * math.pi) for z in (a, b)]
    cdf = [0.5 * (1 + math.erf(z / math.sqrt(2))) for z in (a, b)]
    mean = 0.1 + 0.45 * (pdf[0] - pdf[1]) / (cdf[1] - cdf[0])  # about 0.367
    assert abs(x.mean() - mean) < 0.003


def test_original_jain_index() -> None:
    assert original_jain_index(np.zeros(6), empty_value=0.5) == 0.5
    assert original_jain_index(np.array([1.0, 0, 0, 0, 0, 0])) == pytest.approx(1 / 6)
    assert original_jain_index(np.array([-2.0, 2.0])) == 0.0  # negative SP payoffs are accepted


# ---------------------------------------------------------------------------------------------- engine: lists
def test_fp_even_positions_resolved_odd_carried_over() -> None:
    g = AuctionGame(AuctionConfig.original_fp(), seed=0)
    # alpha = 1: always submits (threshold <= 1), d = floor(5 * 1) = 5; lowest price wins (equal durations)
    r = conserved(g, actions([1.0] * 6, [5.0, 6.0, 2.0, 7.0, 8.0, 9.0]))
    assert r.participated.all()
    assert r.winner[0] == 2  # position 2: resolved and activated
    assert r.payment[0, 2] == 2.0 * 5
    np.testing.assert_array_equal(r.payoff[0], [-6.0, -1.0, 2.0 * 5 - 1.0, -1.0, -6.0, -1.0])
    assert g.state.pending[0].tolist() == [False, True, False, True, False, True]
    assert r.free[0].tolist() == [True, False, False, False, True, False]
    # next step: list = [1, 3, 5] (carried, in order) + [0, 4] (new, seat order); lowest is seat 0 at position 3
    r = conserved(g, actions([1.0] * 6, [3.0, 0.0, 0.0, 0.0, 4.0, 0.0]))
    assert r.participated[0].tolist() == [True, False, False, False, True, False]
    assert r.winner[0] == -1  # winner at an odd position: no activation
    # positions 0, 2, 4 = seats 1, 5, 4 are resolved and lose
    np.testing.assert_array_equal(r.payoff[0], [-1.0, -6.0, -1.0, -1.0, -6.0, -6.0])
    assert g.state.pending[0].tolist() == [True, False, False, True, False, False]
    # the list is now [3, 0] (+ new bids of seats 1, 4, 5): seat 0 competes again at position 1
    created = g.state.pending_created[0]
    assert created[3] == 0 and created[0] == 1


def test_fp_duration_zero_occupies_nothing_and_earns_zero() -> None:
    g = AuctionGame(AuctionConfig.original_fp(n_bidders=1), seed=0)
    for _ in range(50):  # alpha = 0.1 submits with probability P(theta <= 0.1) > 0
        r = conserved(g, actions([0.1], [5.0]))
        if r.won[0, 0]:
            break
    assert r.won[0, 0] and r.payment[0, 0] == 0.0 and r.payoff[0, 0] == -1.0
    assert r.free[0, 0]


def test_release_at_t_plus_d_plus_one() -> None:
    g = AuctionGame(AuctionConfig.original_fp(n_bidders=1, initial_reserve=1000.0), seed=0)
    r = conserved(g, actions([1.0], [2.0]))  # d = 5
    assert r.won[0, 0]
    free = []
    for _ in range(6):
        r = conserved(g, actions([np.nan], [np.nan]) if not g.state.free[0, 0] else actions([0.0], [1.0]))
        free.append(bool(g.state.free[0, 0]))
    assert free == [False, False, False, False, True, True]  # decides again at t + 6 = t + d + 1


def test_sp_lone_bid_earns_zero_and_tie_bug_in_the_engine() -> None:
    r = conserved(AuctionGame(AuctionConfig.original_sp(n_bidders=1), seed=0), actions([1.0], [7.0]))
    assert r.won[0, 0] and r.payment[0, 0] == 0.0 and r.payoff[0, 0] == -1.0
    B = 4000
    g = AuctionGame(AuctionConfig.original_sp(n_bidders=3, initial_reserve=1000.0), n_games=B, seed=1)
    r = conserved(g, actions([1.0, 1.0, 1.0], [4.0, 4.0, 4.0], n_games=B))
    # three tied bids, two coin flips: keep/keep -> seat 0 (second 4); keep/take -> seat 2 (second 4);
    # take/keep -> position 1 (odd): no activation; take/take -> seat 2 with second unset -> P * d = 20
    freq = np.bincount(r.winner + 1, minlength=4) / B
    np.testing.assert_allclose(freq, [0.25, 0.25, 0.0, 0.5], atol=0.04)
    assert (r.payoff[r.winner == 0, 0] == -1.0).all()  # (4 - 4) * 5 - 1
    seat2 = r.payoff[r.winner == 2, 2]
    assert set(np.unique(seat2)) == {-1.0, (4.0 - 20.0) * 5 - 1.0}
    assert 0.4 < np.mean(seat2 < -1.0) < 0.6
    assert set(np.unique(r.payment[r.winner == 2, 2])) == {0.0, -80.0}  # SP records the payoff


def test_no_reserve_check_price_is_clipped() -> None:
    g = AuctionGame(AuctionConfig.original_fp(n_bidders=1, initial_reserve=3.0), seed=0)
    r = g.step(actions([1.0], [9.0]))
    assert r.price[0, 0] == 9.0  # the reserve does not cap the price
    r2 = AuctionGame(AuctionConfig.original_fp(n_bidders=1), seed=0).step(actions([1.0], [0.0]))
    assert r2.price[0, 0] == 0.1  # beta = 0 -> 0.01 * 10


# ---------------------------------------------------------------------------------------------- games, Jain
def test_game_ends_every_151_steps_and_counter_survives_bankruptcy() -> None:
    g = AuctionGame(AuctionConfig.original_fp(n_bidders=2), seed=0)
    ends, bankrupt_steps, g_values = [], [], []
    for t in range(1, 460):
        r = conserved(g, actions([0.0, 0.0], [1.0, 1.0]))  # alpha = 0 never submits: -1 per step
        if r.game_end[0]:
            ends.append(t)
        if r.bankrupt[0, 0]:
            bankrupt_steps.append(t)
            g_values.append(r.game_payoff[0, 0])
    assert ends == [150, 301, 452]  # G events at steps 150 + 151 k
    assert bankrupt_steps[:3] == [20, 40, 60]  # detected one step late: reserve 0 after 20 waits
    assert g_values[0] == -20.0  # G = savings - 20, no extra penalty
    assert g.state.reserve[0, 0] > 0


def test_game_payoff_g_at_regular_end() -> None:
    g = AuctionGame(AuctionConfig.original_fp(n_bidders=1, initial_reserve=1000.0), seed=0)
    for _ in range(150):
        r = g.step(actions([0.0], [1.0]))
    assert r.game_end[0] and r.game_payoff[0, 0] == -150.0
    for _ in range(151):
        r = g.step(actions([0.0], [1.0]))
    assert r.game_end[0] and r.game_payoff[0, 0] == -151.0
    assert g.state.reserve[0, 0] == 1000.0


def test_jain_window_is_stale_and_half_when_empty() -> None:
    cfg = AuctionConfig.original_fp(n_bidders=2, game_length=5, initial_reserve=1000.0)
    g = AuctionGame(cfg, seed=0)
    plan = {0: [1.0, 0.0], 1: [0.0, 1.0], 7: [0.0, 1.0]}
    jains = []
    for t in range(12):
        alpha = plan.get(t, [0.0, 0.0])
        a = actions(alpha, [2.0, 3.0])
        a[0, ~g.state.free[0], :] = np.nan
        r = conserved(g, a)
        if t in plan:
            assert r.won[0, int(np.argmax(alpha))]
        if r.game_end[0]:
            jains.append(r.jain[0])
    x0, x1 = 2.0 * 5, 3.0 * 5
    assert jains[0] == pytest.approx((x0 + x1) ** 2 / (2 * (x0**2 + x1**2)))
    # game 2: seat 1's step-1 payment is pruned at its win at step 7; seat 0's step-0 payment stays (stale)
    assert jains[1] == pytest.approx((x0 + x1) ** 2 / (2 * (x0**2 + x1**2)))
    assert jains[1] != 0.5
    g2 = AuctionGame(
        AuctionConfig.original_fp(n_bidders=2, game_length=3, extrinsic_signal="fairness"), seed=0
    )
    for _ in range(3):
        r = g2.step(actions([0.0, 0.0], [1.0, 1.0]))
    assert r.game_end[0] and r.jain[0] == 0.5 and (r.extrinsic == 0.5).all()


def test_stale_window_differs_from_a_pruned_one() -> None:
    cfg = AuctionConfig.original_fp(n_bidders=2, game_length=5, initial_reserve=1000.0)
    g = AuctionGame(cfg, seed=0)
    plan = {0: [1.0, 0.0], 1: [0.0, 1.0], 7: [0.0, 1.0], 13: [0.0, 1.0]}
    jains = []
    for t in range(18):
        a = actions(plan.get(t, [0.0, 0.0]), [2.0, 3.0 if t < 10 else 4.0])
        a[0, ~g.state.free[0], :] = np.nan
        r = g.step(a)
        if r.game_end[0]:
            jains.append(r.jain[0])
    # game 3 ends after step 17: seat 1 holds only its step-13 payment (4 * 5), seat 0 still its step-0 one
    x0, x1 = 10.0, 20.0
    assert jains[2] == pytest.approx((x0 + x1) ** 2 / (2 * (x0**2 + x1**2)))


# ---------------------------------------------------------------------------------------------- statistics (C10)
@pytest.mark.parametrize("preset", ["original_fp", "original_sp"])
def test_random_policy_resolution_statistics(preset: str) -> None:
    B, steps = 8, 400
    g = AuctionGame(getattr(AuctionConfig, preset)(), n_games=B, seed=11)
    rng = np.random.default_rng(0)
    late = total = resolving = no_activation = 0
    delays: list[int] = []
    for t in range(steps):
        pending, created = g.state.pending.copy(), g.state.pending_created.copy()
        a = np.zeros((B, 6, 3))
        a[..., 0] = rng.random((B, 6))
        a[..., 1] = 10.0 * rng.random((B, 6))
        r = conserved(g, a)
        after = g.state.pending
        on_time = r.participated & ~after
        delayed = pending & ~after
        total += int(on_time.sum() + delayed.sum())
        late += int(delayed.sum())
        delays += list(t - created[delayed])
        any_resolved = (on_time | delayed).any(axis=1)
        resolving += int(any_resolved.sum())
        no_activation += int((any_resolved & (r.winner < 0)).sum())
    # the original measured 52 % late and 41 % of resolving steps without activation
    assert 0.35 < late / total < 0.70
    assert 0.20 < no_activation / resolving < 0.60
    assert set(delays) <= {1, 2}
