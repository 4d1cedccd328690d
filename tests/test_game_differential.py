"""The compiled engine against the former numpy engine (``envs/legacy_game.py``) over random configurations,
batch sizes and masks: the same numbers in every result field, state field and random stream, up to the sign of
zeros (the former engine's signs of zeros depended on the batch size); the largest difference is printed."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame
from sb3_draco.envs.legacy_game import AuctionGame as LegacyGame
from test_game_golden import STATE_FIELDS, random_actions

LARGEST = [0.0]


@st.composite
def configs(draw: st.DrawFn) -> AuctionConfig:
    rules = draw(st.sampled_from(["paper", "paper", "textbook", "original"]))
    n = draw(st.integers(1, 6))
    changes: dict[str, object] = {
        "n_bidders": n,
        "game_length": draw(st.integers(3, 40)),
        "carrying_cost": draw(st.sampled_from([0.0, 0.5, 1.0])),
        "joining_cost": draw(st.sampled_from([0.0, 2.0, 5.0])),
        "entry_cost": draw(st.sampled_from([0.0, 0.3])),
        "backoff_cost": draw(st.sampled_from([0.0, 0.5])),
        "extrinsic_signal": draw(st.sampled_from(["payoff", "fairness"])),
    }
    if rules == "original":
        mechanism = draw(st.sampled_from(["first_price", "second_price"]))
        preset = AuctionConfig.original_fp if mechanism == "first_price" else AuctionConfig.original_sp
        changes["initial_reserve"] = draw(st.sampled_from([20.0, 8.0, math.inf]))
        return preset(**changes)
    changes["mechanism"] = draw(st.sampled_from(["first_price", "second_price"]))
    changes["direction"] = draw(st.sampled_from(["forward", "reverse"]))
    changes["backoff_threshold"] = draw(st.sampled_from([0.0, 0.1, 0.4]))
    changes["max_backoff_duration"] = draw(st.integers(1, 5))
    changes["bankruptcy_penalty"] = draw(st.sampled_from([0.0, 10.0]))
    if draw(st.booleans()):
        changes["reserve_price"] = draw(st.sampled_from([0.3, 3.0]))
    if rules == "textbook":
        changes["mode"] = "textbook"
        changes["initial_reserve"] = draw(st.sampled_from([math.inf, 5.0]))
        changes.update(duration_rule="fixed", fixed_duration=draw(st.sampled_from([0, 2])), max_price=1.0)
        changes["min_price"] = draw(st.sampled_from([0.0, 0.1]))
        changes["reserve_price"] = None
        return AuctionConfig(**changes)
    changes["initial_reserve"] = draw(st.sampled_from([20.0, 9.0, math.inf]))
    changes["duration_rule"] = draw(st.sampled_from(["action", "fixed"]))
    changes["scoring"] = draw(st.sampled_from(["default", "price", "duration_per_price"]))
    return AuctionConfig(**changes)


def _same(x: np.ndarray, y: np.ndarray, what: str) -> None:
    assert x.dtype == y.dtype and x.shape == y.shape, what
    xf, yf = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    both_nan = np.isnan(xf) & np.isnan(yf)
    assert ((xf == yf) | both_nan).all(), f"{what}: {xf[~((xf == yf) | both_nan)]} != {yf[~((xf == yf) | both_nan)]}"
    finite = np.isfinite(xf) & np.isfinite(yf)
    if finite.any():
        LARGEST[0] = max(LARGEST[0], float(np.max(np.abs(xf[finite] - yf[finite]))))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs(), n_games=st.sampled_from([1, 2, 7, 33, 64]), seed=st.integers(0, 10_000))
def test_compiled_engine_matches_the_legacy_engine(cfg: AuctionConfig, n_games: int, seed: int) -> None:
    new, old = AuctionGame(cfg, n_games, seed), LegacyGame(cfg, n_games, seed)
    _same(new.reset(), old.reset(), "reset")
    rng = np.random.default_rng(seed + 1)
    free = np.ones((n_games, cfg.n_bidders), dtype=bool)
    for t in range(60):
        mask = (rng.random(n_games) < 0.6) if rng.random() < 0.5 else None
        a = random_actions(rng, cfg, n_games, free, mask)
        r_new, r_old = new.step(a.copy(), active=mask), old.step(a.copy(), active=mask)
        for field in STEP_RESULT_FIELDS:
            _same(getattr(r_new, field), getattr(r_old, field), f"step {t} {field}")
        free = r_new.free
    for field in STATE_FIELDS:
        _same(getattr(new.state, field), getattr(old.state, field), f"state {field}")
    _same(new.observe(), old.observe(), "observe")
    assert new.rng.bit_generator.state == old.rng.bit_generator.state
    print(f"largest difference so far: {LARGEST[0]!r}")
