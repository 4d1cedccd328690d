"""The few-games step's shortcuts (envs/game.py, ``_step_fast``): each one against the straightforward result.

The golden trajectories (tests/test_game_golden.py) pin the numbers; these tests name the cases the shortcuts
single out, so that a failure says which one broke: the bound score call of mechanisms.bind_score_into, the
winner gather written straight into the market memory when every game has a winner (and not when some game has
none), the clip in the actions' own layout with the price cap applied after it, the copied result dict, and the
one-game forms (checked against game 0 of two identical games, and on ties and steps without bids).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame
from sb3_draco.envs.mechanisms import (
    SCORING_RULES,
    bind_score_into,
    bind_score_of_price,
    register_scoring_rule,
    score_into,
)
from sb3_draco.envs.observation import FEATURE_INDEX, feature_scale

_PRICE = FEATURE_INDEX["last_price"]
_DURATION = FEATURE_INDEX["last_duration"]


def _bits(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x).tobytes()


@pytest.mark.parametrize("name", ["price", "duration_per_price"])
@pytest.mark.parametrize("forward", [True, False])
@pytest.mark.parametrize("min_price", [0.0, 0.1])
def test_bound_scores_equal_score_into_bit_for_bit(name: str, forward: bool, min_price: float) -> None:
    rng = np.random.default_rng(0)
    special = [min_price, 10.0] + ([-0.0, 0.0] if min_price == 0.0 else [min_price, 5.0])  # engine's range
    price = np.concatenate([special, min_price + 10 * rng.random(20)]).reshape(4, 6)
    duration = np.floor(rng.random((4, 6)) * 6)
    rule = SCORING_RULES[name]
    expected = np.empty_like(price)
    score_into(rule, forward, min_price)(price, duration, expected)
    out = np.full_like(price, 7.0)
    write = bind_score_into(rule, forward, min_price, price, duration, out)
    write()
    assert _bits(out) == _bits(expected)
    price *= 2.0  # the bound call reads its arrays when called
    score_into(rule, forward, min_price)(price, duration, expected)
    write()
    assert _bits(out) == _bits(expected)


@pytest.mark.parametrize("name", ["price", "duration_per_price"])
@pytest.mark.parametrize("forward", [True, False])
@pytest.mark.parametrize("min_price", [0.0, 0.1])
def test_scores_of_a_price_argument_equal_score_into_and_keep_nan(
    name: str, forward: bool, min_price: float
) -> None:
    rng = np.random.default_rng(1)
    price = (min_price + 10 * rng.random(24)).reshape(4, 6)
    price[1, 2] = price[3, 0] = np.nan  # not submitted: the one-game step scores its NaN price result
    duration = np.floor(1 + rng.random((4, 6)) * 5)
    rule = SCORING_RULES[name]
    expected = np.empty_like(price)
    with np.errstate(all="raise"):  # NaN prices raise no floating-point exception
        score_into(rule, forward, min_price)(price, duration, expected)
        out = np.full_like(price, 7.0)
        bind_score_of_price(rule, forward, min_price, duration)(price, out)
    assert _bits(out) == _bits(expected)
    assert np.isnan(out[1, 2]) and np.isnan(out[3, 0]) and np.isfinite(np.delete(out, [8, 18])).all()


def test_bound_scores_of_a_user_rule_call_it() -> None:
    name = "test_fast_paths_rule"
    register_scoring_rule(name, lambda p, d, forward: p * 3.0 - d, overwrite=True)
    try:
        price, duration, out = np.arange(6.0), np.ones(6), np.zeros(6)
        bind_score_into(SCORING_RULES[name], True, 0.0, price, duration, out)()
        np.testing.assert_array_equal(out, np.arange(6.0) * 3.0 - 1.0)
    finally:
        SCORING_RULES.pop(name, None)


def _obs(raw: object, scale: float) -> np.ndarray:
    """The observation of raw feature values: scaled in float64, then cast (as the engine does)."""
    return (np.asarray(raw, dtype=np.float64) * scale).astype(np.float32)


def _actions(alpha: list[list[float]], price: list[list[float]], duration: float = 2.0) -> np.ndarray:
    a = np.empty((len(alpha), len(alpha[0]), 3))
    a[..., 0], a[..., 1], a[..., 2] = alpha, price, duration
    return a


def test_market_memory_with_a_winner_in_every_game_and_in_some() -> None:
    cfg = AuctionConfig.paper_fp(n_bidders=2)
    scale = feature_scale(cfg)
    g = AuctionGame(cfg, n_games=2, seed=0)
    g.reset()
    # Every game has a winner (scores duration / price): the gather writes the winners' prices and durations
    # straight into the memory.
    r = g.step(_actions([[1, 1], [1, 1]], [[3.0, 4.0], [5.0, 2.0]], 1.0))
    assert r.winner.tolist() == [0, 1] and r.clearing_price.tolist() == [3.0, 2.0]
    obs = g.observe()
    np.testing.assert_array_equal(obs[:, :, _PRICE], _obs([[3.0, 3.0], [2.0, 2.0]], scale[_PRICE]))
    # Game 0 gets no bid (its winner is busy, the other seat backs off) and keeps its memory; game 1 records
    # its new winner (the winner of the first step is busy).
    r = g.step(_actions([[0.0, 0.0], [1, 1]], [[6.0, 6.0], [7.0, 8.0]], 1.0))
    assert r.winner.tolist() == [-1, 0] and r.backed_off[0].tolist() == [False, True]
    assert math.isnan(r.clearing_price[0]) and r.clearing_price[1] == 7.0
    obs = g.observe()
    np.testing.assert_array_equal(obs[:, :, _PRICE], _obs([[3.0, 3.0], [7.0, 7.0]], scale[_PRICE]))
    np.testing.assert_array_equal(obs[:, :, _DURATION], _obs(np.ones((2, 2)), scale[_DURATION]))


def test_clearing_price_survives_the_game_end_that_clears_the_memory() -> None:
    """The market memory holds the winner's price and is cleared at a game end in the same step: the result's
    clearing price is taken before."""
    cfg = AuctionConfig.paper_fp(n_bidders=2, game_length=1)
    g = AuctionGame(cfg, n_games=1, seed=0)
    g.reset()
    r = g.step(_actions([[1, 1]], [[3.0, 4.0]], 2.0))
    assert r.game_end.tolist() == [True]
    assert r.clearing_price.tolist() == [3.0] and r.payment[0].tolist() == [6.0, 0.0]
    np.testing.assert_array_equal(g.observe()[0, :, _PRICE], [0.0, 0.0])


def test_price_cap_after_the_clip_is_the_clip_with_the_capped_bound() -> None:
    """Prices are clipped to [min_price, min(max_price, reserve)], the durations to [1, max_duration]."""
    cfg = AuctionConfig.paper_fp(n_bidders=3, initial_reserve=4.0, max_price=10.0)
    g = AuctionGame(cfg, n_games=1, seed=0)
    g.reset()
    r = g.step(_actions([[1, 1, 1]], [[-3.0, 25.0, 3.5]], 9.7))
    np.testing.assert_array_equal(r.price, [[cfg.min_price, 4.0, 3.5]])
    assert g._dur.tolist() == [[5.0], [5.0], [5.0]]  # rounded and clipped (white-box: the engine's buffer)


def test_every_result_has_its_own_fields() -> None:
    """The result dict is a copy of the quiet step's template: results never share their dict, the template
    is never written (a quiet step after an eventful one has the quiet constants again)."""
    cfg = AuctionConfig.paper_fp(n_bidders=2, initial_reserve=5.5)  # the loser of the first bid goes bankrupt
    g = AuctionGame(cfg, n_games=1, seed=0)
    g.reset()
    busy = _actions([[0.0, 0.0]], [[1.0, 1.0]])  # nobody bids: the carrying cost only
    eventful = g.step(_actions([[1, 1]], [[1.0, 2.0]], 1.0))
    assert eventful.bankrupt.any()
    quiet = g.step(busy)
    assert not quiet.bankrupt.any() and not quiet.refill.any() and np.isnan(quiet.game_payoff).all()
    assert vars(eventful) is not vars(quiet)
    assert list(vars(quiet)) == list(STEP_RESULT_FIELDS)
    assert eventful.bankrupt.any()  # unchanged by the later step


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and _bits(a) == _bits(b)


@pytest.mark.parametrize(
    "make",
    [
        AuctionConfig.paper_fp,
        AuctionConfig.paper_sp,
        lambda: AuctionConfig.paper_fp(direction="forward", scoring="price", backoff_cost=0.5),
        lambda: AuctionConfig.paper_fp(carrying_cost=0.0, initial_reserve=9.0),  # elementwise products
        lambda: AuctionConfig.paper_sp(reserve_price=3.0),  # scores through the negated mask
    ],
)
def test_one_game_is_game_zero_of_two_identical_games(make: object) -> None:
    """One game takes its own shortcuts (the best row by argmax, the scores of the NaN price result, the cost
    terms and the winner's spread as matrix products, the winner index as a constant, the bankruptcy test by
    argmin); every result field, bit for bit, is that of game 0 of two games fed the same actions. Paper mode
    with continuous prices inside the bounds draws nothing (no ties), so the two engines stay comparable."""
    cfg = make()  # type: ignore[operator]
    one, two = AuctionGame(cfg, n_games=1, seed=3), AuctionGame(cfg, n_games=2, seed=3)
    one.reset(), two.reset()
    rng = np.random.default_rng(5)
    n, winners, bankrupt = cfg.n_bidders, 0, 0
    for _ in range(300):
        a = np.empty((1, n, 3))
        a[..., 0] = rng.random((1, n)) * 1.2 - 0.1
        a[..., 1] = 0.5 + rng.random((1, n)) * 9.0  # continuous, never clipped: no tied scores
        a[..., 2] = rng.integers(0, 7, (1, n))
        a[0, ~one.state.free[0]] = np.nan  # ignored rows may hold anything
        r1, r2 = one.step(a), two.step(np.concatenate([a, a]))
        for name in STEP_RESULT_FIELDS:
            assert _same_bits(getattr(r1, name), getattr(r2, name)[:1]), name
        winners += int(r1.winner[0] >= 0)
        bankrupt += int(r1.bankrupt.any())
    assert _same_bits(one.observe(), two.observe()[:1])
    assert 0 < winners < 300 and bankrupt > 0  # both branches of the winner and the bankruptcy test ran


def test_one_game_ties_and_no_bids_take_the_exact_path() -> None:
    """Two seats tied at the best score share the wins (uniform draw); without bids nobody wins."""
    cfg = AuctionConfig.paper_fp(n_bidders=3, initial_reserve=math.inf)
    wins = np.zeros(3, dtype=int)
    for seed in range(60):  # the first step of a game: every seat free, seats 0 and 1 tied at the best score
        g = AuctionGame(cfg, n_games=1, seed=seed)
        g.reset()
        r = g.step(_actions([[1.0, 1.0, 1.0]], [[2.0, 2.0, 9.0]], 1.0))
        assert r.winner[0] in (0, 1) and r.won[0].sum() == 1
        wins += r.won[0]
    assert wins[2] == 0 and min(wins[0], wins[1]) > 15
    for _ in range(3):  # until every seat is free
        g.step(_actions([[0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0]]))
    r = g.step(_actions([[0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0]]))  # everybody backs off
    assert r.winner.tolist() == [-1] and math.isnan(r.clearing_price[0]) and np.isnan(r.price).all()
    assert not r.won.any() and r.payment.tolist() == [[0.0, 0.0, 0.0]]
