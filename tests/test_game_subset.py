"""Subset stepping: ``AuctionGame.step(actions, active=mask)`` advances only the selected games.

An inactive game does not advance at all (state, clocks, observation unchanged, its result rows say that nothing
happened); a game's trajectory depends only on its own actions and on the engine's random stream.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame, StepResult
from sb3_draco.envs.observation import FEATURE_INDEX

STATE_FIELDS = (
    "reserve",
    "free",
    "values",
    "step_in_game",
    "occupied_left",
    "backoff_left",
    "pending",
    "pending_created",
    "clock",
)

PRESETS = {
    "paper_fp": AuctionConfig.paper_fp,
    "paper_sp": AuctionConfig.paper_sp,
    "textbook_fp": AuctionConfig.textbook_fp,
    "textbook_sp_reverse": AuctionConfig.textbook_sp_reverse,
    "original_fp": AuctionConfig.original_fp,
    "original_sp": AuctionConfig.original_sp,
}


def snapshot(g: AuctionGame) -> dict[str, np.ndarray]:
    st_ = g.state
    snap = {name: np.array(getattr(st_, name)) for name in STATE_FIELDS}
    snap["obs"] = g.observe()
    return snap


def random_actions(rng: np.random.Generator, B: int, n: int) -> np.ndarray:
    return rng.random((B, n, 3)) * [1.3, 12.0, 7.0] - [0.1, 1.0, 1.0]  # includes out-of-range values


def assert_nothing_happened(r: StepResult, b: int, before: dict[str, np.ndarray]) -> None:
    """Result row ``b`` of an inactive game."""
    assert (r.payoff[b] == 0).all() and (r.refill[b] == 0).all() and (r.payment[b] == 0).all()
    np.testing.assert_array_equal(r.free[b], before["free"][b])
    for name in ("participated", "won", "backed_off", "bankrupt", "game_over"):
        assert not getattr(r, name)[b].any(), name
    for name in ("price", "game_payoff", "extrinsic"):
        assert np.isnan(getattr(r, name)[b]).all(), name
    assert not r.game_end[b] and np.isnan(r.jain[b]) and np.isnan(r.clearing_price[b])
    assert r.winner[b] == -1
    np.testing.assert_array_equal(r.values[b], before["values"][b])  # still the values in force
    np.testing.assert_array_equal(r.obs[b], before["obs"][b])


def assert_unchanged(g: AuctionGame, b: int, before: dict[str, np.ndarray]) -> None:
    after = snapshot(g)
    for name, value in before.items():
        np.testing.assert_array_equal(after[name][b], value[b], err_msg=name)


# ---------------------------------------------------------------------------------------------- inactive games
@pytest.mark.parametrize("preset", list(PRESETS))
def test_inactive_games_are_bit_for_bit_unchanged(preset: str) -> None:
    cfg = PRESETS[preset](game_length=7)
    B, n = 5, cfg.n_bidders
    g = AuctionGame(cfg, n_games=B, seed=1)
    rng = np.random.default_rng(2)
    n_inactive = 0
    for _ in range(60):
        mask = rng.random(B) < 0.5
        before = snapshot(g)
        a = random_actions(rng, B, n)
        a[~mask] = np.nan  # rows of inactive games are not read
        r = g.step(a, active=mask)
        np.testing.assert_array_equal(g.state.reserve, before["reserve"] + r.payoff + r.refill)
        for b in np.flatnonzero(~mask):
            assert_nothing_happened(r, b, before)
            assert_unchanged(g, b, before)
            n_inactive += 1
        np.testing.assert_array_equal(g.state.clock, before["clock"] + mask)
    assert n_inactive > 100


@pytest.mark.parametrize("preset", list(PRESETS))
def test_all_true_mask_is_the_same_as_none(preset: str) -> None:
    cfg = PRESETS[preset](game_length=6)
    g0, g1 = AuctionGame(cfg, n_games=3, seed=4), AuctionGame(cfg, n_games=3, seed=4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = np.round(random_actions(rng, 3, cfg.n_bidders), 1)  # frequent ties: random tie-breaks
        r0, r1 = g0.step(a), g1.step(a, active=np.ones(3, dtype=bool))
        for name in STEP_RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(r0, name), getattr(r1, name), err_msg=name)


@pytest.mark.parametrize("preset", list(PRESETS))
def test_an_all_false_mask_changes_nothing(preset: str) -> None:
    cfg = PRESETS[preset]()
    g = AuctionGame(cfg, n_games=2, seed=0)
    g.step(random_actions(np.random.default_rng(0), 2, cfg.n_bidders))
    before = snapshot(g)
    r = g.step(np.full((2, cfg.n_bidders, 3), np.nan), active=np.zeros(2, dtype=bool))
    for b in range(2):
        assert_nothing_happened(r, b, before)
        assert_unchanged(g, b, before)
    assert g.state.global_step == 2  # step() was called twice


# ---------------------------------------------------------------------------------------------- equivalence
def distinct_price_actions(rng: np.random.Generator, B: int, n: int) -> np.ndarray:
    """Deterministic outcomes: distinct prices (no ties), alpha in {0, 1}, duration 1..3.

    Prices are small (0.1 .. 0.2): the paper's cap ``price <= reserve`` (which could make capped prices equal)
    practically never binds. Under ``rules="original"`` alpha = 1 always submits and alpha = 0 never does (the
    truncated-normal threshold lies in (0, 1] almost surely), so the random thresholds play no role either.
    """
    a = np.empty((B, n, 3))
    a[..., 0] = rng.random((B, n)) < 0.8
    # distinct within a step (spacing 0.0173 > jitter 0.01) and, through the jitter, across steps (carried-over
    # bids of rules="original" compete with new ones; equal prices would flip coins)
    a[..., 1] = np.stack([rng.permutation(n) for _ in range(B)]) * 0.0173 + 0.1031 + 0.01 * rng.random((B, 1))
    a[..., 2] = rng.integers(1, 4, (B, n))
    return a


@pytest.mark.parametrize("preset", ["paper_fp", "paper_sp", "original_fp", "original_sp"])
def test_stepping_games_one_at_a_time_equals_stepping_them_together(preset: str) -> None:
    cfg = PRESETS[preset](game_length=5, initial_reserve=15.0)
    n = cfg.n_bidders
    both = AuctionGame(cfg, n_games=2, seed=0)
    split = AuctionGame(cfg, n_games=2, seed=0)
    rng = np.random.default_rng(3)
    first, second = np.array([True, False]), np.array([False, True])
    for _ in range(40):
        if preset.startswith("paper"):
            a = distinct_price_actions(rng, 2, n)
            a[..., 2] = 1.0  # FP scores duration / price: equal durations keep the scores distinct
        else:
            a = distinct_price_actions(rng, 2, n)
        r = both.step(a)
        r0 = split.step(a, active=first)
        r1 = split.step(a, active=second)
        for name in STEP_RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(r0, name)[0], getattr(r, name)[0], err_msg=name)
            np.testing.assert_array_equal(getattr(r1, name)[1], getattr(r, name)[1], err_msg=name)
        s, s_split = both.state, split.state
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(getattr(s_split, name), getattr(s, name), err_msg=name)


@st.composite
def deterministic_configs(draw: st.DrawFn) -> AuctionConfig:
    n = draw(st.integers(2, 5))
    length = draw(st.integers(1, 8))
    reserve = draw(st.sampled_from([4.0, 9.0, 30.0, math.inf]))
    if draw(st.booleans()):
        preset = draw(st.sampled_from([AuctionConfig.original_fp, AuctionConfig.original_sp]))
        return preset(n_bidders=n, game_length=length, initial_reserve=reserve)
    mechanism = draw(st.sampled_from(["first_price", "second_price"]))
    return AuctionConfig(
        n_bidders=n,
        mechanism=mechanism,
        direction=draw(st.sampled_from(["forward", "reverse"])),
        duration_rule="fixed" if mechanism == "second_price" else draw(st.sampled_from(["action", "fixed"])),
        scoring="price",  # with distinct prices the winner is unique
        fixed_duration=draw(st.integers(0, 3)),
        game_length=length,
        initial_reserve=reserve,
        max_backoff_duration=draw(st.integers(1, 4)),
        bankruptcy_penalty=draw(st.sampled_from([0.0, 3.0])),
        extrinsic_signal=draw(st.sampled_from(["payoff", "fairness"])),
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=deterministic_configs(), seed=st.integers(0, 2**16), B=st.integers(2, 4))
def test_a_game_follows_its_own_actions_whatever_the_others_do(cfg: AuctionConfig, seed: int, B: int) -> None:
    """Each game of a masked batch equals a one-game engine stepped only at the game's active steps."""
    n = cfg.n_bidders
    rng = np.random.default_rng(seed)
    batch = AuctionGame(cfg, n_games=B, seed=seed)
    singles = [AuctionGame(cfg, seed=seed + 1 + b) for b in range(B)]
    for _ in range(30):
        mask = rng.random(B) < 0.6
        a = distinct_price_actions(rng, B, n)
        before = snapshot(batch)
        r = batch.step(a, active=mask)
        for b in range(B):
            if not mask[b]:
                assert_nothing_happened(r, b, before)
                continue
            rs = singles[b].step(a[b : b + 1])
            for name in STEP_RESULT_FIELDS:
                np.testing.assert_array_equal(getattr(r, name)[b], getattr(rs, name)[0], err_msg=name)
        for b in range(B):
            s_b, s_1 = batch.state, singles[b].state
            for name in STATE_FIELDS:
                np.testing.assert_array_equal(getattr(s_b, name)[b], getattr(s_1, name)[0], err_msg=name)


