"""DRACO2 on small gymnasium envs (no auction envs): runs, SB3 plumbing, algorithm internals, validation."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.wrappers import FrameStackObservation
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_draco import DRACO2
from sb3_draco.common.nan_guard import NonFiniteError
from sb3_draco.draco2.credit import credit_window_ends, credit_windows
from sb3_draco.draco2.draco2 import RunningScale

GAME_LENGTH = 8
NU = 4  # history length of the test observations


class SignalEnv(gym.Env):
    """
    A tiny repeated game with the auction's reward contract: the reward is an immediate payoff ``u``, every
    ``game_length`` steps the game is truncated and ``info["extrinsic_reward"]`` carries the game's summed
    payoff. ``u = 1 - (a_0 - target)^2 - 0.1 a_1`` with the target the first observation component.

    :param nan_reward_at: step (0-based, counted over the env's life) that returns a NaN reward
    :param nan_obs_at: step that returns a NaN observation
    :param nan_extrinsic: deliver a NaN extrinsic signal
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        game_length: int = GAME_LENGTH,
        nan_reward_at: int | None = None,
        nan_obs_at: int | None = None,
        nan_extrinsic: bool = False,
    ) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.game_length = game_length
        self.nan_reward_at = nan_reward_at
        self.nan_obs_at = nan_obs_at
        self.nan_extrinsic = nan_extrinsic
        self.total_steps = 0
        self._t = 0
        self._game_payoff = 0.0
        self._obs = np.zeros(3, dtype=np.float32)

    def _draw(self) -> np.ndarray:
        self._obs = self.np_random.uniform(-1.0, 1.0, size=3).astype(np.float32)
        return self._obs

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        self._game_payoff = 0.0
        return self._draw(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        target = 0.5 * (self._obs[0] + 1.0)
        reward = 1.0 - (float(action[0]) - target) ** 2 - 0.1 * float(action[1])
        if self.nan_reward_at is not None and self.total_steps == self.nan_reward_at:
            reward = float("nan")
        self._game_payoff += reward
        self._t += 1
        self.total_steps += 1
        obs = self._draw().copy()
        if self.nan_obs_at is not None and self.total_steps - 1 == self.nan_obs_at:
            obs[1] = np.nan
        info: dict[str, Any] = {}
        truncated = self._t >= self.game_length
        if truncated:
            info["extrinsic_reward"] = float("nan") if self.nan_extrinsic else self._game_payoff
        return obs, reward, False, truncated, info


def make_env(history: bool = False, **kwargs: Any) -> gym.Env:
    env: gym.Env = SignalEnv(**kwargs)
    if history:
        # (nu, F) windows of the last observations, zero padded: the layout of the auction's history views.
        env = FrameStackObservation(env, stack_size=NU, padding_type="zero")
    return Monitor(env)


def tiny_kwargs(policy: str, **overrides: Any) -> dict[str, Any]:
    policy_kwargs: dict[str, Any] = {"net_arch": [16], "log_diag_init": -1.0}
    if policy == "DracoPolicy":
        policy_kwargs["features_extractor_kwargs"] = {
            "features_dim": 16,
            "filter_widths": (1, 2),
            "n_filters": 4,
        }
    kwargs: dict[str, Any] = {
        "n_steps": 16,
        "nu": 3,
        "curiosity_kwargs": {"hidden_dim": 16},
        "credit_kwargs": {"hidden_dim": 16},
        "fsp_kwargs": {"psi_net_arch": (16,)},
        "fsp_batch_size": 16,
        "fsp_gradient_steps": 1,
        "policy_kwargs": policy_kwargs,
        "seed": 0,
        "device": "cpu",
    }
    kwargs.update(overrides)
    return kwargs


def vec_env(n_envs: int, history: bool = False, seed: int = 0, **kwargs: Any) -> DummyVecEnv:
    venv = DummyVecEnv([lambda: make_env(history, **kwargs) for _ in range(n_envs)])
    venv.seed(seed)
    return venv


class Capture(BaseCallback):
    """Copies the processed rollout (before ``train`` flattens it) and the r_bar state at rollout start."""

    def __init__(self) -> None:
        super().__init__()
        self.rollouts: list[dict[str, Any]] = []
        self._start: dict[str, Any] = {}

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        model = self.model
        assert isinstance(model, DRACO2)
        self._start = model.avg_reward.state_dict()

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, DRACO2)
        buf = model.rollout_buffer
        names = (
            "advantages",
            "returns",
            "rewards",
            "values",
            "payoffs",
            "extrinsic",
            "episode_ends",
            "br_mask",
        )
        data: dict[str, Any] = {name: np.array(getattr(buf, name), copy=True) for name in names}
        data["next_observations"] = buf.next_observations.copy()
        data["observations"] = buf.observations.copy()
        data["avg_reward_start"] = dict(self._start)
        # Values with the parameters that collected the rollout (train() has not run yet).
        with th.no_grad():
            obs_shape = buf.obs_shape
            data["v_next"] = model.policy.predict_values(
                th.as_tensor(buf.next_observations.reshape(-1, *obs_shape))
            )
            data["v_now"] = model.policy.predict_values(
                th.as_tensor(buf.observations.reshape(-1, *obs_shape))
            )
        self.rollouts.append(data)


