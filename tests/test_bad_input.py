"""Every invalid input gets a clear error naming the argument, the value and the allowed range.

Each test (or parametrized row) here is one row of the bad-input table in docs/rules.md.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame
from sb3_draco.envs.mechanisms import SCORING_RULES, register_scoring_rule

nan, inf = math.nan, math.inf

# (field, invalid value, fragment of the allowed range in the message)
CONFIG_ROWS = [
    ("n_bidders", 0, ">= 1"),
    ("n_bidders", -3, ">= 1"),
    ("n_bidders", 2.5, "integer"),
    ("n_bidders", "6", "integer"),
    ("n_bidders", True, "integer"),
    ("n_bidders", None, "integer"),
    ("mechanism", "third_price", "first_price"),
    ("mechanism", 1, "first_price"),
    ("direction", "up", "reverse"),
    ("mode", "arcade", "textbook"),
    ("rules", "authors", "original"),
    ("initial_reserve", 0.0, "in (0, 1e+12]"),
    ("initial_reserve", -5.0, "in (0, 1e+12]"),
    ("initial_reserve", nan, "in (0, 1e+12]"),
    ("initial_reserve", -inf, "in (0, 1e+12]"),
    ("initial_reserve", "20", "in (0, 1e+12]"),
    ("carrying_cost", -1.0, "in [0, 1e+12]"),
    ("carrying_cost", nan, "in [0, 1e+12]"),
    ("carrying_cost", inf, "in [0, 1e+12]"),
    ("joining_cost", -0.5, "in [0, 1e+12]"),
    ("joining_cost", inf, "in [0, 1e+12]"),
    ("entry_cost", -0.1, "in [0, 1e+12]"),
    ("backoff_cost", nan, "in [0, 1e+12]"),
    ("bankruptcy_penalty", -10.0, "in [0, 1e+12]"),
    ("min_price", -0.1, "in [0, 1e+12]"),
    ("min_price", inf, "in [0, 1e+12]"),
    ("max_price", -1.0, "in (0, 1e+12]"),
    ("max_price", 0.0, "in (0, 1e+12]"),
    ("max_price", nan, "in (0, 1e+12]"),
    ("max_price", inf, "in (0, 1e+12]"),
    ("max_price", 0.05, "> min_price"),
    ("max_price", 1e308, "in (0, 1e+12]"),
    ("initial_reserve", 1e13, "in (0, 1e+12] (or math.inf)"),
    ("joining_cost", 2e12, "in [0, 1e+12]"),
    ("value_high", 1e300, "in (0, 1e+12]"),
    ("max_duration", 0, ">= 1"),
    ("max_duration", 1.5, "integer"),
    ("duration_rule", "random", "action"),
    ("fixed_duration", -1, ">= 0"),
    ("game_length", 0, ">= 1"),
    ("backoff_threshold", -0.1, "[0, 1]"),
    ("backoff_threshold", 1.5, "[0, 1]"),
    ("backoff_threshold", nan, "[0, 1]"),
    ("backoff_threshold", "0.1", "[0, 1]"),
    ("backoff_threshold", (0.1, 0.2), "n_bidders=6"),
    ("backoff_threshold", (0.1, 0.2, 0.3, 0.4, 0.5, 2.0), "[0, 1]"),
    ("max_backoff_duration", 0, ">= 1"),
    ("extrinsic_signal", "money", "fairness"),
    ("scoring", "lowest", "duration_per_price"),
    ("value_distribution", "normal", "uniform"),
    ("value_low", -1.0, "in [0, 1e+12]"),
    ("value_low", nan, "in [0, 1e+12]"),
    ("value_high", 0.0, "in (0, 1e+12]"),
    ("value_high", inf, "in (0, 1e+12]"),
    ("reserve_price", 0.01, "[min_price=0.1, max_price=10]"),
    ("reserve_price", 11.0, "[min_price=0.1, max_price=10]"),
    ("reserve_price", nan, "[min_price=0.1, max_price=10]"),
    ("jain_empty_value", -0.1, "[0, 1]"),
    ("jain_empty_value", 1.5, "[0, 1]"),
    ("jain_empty_value", nan, "[0, 1]"),
]


def test_every_field_has_an_invalid_row() -> None:
    assert {row[0] for row in CONFIG_ROWS} == set(AuctionConfig.field_names())


@pytest.mark.parametrize(("field", "value", "allowed"), CONFIG_ROWS)
def test_invalid_config_value(field: str, value, allowed: str) -> None:
    with pytest.raises(ValueError) as info:
        AuctionConfig(**{field: value})
    msg = str(info.value)
    assert f"AuctionConfig.{field}=" in msg
    if isinstance(value, tuple):
        assert str(value[-1]) in msg or repr(value) in msg
    else:
        assert repr(value) in msg or (isinstance(value, int) and repr(float(value)) in msg), msg
    assert allowed in msg, msg


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"rules": "original", "mode": "textbook"}, "rules"),
        ({"rules": "original", "direction": "forward"}, "rules"),
        ({"rules": "original", "duration_rule": "fixed"}, "duration_rule"),
        ({"rules": "original", "scoring": "price"}, "scoring"),
        ({"value_low": 2.0, "value_high": 1.0}, "value_high"),
        ({"min_price": 5.0, "max_price": 4.0}, "max_price"),
        ({"scoring": "duration_per_price", "duration_rule": "fixed", "fixed_duration": 0}, "fixed_duration"),
    ],
)
def test_invalid_combinations(changes: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"AuctionConfig.{field}="):
        AuctionConfig(**changes)


def test_second_price_needs_a_critical_price() -> None:
    register_scoring_rule("test_no_inverse", lambda p, d, fwd: p, overwrite=True)
    try:
        with pytest.raises(ValueError, match="critical_price"):
            AuctionConfig(mechanism="second_price", scoring="test_no_inverse")
        AuctionConfig(mechanism="first_price", scoring="test_no_inverse")  # fine with first price
    finally:
        SCORING_RULES.pop("test_no_inverse")


def test_config_io_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown key"):
        AuctionConfig.from_dict({"n_bidder": 6})
    with pytest.raises(ValueError, match="expects a dict"):
        AuctionConfig.from_dict([("n_bidders", 6)])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="suffix"):
        AuctionConfig.load(tmp_path / "x.toml")
    with pytest.raises(ValueError, match="unknown field"):
        AuctionConfig().replace(colour="red")


def test_register_scoring_rule_errors() -> None:
    with pytest.raises(ValueError, match="default"):
        register_scoring_rule("default", lambda p, d, f: p)
    with pytest.raises(ValueError, match="already registered"):
        register_scoring_rule("price", lambda p, d, f: p)
    with pytest.raises(TypeError, match="callable"):
        register_scoring_rule("x", 3)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- engine
@pytest.mark.parametrize(
    ("kwargs", "exc", "fragment"),
    [
        ({"config": "paper"}, TypeError, "config="),
        ({"n_games": 0}, ValueError, "n_games=0"),
        ({"n_games": 1.5}, ValueError, "n_games=1.5"),
        ({"n_games": True}, ValueError, "n_games=True"),
        ({"seed": -1}, ValueError, "seed=-1"),
        ({"seed": "a"}, ValueError, "seed='a'"),
    ],
)
def test_invalid_engine_arguments(kwargs: dict, exc: type, fragment: str) -> None:
    with pytest.raises(exc, match=re.escape(fragment)):
        AuctionGame(**kwargs)


@pytest.mark.parametrize("shape", [(2, 6, 2), (6, 3), (2, 7, 3), (1, 6, 3), (2, 6, 3, 1)])
def test_wrong_action_shape(shape) -> None:
    g = AuctionGame(n_games=2)
    with pytest.raises(ValueError, match=re.escape(f"actions.shape={shape}")) as info:
        g.step(np.zeros(shape))
    assert "(2, 6, 3)" in str(info.value)


@pytest.mark.parametrize(
    "bad", [np.full((1, 6, 3), "a"), np.zeros((1, 6, 3), dtype=complex), [[["x"] * 3] * 6], object()]
)
def test_wrong_action_type(bad) -> None:
    with pytest.raises(TypeError, match="actions"):
        AuctionGame().step(bad)


def test_integer_and_list_actions_are_accepted() -> None:
    r = AuctionGame(AuctionConfig(n_bidders=2)).step([[[1, 3, 2], [1, 4, 2]]])
    assert r.winner[0] == 0  # duration / price: 2/3 beats 2/4
    assert r.won[0].tolist() == [True, False]


@pytest.mark.parametrize("value", [nan, inf, -inf])
@pytest.mark.parametrize("column", [0, 1, 2])
def test_non_finite_action_of_a_free_seat(value: float, column: int) -> None:
    g = AuctionGame(n_games=3)
    a = np.ones((3, 6, 3))
    a[2, 4, column] = value
    with pytest.raises(ValueError) as info:
        g.step(a)
    msg = str(info.value)
    assert f"actions[2, 4, {column}]" in msg and "seat 4" in msg and "game 2" in msg
    assert ("alpha", "price", "duration")[column] in msg


@pytest.mark.parametrize(
    "make", [AuctionConfig.paper_fp, AuctionConfig.textbook_sp, AuctionConfig.original_fp], ids=str
)
def test_a_failed_step_leaves_the_games_untouched(make: object) -> None:
    """A rejected step changes nothing: state, observation, clock, random stream; the next step is the step
    that would have come without the failed one."""
    cfg = make()  # type: ignore[operator]
    n = cfg.n_bidders
    rng = np.random.default_rng(0)

    def actions() -> np.ndarray:
        a = np.empty((3, n, 3))
        a[..., 0], a[..., 1], a[..., 2] = rng.random((3, n)), 0.1 + rng.random((3, n)), 2.0
        return a

    plays = [actions() for _ in range(8)]
    clean, failing = AuctionGame(cfg, n_games=3, seed=5), AuctionGame(cfg, n_games=3, seed=5)
    for t, a in enumerate(plays):
        if t in (2, 5):
            free = np.argwhere(failing.state.free[:2])[0]  # a free seat of an active game
            bad = a.copy()
            bad[free[0], free[1], 1] = np.nan
            before = {f: np.array(getattr(failing.state, f)) for f in ("reserve", "free", "values", "clock")}
            obs, rng_state = failing.observe(), failing.rng.bit_generator.state
            with pytest.raises(ValueError, match="must be finite"):
                failing.step(bad, active=np.array([True, True, t == 2]))
            for f, x in before.items():
                np.testing.assert_array_equal(getattr(failing.state, f), x)
            np.testing.assert_array_equal(failing.observe(), obs)
            assert failing.rng.bit_generator.state == rng_state
        r_clean, r_failing = clean.step(a), failing.step(a)
        np.testing.assert_array_equal(r_clean.payoff, r_failing.payoff)
        np.testing.assert_array_equal(r_clean.obs, r_failing.obs)


def test_non_finite_action_of_a_seat_that_is_not_free_is_ignored() -> None:
    g = AuctionGame(AuctionConfig(n_bidders=2))
    g.step(np.array([[[1.0, 2.0, 3.0], [0.0, 9.0, 1.0]]]))  # seat 0 wins (occupied), seat 1 backs off
    r = g.step(np.full((1, 2, 3), np.nan))
    assert not r.participated.any()


def test_unread_duration_column_may_be_nan() -> None:
    g = AuctionGame(AuctionConfig.paper_sp(n_bidders=2))
    a = np.array([[[1.0, 2.0, np.nan], [1.0, 3.0, np.inf]]])
    assert g.step(a).winner[0] == 1


def test_out_of_range_engine_actions_are_clipped() -> None:
    g = AuctionGame(AuctionConfig(n_bidders=2))
    r = g.step(np.array([[[7.0, -3.0, 99.0], [-2.0, 50.0, -5.0]]]))
    assert r.participated[0].tolist() == [True, False]  # alpha 7 -> 1; alpha -2 -> 0 (backs off)
    assert r.price[0, 0] == 0.1  # min_price
    assert g.state.occupied_left[0, 0] == 5  # max_duration
    assert g.state.backoff_left[0, 1] == 4  # alpha clipped to 0: the longest backoff


# ---------------------------------------------------------------------------------------------- ActionMap
def test_shading_in_paper_mode() -> None:
    with pytest.raises(ValueError, match=r"shading.*textbook"):
        ActionMap(AuctionConfig.paper_fp(), action_mode="shading")


@pytest.mark.parametrize(
    ("kwargs", "exc", "fragment"),
    [
        ({"action_mode": "relative"}, ValueError, "action_mode='relative'"),
        ({"reverse_shading": "inverse"}, ValueError, "reverse_shading='inverse'"),
        ({"shading_max": 0.0}, ValueError, "shading_max=0.0"),
        ({"shading_max": -1.0}, ValueError, "shading_max=-1.0"),
        ({"shading_max": nan}, ValueError, "shading_max=nan"),
        ({"shading_max": "2"}, ValueError, "shading_max='2'"),
        ({"backoff": "yes"}, TypeError, "backoff='yes'"),
    ],
)
def test_invalid_action_map_arguments(kwargs: dict, exc: type, fragment: str) -> None:
    with pytest.raises(exc, match=re.escape(fragment)):
        ActionMap(AuctionConfig.textbook_fp(), **kwargs)


def test_action_map_needs_a_config() -> None:
    with pytest.raises(TypeError, match="config"):
        ActionMap("textbook")  # type: ignore[arg-type]


@pytest.mark.parametrize("value", [nan, inf, -inf])
def test_clip_rejects_non_finite(value: float) -> None:
    amap = ActionMap(AuctionConfig.paper_fp())
    with pytest.raises(ValueError, match=r"action\[1, 2\] \(duration\)"):
        amap.clip(np.array([[0.5, 0.5, 0.5], [0.5, 0.5, value]]))


def test_clip_clips_to_the_box_and_counts() -> None:
    amap = ActionMap(AuctionConfig.paper_fp())
    clipped, n = amap.clip(np.array([[1.5, -0.2, 0.5], [0.1, 0.2, 0.3]]))
    np.testing.assert_array_equal(clipped, [[1.0, 0.0, 0.5], [0.1, 0.2, 0.3]])
    assert n == 2
    single, n1 = amap.clip(np.array([0.5, 2.0, 0.5], dtype=np.float32))
    assert single.shape == (3,) and n1 == 1
    assert amap.action_space.contains(single.astype(np.float32))


@pytest.mark.parametrize("shape", [(2, 2), (4,), (2, 3, 1)])
def test_action_map_wrong_shape(shape) -> None:
    with pytest.raises(ValueError, match="expected"):
        ActionMap(AuctionConfig.paper_fp()).to_engine(np.zeros(shape))


def test_shading_needs_finite_values_of_the_right_shape() -> None:
    amap = ActionMap(AuctionConfig.textbook_fp(), action_mode="shading")
    with pytest.raises(ValueError, match="values=None"):
        amap.to_engine(np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"values.shape"):
        amap.to_engine(np.zeros((2, 1)), np.zeros(3))
    with pytest.raises(ValueError, match="NaN/inf"):
        amap.to_engine(np.zeros((2, 1)), np.array([0.5, np.nan]))
    with pytest.raises(ValueError, match="finite"):
        amap.to_engine(np.array([[np.nan]]), np.array([0.5]))
