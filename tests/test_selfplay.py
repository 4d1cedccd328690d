"""Equilibrium check B8: six learners in self-play in the textbook first-price auction (``docs/equilibrium.md``).

Fast tests: the evaluation is exact (to Monte Carlo noise) on scripted populations whose distance to the BNE is
known in closed form, the verdict rule and its borders, the PPO centring equals B7's ``CentredActions``, the
pipeline runs end to end and is seeded-reproducible, the report and the CLI, bad input. Slow tests train at the
anchor budget and assert what the anchors document asserts: the population is near the BNE **or** flagged as
collusive, with a revenue that is consistent with the flag.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from sb3_draco.envs import AuctionConfig
from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.observation import FEATURE_INDEX
from sb3_draco.experiments.equilibrium import (
    BNEViewPolicy,
    evaluate_policy,
    make_check_env,
    write_equilibrium_report,
)
from sb3_draco.experiments.equilibrium_cli import add_equilibrium_parser, run_equilibrium_cli
from sb3_draco.experiments.selfplay import (
    SELFPLAY_CHECK,
    VERDICTS,
    SelfPlayResult,
    centre_gaussian_actions,
    evaluate_selfplay,
    run_selfplay_check,
    selfplay_hyperparams,
    selfplay_verdict,
)
from sb3_draco.population.learners import build_learner

BNE_SLOPE = 5 / 6
BNE_REVENUE = 5 / 7


class Shading:
    """Bids ``k * v`` on a population seat's view (flat observation, shading action)."""

    def __init__(self, k: float) -> None:
        self.k = k
        self.action_map = ActionMap(AuctionConfig.textbook_fp(6), action_mode="shading")

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        v = np.asarray(obs, dtype=np.float64)[:, FEATURE_INDEX["private_value"]]
        engine = np.zeros((v.size, 3))
        engine[:, 0] = 1.0
        engine[:, 1] = self.k * v
        return self.action_map.from_engine(engine, v), None


# ---------------------------------------------------------------- verdict


@pytest.mark.parametrize(
    "slope, verdict",
    [
        (BNE_SLOPE, "near BNE"),
        (0.75, "near BNE"),  # the band's lower border 0.9 * 5/6 is inclusive
        (1.1 * BNE_SLOPE, "near BNE"),
        (0.7499, "collusive"),
        (0.3, "collusive"),
        (0.92, "neither"),  # overbidding
        (math.nan, "neither"),
    ],
)
def test_verdict_rule(slope: float, verdict: str) -> None:
    assert selfplay_verdict(slope) == verdict
    assert verdict in VERDICTS


def test_check_is_the_anchor() -> None:
    chk = SELFPLAY_CHECK
    assert chk.name == "B8" and chk.n_learners == 6
    assert chk.config.mechanism == "first_price" and chk.config.textbook
    assert chk.target_slope == pytest.approx(BNE_SLOPE)
    assert chk.bne_revenue == pytest.approx(BNE_REVENUE)
    assert (chk.near_rtol, chk.collusive_below, chk.default_steps) == (0.10, 0.75, 100_000)


# ---------------------------------------------------------------- evaluation on scripted populations


def test_bne_population_is_at_the_equilibrium() -> None:
    ev = evaluate_selfplay([BNEViewPolicy("B7")] * 6, n_games=250)
    assert ev.verdict == "near BNE" and ev.n_auctions == 20_000
    assert ev.mean_slope == pytest.approx(BNE_SLOPE, abs=1e-6)
    assert ev.mean_l2 < 1e-6
    for x in ev.learners:
        assert abs(x.eps_rel_bne) < 1e-9
        # the best response to the others' empirical bids: cross-fitted, so only Monte Carlo noise is left
        assert abs(x.eps_rel) < 0.003
    assert abs(ev.revenue - BNE_REVENUE) < 4 * ev.revenue_se
    assert ev.efficiency == 1.0
    assert sum(x.win_rate for x in ev.learners) == pytest.approx(1.0)


def test_shaded_population_has_the_closed_form_losses() -> None:
    # all six bid k v (k = 0.6): revenue k E[max of 6 values] = 6k/7. Against BNE bidders eps_rel is
    # 1 - 6 (1 - k) (6k/5)^5. Against the other five (highest bid uniform-power: G(b) = (b/k)^5 on [0, k]) the best
    # response is 5/6 v below v = 6k/5 and k above: E u* = (1/6) (5/(6k))^5 (6k/5)^7 / 7 + int_{6k/5}^1 (v - k) dv,
    # E u = (1 - k)/7.
    k = 0.6
    ev = evaluate_selfplay([Shading(k)] * 6, n_games=250)
    assert ev.verdict == "collusive"
    assert ev.mean_slope == pytest.approx(k, abs=1e-6)
    assert abs(ev.revenue - 6 * k / 7) < 4 * ev.revenue_se
    cap = 6 * k / 5
    u_star = (5 / (6 * k)) ** 5 * cap**7 / 42 + ((1 - k) ** 2 - (cap - k) ** 2) / 2
    eps_others = 1 - (1 - k) / 7 / u_star  # 0.3289
    for x in ev.learners:
        assert x.eps_rel_bne == pytest.approx(1 - 6 * (1 - k) * (6 * k / 5) ** 5, rel=1e-9)
        assert x.eps_rel == pytest.approx(eps_others, abs=0.012)