# ---------------------------------------------------------------------------------------------------------
# Runs (SB3's test_run pattern)
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.parametrize("policy", ["MlpPolicy", "DracoPolicy"])
@pytest.mark.parametrize("variant", ["sht", "cur", "dra"])
def test_run(variant: str, policy: str, n_envs: int) -> None:
    env = vec_env(n_envs, history=policy == "DracoPolicy")
    model = DRACO2(policy, env, variant=variant, **tiny_kwargs(policy))
    model.learn(total_timesteps=3 * 16 * n_envs)
    assert model.num_timesteps == 3 * 16 * n_envs
    values = model.logger.name_to_value
    for key in ("train/policy_loss", "train/value_loss", "train/entropy", "train/eta", "train/avg_reward"):
        assert np.isfinite(values[key]), key
    assert "train/l_diag_0" in values and "train/l_diag_1" in values and "train/correlation" in values
    if variant in ("cur", "dra"):
        assert np.isfinite(values["train/forward_loss"]) and np.isfinite(values["train/inverse_loss"])
        assert "train/intrinsic_reward" in values
        # phi is shared: the curiosity feature model is the policy's extractor, stepped by one optimiser.
        assert model.curiosity is not None and model.curiosity.feature_net is model.policy.features_extractor
        assert model.curiosity_optimizer is not None
        policy_ids = {id(p) for p in model.policy.parameters()}
        curiosity_ids = {id(p) for g in model.curiosity_optimizer.param_groups for p in g["params"]}
        assert curiosity_ids and not curiosity_ids & policy_ids
    else:
        assert model.curiosity is None and "train/forward_loss" not in values
    if variant == "dra":
        # Signals arrive every GAME_LENGTH steps: the assigner trained.
        assert np.isfinite(values["train/credit_loss"]) and np.isfinite(values["train/attention_entropy"])
        assert int(model.credit_replay.size) > 0  # type: ignore[union-attr]
    obs = env.reset()
    assert isinstance(obs, np.ndarray)
    action, state = model.predict(obs, deterministic=True)
    assert action.shape == (n_envs, 2) and state is None
    assert np.all((action >= 0.0) & (action <= 1.0))


def test_logged_keys(tmp_path: Any) -> None:
    """The train/ keys reach the logger outputs (CSV here; TensorBoard uses the same records)."""
    model = DRACO2("MlpPolicy", vec_env(1), variant="dra", **tiny_kwargs("MlpPolicy"))
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(4 * 16, log_interval=1)
    with open(tmp_path / "progress.csv") as handle:
        header = set(handle.readline().strip().split(","))
    for key in (
        "forward_loss",
        "inverse_loss",
        "intrinsic_reward",
        "credit_loss",
        "attention_entropy",
        "eta",
        "avg_reward",
        "policy_loss",
        "value_loss",
        "entropy",
        "l_diag_0",
        "l_diag_1",
        "correlation",
        "grad_norm_actor",
        "grad_norm_critic",
        "grad_norm_curiosity",
    ):
        assert f"train/{key}" in header, key


