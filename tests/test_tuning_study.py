"""Studies in one process: the SQLite default, seeding, the budget, pruning, NaN trials, two objectives, export."""

from __future__ import annotations

import json
from pathlib import Path

import optuna
import pytest
import torch as th
from optuna.trial import TrialState

from sb3_draco.common.hyperparams import load_hyperparams
from sb3_draco.tuning.__main__ import main as tune_main
from sb3_draco.tuning.evaluation import build_opponents, evaluate, parse_opponents
from sb3_draco.tuning.export import best_trial, export_trial
from sb3_draco.tuning.objective import TuneObjective, TuneSettings
from sb3_draco.tuning.reruns import rerun
from sb3_draco.tuning.space import space_from_dict
from sb3_draco.tuning.storage import default_storage_url, make_storage
from sb3_draco.tuning.study import make_pruner, make_sampler, open_study, run_worker

optuna.logging.set_verbosity(optuna.logging.WARNING)

#: A tiny trial: 256 training steps on 2 games, evaluations on 2 games at steps 128 and 256.
TINY = ["--steps", "256", "--n-games", "2", "--eval-every", "128", "--eval-games", "2"]


def _tune(tmp: Path, *extra: str) -> int:
    return tune_main(["tune", "--scenario", "fp-hetero-payoff", *TINY, "--out", str(tmp), *extra])


def _load(tmp: Path, name: str = "fp-hetero-payoff-draco2-dra-payoff") -> optuna.Study:
    return optuna.load_study(study_name=name, storage=make_storage(default_storage_url(tmp)))