def test_a_lone_deviator_is_the_one_that_loses() -> None:
    # five BNE bidders and one at 0.75 v: the deviator's best response is the BNE (B7's closed form 0.1143)
    ev = evaluate_selfplay([BNEViewPolicy("B7")] * 5 + [Shading(0.75)], n_games=250)
    deviator = ev.learners[5]
    assert deviator.eps_rel == pytest.approx(0.1143, abs=0.012)
    assert deviator.eps_rel_bne == pytest.approx(1 - 6 * 0.25 * 0.9**5, rel=1e-9)
    assert max(x.eps_rel for x in ev.learners[:5]) < 0.03
    assert ev.efficiency < 1.0  # the deviator sometimes loses with the highest value


def test_evaluation_is_deterministic_for_a_seed() -> None:
    pols = [Shading(0.7 + 0.02 * s) for s in range(6)]
    a, b = evaluate_selfplay(pols, n_decisions=2000), evaluate_selfplay(pols, n_decisions=2000)
    assert a == b
    c = evaluate_selfplay(pols, n_decisions=2000, seed=1)
    assert c.revenue != a.revenue


# ---------------------------------------------------------------- PPO centring


def test_centred_ppo_equals_centred_actions() -> None:
    # B7 trains PPO through CentredActions (a VecEnv wrapper); a population seat cannot be wrapped, so B8 centres
    # the policy itself. Same seed and hyperparameters: the same policy, to float rounding.
    from sb3_draco.experiments.selfplay import _CentreAtStart

    params = selfplay_hyperparams("ppo")
    wrapped = build_learner(
        "ppo", make_check_env("B7", n_envs=4, seed=0, centred_actions=True), params, seed=0
    )
    wrapped.learn(1024)
    hooked = build_learner("ppo", make_check_env("B7", n_envs=4, seed=0), params, seed=0)
    hooked.learn(1024, callback=_CentreAtStart())
    a = evaluate_policy("B7", wrapped, n_decisions=1000, centred_actions=True)
    b = evaluate_policy("B7", hooked, n_decisions=1000)
    assert a.slope != pytest.approx(0.75, abs=1e-3)  # it did learn something
    assert b.slope == pytest.approx(a.slope, abs=1e-5)
    assert b.eps_rel == pytest.approx(a.eps_rel, abs=1e-5)
    assert float(hooked.policy.log_std.detach()[0]) == pytest.approx(
        float(wrapped.policy.log_std.detach()[0]) - math.log(2), abs=1e-5
    )
    with pytest.raises(ValueError, match="centred already"):
        centre_gaussian_actions(hooked)


def test_centring_refuses_other_policies() -> None:
    model = build_learner("sht", make_check_env("B7", n_envs=2, seed=0), selfplay_hyperparams("sht"), seed=0)
    with pytest.raises(TypeError, match="Gaussian actor-critic"):
        centre_gaussian_actions(model)


# ---------------------------------------------------------------- pipeline


@pytest.fixture(scope="module")
def quick() -> list[SelfPlayResult]:
    return [
        run_selfplay_check("ppo", steps=256, seed=0, n_games=4, n_eval=400),
        run_selfplay_check("dra", steps=256, seed=0, n_games=4, n_eval=400),
    ]


def test_pipeline_runs_end_to_end(quick: list[SelfPlayResult]) -> None:
    ppo, dra = quick
    assert (ppo.algo, ppo.centred_actions, dra.algo, dra.centred_actions) == (
        "ppo",
        True,
        "draco2-dra",
        False,
    )
    for r in quick:
        assert (r.check, r.steps, r.engine_steps, r.n_games) == ("B8", 256, 64, 4)
        assert r.verdict in VERDICTS
        rows = r.learner_rows()
        assert [row["seat"] for row in rows] == list(range(6))
        for row in rows:
            for key in ("slope", "intercept", "l2", "linf", "eps_rel", "eps_rel_bne", "u_policy", "win_rate"):
                assert math.isfinite(row[key]), key
        summary = r.row()
        for key in ("mean_slope", "mean_l2", "mean_eps_rel", "revenue", "efficiency", "wall_seconds"):
            assert math.isfinite(summary[key]), key
        assert summary["bne_revenue"] == pytest.approx(BNE_REVENUE)
        assert r.evaluation.n_auctions == 400
        assert r.hyperparams["device"] == "cpu"
        # B7's calibration is what the learners got
        assert r.hyperparams["gae_lambda"] == 0.0