def test_verbose_logs_once_per_log_interval(tmp_path: Any) -> None:
    """As SB3's A2C: the default log_interval of 100 rollouts writes nothing in 4 rollouts, 2 writes twice."""
    for log_interval, rows in ((100, 0), (2, 2)):
        model = DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy"))
        model.set_logger(configure(str(tmp_path / str(log_interval)), ["csv"]))
        model.learn(4 * 16) if log_interval == 100 else model.learn(4 * 16, log_interval=log_interval)
        text = (tmp_path / str(log_interval) / "progress.csv").read_text().strip().splitlines()
        assert max(len(text) - 1, 0) == rows


@pytest.mark.filterwarnings("ignore:rich is experimental")
def test_stock_actor_critic_policy_and_progress_bar() -> None:
    model = DRACO2(ActorCriticPolicy, vec_env(1), variant="dra", **tiny_kwargs("MlpPolicy", policy_kwargs={}))
    model.learn(32, progress_bar=True)
    assert "train/l_diag_0" not in model.logger.name_to_value  # no Cholesky factor to report


def test_predict_deterministic_is_best_response_mean() -> None:
    model = DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy"))
    model.learn(32)
    obs = np.stack([make_env().observation_space.sample() for _ in range(5)])
    action, _ = model.predict(obs, deterministic=True)
    with th.no_grad():
        mean = model.policy.get_distribution(th.as_tensor(obs)).mode().numpy()
    np.testing.assert_allclose(action, np.clip(mean, 0.0, 1.0), rtol=1e-6, atol=1e-6)
    # The initial mean starts at the centre of the Box, not at its lower edge.
    fresh = DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy"))
    action_net = fresh.policy.action_net
    assert isinstance(action_net, th.nn.Linear)
    np.testing.assert_allclose(action_net.bias.detach().numpy(), [0.5, 0.5])


def test_evaluate_policy_and_eval_callback() -> None:
    model = DRACO2("MlpPolicy", vec_env(1), variant="cur", **tiny_kwargs("MlpPolicy"))
    eval_env = vec_env(1, seed=5)
    callback = EvalCallback(eval_env, eval_freq=16, n_eval_episodes=1, verbose=0)
    model.learn(48, callback=callback)
    assert callback.last_mean_reward > -np.inf
    mean, std = evaluate_policy(model, vec_env(1, seed=7), n_eval_episodes=2)
    assert np.isfinite(mean) and np.isfinite(std)


def test_vec_normalize() -> None:
    env = VecNormalize(vec_env(2), norm_obs=True, norm_reward=False)
    model = DRACO2("MlpPolicy", env, variant="dra", **tiny_kwargs("MlpPolicy", gae_lambda=0.95))
    model.learn(64)
    assert model.get_vec_normalize_env() is env
    assert not isinstance(env.obs_rms, dict) and env.obs_rms.count > 1
    # Normalising payoffs twice is allowed but flagged.
    both = DRACO2("MlpPolicy", VecNormalize(vec_env(1)), variant="sht", **tiny_kwargs("MlpPolicy"))
    with pytest.warns(UserWarning, match="normalised twice"):
        both.learn(16)


def test_device_auto_and_string_env() -> None:
    model = DRACO2("MlpPolicy", "Pendulum-v1", variant="dra", **tiny_kwargs("MlpPolicy", device="auto"))
    assert model.curiosity is not None and model.credit_assigner is not None
    assert model.policy.device == model.curiosity.device == model.credit_assigner.device
    model.learn(16)


def test_seeded_runs_are_identical() -> None:
    params = []
    for _ in range(2):
        model = DRACO2("MlpPolicy", vec_env(2, seed=3), variant="dra", **tiny_kwargs("MlpPolicy", seed=3))
        model.learn(96)
        params.append(model.get_parameters())
    assert params[0].keys() == params[1].keys()
    for name in ("policy", "curiosity", "credit_assigner", "credit_replay"):
        for key, value in params[0][name].items():
            assert th.equal(value, params[1][name][key]), f"{name}.{key}"
    other = DRACO2("MlpPolicy", vec_env(2, seed=3), variant="dra", **tiny_kwargs("MlpPolicy", seed=4))
    other.learn(96)
    assert not th.equal(
        other.get_parameters()["policy"]["action_net.weight"], params[0]["policy"]["action_net.weight"]
    )