@pytest.mark.parametrize("preset", list(PRESETS))
def test_masked_runs_are_reproducible(preset: str) -> None:
    """Same seed, same actions, same masks: the same results (random draws included)."""
    cfg = PRESETS[preset](game_length=6)
    runs = []
    for _ in range(2):
        g = AuctionGame(cfg, n_games=4, seed=11)
        rng = np.random.default_rng(5)
        out = []
        for _ in range(25):
            a = np.round(random_actions(rng, 4, cfg.n_bidders), 1)
            out.append(g.step(a, active=rng.random(4) < 0.5))
        runs.append(out)
    for r0, r1 in zip(*runs):
        for name in STEP_RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(r0, name), getattr(r1, name), err_msg=name)


def test_private_values_of_inactive_games_are_kept_and_active_ones_redrawn() -> None:
    g = AuctionGame(AuctionConfig.textbook_sp(n_bidders=3), n_games=4, seed=0)
    mask = np.array([True, False, True, False])
    v = g.state.values.copy()
    r = g.step(np.ones((4, 3, 3)) * 0.5, active=mask)
    np.testing.assert_array_equal(r.values, v)  # the values in force (inactive: still in force)
    after = g.state.values
    np.testing.assert_array_equal(after[~mask], v[~mask])
    assert (after[mask] != v[mask]).all()
    obs = r.obs[..., FEATURE_INDEX["private_value"]]
    np.testing.assert_allclose(obs, after, rtol=1e-6)


