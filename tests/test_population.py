"""Tests of lock-step population training: several real learners in the same games."""

from __future__ import annotations

import csv
import json
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_draco.envs import AuctionConfig
from sb3_draco.population import LearnerSpec, PopulationSpec, get_scenario
from sb3_draco.population.hub import PopulationError
from sb3_draco.population.runner import PopulationRunner
from sb3_draco.population.schema import GAME_COLUMNS

SMALL_NET = {"net_arch": [16]}
DRACO_FAST = {
    "n_steps": 8,
    "policy_kwargs": {"net_arch": [16], "features_extractor_kwargs": {"features_dim": 16}},
}


def mixed_spec(n_games: int = 2, game_length: int = 25) -> PopulationSpec:
    config = AuctionConfig.paper_fp(game_length=game_length)
    return PopulationSpec(
        config=config,
        learners=(
            LearnerSpec("dra", "draco2-dra", (0, 1), hyperparams={**DRACO_FAST, "nu": 4}),
            LearnerSpec(
                "ppo", "ppo", (2,), hyperparams={"n_steps": 8, "batch_size": 16, "policy_kwargs": SMALL_NET}
            ),
            LearnerSpec(
                "sac",
                "sac",
                (3,),
                hyperparams={
                    "learning_starts": 10,
                    "batch_size": 16,
                    "buffer_size": 500,
                    "policy_kwargs": SMALL_NET,
                },
            ),
            LearnerSpec("bots", "scripted:random", (4, 5)),
        ),
        n_games=n_games,
        history=4,
        name="mixed-test",
    )


class StepLog(BaseCallback):
    """Records what the learner's own learn() loop sees at every step (a real SB3 callback)."""

    def __init__(self) -> None:
        super().__init__(0)
        self.rewards: list[np.ndarray] = []
        self.acted: list[list[bool]] = []
        self.obs_shapes: list[tuple[int, ...]] = []

    def _on_step(self) -> bool:
        self.rewards.append(np.array(self.locals["rewards"], dtype=np.float64))
        self.acted.append([bool(i["acted"]) for i in self.locals["infos"]])
        self.obs_shapes.append(tuple(np.asarray(self.locals["new_obs"]).shape))
        return True


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_mixed_population_lockstep_accounting(tmp_path: Path) -> None:
    spec = mixed_spec()
    logs = {name: StepLog() for name in ("dra", "ppo", "sac")}
    steps = 60
    runner = PopulationRunner(spec, seed=3, steps=steps, out_dir=tmp_path, progress=False, tensorboard=False)
    runner.callbacks = {name: [cb] for name, cb in logs.items()}
    threads = th.get_num_threads()
    result = runner.run()
    assert th.get_num_threads() == threads  # the process-wide thread count is restored
    assert result.steps == steps
    rows = read_rows(tmp_path / "games.csv")
    assert list(rows[0]) == list(GAME_COLUMNS)
    # 60 steps of 25-step games: 2 games per slot ended, 6 bidders, 2 slots.
    assert len(rows) == 2 * 2 * 6 == result.rows
    seats_of = {"dra": [0, 1], "ppo": [2], "sac": [3]}
    for name, log in logs.items():
        # Exactly one observation per engine step for every seat of every game, none skipped or repeated.
        assert len(log.rewards) == steps
        m = len(seats_of[name])
        assert all(shape[0] == spec.n_games * m for shape in log.obs_shapes)
        rewards = np.stack(log.rewards).reshape(steps, spec.n_games, m)
        acted = np.array(log.acted).reshape(steps, spec.n_games, m)
        for j, seat in enumerate(seats_of[name]):
            for slot in range(spec.n_games):
                mine = [r for r in rows if int(r["seat"]) == seat and int(r["slot"]) == slot]
                # Rewards of the ended games add up to the games' payoffs (float32 rewards)
                ended = sum(float(r["game_payoff"]) for r in mine)
                np.testing.assert_allclose(rewards[:50, slot, j].sum(), ended, rtol=1e-4, atol=1e-3)
                # every decision the seat had was handed to the learner
                assert acted[:50, slot, j].sum() == sum(int(r["decisions"]) for r in mine)
    # Money flow: the bidders' payoffs of a game are the welfare column.
    for slot in range(spec.n_games):
        for game in (0, 1):
            mine = [r for r in rows if int(r["slot"]) == slot and int(r["game"]) == game]
            np.testing.assert_allclose(
                sum(float(r["game_payoff"]) for r in mine), float(mine[0]["welfare"]), rtol=1e-12
            )
    assert (tmp_path / "done.json").is_file()
    assert {p.name for p in (tmp_path / "models").iterdir()} == {
        "dra.zip",
        "ppo.zip",
        "sac.zip",
        "models.json",
    }
    index = json.loads((tmp_path / "models" / "models.json").read_text())
    assert index["save_form"] == "full" and set(index["models"]) == {"dra", "ppo", "sac"}
    assert index["models"]["dra"] == {
        "file": "dra.zip",
        "class": "DRACO2",
        "bytes": (tmp_path / "models" / "dra.zip").stat().st_size,
    }


