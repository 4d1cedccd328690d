"""Tests of the scripted bidders (``envs/bidders.py``): shapes, ranges, equilibrium values, pacing."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_draco.envs import bidders as bd
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame
from sb3_draco.envs.observation import FEATURE_INDEX, N_FEATURES

PRESETS = {
    "textbook_fp": AuctionConfig.textbook_fp(6),
    "textbook_sp": AuctionConfig.textbook_sp(6),
    "textbook_fp_reverse": AuctionConfig.textbook_fp_reverse(6),
    "textbook_sp_reverse": AuctionConfig.textbook_sp_reverse(6),
    "paper_fp": AuctionConfig.paper_fp(),
    "paper_sp": AuctionConfig.paper_sp(),
}

DEFAULT_KWARGS: dict[str, dict[str, object]] = {"linear_shading": {"k": 0.9}, "constant": {"price": 0.4}}


def engine_rows(cfg: AuctionConfig, n_games: int = 50, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Real engine observations and values, flattened to (k, F) and (k,)."""
    game = AuctionGame(cfg, n_games=n_games, seed=seed)
    obs = game.reset()
    return obs.reshape(-1, N_FEATURES), np.asarray(game.state.values).reshape(-1)


def bound(name: str, cfg: AuctionConfig, seed: int = 0, **kwargs: object) -> bd.ScriptedBidder:
    bidder = bd.make_bidder(name, **{**DEFAULT_KWARGS.get(name, {}), **kwargs})
    bidder.reset(cfg, seed=seed)
    return bidder


# ---------------------------------------------------------------- registry and validation


def test_registry_and_make_bidder() -> None:
    assert set(bd.SCRIPTED_BIDDERS) == {
        "truthful",
        "linear_shading",
        "bne",
        "constant",
        "random",
        "always_backoff",
        "budget_pacing",
    }
    for name, cls in bd.SCRIPTED_BIDDERS.items():
        assert cls.name == name
        assert isinstance(bd.make_bidder(name, **DEFAULT_KWARGS.get(name, {})), cls)
    with pytest.raises(ValueError, match="truthful") as info:
        bd.make_bidder("nope")
    assert "'nope'" in str(info.value) and "budget_pacing" in str(info.value)


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: bd.LinearShadingBidder(k=-0.1), r"k=-0.1 .*\[0, 2\]"),
        (lambda: bd.LinearShadingBidder(k=np.nan), "k=nan"),
        (lambda: bd.ConstantBidder(price=-1.0), "price=-1.0"),
        (lambda: bd.ConstantBidder(alpha=1.5), r"alpha=1.5 .*\[0, 1\]"),
        (lambda: bd.ConstantBidder(duration=0), "duration=0"),
        (lambda: bd.BudgetPacingBidder(gain=0.0), "gain=0.0"),
        (lambda: bd.BudgetPacingBidder(target_spend_rate=-1.0), "target_spend_rate=-1.0"),
        (lambda: bd.BudgetPacingBidder(max_mu=-1.0), "max_mu=-1.0"),
    ],
)
def test_constructor_validation(factory, match: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=match):
        factory()


def test_reset_and_act_validation() -> None:
    cfg = PRESETS["textbook_fp"]
    bidder = bd.TruthfulBidder()
    with pytest.raises(RuntimeError, match="reset"):
        bidder.act(np.zeros((1, N_FEATURES)), np.zeros(1))
    with pytest.raises(TypeError, match="AuctionConfig"):
        bidder.reset("textbook_fp")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="seed"):
        bidder.reset(cfg, seed=-1)
    bidder.reset(cfg)
    with pytest.raises(ValueError, match=r"obs\.shape"):
        bidder.act(np.zeros((3, N_FEATURES - 1)), np.zeros(3))
    with pytest.raises(ValueError, match=r"values\.shape"):
        bidder.act(np.zeros((3, N_FEATURES)), np.zeros(2))
    with pytest.raises(ValueError, match="duration=9"):
        bd.ConstantBidder(duration=9).reset(PRESETS["paper_fp"])  # max_duration = 5
    with pytest.raises(ValueError, match="backoff_threshold"):
        bd.AlwaysBackoffBidder().reset(cfg)  # textbook presets: threshold 0, nobody can back off
    with pytest.raises(ValueError, match="direction='reverse'"):
        bd.BudgetPacingBidder().reset(PRESETS["textbook_fp_reverse"])
    with pytest.raises(ValueError, match="participation costs"):
        bd.BNEBidder().reset(AuctionConfig.textbook_fp(6, joining_cost=0.1, backoff_threshold=0.5))