# ---------------------------------------------------------------------------------------------- clocks
def test_clocks_diverge_and_games_end_after_game_length_active_steps() -> None:
    L = 4
    cfg = AuctionConfig.paper_fp(n_bidders=2, game_length=L, initial_reserve=1000.0)
    g = AuctionGame(cfg, n_games=3, seed=0)
    ends: dict[int, list[int]] = {0: [], 1: [], 2: []}
    for t in range(1, 17):
        mask = np.array([True, t % 2 == 0, False])  # game 0 every step, game 1 every other step, game 2 never
        r = g.step(np.tile([[1.0, 2.0, 1.0], [0.0, 3.0, 1.0]], (3, 1, 1)), active=mask)
        for b in np.flatnonzero(r.game_end):
            ends[int(b)].append(t)
            assert r.game_over[b].all() and not np.isnan(r.jain[b]) and not np.isnan(r.game_payoff[b]).any()
        assert not r.game_over[2].any()
        st_ = g.state
        assert st_.clock.tolist() == [t, t // 2, 0]
        assert st_.step_in_game.tolist() == [t % L, (t // 2) % L, 0]
        time_left = r.obs[:, 0, FEATURE_INDEX["time_left"]]
        np.testing.assert_allclose(time_left, (L - st_.step_in_game) / L, rtol=1e-6)
    assert ends == {0: [4, 8, 12, 16], 1: [8, 16], 2: []}


def test_a_game_end_restarts_only_the_ended_games() -> None:
    cfg = AuctionConfig.paper_fp(n_bidders=2, game_length=2)
    g = AuctionGame(cfg, n_games=2, seed=0)
    a = np.tile([[1.0, 2.0, 3.0], [1.0, 9.0, 1.0]], (2, 1, 1))  # seat 0 wins and is in service for 3 steps
    g.step(a)
    g.step(a, active=np.array([False, True]))  # game 1 ends, game 0 does not advance
    st_ = g.state
    assert st_.step_in_game.tolist() == [1, 0]
    assert st_.occupied_left[0].tolist() == [3, 0] and st_.occupied_left[1].tolist() == [0, 0]
    assert st_.reserve[1].tolist() == [20.0, 20.0] and st_.reserve[0].tolist() != [20.0, 20.0]
    r = g.step(a, active=np.array([True, False]))
    assert r.game_end.tolist() == [True, False]


def test_original_rules_period_is_per_game() -> None:
    cfg = AuctionConfig.original_fp(n_bidders=1, game_length=3, initial_reserve=1000.0)
    g = AuctionGame(cfg, n_games=2, seed=0)
    ends: dict[int, list[int]] = {0: [], 1: []}
    steps = [0, 0]
    for t in range(40):
        mask = np.array([True, t % 3 == 0])
        r = g.step(np.zeros((2, 1, 3)), active=mask)
        steps = [s + int(m) for s, m in zip(steps, mask)]
        for b in np.flatnonzero(r.game_end):
            ends[int(b)].append(steps[b])
    # games end after 3 steps of their own, then every 4 (the original's period game_length + 1)
    assert ends[0] == [3, 7, 11, 15, 19, 23, 27, 31, 35, 39]
    assert ends[1] == [3, 7, 11]


def test_original_pending_bids_wait_in_an_inactive_game() -> None:
    g = AuctionGame(AuctionConfig.original_fp(), n_games=2, seed=0)
    a = np.zeros((2, 6, 3))
    a[..., 0] = 1.0
    a[..., 1] = [5.0, 6.0, 2.0, 7.0, 8.0, 9.0]
    g.step(a)  # odd positions carried over in both games
    pending = g.state.pending.copy()
    created = g.state.pending_created.copy()
    assert pending[1].tolist() == [False, True, False, True, False, True]
    idle = np.zeros((2, 6, 3))  # alpha = 0: no new bid
    r = g.step(idle, active=np.array([True, False]))
    # game 0 resolves its carried list [1, 3, 5] (positions 0 and 2; seat 3 carried again), game 1 waits
    assert r.winner.tolist() == [1, -1]
    assert g.state.pending[0].tolist() == [False, False, False, True, False, False]
    np.testing.assert_array_equal(g.state.pending[1], pending[1])
    np.testing.assert_array_equal(g.state.pending_created[1], created[1])
    r = g.step(idle, active=np.array([False, True]))  # game 1's carried bids resolve now, the same way
    assert r.winner.tolist() == [-1, 1]
    assert g.state.pending[1].tolist() == [False, False, False, True, False, False]


# ---------------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("active", "fragment"),
    [
        (np.ones(3, dtype=bool), "active.shape=(3,)"),
        (np.ones((2, 1), dtype=bool), "active.shape=(2, 1)"),
        (np.ones(2, dtype=np.int64), "active.dtype=int64"),
        (np.ones(2), "active.dtype=float64"),
        ([1, 0], "active.dtype=int64"),
        ("ab", "active.dtype=<U2"),
    ],
)
def test_bad_active_masks(active: object, fragment: str) -> None:
    g = AuctionGame(n_games=2)
    with pytest.raises(ValueError, match=re.escape(fragment)) as info:
        g.step(np.ones((2, 6, 3)), active=active)  # type: ignore[arg-type]
    assert "(n_games,)" in str(info.value) and "2" in str(info.value)


def test_a_list_of_bools_is_accepted_and_nan_rows_of_inactive_games_are_ignored() -> None:
    g = AuctionGame(n_games=2)
    a = np.ones((2, 6, 3))
    a[1] = np.nan
    r = g.step(a, active=[True, False])
    assert r.participated[0].all() and not r.participated[1].any()
    with pytest.raises(ValueError, match=re.escape("actions[1, 0, 0]")):
        g.step(a, active=[True, True])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(preset=st.sampled_from(list(PRESETS)), seed=st.integers(0, 2**16), B=st.integers(1, 4))
def test_money_conservation_with_masks(preset: str, seed: int, B: int) -> None:
    cfg = PRESETS[preset](game_length=5, initial_reserve=8.0)
    g = AuctionGame(cfg, n_games=B, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(25):
        before = g.state.reserve.copy()
        r = g.step(random_actions(rng, B, cfg.n_bidders), active=rng.random(B) < 0.5)
        np.testing.assert_array_equal(g.state.reserve, before + r.payoff + r.refill)
        assert np.isnan(r.game_payoff[~r.game_over]).all()
        assert not np.isnan(r.game_payoff[r.game_over]).any()


@pytest.mark.parametrize("B", [2, 40])  # dense (few games) and index-based (many games) winner bookkeeping
def test_a_nan_score_leaves_its_game_without_winner(B: int) -> None:
    """A user scoring rule returning NaN: that game has no winner (as in ``select_winner``), the others play."""
    from sb3_draco.envs.mechanisms import SCORING_RULES, register_scoring_rule

    register_scoring_rule(
        "test_nan_above_5",
        lambda p, d, fwd: np.where(p < 5.0, -p, np.nan),
        lambda s, d, fwd: -s,
        overwrite=True,
    )
    try:
        cfg = AuctionConfig.paper_fp(n_bidders=3, scoring="test_nan_above_5")
        g = AuctionGame(cfg, n_games=B, seed=0)
        a = np.tile([[1.0, 2.0, 1.0], [1.0, 3.0, 1.0], [1.0, 4.0, 1.0]], (B, 1, 1))
        a[0, 2, 1] = 6.0  # game 0: a NaN score
        before = g.state.reserve.copy()
        r = g.step(a)
        np.testing.assert_array_equal(g.state.reserve, before + r.payoff + r.refill)
        assert r.winner[0] == -1 and not r.won[0].any() and np.isnan(r.clearing_price[0])
        assert (r.winner[1:] == 0).all() and (r.clearing_price[1:] == 2.0).all()
    finally:
        SCORING_RULES.pop("test_nan_above_5")