def test_seeded_runs_are_identical(tmp_path: Path) -> None:
    spec = mixed_spec()
    outs = []
    for k in range(2):
        PopulationRunner(
            spec, seed=7, steps=40, out_dir=tmp_path / str(k), progress=False, tensorboard=False
        ).run()
        outs.append(
            ((tmp_path / str(k) / "games.csv").read_text(), (tmp_path / str(k) / "train.csv").read_text())
        )
    assert outs[0] == outs[1]
    PopulationRunner(
        spec, seed=8, steps=40, out_dir=tmp_path / "other", progress=False, tensorboard=False
    ).run()
    assert (tmp_path / "other" / "games.csv").read_text() != outs[0][0]


class Boom(BaseCallback):
    def __init__(self, at: int) -> None:
        super().__init__(0)
        self.at = at
        self.calls = 0

    def _on_step(self) -> bool:
        self.calls += 1
        if self.calls == self.at:
            raise RuntimeError("deliberate failure inside the learner")
        return True


class StopEarly(BaseCallback):
    def __init__(self, at: int) -> None:
        super().__init__(0)
        self.at = at
        self.calls = 0

    def _on_step(self) -> bool:
        self.calls += 1
        return self.calls < self.at


def _run_in_thread(fn: Any, timeout: float = 120.0) -> dict[str, Any]:
    out: dict[str, Any] = {}

    def target() -> None:
        try:
            out["result"] = fn()
        except BaseException as exc:
            out["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), "the population run hung"
    return out


def test_a_learner_that_raises_stops_the_run_with_a_clear_error(tmp_path: Path) -> None:
    runner = PopulationRunner(
        mixed_spec(), seed=0, steps=200, out_dir=tmp_path, progress=False, tensorboard=False
    )
    runner.callbacks = {"ppo": [Boom(at=15)]}
    out = _run_in_thread(runner.run)
    err = out.get("error")
    assert isinstance(err, PopulationError), out
    assert "learner 'ppo' failed" in str(err) and "deliberate failure" in str(err)


def test_a_learner_that_stops_early_is_frozen_and_the_others_go_on(tmp_path: Path) -> None:
    runner = PopulationRunner(
        mixed_spec(), seed=0, steps=60, out_dir=tmp_path, progress=False, tensorboard=False
    )
    runner.callbacks = {"sac": [StopEarly(at=10)]}
    out = _run_in_thread(runner.run)
    assert "error" not in out, out.get("error")
    assert out["result"].steps == 60
    assert runner.models["sac"].num_timesteps == 10 * 2
    assert runner.models["ppo"].num_timesteps == 60 * 2


def test_scenarios_build_and_reject_bad_names() -> None:
    spec = get_scenario("sp-all-cur-fairness", n_games=4)
    assert spec.config.mechanism == "second_price" and spec.config.extrinsic_signal == "fairness"
    assert [ls.algo for ls in spec.learners] == ["draco2-cur"] * 6
    with pytest.raises(ValueError, match="scenario 'fp-hetero' is unknown"):
        get_scenario("fp-hetero")


def test_bad_populations_are_rejected() -> None:
    config = AuctionConfig.paper_fp()
    with pytest.raises(ValueError, match=r"seats \[5\] have no owner"):
        PopulationSpec(config=config, learners=(LearnerSpec("a", "ppo", (0, 1, 2, 3, 4)),))
    with pytest.raises(ValueError, match="seat 1 is owned by both"):
        PopulationSpec(
            config=config,
            learners=(LearnerSpec("a", "ppo", (0, 1)), LearnerSpec("b", "a2c", (1, 2, 3, 4, 5))),
        )
    with pytest.raises(ValueError, match=r"seat 6 is invalid: must be an integer in \[0, 5\]"):
        PopulationSpec(config=config, learners=(LearnerSpec("a", "ppo", (0, 1, 2, 3, 4, 5, 6)),))
    bad_algo = PopulationSpec(config=config, learners=(LearnerSpec("a", "ppo2", (0, 1, 2, 3, 4, 5)),))
    with pytest.raises(ValueError, match="algorithm 'ppo2' is unknown"):
        PopulationRunner(bad_algo, steps=10)
    bad_hp = PopulationSpec(
        config=config, learners=(LearnerSpec("a", "ppo", (0, 1, 2, 3, 4, 5), hyperparams={"nsteps": 3}),)
    )
    with pytest.raises(ValueError, match=r"hyperparameter\(s\) \['nsteps'\] are unknown for 'ppo'"):
        PopulationRunner(bad_hp, steps=10)
    bad_bot = PopulationSpec(
        config=config, learners=(LearnerSpec("a", "scripted:nobody", (0, 1, 2, 3, 4, 5)),)
    )
    with pytest.raises(ValueError, match="make_bidder: name='nobody' is invalid"):
        PopulationRunner(bad_bot, steps=10)
    good = PopulationSpec(config=config, learners=(LearnerSpec("a", "ppo", (0, 1, 2, 3, 4, 5)),))
    for threads in (0, True, 1.5):
        with pytest.raises(ValueError, match=rf"torch_threads={threads!r} is invalid: must be None"):
            PopulationRunner(good, steps=10, torch_threads=threads)  # type: ignore[arg-type]


RESUME_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_population import mixed_spec
from sb3_draco.population.runner import PopulationRunner
PopulationRunner(mixed_spec(game_length=10), seed=3, steps=100000, out_dir={out!r}, checkpoint_every=10, progress=False,
                 tensorboard=False).run()
"""


def test_resume_after_kill_9_repeats_no_row_and_loses_none(tmp_path: Path) -> None:
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    code = RESUME_SCRIPT.format(tests=str(Path(__file__).parent), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "OMP_NUM_THREADS": "1"})
    meta = out / "checkpoint" / "meta.json"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if meta.is_file() and json.loads(meta.read_text())["step"] >= 20:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    checkpoint_step = json.loads(meta.read_text())["step"]
    assert json.loads(meta.read_text())["save_form"] == "full"
    steps = checkpoint_step + 15
    ref = PopulationRunner(
        mixed_spec(game_length=10),
        seed=3,
        steps=steps,
        out_dir=tmp_path / "ref",
        progress=False,
        tensorboard=False,
    )
    ref.run()
    result = PopulationRunner(
        mixed_spec(game_length=10),
        seed=3,
        steps=steps,
        out_dir=out,
        checkpoint_every=10,
        progress=False,
        tensorboard=False,
    ).run(resume=True)
    assert result.steps == steps
    ref_rows, rows = read_rows(tmp_path / "ref" / "games.csv"), read_rows(out / "games.csv")
    keys = [(r["slot"], r["game"], r["seat"]) for r in rows]
    assert len(keys) == len(set(keys)), "duplicated metric rows after resume"
    assert keys == [(r["slot"], r["game"], r["seat"]) for r in ref_rows], "missing metric rows after resume"
    before = [r for r in rows if int(r["step"]) <= checkpoint_step]
    assert before and before == [r for r in ref_rows if int(r["step"]) <= checkpoint_step]


class FirstWeights(BaseCallback):
    """Keeps a copy of the policy's parameters as the learner's learn() loop starts."""

    def __init__(self) -> None:
        super().__init__(0)
        self.weights: th.Tensor | None = None

    def _on_training_start(self) -> None:
        self.weights = th.nn.utils.parameters_to_vector(self.model.policy.parameters()).detach().clone()

    def _on_step(self) -> bool:
        return True


def test_every_learner_gets_its_own_seed(tmp_path: Path) -> None:
    ppo = {"n_steps": 8, "batch_size": 16, "policy_kwargs": SMALL_NET}
    spec = PopulationSpec(
        config=AuctionConfig.paper_fp(game_length=10),
        learners=(
            LearnerSpec("a", "ppo", (0,), hyperparams=ppo),
            LearnerSpec("b", "ppo", (1,), hyperparams=ppo),
            LearnerSpec("c", "ppo", (2,), hyperparams=ppo),
            LearnerSpec("bots", "scripted:random", (3, 4, 5)),
        ),
        n_games=2,
        history=4,
        name="seeds-test",
    )
    seen: dict[int, list[int]] = {}
    for seed in (7, 8):
        logs = {name: FirstWeights() for name in ("a", "b", "c")}
        runner = PopulationRunner(
            spec,
            seed=seed,
            steps=8,
            out_dir=tmp_path / str(seed),
            progress=False,
            tensorboard=False,
            callbacks={k: [v] for k, v in logs.items()},
        )
        runner.run()
        seen[seed] = [int(runner.models[name].seed) for name in ("a", "b", "c")]
        # Same algorithm, same hyperparameters: only the seed can tell their first weights apart.
        first = [logs[name].weights for name in ("a", "b", "c")]
        assert all(w is not None for w in first)
        assert not th.equal(first[0], first[1]) and not th.equal(first[1], first[2])
    for seeds in seen.values():
        assert len(set(seeds)) == 3
    assert set(seen[7]).isdisjoint(seen[8])


def test_the_default_thread_count_follows_the_users_choice(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sb3_draco.population import runner

    spec = mixed_spec()
    previous = th.get_num_threads()
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    try:
        th.set_num_threads(runner._THREADS_AT_IMPORT)  # as torch started: no choice of the user
        assert PopulationRunner(spec, out_dir=tmp_path).torch_threads == runner.available_cores()
        th.set_num_threads(1 if runner._THREADS_AT_IMPORT != 1 else 2)
        assert PopulationRunner(spec, out_dir=tmp_path).torch_threads == th.get_num_threads()
        th.set_num_threads(runner._THREADS_AT_IMPORT)
        monkeypatch.setenv("OMP_NUM_THREADS", str(runner._THREADS_AT_IMPORT))
        assert PopulationRunner(spec, out_dir=tmp_path).torch_threads == runner._THREADS_AT_IMPORT
    finally:
        th.set_num_threads(previous)
    assert PopulationRunner(spec, out_dir=tmp_path, torch_threads=3).torch_threads == 3
