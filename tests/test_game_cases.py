"""Cases of the step that a batch size or an event could single out: the market memory with a winner in every
game and in some, the clearing price of a step that ends the game, the price cap, one game against two, ties
and steps without bids. The golden trajectories (tests/test_game_golden.py) pin the numbers; these tests say
which case broke."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame
from sb3_draco.envs.observation import FEATURE_INDEX, feature_scale

_PRICE = FEATURE_INDEX["last_price"]
_DURATION = FEATURE_INDEX["last_duration"]


def _bits(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x).tobytes()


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
    assert r.winner[0] == 0 and r.payment[0, 0] == cfg.min_price * 5.0  # duration 9.7 -> 5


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
    """Every result field of one game, bit for bit, is that of game 0 of two games fed the same actions. Paper
    mode with continuous prices inside the bounds draws nothing (no ties), so the two engines stay comparable."""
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


def test_one_game_ties_and_no_bids() -> None:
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


@pytest.mark.parametrize("mechanism", ["first_price", "second_price"])
def test_a_python_scoring_rule_plays_the_game_of_the_compiled_rule_it_copies(mechanism: str) -> None:
    """The slower path of a Python rule (scored outside the compiled step, critical prices too) gives the numbers
    of the compiled rule with the same formulas, ties and their random keys included."""
    from sb3_draco.envs.mechanisms import SCORING_RULES, register_scoring_rule

    register_scoring_rule(
        "test_copy_of_price",
        lambda p, d, forward: p if forward else -p,
        lambda s, d, forward: s if forward else -s,
        overwrite=True,
    )
    try:
        configs = [
            AuctionConfig(
                n_bidders=4,
                mechanism=mechanism,
                direction="forward",
                reserve_price=2.0,
                game_length=17,
                scoring=rule,
            )
            for rule in ("price", "test_copy_of_price")
        ]
        compiled, python = (AuctionGame(cfg, n_games=5, seed=1) for cfg in configs)
        rng = np.random.default_rng(2)
        for t in range(80):
            a = np.empty((5, 4, 3))
            a[..., 0], a[..., 1], a[..., 2] = rng.random((5, 4)), np.round(rng.random((5, 4)) * 8.0), 2.0
            mask = rng.random(5) < 0.8 if t % 3 else None
            r1, r2 = compiled.step(a, active=mask), python.step(a, active=mask)
            for name in STEP_RESULT_FIELDS:
                np.testing.assert_array_equal(getattr(r1, name), getattr(r2, name), err_msg=f"{t} {name}")
        assert compiled.rng.bit_generator.state == python.rng.bit_generator.state
    finally:
        SCORING_RULES.pop("test_copy_of_price", None)