# ---------------------------------------------------------------- shapes and ranges


def _playable(preset: str, name: str) -> bool:
    cfg = PRESETS[preset]
    if name == "always_backoff":  # needs a seat that can back off (textbook presets: threshold 0)
        return bool((cfg.thresholds > 0).any())
    if name == "budget_pacing":  # forward only
        return cfg.forward
    return True


@pytest.mark.parametrize(
    "preset, name", [(p, b) for p in sorted(PRESETS) for b in sorted(bd.SCRIPTED_BIDDERS) if _playable(p, b)]
)
def test_shapes_and_ranges(preset: str, name: str) -> None:
    cfg = PRESETS[preset]
    obs, values = engine_rows(cfg)
    actions = bound(name, cfg).act(obs, values)
    assert actions.shape == (obs.shape[0], 3)
    assert actions.dtype == np.float64
    assert np.isfinite(actions).all()
    assert ((actions[:, 0] >= 0) & (actions[:, 0] <= 1)).all()
    assert ((actions[:, 1] >= cfg.min_price) & (actions[:, 1] <= cfg.max_price)).all()
    dur = actions[:, 2]
    assert ((dur >= 1) & (dur <= cfg.max_duration) & (dur == np.round(dur))).all()
    # the engine accepts them
    game = AuctionGame(cfg, n_games=50, seed=0)
    game.reset()
    game.step(actions.reshape(50, cfg.n_bidders, 3))


# ---------------------------------------------------------------- strategies


def test_truthful_shading_and_bne_values_textbook() -> None:
    fp, sp = PRESETS["textbook_fp"], PRESETS["textbook_sp"]
    fpr, spr = PRESETS["textbook_fp_reverse"], PRESETS["textbook_sp_reverse"]
    obs, v = engine_rows(fp)
    np.testing.assert_allclose(bound("truthful", fp).act(obs, v)[:, 1], v)
    np.testing.assert_allclose(bound("bne", fp).act(obs, v)[:, 1], 5 / 6 * v)
    np.testing.assert_allclose(bound("bne", sp).act(obs, v)[:, 1], v)
    np.testing.assert_allclose(bound("linear_shading", fp, k=0.7).act(obs, v)[:, 1], 0.7 * v)
    np.testing.assert_allclose(
        bound("bne", AuctionConfig.textbook_fp(3)).act(obs[:30], v[:30])[:, 1], 2 / 3 * v[:30]
    )
    obs_r, c = engine_rows(fpr)
    np.testing.assert_allclose(bound("bne", fpr).act(obs_r, c)[:, 1], (1 + 5 * c) / 6)
    np.testing.assert_allclose(bound("bne", spr).act(obs_r, c)[:, 1], c)
    np.testing.assert_allclose(bound("truthful", fpr).act(obs_r, c)[:, 1], c)
    # the reverse shading mirror: k = (n-1)/n is the reverse BNE, k = 1 truthful
    np.testing.assert_allclose(bound("linear_shading", fpr, k=5 / 6).act(obs_r, c)[:, 1], (1 + 5 * c) / 6)
    np.testing.assert_allclose(bound("linear_shading", fpr, k=1.0).act(obs_r, c)[:, 1], c)
    # everybody submits in the textbook presets
    assert (bound("bne", fp).act(obs, v)[:, 0] == 1.0).all()


def test_values_default_to_the_observed_private_value() -> None:
    cfg = PRESETS["textbook_fp"]
    obs, v = engine_rows(cfg)
    np.testing.assert_allclose(bound("bne", cfg).act(obs)[:, 1], 5 / 6 * v, atol=1e-6)  # float32 observation


