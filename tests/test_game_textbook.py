"""Textbook mode: private values/costs drawn every step, quasi-linear payoffs, reserve price, optional costs."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame
from sb3_draco.envs.observation import FEATURE_INDEX


def actions(price, alpha=1.0, n_games: int = 1) -> np.ndarray:
    price = np.asarray(price, float)
    if price.ndim == 1:
        price = np.repeat(price[None], n_games, axis=0)
    out = np.zeros((*price.shape, 3))
    out[..., 0] = alpha
    out[..., 1] = price
    return out


def test_values_drawn_in_range_visible_in_obs_and_reported() -> None:
    cfg = AuctionConfig.textbook_fp(n_bidders=4, value_low=0.2, value_high=0.7)
    g = AuctionGame(cfg, n_games=50, seed=1)
    obs = g.reset()
    for _ in range(20):
        v = g.state.values.copy()
        assert ((v >= 0.2) & (v <= 0.7)).all()
        np.testing.assert_allclose(obs[..., FEATURE_INDEX["private_value"]], v / 0.7, rtol=1e-6)
        r = g.step(actions(np.full((50, 4), 0.3)))
        np.testing.assert_array_equal(r.values, v)  # the values in force this step
        assert not np.array_equal(g.state.values, v)  # fresh draw for the next decision
        obs = r.obs


def test_values_are_uniform() -> None:
    g = AuctionGame(AuctionConfig.textbook_sp(), n_games=2000, seed=2)
    v = g.state.values.ravel()
    assert abs(v.mean() - 0.5) < 0.01 and abs(v.var() - 1 / 12) < 0.005


@pytest.mark.parametrize(
    "preset", ["textbook_fp", "textbook_sp", "textbook_fp_reverse", "textbook_sp_reverse"]
)
def test_quasi_linear_payoffs(preset: str) -> None:
    cfg = getattr(AuctionConfig, preset)(n_bidders=3)
    g = AuctionGame(cfg, n_games=200, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        v = g.state.values.copy()
        bids = rng.random((200, 3))
        r = g.step(actions(bids))
        order = np.sort(bids, axis=1)
        if cfg.forward:
            best, second = order[:, -1], order[:, -2]
            expected_winner = bids.argmax(axis=1)
        else:
            best, second = order[:, 0], order[:, 1]
            expected_winner = bids.argmin(axis=1)
        np.testing.assert_array_equal(r.winner, expected_winner)
        clearing = best if cfg.mechanism == "first_price" else second
        np.testing.assert_allclose(r.clearing_price, clearing)
        rows = np.arange(200)
        vw = v[rows, expected_winner]
        expected = (vw - clearing) if cfg.forward else (clearing - vw)
        np.testing.assert_allclose(r.payoff[rows, expected_winner], expected)  # not multiplied by a duration
        np.testing.assert_allclose(r.payment[rows, expected_winner], clearing)
        losers = ~r.won
        assert (r.payoff[losers] == 0.0).all()  # no carrying/joining cost in the presets
        assert r.free.all()  # fixed_duration 0: no occupancy


def test_forward_reserve_price() -> None:
    cfg = AuctionConfig.textbook_sp(n_bidders=3, reserve_price=0.4)
    g = AuctionGame(cfg, seed=0)
    r = g.step(actions([0.9, 0.3, 0.2]))  # only one bid above the reserve: pays the reserve
    assert r.winner[0] == 0 and r.clearing_price[0] == 0.4
    r = g.step(actions([0.9, 0.5, 0.2]))  # second price above the reserve
    assert r.clearing_price[0] == 0.5
    r = g.step(actions([0.35, 0.3, 0.2]))  # nobody meets the reserve: no sale
    assert r.winner[0] == -1 and np.isnan(r.clearing_price[0])
    fp = AuctionGame(AuctionConfig.textbook_fp(n_bidders=2, reserve_price=0.4), seed=0)
    r = fp.step(actions([0.39, 0.1]))
    assert r.winner[0] == -1


def test_reverse_reserve_price_is_the_maximum_acceptable_ask() -> None:
    cfg = AuctionConfig.textbook_sp_reverse(n_bidders=3, reserve_price=0.6)
    g = AuctionGame(cfg, seed=0)
    r = g.step(actions([0.7, 0.3, 0.65]))
    assert r.winner[0] == 1 and r.clearing_price[0] == 0.6  # alone below the reserve: paid the reserve
    r = g.step(actions([0.5, 0.3, 0.65]))
    assert r.clearing_price[0] == 0.5
    alone = AuctionGame(AuctionConfig.textbook_sp_reverse(n_bidders=2), seed=0)
    r = alone.step(actions([0.3, 0.2], alpha=np.array([[1.0, 1.0]])))
    assert r.clearing_price[0] == 0.3
    solo = AuctionGame(AuctionConfig.textbook_sp_reverse(n_bidders=1), seed=0)
    assert solo.step(actions([0.3])).clearing_price[0] == 1.0  # alone, no reserve price: max_price


def test_optional_entry_and_joining_costs() -> None:
    cfg = AuctionConfig.textbook_fp(n_bidders=3, entry_cost=0.05, joining_cost=0.1)
    g = AuctionGame(cfg, seed=4)
    v = g.state.values.copy()
    r = g.step(actions([0.5, 0.4, 0.3]))
    np.testing.assert_allclose(r.payoff[0], [v[0, 0] - 0.5 - 0.05, -0.15, -0.15])


def test_backoff_in_textbook_mode() -> None:
    cfg = AuctionConfig.textbook_sp(n_bidders=2, backoff_threshold=0.5, max_backoff_duration=1)
    g = AuctionGame(cfg, seed=0)
    r = g.step(actions([0.9, 0.8], alpha=np.array([[0.2, 0.9]])))
    assert r.backed_off[0].tolist() == [True, False] and r.winner[0] == 1
    assert r.free.all()  # a backoff of max_backoff_duration = 1 step


# ---------------------------------------------------------------------------------------------- ActionMap
def test_action_map_shading_forward_puts_the_equilibria_inside() -> None:
    from sb3_draco.envs.actions import ActionMap

    amap = ActionMap(AuctionConfig.textbook_fp(), action_mode="shading")
    assert amap.components == ("price",) and amap.shading_max == 1.5
    v = np.array([0.3, 0.9])
    e = amap.to_engine(np.array([[5 / 9], [5 / 9]]), v)
    np.testing.assert_allclose(e[:, 1], 5 / 6 * v)  # BNE (n-1)/n v at a = 5/9
    np.testing.assert_array_equal(e[:, 0], 1.0)  # no backoff component: always participate
    np.testing.assert_allclose(amap.from_engine(e, v), [[5 / 9], [5 / 9]])


def test_action_map_reverse_shading_forms() -> None:
    from sb3_draco.envs.actions import ActionMap

    cfg = AuctionConfig.textbook_fp_reverse()
    cost = np.array([0.1, 0.5, 0.9])
    bne = (1 + 5 * cost) / 6
    amap = ActionMap(cfg, action_mode="shading")
    assert amap.shading_max == 2.0
    a = amap.from_engine(np.stack([np.ones(3), bne, np.zeros(3)], axis=1), cost)[:, 0]
    assert a[0] > 1.0 and (a[1:] > 0).all() and (a[1:] < 1).all()  # cost form: not interior for c < 1/7
    mirror = ActionMap(cfg, action_mode="shading", reverse_shading="mirror")
    a = mirror.from_engine(np.stack([np.ones(3), bne, np.zeros(3)], axis=1), cost)[:, 0]
    np.testing.assert_allclose(a, 5 / 9)  # mirror form: the BNE is a = 5/9 for every cost
    np.testing.assert_allclose(mirror.to_engine(a[:, None], cost)[:, 1], bne)


def test_action_map_absolute_and_components() -> None:
    from sb3_draco.envs.actions import ActionMap

    paper = ActionMap(AuctionConfig.paper_fp())
    assert paper.components == ("alpha", "price", "duration")
    assert paper.action_space.shape == (3,) and paper.action_space.dtype == np.float32
    e = paper.to_engine(np.array([[0.3, 0.0, 0.0], [1.0, 1.0, 1.0], [0.5, 0.5, 0.6]]))
    np.testing.assert_allclose(e, [[0.3, 0.1, 1.0], [1.0, 10.0, 5.0], [0.5, 5.05, 3.0]])
    np.testing.assert_allclose(paper.from_engine(e)[:2], [[0.3, 0.0, 0.0], [1.0, 1.0, 1.0]])
    assert ActionMap(AuctionConfig.paper_sp()).components == ("alpha", "price")
    assert ActionMap(AuctionConfig.original_fp()).components == ("alpha", "price")
    assert ActionMap(AuctionConfig.textbook_sp(), backoff=True).components == ("alpha", "price")
