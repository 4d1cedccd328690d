"""Tests of ``LockstepGame``: every seat of the games stepped together (the population's view)."""

from __future__ import annotations

import cloudpickle
import numpy as np
import pytest

from sb3_draco.envs import AuctionConfig, AuctionVecEnv, RandomBidder
from sb3_draco.envs.lockstep import LockstepGame
from sb3_draco.envs.observation import N_FEATURES


@pytest.mark.parametrize("history", [None, 4])
@pytest.mark.parametrize(
    "config", [AuctionConfig.paper_fp(), AuctionConfig.paper_sp(), AuctionConfig.original_fp()]
)
def test_one_learner_seat_matches_the_step_synchronised_vec_env(
    config: AuctionConfig, history: int | None
) -> None:
    """Seat 0 learning, seats 1-5 scripted: bit for bit the single-seat AuctionVecEnv with sync='step'."""
    B = 3
    venv = AuctionVecEnv(
        config, n_games=B, seat=0, opponents=RandomBidder(), history=history, seed=11, sync="step"
    )
    game = LockstepGame(
        config, n_games=B, fixed=dict.fromkeys(range(1, 6), RandomBidder()), history=history, seed=11
    )
    # One RandomBidder object per fixed set, as in the view (dict.fromkeys shares one object).
    obs_v = venv.reset()
    obs_l = game.reset()
    np.testing.assert_array_equal(obs_l[:, 0], obs_v)
    rng = np.random.default_rng(0)
    k = venv.action_space.shape[0]
    for t in range(250):
        a = rng.uniform(-0.1, 1.1, size=(B, k))
        obs_v, rew_v, done_v, infos_v = venv.step(a)
        full = np.zeros((B, 6, k))
        full[:, 0] = a
        res = game.step(full)
        np.testing.assert_array_equal(res.obs[:, 0], obs_v, err_msg=f"step {t}")
        np.testing.assert_array_equal(res.payoff[:, 0].astype(np.float32), rew_v)
        np.testing.assert_array_equal(res.game_over[:, 0], done_v)
        for g in np.flatnonzero(done_v):
            np.testing.assert_array_equal(res.closing_obs[g, 0], infos_v[g]["terminal_observation"])
        assert [i["acted"] for i in infos_v] == res.acted[:, 0].tolist()
        assert [i["clipped_action"] for i in infos_v] == res.clipped[:, 0].tolist()


def test_money_is_conserved_and_every_seat_is_observed() -> None:
    config = AuctionConfig.paper_fp()
    game = LockstepGame(config, n_games=4, fixed={5: "random"}, history=3, seed=3)
    obs = game.reset()
    assert obs.shape == (4, 6, 3, N_FEATURES) and obs.dtype == np.float32
    assert game.learner_seats == [0, 1, 2, 3, 4] and game.fixed_seats == [5]
    reserve0 = np.array(game.game.state.reserve, dtype=np.float64)
    rng = np.random.default_rng(1)
    booked = np.zeros((4, 6))
    for _ in range(500):
        res = game.step(rng.uniform(0, 1, size=(4, 6, 3)))
        booked += res.payoff + res.engine.refill
        assert res.obs.shape == (4, 6, 3, N_FEATURES)
    np.testing.assert_allclose(np.array(game.game.state.reserve) - reserve0, booked, rtol=0, atol=1e-9)


def test_bad_actions_are_reported() -> None:
    game = LockstepGame(AuctionConfig.paper_fp(), n_games=2, seed=0)
    game.reset()
    with pytest.raises(ValueError, match="expected"):
        game.step(np.zeros((2, 5, 3)))
    bad = np.zeros((2, 6, 3))
    bad[1, 4, 1] = np.nan
    with pytest.raises(ValueError, match=r"'price' of seat 4 in game 1 is nan"):
        game.step(bad)
    with pytest.raises(ValueError, match="fixed seats"):
        LockstepGame(AuctionConfig.paper_fp(), fixed={7: "random"})
    with pytest.raises(ValueError, match="n_games"):
        LockstepGame(AuctionConfig.paper_fp(), n_games=0)


def test_replay_of_the_action_log_continues_identically(tmp_path) -> None:
    class Half:
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            return np.full((obs.shape[0], 2), 0.5, dtype=np.float32), None

    config = AuctionConfig.paper_sp()
    a = LockstepGame(config, n_games=3, fixed={0: RandomBidder(), 1: "truthful"}, history=2, seed=5)
    a.reset()
    a.start_log(tmp_path / "actions.bin")
    rng = np.random.default_rng(2)
    k = a.action_space.shape[0]
    for t in range(57):
        if t == 20:
            a.freeze([3], Half())
        a.step(rng.uniform(0, 1, size=(3, 6, k)))
    saved = cloudpickle.loads(cloudpickle.dumps(a.checkpoint()))
    for _ in range(9):  # steps after the checkpoint are dropped from the log by the replay
        a.step(rng.uniform(0, 1, size=(3, 6, k)))
    b = LockstepGame(config, n_games=3, fixed={0: RandomBidder(), 1: "truthful"}, history=2, seed=99)
    with pytest.raises(ValueError, match=r"seats \[3\] were frozen"):
        b.replay(tmp_path / "actions.bin", saved)
    b.replay(tmp_path / "actions.bin", saved, models={3: Half()})
    assert b.steps_done == 57 and b.learner_seats == [2, 4, 5]
    # a continues from step 66; rebuild a second reference from the log at step 57 the same way
    c = LockstepGame(config, n_games=3, fixed={0: RandomBidder(), 1: "truthful"}, history=2, seed=1)
    c.replay(tmp_path / "actions.bin", saved, models={3: Half()})
    for _ in range(80):
        act = rng.uniform(0, 1, size=(3, 6, k))
        rb, rc = b.step(act), c.step(act)
        np.testing.assert_array_equal(rb.obs, rc.obs)
        np.testing.assert_array_equal(rb.payoff, rc.payoff)
    with pytest.raises(ValueError, match="fewer than"):
        LockstepGame(config, n_games=3, seed=0).replay(tmp_path / "missing.bin", saved, models={3: Half()})


def test_freeze_hands_seats_to_a_model() -> None:
    class Constant:
        def __init__(self) -> None:
            self.calls = 0

        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            self.calls += 1
            return np.full((obs.shape[0], 3), 0.5, dtype=np.float32), None

    game = LockstepGame(AuctionConfig.paper_fp(), n_games=2, seed=0)
    game.reset()
    model = Constant()
    game.freeze([2, 3], model)
    assert game.learner_seats == [0, 1, 4, 5]
    nan_for_frozen = np.zeros((2, 6, 3))
    nan_for_frozen[:, [2, 3]] = np.nan  # not read: those seats are frozen
    game.step(nan_for_frozen)
    assert model.calls == 1
