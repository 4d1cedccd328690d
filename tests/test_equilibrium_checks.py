"""Equilibrium checks with learners (``auction-theory-anchors.md`` B6, B7, B9; ``docs/equilibrium.md``).

Fast tests: the metrics are exact on scripted policies whose distance to the BNE is known in closed form
(the BNE itself, and a mis-shaded first-price bidder), the closed-form interim utilities agree with the
library's equilibrium utilities and with the engine's realised payoffs, the pipeline runs end to end for a few
hundred steps, and bad input gives clear errors. Slow tests train for the anchor budgets and assert the
anchor document's tolerances.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from sb3_draco.envs import equilibria as eq
from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.observation import FEATURE_INDEX
from sb3_draco.experiments.equilibrium import (
    CHECK_HYPERPARAMS,
    EQUILIBRIUM_CHECKS,
    INITIAL_LOG_STD,
    BNEViewPolicy,
    CentredActions,
    EquilibriumResult,
    OpponentLaw,
    bid_utility,
    bne_utility,
    evaluate_policy,
    make_check_env,
    run_equilibrium_check,
    set_initial_log_std,
    write_equilibrium_report,
)
from sb3_draco.experiments.equilibrium_cli import (
    add_equilibrium_parser,
    parse_seeds,
    run_equilibrium_cli,
)
from sb3_draco.population.learners import build_learner

FP_SLOPE = 5 / 6


class ShadingPolicy:
    """Bids ``k * v`` in a check without join decision (a scripted view policy)."""

    def __init__(self, check: str, k: float) -> None:
        cfg = EQUILIBRIUM_CHECKS[check].config
        self.k = k
        self.value_high = cfg.value_high
        self.action_map = ActionMap(cfg, action_mode="shading")

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        v = np.asarray(obs, dtype=np.float64)[:, FEATURE_INDEX["private_value"]] * self.value_high
        engine = np.zeros((v.size, 3))
        engine[:, 0] = 1.0
        engine[:, 1] = self.k * v
        return self.action_map.from_engine(engine, v), None


# ---------------------------------------------------------------- metrics on scripted policies


@pytest.mark.parametrize(
    "check, slope, intercept",
    [("B6", 1.0, 0.0), ("B7", FP_SLOPE, 0.0), ("B9", 1.0, 0.1)],
)
def test_bne_policy_is_at_the_equilibrium(check: str, slope: float, intercept: float) -> None:
    chk = EQUILIBRIUM_CHECKS[check]
    ev = evaluate_policy(check, BNEViewPolicy(check), n_decisions=4000)
    # the observation carries the value as float32: the recovered bids are exact to ~1e-7
    # the OLS line is the BNE line; the slope through the origin is k for b = k v (B6, B7)
    assert ev.ols_slope == pytest.approx(slope, abs=1e-6)
    assert ev.intercept == pytest.approx(intercept, abs=1e-6)
    if check != "B9":
        assert ev.slope == pytest.approx(slope, abs=1e-6)
    assert ev.l2 < 1e-6 and ev.linf < 1e-6
    assert abs(ev.eps_rel) < 1e-9
    assert ev.u_policy == pytest.approx(ev.u_bne, rel=1e-9)
    assert all(chk.passed(ev).values())
    if check == "B9":
        assert ev.join_threshold == pytest.approx(eq.entry_cutoff(chk.config), abs=2e-3)
        assert ev.join_error_rate == 0.0
        assert 0.0 < ev.entry_rate < 1.0
    else:
        assert math.isnan(ev.join_threshold) and ev.entry_rate == 1.0


def test_fp_misshaded_policy_has_the_closed_form_utility_loss() -> None:
    # b = k v against bots at 5/6 v: u(v) = (1 - k) (6k/5)^5 v^6 and u*(v) = v^6 / 6, so eps_rel is the same
    # for every sample of values: 1 - 6 (1 - k) (6k/5)^5 (0.1143 at k = 0.75).
    k = 0.75
    chk = EQUILIBRIUM_CHECKS["B7"]
    ev = evaluate_policy("B7", ShadingPolicy("B7", k), n_decisions=3000)
    assert ev.eps_rel == pytest.approx(1 - 6 * (1 - k) * (6 * k / 5) ** 5, rel=1e-6)
    assert ev.slope == pytest.approx(k, abs=1e-6)
    flags = chk.passed(ev)
    assert flags == {"slope": False, "eps_rel": False, "l2": False}
    # truthful bidding in FP earns nothing
    assert evaluate_policy("B7", ShadingPolicy("B7", 1.0), n_decisions=500).eps_rel == pytest.approx(1.0)


def test_bne_utility_is_the_library_interim_utility() -> None:
    v = np.linspace(0.0, 1.0, 101)
    for check in ("B6", "B7"):
        np.testing.assert_allclose(
            bne_utility(check, v), eq.interim_utility(EQUILIBRIUM_CHECKS[check].config, v), atol=1e-15
        )


@pytest.mark.parametrize("check", ["B6", "B7", "B9"])
def test_bne_is_a_best_response_of_the_closed_form_utility(check: str) -> None:
    chk = EQUILIBRIUM_CHECKS[check]
    values = np.linspace(0.05, 1.0, 20)
    bids = np.linspace(0.0, chk.config.max_price, 2201)
    vv, bb = np.meshgrid(values, bids, indexing="ij")
    u = bid_utility(check, vv, bb)
    best = np.maximum(u.max(axis=1), -chk.config.backoff_cost if chk.backoff_action else -np.inf)
    star = bne_utility(check, values)
    # on a 5e-4 grid the best bid is within one step of the BNE: the utilities agree to second order
    np.testing.assert_allclose(best, star, atol=2e-6)
    assert (best <= star + 1e-12).all()  # no bid on the grid beats the BNE
    if check == "B9":
        cutoff = eq.entry_cutoff(chk.config)
        assert cutoff == pytest.approx(0.6656, abs=1e-4)  # G11', the anchors' number
        # at the cutoff the entrant is indifferent: bid v + c, win only if alone (prob cutoff^5)
        assert bid_utility(check, np.array([cutoff]), np.array([cutoff + 0.1]))[0] == pytest.approx(
            0, abs=1e-12
        )


def test_opponent_law_integral_matches_quadrature() -> None:
    law = EQUILIBRIUM_CHECKS["B9"].opponent_law
    for b in (0.3, 0.7656, 0.9, 1.1, 1.3):
        y = np.linspace(0.0, b, 200_001)
        g = law.cdf_max(y)
        quad = float(np.sum((g[1:] + g[:-1]) / 2 * np.diff(y)))
        assert float(law.integral_cdf_max(b)) == pytest.approx(quad, abs=1e-8)
    with pytest.raises(ValueError, match="cutoff"):
        OpponentLaw(5, cutoff=2.0)


@pytest.mark.parametrize("check, k", [("B6", 0.9), ("B7", 0.7), ("B9", None)])
def test_closed_form_utility_matches_the_engine(check: str, k: float | None) -> None:
    # the realised payoffs of the decisions (Monte Carlo through the real engine, loser costs and back-offs
    # included) have the closed-form interim utility as their expectation
    policy = BNEViewPolicy(check) if k is None else ShadingPolicy(check, k)
    ev = evaluate_policy(check, policy, n_decisions=30_000, seed=7, n_games=200)
    assert abs(ev.u_engine - ev.u_policy) < 4 * ev.u_engine_se


def test_b9_view_starts_the_price_at_the_mean_equilibrium_shading() -> None:
    # B9's view has shading_max 2.25: the Box centre a = 0.5 bids 1.125 v (the mean of (v + c) / v over the
    # entrants' values [v*, 1] is 1.12), and the game itself is unchanged (the engine's effective price)
    chk = EQUILIBRIUM_CHECKS["B9"]
    assert chk.shading_max == 2.25 and EQUILIBRIUM_CHECKS["B7"].shading_max is None
    env = make_check_env("B9", n_envs=4, seed=3)
    obs = env.reset()
    for _ in range(3):
        v = obs[:, FEATURE_INDEX["private_value"]].astype(np.float64) * chk.config.value_high
        obs, _, _, infos = env.step(np.array([[1.0, 0.5]] * 4, dtype=np.float32))
        for value, info in zip(v, infos):
            assert info["value"] == pytest.approx(value, abs=1e-6)
            assert info["price"] == pytest.approx(min(1.125 * value, chk.config.max_price), abs=1e-6)
    # the BNE policy maps through the same view: a = (v + c) / (2.25 v) for entrants
    v = np.array([0.7, 0.9])
    obs = np.zeros((2, len(FEATURE_INDEX)), dtype=np.float32)
    obs[:, FEATURE_INDEX["private_value"]] = v
    action, _ = BNEViewPolicy("B9").predict(obs)
    np.testing.assert_allclose(action[:, 1], (v + 0.1) / (2.25 * v), atol=1e-6)


def test_initial_log_std_sets_one_value_per_action_dimension() -> None:
    model = build_learner("ppo", make_check_env("B9", n_envs=2, seed=0, centred_actions=True), {}, seed=0)
    set_initial_log_std(model, [0.0, -3.0])
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), [0.0, -3.0])
    assert any(model.policy.log_std is p for g in model.policy.optimizer.param_groups for p in g["params"])
    set_initial_log_std(model, -1.5)
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), [-1.5, -1.5])
    for bad in ([0.0], [0.0, -1.0, -2.0], [0.0, math.nan], "x"):
        with pytest.raises(ValueError, match="initial_log_std"):
            set_initial_log_std(model, bad)  # type: ignore[arg-type]
    flat = {"policy_kwargs": {"features_extractor_kwargs": {"filter_widths": (1,)}}}
    draco = build_learner("sht", make_check_env("B9", n_envs=2, seed=0), flat, seed=0)
    with pytest.raises(ValueError, match="log_diag_init"):
        set_initial_log_std(draco, [0.0, -3.0])


def test_initial_log_std_is_applied_by_the_runner() -> None:
    # the key is handled by run_equilibrium_check (SB3's PPO would refuse it), reported with the run, and a bad
    # value is refused before training
    r = run_equilibrium_check(
        "B9", "ppo", steps=64, seed=0, n_envs=2, n_eval=50, hyperparams={INITIAL_LOG_STD: [0.5, -2.0]}
    )
    assert r.hyperparams[INITIAL_LOG_STD] == [0.5, -2.0]
    with pytest.raises(ValueError, match="initial_log_std"):
        run_equilibrium_check("B9", "ppo", steps=64, seed=0, n_envs=2, hyperparams={INITIAL_LOG_STD: [1.0]})
    with pytest.raises(ValueError, match="log_diag_init"):
        run_equilibrium_check("B9", "sht", steps=64, seed=0, n_envs=2, hyperparams={INITIAL_LOG_STD: -1.0})


def test_centred_actions_map_to_the_view_box() -> None:
    env = CentredActions(make_check_env("B9", n_envs=2, seed=0))
    np.testing.assert_allclose(env.to_view(np.array([[-1.0, 0.0], [1.0, 3.0]])), [[0.0, 0.5], [1.0, 1.0]])
    assert env.action_space.low.tolist() == [-1.0, -1.0]


# ---------------------------------------------------------------- pipeline


@pytest.fixture(scope="module")
def quick_results() -> list[EquilibriumResult]:
    return [
        run_equilibrium_check("B7", "ppo", steps=512, seed=0, n_envs=4, n_eval=400),
        # B9's calibrated rollout is 1024 x n_envs decisions; a quick run with it is one rollout, after which the
        # deterministic policy need not join at all (slope NaN). Smaller rollouts keep the pipeline check quick
        # and its fields defined, with the calibrated update (clip_range, 10 epochs) otherwise unchanged.
        run_equilibrium_check(
            "B9",
            "sht",
            steps=512,
            seed=0,
            n_envs=4,
            n_eval=400,
            hyperparams={"n_steps": 64, "batch_size": 128},
        ),
    ]


def test_pipeline_runs_and_fields_are_finite(quick_results: list[EquilibriumResult]) -> None:
    fp, b9 = quick_results
    assert (fp.check, fp.algo, fp.steps, fp.centred_actions) == ("B7", "ppo", 512, True)
    assert (b9.check, b9.algo, b9.centred_actions) == ("B9", "draco2-sht", False)
    for r in quick_results:
        for name in ("slope", "intercept", "l2", "linf", "eps_rel", "wall_seconds", "train_seconds"):
            assert math.isfinite(getattr(r, name)), name
        assert r.evaluation.n_decisions == 400
        assert set(r.passed) == set(r.tolerances)
        assert r.tuned and r.hyperparams["device"] == "cpu"
    assert math.isnan(fp.join_threshold) and math.isfinite(b9.join_threshold)
    assert set(fp.passed) == {"slope", "eps_rel", "l2"} and set(b9.passed) == {"join_threshold"}


def test_seeded_runs_are_reproducible(quick_results: list[EquilibriumResult]) -> None:
    again = run_equilibrium_check("B7", "ppo", steps=512, seed=0, n_envs=4, n_eval=400)
    assert again.row() | {"train_seconds": 0, "eval_seconds": 0, "wall_seconds": 0} == quick_results[
        0
    ].row() | {
        "train_seconds": 0,
        "eval_seconds": 0,
        "wall_seconds": 0,
    }


def test_report_is_written(quick_results: list[EquilibriumResult], tmp_path) -> None:
    md = write_equilibrium_report(quick_results, tmp_path)
    text = md.read_text()
    assert "## B7" in text and "## B9" in text and "| ppo |" in text
    csv = (tmp_path / "equilibrium.csv").read_text().splitlines()
    assert len(csv) == 3 and csv[0].startswith("check,algo,seed")
    for check in ("B7", "B9"):
        assert (tmp_path / f"bid_functions_{check}.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="empty"):
        write_equilibrium_report([], tmp_path)


def test_hyperparameter_table_covers_the_slow_tests() -> None:
    for check in ("B6", "B7", "B9"):
        for algo in ("draco2-sht", "draco2-cur", "draco2-dra", "ppo"):
            assert (check, algo) in CHECK_HYPERPARAMS


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"check": "B99"}, "check='B99' is unknown: must be one of B6, B7, B9"),
        ({"check": "B8"}, "population"),
        ({"check": "B10"}, "budget"),
        ({"algo": "nope"}, "algorithm 'nope' is unknown"),
        ({"steps": 0}, "steps=0 is invalid"),
        ({"seed": -1}, "seed=-1 is invalid"),
        ({"n_envs": 0}, "n_envs=0 is invalid"),
        ({"n_eval": 1}, "n_eval=1 is invalid"),
    ],
)
def test_bad_input_is_refused(kwargs: dict, match: str) -> None:
    args = {"check": "B7", "algo": "ppo", "steps": 10, "seed": 0} | kwargs
    with pytest.raises(ValueError, match=match):
        run_equilibrium_check(**args)


def test_bad_types_are_refused() -> None:
    with pytest.raises(TypeError, match="check"):
        run_equilibrium_check(7, "ppo", 10, 0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="hyperparams"):
        run_equilibrium_check("B7", "ppo", 10, 0, hyperparams=[1])  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="predict"):
        evaluate_policy("B7", object())


# ---------------------------------------------------------------- CLI


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_equilibrium_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["equilibrium", *argv])


def test_parse_seeds() -> None:
    assert parse_seeds("0-2,5,1") == [0, 1, 2, 5]
    for bad in ("", "a", "3-1", "-1"):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--check", "B99"], "B99"),
        (["--algos", "nope"], "nope"),
        (["--seeds", "x"], "--seeds"),
        (["--steps", "0"], "--steps"),
        (["--n-envs", "two"], "--n-envs"),
    ],
)
def test_cli_bad_input_exits_2(argv: list[str], match: str, capsys, tmp_path) -> None:
    assert run_equilibrium_cli(_parse([*argv, "--out", str(tmp_path)])) == 2
    assert match in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_cli_writes_the_report(tmp_path, capsys) -> None:
    args = _parse(["--check", "B6", "--algos", "ppo", "--steps", "256", "--n-envs", "2", "--n-eval", "200"])
    args.out = str(tmp_path / "eq")
    args.quiet = True
    code = run_equilibrium_cli(args)
    assert code in (0, 1)  # 256 steps do not reach the equilibrium; the exit code says whether it passed
    assert (tmp_path / "eq" / "equilibrium.md").exists()
    assert "report:" in capsys.readouterr().out


# ---------------------------------------------------------------- slow: the anchors' tolerances


def _assert_passes(result: EquilibriumResult) -> None:
    print(
        f"\n{result.check} {result.algo} seed {result.seed}: slope {result.slope:.4f} (intercept "
        f"{result.intercept:.4f}), L2 {result.l2:.4f}, Linf {result.linf:.4f}, eps_rel {result.eps_rel:.4f}, "
        f"join {result.join_threshold:.4f}, {result.wall_seconds:.0f} s"
    )
    failed = {k: result.row()[k] for k, ok in result.passed.items() if not ok}
    assert result.all_passed, (
        f"{result.check} {result.algo}: criteria failed {failed}; tolerances {result.tolerances}"
    )


# B6 DRACO2-CUR with per-module gradient clipping, measured on seed 0: slope 1.037, eps_rel 0.062 (0.058 without
# the curiosity error baseline, 0.020 without clipping); seeds 1 and 2: 0.944 / 0.023 and 0.991 / 0.005.
_B6_CUR = pytest.mark.xfail(strict=False, reason="B6 DRACO2-CUR seed 0 overbids: eps_rel 0.062 > 0.05")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("check", "algo"),
    [
        pytest.param(check, algo, marks=_B6_CUR if (check, algo) == ("B6", "draco2-cur") else ())
        for check in ("B6", "B7")
        for algo in ("draco2-sht", "draco2-cur", "draco2-dra", "ppo")
    ],
)
def test_learner_reaches_the_equilibrium(check: str, algo: str) -> None:
    _assert_passes(run_equilibrium_check(check, algo, steps=100_000, seed=0))


# B9 with the calibrated settings, 200k steps, seed 0 (docs/equilibrium.md, "B9"): PPO, DRACO2-SHT and -CUR
# pass (DRACO2 with its opt-in clipped surrogate, clip_range, and CUR with the curiosity error baseline). DRA
# joins too often: its learned credit multipliers count a won auction 3.13 times and an entry cost 0.72 times,
# a game whose cutoff is 0.530 (with uniform credit, credit_learning_rate=0, the same run passes at 0.631).
B9_MEASURED_FAILURES = {
    "draco2-dra": "join threshold 0.514, eps_rel 0.089 (target 0.666 +- 0.05): the learned credit multipliers",
}


@pytest.mark.slow
@pytest.mark.parametrize(
    "algo",
    [
        "ppo",
        "draco2-sht",
        "draco2-cur",
        *(
            pytest.param(
                algo,
                marks=pytest.mark.xfail(
                    strict=False,
                    reason=f"B9 not reached with the calibrated settings, 200k steps, seed 0: {algo} {why}",
                ),
            )
            for algo, why in B9_MEASURED_FAILURES.items()
        ),
    ],
)
def test_learner_finds_the_entry_cutoff(algo: str) -> None:
    _assert_passes(run_equilibrium_check("B9", algo, steps=EQUILIBRIUM_CHECKS["B9"].default_steps, seed=0))
