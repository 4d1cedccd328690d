"""Property tests (hypothesis): money conservation, fairness bounds, seat symmetry, determinism, batching."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def configs(draw: st.DrawFn) -> AuctionConfig:
    rules = draw(st.sampled_from(["paper", "original"]))
    n = draw(st.integers(1, 6))
    if rules == "original":
        preset = draw(st.sampled_from([AuctionConfig.original_fp, AuctionConfig.original_sp]))
        return preset(
            n_bidders=n,
            initial_reserve=draw(st.floats(1.0, 40.0)),
            game_length=draw(st.integers(1, 12)),
            extrinsic_signal=draw(st.sampled_from(["payoff", "fairness"])),
        )
    mode = draw(st.sampled_from(["paper", "textbook"]))
    mechanism = draw(st.sampled_from(["first_price", "second_price"]))
    direction = draw(st.sampled_from(["forward", "reverse"]))
    duration_rule = draw(st.sampled_from(["action", "fixed"]))
    reserve = draw(st.one_of(st.just(math.inf), st.floats(0.5, 40.0)))
    return AuctionConfig(
        n_bidders=n,
        mechanism=mechanism,
        direction=direction,
        mode=mode,
        initial_reserve=reserve,
        carrying_cost=draw(st.floats(0.0, 2.0)),
        joining_cost=draw(st.floats(0.0, 6.0)),
        entry_cost=draw(st.floats(0.0, 1.0)),
        backoff_cost=draw(st.floats(0.0, 1.0)),
        duration_rule=duration_rule,
        fixed_duration=draw(st.integers(0, 4)),
        game_length=draw(st.integers(1, 12)),
        backoff_threshold=draw(st.floats(0.0, 1.0)),
        max_backoff_duration=draw(st.integers(1, 4)),
        bankruptcy_penalty=draw(st.floats(0.0, 10.0)),
        extrinsic_signal=draw(st.sampled_from(["payoff", "fairness"])),
        reserve_price=draw(st.one_of(st.none(), st.floats(0.1, 10.0))),
    )


def random_actions(rng: np.random.Generator, B: int, n: int) -> np.ndarray:
    a = rng.random((B, n, 3)) * [1.3, 12.0, 7.0] - [0.1, 1.0, 1.0]  # includes out-of-range values
    return a


@SETTINGS
@given(cfg=configs(), seed=st.integers(0, 2**16), B=st.integers(1, 4))
def test_money_conservation_and_signal_bounds(cfg: AuctionConfig, seed: int, B: int) -> None:
    g = AuctionGame(cfg, n_games=B, seed=seed)
    g.reset()
    rng = np.random.default_rng(seed)
    n = cfg.n_bidders
    for _ in range(25):
        before = g.state.reserve.copy()
        r = g.step(random_actions(rng, B, n))
        after = g.state.reserve
        if math.isinf(cfg.initial_reserve):
            assert np.isinf(after).all() and (r.refill == 0).all()
        else:
            np.testing.assert_array_equal(after, before + r.payoff + r.refill)
        assert r.obs.shape == (B, n, 11) and np.isfinite(r.obs).all()
        assert (r.won.sum(axis=1) <= 1).all()
        assert ((r.winner >= 0) == r.won.any(axis=1)).all()
        if cfg.rules == "paper":
            assert not (r.won & ~r.participated).any()
            assert np.isfinite(r.payoff).all()
            if cfg.extrinsic_signal == "fairness":
                delivered = r.extrinsic[~np.isnan(r.extrinsic)]
                ok = ((delivered >= 1 / n - 1e-12) & (delivered <= 1 + 1e-12)) | (
                    delivered == cfg.jain_empty_value
                )
                assert ok.all()
                assert np.isnan(r.extrinsic[~r.game_end]).all()
        if r.game_end.any():
            assert r.game_over[r.game_end].all()
        assert np.isnan(r.game_payoff[~r.game_over]).all()
        assert not np.isnan(r.game_payoff[r.game_over]).any()


@st.composite
def distinct_price_games(draw: st.DrawFn) -> tuple[AuctionConfig, np.ndarray, np.ndarray]:
    n = draw(st.integers(2, 6))
    mechanism = draw(st.sampled_from(["first_price", "second_price"]))
    direction = draw(st.sampled_from(["forward", "reverse"]))
    # A large reserve: the price cap (price <= reserve) never binds, so distinct prices stay distinct (no ties).
    reserve = draw(st.sampled_from([1000.0, math.inf]))
    cfg = AuctionConfig(
        n_bidders=n,
        mechanism=mechanism,
        direction=direction,
        duration_rule="fixed",
        game_length=8,
        initial_reserve=reserve,
    )
    steps = 10
    # distinct prices per step (no ties), alpha in {0, 1} away from the threshold
    prices = np.stack([draw(st.permutations(list(range(1, n + 1)))) for _ in range(steps)]).astype(float)
    alphas = np.array(
        draw(
            st.lists(
                st.lists(st.sampled_from([0.0, 1.0]), min_size=n, max_size=n), min_size=steps, max_size=steps
            )
        )
    )
    return cfg, prices + 0.5, alphas


def run(
    cfg: AuctionConfig, prices: np.ndarray, alphas: np.ndarray, perm: np.ndarray | None = None, seed: int = 0
):
    g = AuctionGame(cfg, seed=seed)
    out = []
    for p, al in zip(prices, alphas):
        a = np.stack([al, p, np.ones_like(p)], axis=-1)[None]
        if perm is not None:
            a = a[:, perm]
        out.append(g.step(a))
    return out


@SETTINGS
@given(game=distinct_price_games(), data=st.data())
def test_seat_symmetry(game, data) -> None:
    cfg, prices, alphas = game
    perm = np.array(data.draw(st.permutations(list(range(cfg.n_bidders)))))
    base = run(cfg, prices, alphas)
    permuted = run(cfg, prices, alphas, perm)
    for r0, r1 in zip(base, permuted):
        for name in ("payoff", "refill", "free", "participated", "won", "payment", "bankrupt", "game_over"):
            np.testing.assert_array_equal(getattr(r1, name), getattr(r0, name)[:, perm], err_msg=name)
        np.testing.assert_array_equal(r1.obs, r0.obs[:, perm])
        np.testing.assert_array_equal(r1.clearing_price, r0.clearing_price)
        w0 = r0.winner[0]
        assert r1.winner[0] == (-1 if w0 < 0 else int(np.flatnonzero(perm == w0)[0]))


def assert_same(r0, r1) -> None:
    for name in STEP_RESULT_FIELDS:
        np.testing.assert_array_equal(getattr(r0, name), getattr(r1, name), err_msg=name)


@settings(max_examples=40, deadline=None)
@given(cfg=configs(), seed=st.integers(0, 2**16))
def test_seeded_determinism(cfg: AuctionConfig, seed: int) -> None:
    g0, g1 = AuctionGame(cfg, n_games=3, seed=seed), AuctionGame(cfg, n_games=3, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(15):
        a = np.round(random_actions(rng, 3, cfg.n_bidders), 1)  # rounding makes ties frequent
        assert_same(g0.step(a), g1.step(a.copy()))
    # reset(seed) reproduces from the start
    g0.reset(seed=seed + 1)
    g1.reset(seed=seed + 1)
    a = np.round(random_actions(rng, 3, cfg.n_bidders), 1)
    assert_same(g0.step(a), g1.step(a))


@SETTINGS
@given(game=distinct_price_games(), B=st.integers(2, 5))
def test_batch_equals_single_games(game, B: int) -> None:
    cfg, prices, alphas = game
    rng = np.random.default_rng(0)
    shifts = [rng.permutation(cfg.n_bidders) for _ in range(B)]  # different (deterministic) inputs per game
    batch = AuctionGame(cfg, n_games=B, seed=0)
    singles = [AuctionGame(cfg, seed=b + 1) for b in range(B)]
    for p, al in zip(prices, alphas):
        a = np.stack([np.stack([al[s], p[s], np.ones_like(p)], axis=-1) for s in shifts])
        rb = batch.step(a)
        for b, g in enumerate(singles):
            rs = g.step(a[b : b + 1])
            for name in STEP_RESULT_FIELDS:
                np.testing.assert_array_equal(getattr(rb, name)[b : b + 1], getattr(rs, name), err_msg=name)