def test_bne_with_reserve_abstains_below_it() -> None:
    # a seat that can back off does so below the reserve; a seat that cannot submits a non-winning price
    cfg = AuctionConfig.textbook_fp(6, reserve_price=0.3, backoff_threshold=0.5)
    v = np.array([0.1, 0.29, 0.3, 0.9])
    obs = np.zeros((4, N_FEATURES), dtype=np.float32)
    act = bound("bne", cfg).act(obs, v)
    np.testing.assert_allclose(act[:, 0], [0.45, 0.45, 1.0, 1.0])  # 0.5 (1 - 0.5 / 5): a one-step backoff
    assert act[2, 1] == pytest.approx(0.3)
    assert act[3, 1] == pytest.approx(5 / 6 * 0.9 + 0.3**6 / (6 * 0.9**5))
    cfg0 = AuctionConfig.textbook_fp(6, reserve_price=0.3)
    act0 = bound("bne", cfg0).act(obs, v)
    assert (act0[:, 0] == 1.0).all() and (act0[:2, 1] == cfg0.min_price).all()


def test_bne_abstention_through_engine_skips_one_auction() -> None:
    cfg = AuctionConfig.textbook_fp(6, reserve_price=0.3, backoff_threshold=0.5)
    game = AuctionGame(cfg, n_games=100, seed=3)
    obs = game.reset()
    table = [bound("bne", cfg)] * 6
    for _ in range(30):
        values = np.asarray(game.state.values).copy()
        res = game.step(bd.joint_actions(table, obs, values))
        obs = res.obs
        np.testing.assert_array_equal(res.participated, values >= 0.3)
        np.testing.assert_array_equal(res.backed_off, values < 0.3)
        assert res.free.all()  # back in the next auction
        assert (res.payoff >= 0).all()  # nobody wins below its value


def test_paper_mode_effective_values() -> None:
    fp, sp = PRESETS["paper_fp"], PRESETS["paper_sp"]
    for cfg, expected in ((fp, fp.carrying_cost), (sp, sp.max_price)):
        obs, v = engine_rows(cfg, n_games=3)
        assert np.isnan(v).all()
        for name in ("truthful", "bne"):
            np.testing.assert_allclose(bound(name, cfg).act(obs, v)[:, 1], expected)
    obs, v = engine_rows(fp, n_games=3)
    # reverse shading in paper FP: c + (1 - k)(max_price - c)
    np.testing.assert_allclose(bound("linear_shading", fp, k=0.5).act(obs, v)[:, 1], 1.0 + 0.5 * 9.0)
    np.testing.assert_allclose(bound("truthful", fp).act(obs, v)[:, 2], fp.max_duration)


def test_textbook_nan_values_give_nan_prices() -> None:
    cfg = PRESETS["textbook_fp"]
    act = bound("bne", cfg).act(np.zeros((2, N_FEATURES)), np.array([np.nan, 0.6]))
    assert np.isnan(act[0, 1]) and act[1, 1] == pytest.approx(0.5)


def test_constant_and_random() -> None:
    cfg = PRESETS["paper_fp"]
    obs, v = engine_rows(cfg, n_games=200)
    act = bound("constant", cfg, price=3.0, alpha=0.5, duration=2).act(obs, v)
    assert (act == [0.5, 3.0, 2.0]).all()
    assert (bound("constant", cfg, price=99.0).act(obs, v)[:, 1] == cfg.max_price).all()  # clipped
    r1 = bound("random", cfg, seed=5).act(obs, v)
    r2 = bound("random", cfg, seed=5).act(obs, v)
    np.testing.assert_array_equal(r1, r2)  # seeded
    assert not np.array_equal(r1, bound("random", cfg, seed=6).act(obs, v))
    assert set(np.unique(r1[:, 2])) == set(range(1, cfg.max_duration + 1))
    assert r1[:, 0].std() > 0.2 and r1[:, 1].std() > 2.0


def test_always_backoff_through_engine() -> None:
    cfg = PRESETS["paper_fp"]
    game = AuctionGame(cfg, n_games=20, seed=1)
    obs = game.reset()
    table = [bd.make_bidder("always_backoff")] + [bd.make_bidder("random") for _ in range(5)]
    for i, b in enumerate(table):
        b.reset(cfg, seed=i)
    free_seen = 0
    for _ in range(40):
        free = np.asarray(game.state.free)[:, 0].copy()
        res = game.step(bd.joint_actions(table, obs, game.state.values))
        obs = res.obs
        assert not res.participated[:, 0].any()
        np.testing.assert_array_equal(res.backed_off[:, 0], free)
        free_seen += int(free.sum())
    assert free_seen > 0


