"""AuctionConfig: presets, derived quantities, copies and YAML/JSON round trips (invalid values: test_bad_input)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig

PRESETS = [
    "paper_fp",
    "paper_sp",
    "textbook_fp",
    "textbook_sp",
    "textbook_fp_reverse",
    "textbook_sp_reverse",
    "original_fp",
    "original_sp",
]


def test_defaults_are_the_paper_fp_game() -> None:
    cfg = AuctionConfig()
    assert cfg == AuctionConfig.paper_fp()
    assert (cfg.n_bidders, cfg.mechanism, cfg.direction, cfg.mode, cfg.rules) == (
        6,
        "first_price",
        "reverse",
        "paper",
        "paper",
    )
    assert (cfg.initial_reserve, cfg.carrying_cost, cfg.joining_cost) == (20.0, 1.0, 5.0)
    assert (cfg.min_price, cfg.max_price, cfg.max_duration, cfg.duration_rule) == (0.1, 10.0, 5, "action")
    assert (cfg.game_length, cfg.backoff_threshold, cfg.bankruptcy_penalty) == (150, 0.1, 10.0)
    assert cfg.scoring_rule_name == "duration_per_price"
    assert cfg.payoff_scale == 50.0


@pytest.mark.parametrize("name", PRESETS)
def test_presets_are_valid_and_consistent(name: str) -> None:
    cfg = getattr(AuctionConfig, name)()
    assert cfg.replace() == cfg
    if name.startswith("textbook"):
        assert cfg.textbook and math.isinf(cfg.initial_reserve)
        assert cfg.carrying_cost == cfg.joining_cost == cfg.entry_cost == 0.0
        assert cfg.fixed_duration == 0 and cfg.duration_rule == "fixed"
        assert cfg.backoff_threshold == 0.0
        assert cfg.forward == (not name.endswith("reverse"))
        assert cfg.scoring_rule_name == "price"
        assert cfg.payoff_scale == cfg.value_high
    if name.startswith("original"):
        assert cfg.rules == "original" and cfg.jain_empty_value == 0.5 and cfg.bankruptcy_penalty == 0.0
    if name.endswith("sp") or name == "paper_sp":
        assert cfg.mechanism == "second_price"


def test_textbook_presets_take_n_bidders_and_changes() -> None:
    cfg = AuctionConfig.textbook_fp(n_bidders=3, reserve_price=0.2)
    assert cfg.n_bidders == 3 and cfg.reserve_price == 0.2
    assert AuctionConfig.paper_sp(n_bidders=2).n_bidders == 2


def test_thresholds_property() -> None:
    np.testing.assert_array_equal(AuctionConfig().thresholds, np.full(6, 0.1))
    cfg = AuctionConfig(n_bidders=3, backoff_threshold=[0.0, 0.5, 1.0])
    assert cfg.backoff_threshold == (0.0, 0.5, 1.0)
    np.testing.assert_array_equal(cfg.thresholds, [0.0, 0.5, 1.0])
    hash(cfg)  # lists are stored as tuples: the frozen config stays hashable


def test_integral_floats_are_accepted_for_int_fields() -> None:
    cfg = AuctionConfig(n_bidders=4.0, game_length=np.int64(7))  # type: ignore[arg-type]
    assert cfg.n_bidders == 4 and isinstance(cfg.n_bidders, int)
    assert cfg.game_length == 7 and isinstance(cfg.game_length, int)


def test_replace_revalidates() -> None:
    cfg = AuctionConfig()
    assert cfg.replace(n_bidders=3).n_bidders == 3
    with pytest.raises(ValueError, match="n_bidders"):
        cfg.replace(n_bidders=0)
    with pytest.raises(ValueError, match="unknown field"):
        cfg.replace(nbidders=3)


def test_payoff_scale() -> None:
    assert AuctionConfig.paper_sp().payoff_scale == 50.0
    assert AuctionConfig(duration_rule="fixed", fixed_duration=0).payoff_scale == 10.0
    assert AuctionConfig.textbook_sp(value_high=2.0).payoff_scale == 2.0


@pytest.mark.parametrize("name", PRESETS)
def test_dict_round_trip(name: str) -> None:
    cfg = getattr(AuctionConfig, name)()
    assert AuctionConfig.from_dict(cfg.to_dict()) == cfg


def test_from_dict_rejects_unknown_keys_and_lists_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="unknown key") as info:
        AuctionConfig.from_dict({"n_bidders": 3, "budget": 5})
    assert "budget" in str(info.value) and "initial_reserve" in str(info.value)


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".json"])
@pytest.mark.parametrize("name", ["textbook_sp", "paper_fp", "original_sp"])
def test_file_round_trip_keeps_inf(tmp_path, suffix: str, name: str) -> None:
    cfg = getattr(AuctionConfig, name)(backoff_threshold=0.0)
    cfg = cfg.replace(backoff_threshold=tuple([0.25] * cfg.n_bidders))
    path = tmp_path / f"cfg{suffix}"
    cfg.save(path)
    back = AuctionConfig.load(path)
    assert back == cfg
    if name == "textbook_sp":
        assert math.isinf(back.initial_reserve)
    if suffix == ".json":
        assert "Infinity" not in path.read_text()  # strict JSON


def test_file_with_bad_suffix_or_content(tmp_path) -> None:
    with pytest.raises(ValueError, match="suffix"):
        AuctionConfig().save(tmp_path / "cfg.txt")
    bad = tmp_path / "list.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="mapping"):
        AuctionConfig.load(bad)
    unknown = tmp_path / "unknown.json"
    unknown.write_text('{"n_bidders": 3, "colour": "red"}')
    with pytest.raises(ValueError, match="colour"):
        AuctionConfig.load(unknown)


@pytest.mark.parametrize(
    "field",
    ["max_price", "min_price", "initial_reserve", "carrying_cost", "joining_cost", "bankruptcy_penalty"],
)
def test_money_fields_are_bounded(field: str) -> None:
    from sb3_draco.envs.config import MAX_MONEY

    with pytest.raises(ValueError, match=rf"AuctionConfig\.{field}=1e\+308 is invalid: must be .*1e\+12"):
        AuctionConfig(**{field: 1e308})
    big = AuctionConfig(max_price=MAX_MONEY, initial_reserve=float("inf"), joining_cost=MAX_MONEY)
    assert big.max_price == MAX_MONEY and big.initial_reserve == float("inf")


def test_a_game_at_the_money_bounds_pays_finite_amounts() -> None:
    import gymnasium as gym
    import numpy as np

    from sb3_draco.envs import BidderEnv
    from sb3_draco.envs.config import MAX_MONEY

    config = AuctionConfig(
        max_price=MAX_MONEY,
        initial_reserve=float("inf"),
        joining_cost=MAX_MONEY,
        carrying_cost=MAX_MONEY,
        entry_cost=MAX_MONEY,
        game_length=50,
    )
    env = BidderEnv(config, seed=0)
    env.reset(seed=0)
    with np.errstate(all="raise"):  # an overflow would raise here
        for t in range(config.game_length):
            action = np.ones(env.action_space.shape, dtype=np.float32) * (t % 2)
            _, reward, terminated, truncated, info = env.step(action)
            assert np.isfinite(reward)
            if terminated or truncated:
                assert np.isfinite(info["game_payoff"])
                break
    assert isinstance(env, gym.Env)