# ---------------------------------------------------------------------------------------------------------
# Algorithm internals
# ---------------------------------------------------------------------------------------------------------
def test_differential_td_bootstraps_through_truncations() -> None:
    """gae_lambda = 0: advantage = r - r_bar + V(S') - V(S), with S' the terminal observation at game ends."""
    capture = Capture()
    model = DRACO2(
        "MlpPolicy",
        vec_env(2),
        variant="sht",
        **tiny_kwargs("MlpPolicy", gae_lambda=0.0, fsp=False, normalize_payoff=False, avg_reward_rate=0.2),
    )
    model.learn(16 * 2 * 2, callback=capture)
    data = capture.rollouts[-1]
    assert data["episode_ends"].sum() == 4  # two games of 8 steps per env, truncated
    # The stored successor at a game end is the terminal observation, not the reset one.
    end_t = int(np.flatnonzero(data["episode_ends"][:, 0])[0])
    assert not np.allclose(data["next_observations"][end_t, 0], data["observations"][end_t + 1, 0])
    v_next, v_now = data["v_next"].numpy().reshape(16, 2), data["v_now"].numpy().reshape(16, 2)
    np.testing.assert_allclose(v_now, data["values"], rtol=1e-5, atol=1e-5)
    # r_bar before each step, from the state at the rollout start.
    start = data["avg_reward_start"]
    r_bar, baselines = float(start["value"]), []
    for t, step_mean in enumerate(data["rewards"].mean(axis=1)):
        if t == 0 and not start["initialized"]:
            r_bar = float(step_mean)
        baselines.append(r_bar)
        r_bar += 0.2 * (step_mean - r_bar)
    expected = data["rewards"] - np.asarray(baselines)[:, None] + v_next - v_now
    np.testing.assert_allclose(data["advantages"], expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(data["returns"], data["advantages"] + data["values"], rtol=1e-5, atol=1e-5)
    assert model.avg_reward.value == pytest.approx(r_bar)
    # SHT without extrinsic weight: the learning reward is the payoff itself.
    np.testing.assert_allclose(data["rewards"], data["payoffs"], rtol=1e-6)


def test_extrinsic_weight_adds_the_signal_at_its_step() -> None:
    capture = Capture()
    model = DRACO2(
        "MlpPolicy",
        vec_env(1),
        variant="sht",
        **tiny_kwargs("MlpPolicy", fsp=False, normalize_payoff=False, extrinsic_weight=2.0),
    )
    model.learn(16, callback=capture)
    data = capture.rollouts[-1]
    signal = ~np.isnan(data["extrinsic"])
    assert signal.sum() == 2 and np.all(signal == data["episode_ends"].astype(bool))
    expected = data["payoffs"] + 2.0 * np.where(signal, data["extrinsic"], 0.0)
    np.testing.assert_allclose(data["rewards"], expected, rtol=1e-5)
    # The signal is the game's summed payoff in this env.
    first_end = int(np.flatnonzero(signal[:, 0])[0])
    assert data["extrinsic"][first_end, 0] == pytest.approx(
        data["payoffs"][: first_end + 1, 0].sum(), rel=1e-5
    )


@pytest.mark.parametrize("variant", ["cur", "dra"])
def test_extrinsic_weight_defaults(variant: str) -> None:
    model = DRACO2("MlpPolicy", vec_env(1), variant=variant, **tiny_kwargs("MlpPolicy"))
    assert model.extrinsic_weight == {"cur": 1.0, "dra": 0.0}[variant]
    assert DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy")).extrinsic_weight == 0.0


def test_clip_range_first_step_equals_the_unclipped_update() -> None:
    """With one gradient step per rollout the ratio is 1, so the clipped surrogate has the paper's gradient."""
    params = []
    for clip_range in (None, 0.2):
        model = DRACO2(
            "MlpPolicy", vec_env(2), variant="sht", **tiny_kwargs("MlpPolicy", clip_range=clip_range)
        )
        model.learn(32)
        params.append(model.policy.state_dict())
    for key, value in params[0].items():
        th.testing.assert_close(params[1][key], value, rtol=1e-5, atol=1e-6, msg=key)


def _one_rollout(model: DRACO2) -> tuple[th.Tensor, th.Tensor, np.ndarray, np.ndarray]:
    """Collect one rollout by hand; return its observations, actions, stored log-probs and FSP mask."""
    _, callback = model._setup_learn(model.n_steps * model.n_envs)
    assert model.env is not None
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    buffer = model.rollout_buffer
    n = buffer.buffer_size * buffer.n_envs
    obs = th.as_tensor(buffer.observations.reshape(n, -1))
    actions = th.as_tensor(buffer.actions.reshape(n, -1))
    return obs, actions, buffer.log_probs.reshape(-1).copy(), buffer.br_mask.reshape(-1).copy()


def test_clip_range_old_log_probs_are_those_of_the_played_actions() -> None:
    model = DRACO2(
        "MlpPolicy", vec_env(2), variant="sht", **tiny_kwargs("MlpPolicy", clip_range=0.2, eta_schedule=0.5)
    )
    obs, actions, rollout_log_probs, br = _one_rollout(model)
    assert br.any() and (~br).any()
    model._store_old_log_probs()
    with th.no_grad():
        _, log_pi, _ = model.policy.evaluate_actions(obs, actions)
    stored = model.rollout_buffer.log_probs.reshape(-1)
    np.testing.assert_allclose(stored, log_pi.numpy(), rtol=1e-5, atol=1e-5)
    # Where zeta was played the rollout already had them; where psi was, it had zeta's sample's.
    np.testing.assert_allclose(stored[br], rollout_log_probs[br], rtol=1e-4, atol=1e-4)
    assert not np.allclose(stored[~br], rollout_log_probs[~br])


def test_clip_range_with_importance_correction_reuses_the_rollouts_old_log_probs() -> None:
    # train() skips the recomputation there: the importance correction stored log pi of the stored actions.
    model = DRACO2(
        "MlpPolicy",
        vec_env(2),
        variant="sht",
        **tiny_kwargs("MlpPolicy", clip_range=0.2, eta_schedule=0.5, fsp_correction="importance"),
    )
    obs, actions, rollout_log_probs, br = _one_rollout(model)
    assert br.any() and (~br).any()
    with th.no_grad():
        _, log_pi, _ = model.policy.evaluate_actions(obs, actions)
    np.testing.assert_allclose(rollout_log_probs, log_pi.numpy(), rtol=1e-5, atol=1e-5)


def test_clip_range_limits_the_update_over_several_epochs() -> None:
    """20 epochs at a large learning rate on one rollout: the clipped update moves the policy less."""
    moved = {}
    for clip_range in (None, 0.05):
        model = DRACO2(
            "MlpPolicy",
            vec_env(2),
            variant="sht",
            **tiny_kwargs("MlpPolicy", clip_range=clip_range, n_epochs=20, learning_rate=3e-2, fsp=False),
        )
        model.set_logger(configure(None, []))
        obs, actions, _, _ = _one_rollout(model)
        with th.no_grad():
            _, before, _ = model.policy.evaluate_actions(obs, actions)
        model.train()
        with th.no_grad():
            _, after, _ = model.policy.evaluate_actions(obs, actions)
        moved[clip_range] = float((after - before).abs().mean())
        if clip_range is not None:
            assert np.isfinite(model.logger.name_to_value["train/approx_kl"])
            assert 0.0 < model.logger.name_to_value["train/clip_fraction"] <= 1.0
        else:
            assert "train/clip_fraction" not in model.logger.name_to_value
    assert moved[0.05] < moved[None]


def test_fsp_mask_correction_zeroes_psi_rows() -> None:
    capture = Capture()
    model = DRACO2("MlpPolicy", vec_env(2), variant="cur", **tiny_kwargs("MlpPolicy", eta_schedule=0.5))
    model.learn(64, callback=capture)
    data = capture.rollouts[-1]
    mask = data["br_mask"]
    assert mask.any() and (~mask).any()
    assert np.all(data["advantages"][~mask] == 0.0)
    assert np.any(data["advantages"][mask] != 0.0)
    assert model.fsp_mixer is not None and len(model.fsp_mixer.memory) == 64
    assert model.logger.name_to_value["train/eta"] == pytest.approx(0.5)


def test_fsp_importance_correction_and_harmonic_eta() -> None:
    model = DRACO2(
        "MlpPolicy",
        vec_env(1),
        variant="sht",
        **tiny_kwargs("MlpPolicy", fsp_correction="importance", eta_schedule="harmonic"),
    )
    model.learn(48)
    values = model.logger.name_to_value
    assert values["train/fsp_importance_weight_max"] <= 1.0 / values["train/eta"] + 1e-6
    assert values["train/eta"] == pytest.approx(256.0 / (256.0 + 48))


def test_without_fsp_every_action_is_the_best_response() -> None:
    capture = Capture()
    model = DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy", fsp=False))
    model.learn(32, callback=capture)
    assert model.fsp_mixer is None and capture.rollouts[-1]["br_mask"].all()
    assert model.logger.name_to_value["train/eta"] == 1.0


def test_credit_windows_stop_at_game_boundaries() -> None:
    nu, n_steps = 3, 4
    # One env; timeline = 2 carried positions (only the second one is a real step) + 4 rollout steps.
    valid = np.array([[False, True, True, True, True, True]])
    ends = np.array([[0, 0, 1, 0, 0, 0]], dtype=np.float32)  # rollout step 0 ended a game
    window, mask = credit_windows(valid, ends, n_steps, nu)
    np.testing.assert_array_equal(window[0], [0, 1, 2])
    expected = np.array(
        [
            [False, True, True],  # step 0: the carried real step and itself (same game)
            [False, False, True],  # step 1 starts a new game
            [False, True, True],
            [True, True, True],
        ]
    )
    np.testing.assert_array_equal(mask[0], expected)
    assert mask[..., -1].all()
    with pytest.raises(ValueError, match="nu - 1 \\+ n_steps"):
        credit_windows(valid[:, 1:], ends[:, 1:], n_steps, nu)


def test_credit_window_ends_cover_each_step_once() -> None:
    episode_ends = np.zeros((7, 1))
    episode_ends[1] = 1.0
    is_end, owner = credit_window_ends(episode_ends, nu=3)
    # Ends: the game end (t=1), the rollout end (t=6) and every 3 steps before it (t=3, t=0).
    np.testing.assert_array_equal(np.flatnonzero(is_end[:, 0]), [0, 1, 3, 6])
    np.testing.assert_array_equal(owner[:, 0], [0, 1, 3, 3, 6, 6, 6])
    assert np.all((owner >= np.arange(7)[:, None]) & (owner - np.arange(7)[:, None] <= 2))


class CreditProbe(BaseCallback):
    """Runs the credit multipliers on the processed rollout (a second time) and keeps them."""

    def __init__(self) -> None:
        super().__init__()
        self.multipliers: list[np.ndarray] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, DRACO2)
        buf = model.rollout_buffer
        with th.no_grad():
            phi = model.phi(th.as_tensor(buf.observations.reshape(-1, *buf.obs_shape)))
        phi = phi.reshape(buf.buffer_size, buf.n_envs, -1)
        self.multipliers.append(
            model._credit_multipliers(buf, buf.scaled_payoffs.astype(np.float64), {}, phi)
        )