def test_joint_actions_batches_shared_bidders() -> None:
    cfg = PRESETS["textbook_fp"]
    game = AuctionGame(cfg, n_games=7, seed=2)
    obs = game.reset()
    bne = bound("bne", cfg)
    table = [bound("truthful", cfg), bne, bne, bne, bne, bne]
    act = bd.joint_actions(table, obs, game.state.values)
    assert act.shape == (7, 6, 3)
    v = np.asarray(game.state.values)
    np.testing.assert_allclose(act[:, 0, 1], v[:, 0])
    np.testing.assert_allclose(act[:, 1:, 1], 5 / 6 * v[:, 1:])
    with pytest.raises(ValueError, match=r"obs\.shape"):
        bd.joint_actions(table[:5], obs)


# ---------------------------------------------------------------- budget pacing


def test_pacing_multiplier_is_a_function_of_reserve_and_time() -> None:
    cfg = AuctionConfig.textbook_sp(6, initial_reserve=5.0, game_length=100)
    pacer = bound("budget_pacing", cfg, gain=10.0)
    obs = np.zeros((4, N_FEATURES), dtype=np.float32)
    # halfway through the game the plan is a reserve of 0.5: on plan, under plan, 0.1 and 0.2 over plan
    obs[:, FEATURE_INDEX["time_left"]] = 0.5
    obs[:, FEATURE_INDEX["reserve"]] = [0.5, 0.8, 0.4, 0.3]
    np.testing.assert_allclose(pacer.multiplier(obs), [0.0, 0.0, 1.0, 2.0], atol=1e-6)
    v = np.full(4, 0.9)
    np.testing.assert_allclose(pacer.act(obs, v)[:, 1], [0.9, 0.9, 0.45, 0.3], atol=1e-6)
    # an unlimited reserve has nothing to pace: the base (equilibrium) bid
    free = bound("budget_pacing", AuctionConfig.textbook_fp(6))
    np.testing.assert_allclose(free.act(obs, v)[:, 1], 0.75)
    # a lower target spend rate plans a higher reserve: at rate 0.02/step half-way the plan is 0.8
    slow = bound("budget_pacing", cfg, gain=10.0, target_spend_rate=0.02)
    np.testing.assert_allclose(slow.multiplier(obs), [3.0, 0.0, 4.0, 5.0], atol=1e-6)


def test_pacing_spends_evenly_in_a_second_price_market() -> None:
    """Closed loop: the pacer against i.i.d. competition (the highest of 5 truthful U[0,1] bids), paying the
    second price from a budget of 5 over 100 auctions (unconstrained spend ~0.12/step, i.e. ~12 per game).

    The engine's textbook mode credits winners with ``v - p``, so its reserve is not a spend budget; this
    harness keeps the budget as the money left (``reserve -= payment``) and builds the two features the pacer
    reads exactly as ``observation.feature_scale`` does."""
    budget0, T, K = 5.0, 100, 400
    cfg = AuctionConfig.textbook_sp(6, initial_reserve=budget0, game_length=T)
    rng = np.random.default_rng(0)
    spent = np.zeros((T, K))

    def run(bidder: bd.ScriptedBidder) -> np.ndarray:
        budget = np.full(K, budget0)
        obs = np.zeros((K, N_FEATURES), dtype=np.float32)
        for t in range(T):
            obs[:, FEATURE_INDEX["reserve"]] = budget / budget0
            obs[:, FEATURE_INDEX["time_left"]] = (T - t) / T
            v = rng.uniform(size=K)
            bid = np.minimum(bidder.act(obs, v)[:, 1], budget)  # the engine's price <= reserve rule
            competing = rng.uniform(size=(K, 5)).max(axis=1)
            budget -= np.where(bid > competing, competing, 0.0)
            spent[t] = (budget0 - budget) / budget0
        return spent.copy()

    paced = run(bound("budget_pacing", cfg))
    plan = np.arange(1, T + 1) / T
    mean = paced.mean(axis=1)
    assert np.abs(mean[: int(0.9 * T)] - plan[: int(0.9 * T)]).max() < 0.05  # on plan all along
    assert mean[-1] > 0.9  # spends (almost) the whole budget
    assert np.median(paced[T // 2]) == pytest.approx(0.5, abs=0.06)
    greedy = run(bound("truthful", cfg))
    # an unpaced truthful bidder spends ~0.12/step: 60 % of the budget after a quarter of the game
    assert greedy.mean(axis=1)[T // 4] > 0.5