def test_seeded_runs_are_reproducible(quick: list[SelfPlayResult]) -> None:
    again = run_selfplay_check("ppo", steps=256, seed=0, n_games=4, n_eval=400)
    assert again.evaluation == quick[0].evaluation
    other = run_selfplay_check("ppo", steps=256, seed=1, n_games=4, n_eval=400)
    assert other.evaluation.mean_slope != quick[0].evaluation.mean_slope


def test_report_has_the_b8_section(quick: list[SelfPlayResult], tmp_path) -> None:
    md = write_equilibrium_report([], tmp_path, selfplay=quick)
    text = md.read_text()
    assert "## B8" in text and "| ppo | 0 |" in text and "| draco2-dra | 0 |" in text
    lines = (tmp_path / "selfplay.csv").read_text().splitlines()
    assert len(lines) == 1 + 12 and lines[0].startswith("check,algo,seed,seat")
    assert len((tmp_path / "selfplay_summary.csv").read_text().splitlines()) == 3
    assert (tmp_path / "bid_functions_B8.png").stat().st_size > 1000
    assert not (tmp_path / "equilibrium.csv").exists()


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"algo": "sac"}, ValueError, "invalid for B8"),
        ({"algo": "nope"}, ValueError, "algorithm 'nope' is unknown"),
        ({"steps": 0}, ValueError, "steps=0 is invalid"),
        ({"seed": -1}, ValueError, "seed=-1 is invalid"),
        ({"n_games": 0}, ValueError, "n_games=0 is invalid"),
        ({"n_eval": 1}, ValueError, "n_eval=1 is invalid"),
        ({"torch_threads": 0}, ValueError, "torch_threads=0 is invalid"),
        ({"hyperparams": [1]}, TypeError, "hyperparams"),
    ],
)
def test_bad_input_is_refused(kwargs: dict, exc: type[Exception], match: str) -> None:
    with pytest.raises(exc, match=match):
        run_selfplay_check(**({"algo": "ppo", "steps": 8} | kwargs))


def test_bad_evaluation_input_is_refused() -> None:
    with pytest.raises(ValueError, match="one per seat"):
        evaluate_selfplay([BNEViewPolicy("B7")] * 5)
    with pytest.raises(TypeError, match=r"policies\[2\]"):
        evaluate_selfplay([BNEViewPolicy("B7")] * 2 + [object()] + [BNEViewPolicy("B7")] * 3)
    with pytest.raises(ValueError, match="n_decisions"):
        evaluate_selfplay([BNEViewPolicy("B7")] * 6, n_decisions=1)


# ---------------------------------------------------------------- CLI


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_equilibrium_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["equilibrium", *argv])


def test_cli_runs_b8(tmp_path, capsys) -> None:
    argv = [
        "--check",
        "b8",
        "--algos",
        "ppo",
        "--steps",
        "128",
        "--n-envs",
        "2",
        "--n-eval",
        "200",
        "--quiet",
    ]
    args = _parse([*argv, "--out", str(tmp_path / "eq")])
    assert run_equilibrium_cli(args) == 0  # a diagnostic: the verdict never fails the command
    assert "## B8" in (tmp_path / "eq" / "equilibrium.md").read_text()
    out = capsys.readouterr().out
    assert "report:" in out


@pytest.mark.parametrize(
    "argv, match",
    [(["--check", "B8", "--algos", "sac"], "invalid for B8"), (["--check", "B8,B99"], "B99")],
)
def test_cli_bad_b8_input_exits_2(argv: list[str], match: str, capsys, tmp_path) -> None:
    assert run_equilibrium_cli(_parse([*argv, "--out", str(tmp_path)])) == 2
    assert match in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------- slow: the anchor's diagnostic


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["draco2-sht", "draco2-cur", "draco2-dra", "ppo"])
def test_selfplay_is_near_the_bne_or_flagged_collusive(algo: str) -> None:
    result = run_selfplay_check(algo, steps=SELFPLAY_CHECK.default_steps, seed=0)
    ev = result.evaluation
    print(
        f"\nB8 {algo} seed 0: mean slope {ev.mean_slope:.4f} ({ev.min_slope:.3f}-{ev.max_slope:.3f}), L2 "
        f"{ev.mean_l2:.4f}, eps_rel {ev.mean_eps_rel:.4f} (max {ev.max_eps_rel:.4f}), revenue {ev.revenue:.4f}, "
        f"{ev.verdict}, {result.wall_seconds:.0f} s"
    )
    for row in result.learner_rows():
        assert all(math.isfinite(row[k]) for k in ("slope", "l2", "eps_rel", "eps_rel_bne")), row
    # the anchors' B8: slope within 10 % of 5/6, or flagged collusive with the revenue reported; "neither"
    # (overbidding above the band, or nothing measurable) is what this test catches
    assert ev.verdict in ("near BNE", "collusive"), f"B8 {algo}: {result.row()}"
    # the flag must agree with the seller's side: a collusive population earns the seller less than the BNE
    if ev.verdict == "collusive":
        assert ev.revenue < BNE_REVENUE - 4 * ev.revenue_se, result.row()
