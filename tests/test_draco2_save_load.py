"""DRACO2 save/load: every module, optimiser and running statistic survives; training continues identically."""

from __future__ import annotations

import pathlib
import zipfile
from typing import Any

import numpy as np
import pytest
import torch as th
from test_draco2 import make_env, tiny_kwargs, vec_env

from sb3_draco import DRACO2

CASES = [
    ("sht", "MlpPolicy"),
    ("cur", "MlpPolicy"),
    ("dra", "MlpPolicy"),
    ("dra", "DracoPolicy"),
]


def _flatten_state(state: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten nested (optimizer / extra-state) dicts to ``path -> leaf``."""
    out: dict[str, Any] = {}
    if isinstance(state, dict):
        for key, value in state.items():
            out.update(_flatten_state(value, f"{prefix}.{key}"))
    elif isinstance(state, (list, tuple)):
        for i, value in enumerate(state):
            out.update(_flatten_state(value, f"{prefix}[{i}]"))
    else:
        out[prefix] = state
    return out


def assert_same_state(a: DRACO2, b: DRACO2) -> None:
    params_a, params_b = a.get_parameters(), b.get_parameters()
    assert params_a.keys() == params_b.keys()
    for name in params_a:
        flat_a, flat_b = _flatten_state(params_a[name]), _flatten_state(params_b[name])
        assert flat_a.keys() == flat_b.keys(), name
        for key, value in flat_a.items():
            other = flat_b[key]
            if isinstance(value, th.Tensor):
                assert th.equal(value, other), f"{name}{key}"
            else:
                assert value == other, f"{name}{key}: {value!r} != {other!r}"
    assert a.avg_reward.state_dict() == b.avg_reward.state_dict()
    assert a.payoff_scale.__dict__ == b.payoff_scale.__dict__
    assert a.extrinsic_scale.__dict__ == b.extrinsic_scale.__dict__
    assert a.num_timesteps == b.num_timesteps


@pytest.mark.parametrize(("variant", "policy"), CASES)
def test_save_load_round_trip(tmp_path: pathlib.Path, variant: str, policy: str) -> None:
    history = policy == "DracoPolicy"
    model = DRACO2(
        policy, vec_env(2, history=history), variant=variant, **tiny_kwargs(policy, eta_schedule=0.5)
    )
    model.learn(96)
    expected = {"policy", "policy.optimizer"}
    if variant != "sht":
        expected |= {"curiosity", "curiosity_optimizer"}
    if variant == "dra":
        expected |= {"credit_assigner", "credit_optimizer", "credit_replay"}
    expected.add("fsp_module")
    assert set(model.get_parameters()) == expected
    path = tmp_path / "draco2.zip"
    model.save(path)

    loaded = DRACO2.load(path, env=vec_env(2, history=history), device="cpu")
    assert loaded.variant == variant and loaded.xi == model.xi and loaded.nu == model.nu
    assert_same_state(model, loaded)
    assert loaded.avg_reward.initialized and loaded.avg_reward.value == model.avg_reward.value
    assert model.fsp_mixer is not None and loaded.fsp_mixer is not None
    assert len(loaded.fsp_mixer.memory) == len(model.fsp_mixer.memory) > 0
    np.testing.assert_array_equal(loaded.fsp_mixer.memory.observations, model.fsp_mixer.memory.observations)
    if variant != "sht":
        assert loaded.curiosity is not None
        # Still shared after loading: one extractor for actor, critic and curiosity.
        assert loaded.curiosity.feature_net is loaded.policy.features_extractor

    # Identical deterministic predictions, also without an env.
    obs = np.stack([make_env(history).observation_space.sample() for _ in range(8)])
    a_model, _ = model.predict(obs, deterministic=True)
    a_loaded, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a_model, a_loaded)
    no_env = DRACO2.load(path, device="cpu")
    np.testing.assert_array_equal(no_env.predict(obs, deterministic=True)[0], a_model)

    # Identical continued training: same fresh env, same seeds -> same parameters and statistics.
    for m in (model, loaded):
        m.set_env(vec_env(2, history=history, seed=11))
        m.set_random_seed(123)
        m.learn(64, reset_num_timesteps=False)
    assert_same_state(model, loaded)


def test_save_load_without_fsp_and_with_importance(tmp_path: pathlib.Path) -> None:
    plain = DRACO2("MlpPolicy", vec_env(1), variant="cur", **tiny_kwargs("MlpPolicy", fsp=False))
    plain.learn(32)
    assert "fsp_module" not in plain.get_parameters()
    plain.save(tmp_path / "plain.zip")
    assert_same_state(plain, DRACO2.load(tmp_path / "plain.zip", device="cpu"))

    weighted = DRACO2(
        "MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy", fsp_correction="importance")
    )
    weighted.learn(32)
    weighted.save(tmp_path / "weighted.zip")
    loaded = DRACO2.load(tmp_path / "weighted.zip", env=vec_env(1), device="cpu")
    assert loaded.fsp_correction == "importance"
    for m in (weighted, loaded):
        m.set_env(vec_env(1, seed=4))
        m.set_random_seed(5)
        m.learn(32, reset_num_timesteps=False)
    assert_same_state(weighted, loaded)


def test_save_load_with_clip_range(tmp_path: pathlib.Path) -> None:
    model = DRACO2(
        "MlpPolicy", vec_env(1), variant="sht", **tiny_kwargs("MlpPolicy", clip_range=0.1, n_epochs=3)
    )
    model.learn(32)
    model.save(tmp_path / "clipped.zip")
    loaded = DRACO2.load(tmp_path / "clipped.zip", env=vec_env(1), device="cpu")
    assert loaded.clip_range == 0.1 and loaded.n_epochs == 3
    assert_same_state(model, loaded)
    for m in (model, loaded):
        m.set_env(vec_env(1, seed=4))
        m.set_random_seed(5)
        m.learn(32, reset_num_timesteps=False)
    assert_same_state(model, loaded)
    default = DRACO2("MlpPolicy", vec_env(1), **tiny_kwargs("MlpPolicy"))
    default.save(tmp_path / "default.zip")
    assert DRACO2.load(tmp_path / "default.zip", device="cpu").clip_range is None


def test_set_parameters_rejects_missing_modules(tmp_path: pathlib.Path) -> None:
    model = DRACO2("MlpPolicy", vec_env(1), variant="dra", **tiny_kwargs("MlpPolicy"))
    params = model.get_parameters()
    del params["credit_assigner"]
    with pytest.raises(ValueError, match="credit_assigner"):
        model.set_parameters(params, exact_match=True)  # type: ignore[arg-type]


def test_per_dimension_initial_std_with_fsp(tmp_path: pathlib.Path) -> None:
    """A per-dimension ``log_diag_init`` reaches the actor and psi (FSP on), and survives save/load."""
    kwargs = tiny_kwargs("MlpPolicy")
    dims = int(np.prod(vec_env(1).action_space.shape))
    init = tuple(-1.0 - 0.5 * i for i in range(dims))
    kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], "log_diag_init": init}
    model = DRACO2("MlpPolicy", vec_env(1), variant="dra", **kwargs)
    assert model.fsp_mixer is not None
    np.testing.assert_allclose(model.fsp_mixer.psi.log_std.detach().numpy(), init, rtol=0, atol=1e-7)
    obs = th.as_tensor(vec_env(1).reset(), dtype=th.float32)
    std = model.policy.get_distribution(obs).distribution.stddev.detach().numpy()[0]
    np.testing.assert_allclose(std, np.exp(init), rtol=1e-5)
    model.learn(32)
    model.save(tmp_path / "per_dim.zip")
    loaded = DRACO2.load(tmp_path / "per_dim.zip", device="cpu")
    assert tuple(loaded.policy.log_diag_init) == init
    assert_same_state(model, loaded)
    with pytest.raises(ValueError, match="log_diag_init"):
        DRACO2(
            "MlpPolicy", vec_env(1), **{**kwargs, "policy_kwargs": {"log_diag_init": (-1.0,) * (dims + 1)}}
        )


def test_light_save_drops_the_memories_and_plays_the_same(tmp_path: pathlib.Path) -> None:
    model = DRACO2("MlpPolicy", vec_env(2), variant="dra", **tiny_kwargs("MlpPolicy", fsp_buffer_size=4000))
    model.learn(512)
    model.save(tmp_path / "full")
    model.save(tmp_path / "light", light=True)
    full, light = tmp_path / "full.zip", tmp_path / "light.zip"
    with zipfile.ZipFile(full) as a, zipfile.ZipFile(light) as b:
        assert "credit_replay.pth" in a.namelist() and "credit_replay.pth" not in b.namelist()
        # psi's reservoir (512 pairs of 5 floats here) is gone from the FSP state.
        assert b.getinfo("fsp_module.pth").file_size < a.getinfo("fsp_module.pth").file_size - 512 * 5 * 4
        assert b.getinfo("data").file_size <= a.getinfo("data").file_size
    assert model.fsp_mixer is not None and model.fsp_mixer.save_memory  # restored after the light save
    restored = DRACO2.load(light, env=vec_env(2), device="cpu")
    assert restored.fsp_mixer is not None and len(restored.fsp_mixer.memory) == 0
    assert restored.credit_replay is not None and int(restored.credit_replay.size) == 0
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 3)).astype(np.float32)
    np.testing.assert_array_equal(
        restored.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    restored.learn(64)  # trains on from empty memories
    assert len(restored.fsp_mixer.memory) > 0


def test_load_names_a_missing_corrupt_or_foreign_file(tmp_path: pathlib.Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nothing\.zip does not exist"):
        DRACO2.load(tmp_path / "nothing")
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match=r"corrupt.zip is not a saved model \(not a valid zip archive"):
        DRACO2.load(corrupt)
    from stable_baselines3 import A2C

    A2C("MlpPolicy", make_env()).save(tmp_path / "a2c")
    with pytest.raises(ValueError, match=r"a2c\.zip was not saved by DRACO2"):
        DRACO2.load(tmp_path / "a2c.zip")