def test_credit_multipliers_are_one_under_uniform_attention() -> None:
    probe = CreditProbe()
    # With a zero learning rate the assigner stays at its exactly uniform initial attention.
    frozen = DRACO2(
        "MlpPolicy", vec_env(2), variant="dra", **tiny_kwargs("MlpPolicy", credit_learning_rate=0.0)
    )
    frozen.learn(64, callback=probe)
    np.testing.assert_allclose(np.concatenate(probe.multipliers), 1.0, rtol=1e-5)
    probe = CreditProbe()
    trained = DRACO2(
        "MlpPolicy", vec_env(2), variant="dra", **tiny_kwargs("MlpPolicy", credit_learning_rate=0.05)
    )
    trained.learn(160, callback=probe)
    last = probe.multipliers[-1]
    assert np.all(np.isfinite(last)) and np.all(last >= 0.0) and not np.allclose(last, 1.0)


def test_running_scale() -> None:
    scale = RunningScale()
    assert scale.scale == 1.0
    scale.update(np.array([3.0, -4.0]))
    assert scale.scale == pytest.approx(np.sqrt(12.5))
    scale.update(np.zeros(2))
    assert scale.scale == pytest.approx(np.sqrt(6.25))


# ---------------------------------------------------------------------------------------------------------
# Validation and NaN detection
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"learning_rate": -1e-3}, "learning_rate"),
        ({"curiosity_learning_rate": -1.0}, "curiosity_learning_rate"),
        ({"credit_learning_rate": -1.0}, "credit_learning_rate"),
        ({"avg_reward_rate": 0.0}, "avg_reward_rate"),
        ({"avg_reward_rate": 1.5}, "avg_reward_rate"),
        ({"gae_lambda": 1.1}, "gae_lambda"),
        ({"xi": -0.1}, "xi"),
        ({"xi": 1.5}, "xi"),
        ({"nu": 0}, "nu"),
        ({"eta_schedule": 1.5}, "eta"),
        ({"eta_schedule": -0.1}, "eta"),
        ({"eta_schedule": "bogus"}, "eta"),
        ({"eta_c": 0.0}, "eta_c"),
        ({"n_steps": 0}, "n_steps"),
        ({"batch_size": 0}, "batch_size"),
        ({"n_epochs": 0}, "n_epochs"),
        ({"ent_coef": -0.1}, "ent_coef"),
        ({"vf_coef": -0.1}, "vf_coef"),
        ({"max_grad_norm": 0.0}, "max_grad_norm"),
        ({"clip_range": 0.0}, "clip_range"),
        ({"clip_range": 1.5}, "clip_range"),
        ({"clip_range": "0.2"}, "clip_range"),
        ({"extrinsic_weight": -1.0}, "extrinsic_weight"),
        ({"curiosity_coef": -1.0}, "curiosity_coef"),
        ({"fsp_buffer_size": 0}, "fsp_buffer_size"),
        ({"fsp_correction": "none"}, "fsp_correction"),
        ({"variant": "long"}, "variant"),
        ({"preset": "papr"}, r"preset must be one of \['paper'\]"),
        ({"batch_size": 17}, r"batch_size must be at most the rollout size n_steps \* n_envs = 16 \* 1 = 16"),
        ({"policy_kwargs": {"net_arch": "64,64"}}, r"policy_kwargs\['net_arch'\]"),
        ({"policy_kwargs": {"net_arch": [64, -1]}}, r"policy_kwargs\['net_arch'\]"),
        ({"policy_kwargs": {"net_arch": {"pi": [64], "q": [8]}}}, r"policy_kwargs\['net_arch'\]"),
        ({"fsp_kwargs": {"psi_mean_init": (0.5,)}}, "mean_init"),
    ],
)
def test_bad_hyperparameters_raise(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DRACO2("MlpPolicy", vec_env(1), **tiny_kwargs("MlpPolicy", **kwargs))


def test_discrete_action_space_raises() -> None:
    with pytest.raises(ValueError, match="action_space"):
        DRACO2("MlpPolicy", "CartPole-v1", device="cpu")


def test_unknown_policy_alias_raises() -> None:
    with pytest.raises(ValueError, match="CnnPolicy"):
        DRACO2("CnnPolicy", vec_env(1))


@pytest.mark.parametrize(
    ("env_kwargs", "match"),
    [
        ({"nan_reward_at": 5}, "reward from env 0"),
        ({"nan_obs_at": 3}, "observation from env 0"),
        ({"nan_extrinsic": True}, "extrinsic_reward.*env 0"),
    ],
)
def test_non_finite_env_output_raises_naming_the_source(env_kwargs: dict[str, Any], match: str) -> None:
    model = DRACO2("MlpPolicy", vec_env(1, **env_kwargs), variant="dra", **tiny_kwargs("MlpPolicy"))
    with pytest.raises(NonFiniteError, match=match):
        model.learn(32)


def test_diverged_loss_is_reported() -> None:
    model = DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy"))
    model.learn(16)
    with th.no_grad():
        model.policy.value_net.weight.fill_(float("inf"))  # type: ignore[union-attr]
    with pytest.raises(NonFiniteError, match=r"critic values V\(S_t\)"):
        model.learn(16, reset_num_timesteps=False)


@pytest.mark.parametrize("steps", [0, -5, float("nan"), float("inf"), "100"])
def test_learn_rejects_a_bad_budget(steps: Any) -> None:
    model = DRACO2("MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy"))
    with pytest.raises(ValueError, match="total_timesteps must be a number >= 1"):
        model.learn(steps)