def test_sqlite_default_export_and_train_round_trip(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert _tune(out, "--n-trials", "2") == 0
    assert (out / "tune.db").is_file()
    study = _load(out)
    trials = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(trials) == 2
    for t in trials:
        assert isinstance(t.user_attrs["seed"], int)
        assert t.user_attrs["command"].startswith("sb3-draco tune ")
        assert (
            "--scenario fp-hetero-payoff" in t.user_attrs["command"]
            and "--steps 256" in t.user_attrs["command"]
        )
        assert {"torch", "stable_baselines3", "optuna", "sb3_draco"} <= set(t.user_attrs["versions"])
        assert sorted(t.intermediate_values) == [128, 256]  # the final evaluation is reported too
        assert [row[0] for row in t.user_attrs["evaluations"]] == [128, 256]
    assert study.user_attrs["settings"]["opponents"] == parse_opponents(None, _config())
    summary = json.loads(capsys.readouterr().out)
    assert summary["best_trial"] == study.best_trial.number
    for name in ("history", "importances", "intermediate", "slice_backoff_threshold"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000

    tuned = load_hyperparams(out / "best.yaml")
    best = study.best_trial
    assert tuned.algo == "draco2-dra"
    assert tuned.config["backoff_threshold"] == pytest.approx(best.params["backoff_threshold"])
    assert tuned.hyperparams["learning_rate"] == pytest.approx(best.params["learning_rate"])
    assert tuned.meta["trial"] == best.number and tuned.meta["seed"] == best.user_attrs["seed"]
    assert tuned.meta["values"]["payoff"] == pytest.approx(best.value)

    # The exported file is what `sb3-draco train --hyperparams FILE` reads: one DRA learner on seat 0 among
    # scripted bidders (a whole game, 150 engine steps, so that the run records one).
    from sb3_draco.cli import main as cli_main

    population = tmp_path / "pop.yaml"
    population.write_text(
        "config: paper_fp\nn_games: 2\nhistory: 8\nlearners:\n  - {name: dra, algo: draco2-dra, seats: [0]}\n"
        "  - {name: bots, algo: 'scripted:random', seats: [1, 2, 3, 4, 5]}\n",
        encoding="utf-8",
    )
    run = tmp_path / "train"
    train = ["train", "--population", str(population), "--hyperparams", str(out / "best.yaml")]
    code = cli_main(
        [*train, "--steps", "155", "--seeds", "1", "--out", str(run), "--no-tensorboard", "--quiet"]
    )
    assert code == 0
    recorded = json.loads((run / "run.json").read_text(encoding="utf-8"))["population"]
    thresholds = recorded["config"]["backoff_threshold"]
    assert thresholds[0] == pytest.approx(best.params["backoff_threshold"])
    assert thresholds[1:] == [0.1] * 5  # the tuned threshold is the tuned learner's own
    (dra,) = [ls for ls in recorded["learners"] if ls["algo"] == "draco2-dra"]
    assert dra["hyperparams"]["learning_rate"] == pytest.approx(best.params["learning_rate"])


def _config():  # the scenario's game
    from sb3_draco.population.scenarios import scenario_config

    return scenario_config("fp-hetero-payoff")


def test_seeded_studies_repeat_and_the_budget_is_global(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    short = ("--no-plots", "--steps", "64", "--eval-every", "64")
    assert _tune(a, "--n-trials", "2", *short) == 0
    assert _tune(b, "--n-trials", "2", *short) == 0
    ta, tb = _load(a).trials, _load(b).trials
    assert [t.params for t in ta] == [t.params for t in tb]
    assert [t.value for t in ta] == [t.value for t in tb]
    assert [t.user_attrs["seed"] for t in ta] == [t.user_attrs["seed"] for t in tb]
    # A trial re-run with its own seed gives its value again; another threshold gives another run.
    study = _load(a)
    (again,) = rerun(study, 1)
    assert again.values[0] == study.trials[1].value
    (other,) = rerun(study, 1, overrides={"backoff_threshold": 0.1})
    assert other.converted.config["backoff_threshold"] == 0.1
    # The budget counts the study's trials, not this worker's: a second worker with the same budget runs none.
    assert _tune(a, "--n-trials", "2", *short) == 0
    assert len(_load(a).trials) == 2
    assert _tune(a, "--n-trials", "3", *short) == 0
    assert len(_load(a).trials) == 3


def _study(tmp: Path, settings: TuneSettings, space, pruner: str = "median") -> optuna.Study:
    storage = make_storage(default_storage_url(tmp))
    sampler = make_sampler("random", 0)
    return open_study(
        storage,
        "s",
        settings,
        space,
        sampler,
        make_pruner(pruner, settings, n_startup_trials=1, n_warmup_steps=0),
    )


def test_pruner_stops_a_deliberately_bad_trial(tmp_path: Path) -> None:
    # A seat that never submits (threshold 0.99, alpha pinned at 0.5 by a tiny std) receives no payment, so the
    # Jain index of the six seats' payments is clearly lower than with a seat that bids.
    settings = TuneSettings(
        scenario="fp-hetero-fairness",
        algo="draco2-dra",
        steps=512,
        n_games=4,
        eval_every=256,
        eval_games=4,
        objective="fairness",
    )
    names = [p for p in space_from_dict("draco2-dra", {}).names if p != "backoff_threshold"]
    space = space_from_dict(
        "draco2-dra",
        {
            **dict.fromkeys(names),  # everything else: the learner's defaults
            "backoff_threshold": {"low": 0.0, "high": 0.99},
            "log_diag_init": {"low": -5.0, "high": 0.0},
        },
    )
    study = _study(tmp_path, settings, space)
    study.enqueue_trial({"backoff_threshold": 0.1, "log_diag_init": 0.0})
    study.enqueue_trial({"backoff_threshold": 0.99, "log_diag_init": -5.0})
    report = run_worker(study, TuneObjective(settings, space), n_trials=2, log=lambda _: None)
    assert report.trials == [0, 1]
    good, bad = study.trials
    assert good.state == TrialState.COMPLETE
    assert bad.state == TrialState.PRUNED
    assert "MedianPruner at step 256" in bad.user_attrs["pruned_reason"]
    assert [row[0] for row in bad.user_attrs["evaluations"]] == [256]  # training stopped at the first report
    assert bad.intermediate_values[256] < good.intermediate_values[256]


def test_nan_trial_is_pruned_with_its_reason(tmp_path: Path) -> None:
    settings = TuneSettings(
        scenario="fp-hetero-payoff", algo="draco2-dra", steps=256, n_games=2, eval_games=2
    )
    space = space_from_dict("draco2-dra", {})
    study = _study(tmp_path, settings, space, pruner="none")
    study.enqueue_trial({"learning_rate": 1e10}, skip_if_exists=False)
    with pytest.warns(UserWarning, match="learning_rate"):  # Optuna: the enqueued value is out of range
        run_worker(study, TuneObjective(settings, space), n_trials=1, log=lambda _: None)
    (trial,) = study.trials
    assert trial.state == TrialState.PRUNED
    assert trial.user_attrs["pruned_reason"].startswith("training diverged: ")
    assert "non-finite" in trial.user_attrs["pruned_reason"]
    assert trial.params["learning_rate"] == 1e10
    # A value the learner's constructor refuses (xi must be in [0, 1]) prunes the trial before any training.
    study.enqueue_trial({"xi": 1.5}, skip_if_exists=False)
    with pytest.warns(UserWarning, match="xi"):
        run_worker(study, TuneObjective(settings, space), n_trials=2, log=lambda _: None)
    rejected = study.trials[1]
    assert rejected.state == TrialState.PRUNED
    assert rejected.user_attrs["pruned_reason"].startswith("the learner rejected the hyperparameters: ")
    assert "xi" in rejected.user_attrs["pruned_reason"] and "evaluations" not in rejected.user_attrs


def test_only_nan_and_inf_count_as_divergence() -> None:
    from sb3_draco.common.nan_guard import NonFiniteError
    from sb3_draco.tuning.objective import _is_divergence

    assert _is_divergence(NonFiniteError("loss"))
    assert _is_divergence(ValueError("mean_actions contains 3 non-finite value(s) (NaN/inf)"))
    assert _is_divergence(ValueError("found invalid values: tensor([nan])"))
    # A bug (here the message of a numpy broadcasting error) is not a bad trial: it must surface.
    assert not _is_divergence(
        ValueError("could not broadcast input array from shape (4,1,2) into shape (4,2,6)")
    )
    assert not _is_divergence(KeyError("info"))


def test_payoff_and_fairness_pareto_front(tmp_path: Path) -> None:
    out = tmp_path / "mo"
    code = _tune(out, "--objective", "both", "--n-trials", "3", "--population-size", "2", "--steps", "128")
    assert code == 0
    study = _load(out, "fp-hetero-payoff-draco2-dra-both")
    assert study.user_attrs["metrics"] == ["payoff", "jain"]
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(complete) == 3 and all(len(t.values) == 2 and 0 < t.values[1] <= 1 for t in complete)
    assert (out / "plots" / "pareto.png").stat().st_size > 1000
    chosen = best_trial(study)
    assert chosen.values[0] == max(t.values[0] for t in study.best_trials)
    pareto = sorted((out / "pareto").glob("trial_*.yaml"))
    assert len(pareto) == len(study.best_trials)
    assert load_hyperparams(out / "best.yaml").meta["values"].keys() == {"payoff", "jain"}


def test_samplers_and_pruners() -> None:
    settings = TuneSettings(scenario="fp-hetero-payoff", algo="draco2-dra", steps=1000, eval_every=250)
    both = TuneSettings(scenario="fp-hetero-payoff", algo="draco2-dra", steps=1000, objective="both")
    assert isinstance(make_sampler("auto", 0, n_objectives=1), optuna.samplers.TPESampler)
    assert isinstance(make_sampler("auto", 0, n_objectives=2), optuna.samplers.NSGAIISampler)
    assert isinstance(make_sampler("random", 0), optuna.samplers.RandomSampler)
    assert isinstance(make_pruner("halving", settings), optuna.pruners.SuccessiveHalvingPruner)
    assert isinstance(make_pruner("hyperband", settings), optuna.pruners.HyperbandPruner)
    assert isinstance(
        make_pruner("median", both), optuna.pruners.NopPruner
    )  # Optuna cannot prune two objectives
    with pytest.raises(ValueError, match="sampler='cmaes' is invalid"):
        make_sampler("cmaes", 0)
    with pytest.raises(ValueError, match="objective='revenue' is invalid"):
        TuneSettings(scenario="fp-hetero-payoff", algo="draco2-dra", steps=10, objective="revenue")
    with pytest.raises(ValueError, match="steps=0 is invalid"):
        TuneSettings(scenario="fp-hetero-payoff", algo="draco2-dra", steps=0)
    assert settings.eval_steps == [250, 500, 750, 1000]


def test_joining_with_other_settings_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "j"
    assert _tune(out, "--n-trials", "0", "--no-plots") == 0  # creates the study, runs nothing
    code = _tune(out, "--n-trials", "1", "--no-plots", "--steps", "300")
    err = capsys.readouterr().err
    assert code == 2
    assert "was created with other settings" in err and "steps: study 256, worker 300" in err
    assert "Traceback" not in err
    space = tmp_path / "space.yaml"
    space.write_text("xi: {low: 0.0, high: 0.5}\n", encoding="utf-8")
    assert _tune(out, "--n-trials", "1", "--no-plots", "--space", str(space)) == 2
    assert "other space" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--storage", "postgres:/oops"], "not a valid database URL"),
        (["--storage", "postgresql+psycopg2://u:pw@127.0.0.1:1/db"], "cannot connect to the database"),
        (["--scenario", "fp-nope"], "scenario 'fp-nope' is unknown"),
        (["--algo", "dqn"], "algorithm 'dqn' is unknown"),
        (["--opponents", "random,bogus,random,random,random"], "opponent 'bogus' is unknown"),
        (["--opponents", "random,random"], "2 entries given: the game has 5 opponent seats"),
    ],
)
def test_cli_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], match: str
) -> None:
    code = tune_main(["tune", "--scenario", "fp-hetero-payoff", *TINY, "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert match in err and err.startswith("sb3-draco tune: error:")
    assert "Traceback" not in err and "pw@" not in err


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("backoff_treshold: {low: 0.0, high: 0.5}\n", "unknown parameter name(s) ['backoff_treshold']"),
        ("xi: {low: 0.4, high: 0.4}\n", "range is empty"),
        ("learning_rate: {low: 0.01, high: 0.001}\n", "range is inverted"),
    ],
)
def test_cli_bad_space_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, match: str
) -> None:
    space = tmp_path / "space.yaml"
    space.write_text(text, encoding="utf-8")
    assert _tune(tmp_path / "o", "--space", str(space)) == 2
    err = capsys.readouterr().err
    assert match in err and "space.yaml" in err and "Traceback" not in err


def test_argparse_rejects_negative_budget(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        tune_main(["tune", "--scenario", "fp-hetero-payoff", "--n-trials", "-1"])
    assert info.value.code == 2
    assert "must be >= 0" in capsys.readouterr().err


def test_evaluation_is_fixed_and_leaves_training_streams_alone(tmp_path: Path) -> None:
    from sb3_draco.envs import AuctionVecEnv
    from sb3_draco.population.learners import build_learner

    config = _config()
    opponents = build_opponents(parse_opponents(None, config))
    env = AuctionVecEnv(config, n_games=2, seat=0, opponents=opponents, history=8, seed=5)
    model = build_learner("ppo", env, {"n_steps": 16, "batch_size": 32}, seed=0)
    before = th.random.get_rng_state()
    first = evaluate(model, env, seed=11)
    second = evaluate(model, env, seed=11)
    assert th.equal(before, th.random.get_rng_state())
    assert first == second and first.n_games == 2 and first.n_episodes >= 2
    nan = evaluate(model, env, seed=11, max_steps=1)
    assert nan.n_games == 0 and nan.jain != nan.jain  # NaN: no game ended


def test_evaluation_counts_every_game_once_though_clocks_drift() -> None:
    from sb3_draco.envs import AuctionConfig, AuctionVecEnv
    from sb3_draco.population.learners import build_learner

    # Long services on short games: the seat skips the steps it is busy, so the views' games end at different
    # view steps and fast games start their second game before the slow ones end their first.
    config = AuctionConfig.paper_fp(game_length=20, max_duration=10)
    opponents = build_opponents(parse_opponents(None, config))
    env = AuctionVecEnv(config, n_games=16, seat=0, opponents=opponents, history=4, seed=5)
    model = build_learner("ppo", env, {"n_steps": 16, "batch_size": 32}, seed=0)
    for seed in (11, 12, 13):
        result = evaluate(model, env, seed=seed)
        assert result.n_games == env.num_envs
        assert result.n_episodes >= env.num_envs


def test_frozen_opponents(tmp_path: Path) -> None:
    from sb3_draco.envs import AuctionVecEnv
    from sb3_draco.population.learners import build_learner

    config = _config()
    env = AuctionVecEnv(config, n_games=2, seat=0, history=8, seed=0)
    build_learner("a2c", env, {}, seed=0).save(tmp_path / "frozen.zip")
    entries = parse_opponents(
        ",".join(["random", f"frozen:{tmp_path / 'frozen.zip'}", "truthful", "constant:price=2.5", "random"]),
        config,
    )
    opponents = build_opponents(entries)
    assert opponents[0] is opponents[4]  # equal entries share one object: their seats are batched
    view = AuctionVecEnv(config, n_games=2, seat=0, opponents=opponents, history=8, seed=0)
    model = build_learner("a2c", view, {}, seed=1)
    assert evaluate(model, view, seed=3).n_games == 2
    with pytest.raises(ValueError, match=r"frozen model .* does not exist"):
        parse_opponents("frozen:/nope/model.zip", config)


def test_export_of_a_study_without_completed_trials(tmp_path: Path) -> None:
    settings = TuneSettings(scenario="fp-hetero-payoff", algo="ppo", steps=64)
    study = _study(tmp_path, settings, space_from_dict("ppo", {}))
    with pytest.raises(ValueError, match="no completed trial"):
        best_trial(study)
    with pytest.raises(ValueError, match="not an sb3-draco study"):
        plain = optuna.create_study(direction="maximize")
        plain.tell(plain.ask(), 1.0)
        export_trial(plain, plain.best_trial, tmp_path / "x.yaml")
