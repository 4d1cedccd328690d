"""Loading, final figures, plots, reports and claim verdicts of population run folders built on disk."""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from sb3_draco.experiments.stats import bootstrap_ci, iqm
from sb3_draco.population.claims import (
    MIN_SEEDS,
    ClaimResult,
    claim_c1,
    claim_c2,
    claim_c3,
    claim_c4,
    claims_json,
    directional_claim,
    evaluate_claims,
    find_runs,
    write_claims_markdown,
)
from sb3_draco.population.plots import plot_curiosity
from sb3_draco.population.report import SUMMARY_COLUMNS, compare_signals, write_report
from sb3_draco.population.results import (
    METRICS,
    aggregate,
    curve,
    difference,
    final_figures,
    final_per_seed,
    final_window,
    load_compare,
    load_run,
    population_roles,
)
from sb3_draco.population.scenarios import get_scenario, homogeneous_population, mixed_population
from sb3_draco.population.schema import GAME_COLUMNS, RUN_FILE, TRAIN_COLUMNS, seed_dir_name
from sb3_draco.population.spec import PopulationSpec

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GAME_LENGTH = 150
N_ENDS = 10  # game ends per slot
N_SLOTS = 2
BASE = {"DRA": 30.0, "CUR": 20.0, "SHT": 10.0}

# value(seed, label, k, slot, seat) -> game payoff of a bidder in the k-th game end (1-based)
PayoffFn = Callable[[int, str, int, int, int], float]


def ranked_payoff(seed: int, label: str, k: int, slot: int, seat: int) -> float:
    """Payoff rising with training, DRA > CUR > SHT, a small per-seed offset."""
    return BASE[label] + 0.1 * seed + k


def write_run(
    folder: Path,
    spec: PopulationSpec,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    payoff: PayoffFn = ranked_payoff,
    jain: Callable[[int, int], float] = lambda seed, k: 0.5,
    done: Sequence[int] | None = None,
    curiosity_in_games: bool = True,
    scenario: str | None = None,
) -> Path:
    """A run folder as the population runner writes it, with the values of the given functions."""
    folder.mkdir(parents=True)
    signal = spec.config.extrinsic_signal
    meta = {
        "kind": "train",
        "scenario": scenario or spec.name,
        "population": spec.to_dict(),
        "seeds": list(seeds),
        "steps": GAME_LENGTH * N_ENDS,
        "command": ["sb3-draco", "train", spec.name],
        "versions": {"sb3_draco": "test"},
    }
    (folder / RUN_FILE).write_text(json.dumps(meta), encoding="utf-8")
    owners = spec.seat_owner()
    for seed in seeds:
        sd = folder / seed_dir_name(seed)
        sd.mkdir()
        games, train = [], []
        for k in range(1, N_ENDS + 1):
            step = GAME_LENGTH * k
            for slot in range(N_SLOTS):
                pays = [payoff(seed, o.label, k, slot, seat) for seat, o in enumerate(owners)]
                for seat, owner in enumerate(owners):
                    cur = owner.label in ("DRA", "CUR")
                    games.append(
                        {
                            "seed": seed,
                            "step": step,
                            "slot": slot,
                            "game": k - 1,
                            "seat": seat,
                            "learner": owner.name,
                            "algo": owner.algo,
                            "label": owner.label,
                            "signal": signal,
                            "game_payoff": pays[seat],
                            "bankruptcies": k % 2,
                            "decisions": 100,
                            "bids": 50,
                            "wins": seat,
                            "backoffs": 10,
                            "mean_price": 1.0 + 0.1 * seat,
                            "backoff_rate": 0.1,
                            "jain": jain(seed, k),
                            "welfare": sum(pays),
                            "intrinsic_reward": (1.0 / k if owner.label == "DRA" else 0.5 / k)
                            if cur and curiosity_in_games
                            else "nan",
                            "forward_loss": 2.0 / k if cur and curiosity_in_games else "",
                        }
                    )
            for owner in owners:
                train.append(
                    {
                        "seed": seed,
                        "step": step,
                        "learner": owner.name,
                        "label": owner.label,
                        "key": "loss",
                        "value": 1.0,
                    }
                )
                if owner.label in ("DRA", "CUR"):
                    # as SB3's logger names them, and bare
                    for key, value in (("intrinsic_reward", 3.0 / k), ("train/forward_loss", 4.0 / k)):
                        train.append(
                            {
                                "seed": seed,
                                "step": step,
                                "learner": owner.name,
                                "label": owner.label,
                                "key": key,
                                "value": value,
                            }
                        )
        for name, columns, rows in (("games.csv", GAME_COLUMNS, games), ("train.csv", TRAIN_COLUMNS, train)):
            with (sd / name).open("w", newline="", encoding="utf-8") as fh:
                writer = csv.DictWriter(fh, fieldnames=columns)
                writer.writeheader()
                writer.writerows(rows)
        if done is None or seed in done:
            (sd / "done.json").write_text("{}", encoding="utf-8")
    return folder


def scenario_run(root: Path, name: str, **kwargs) -> Path:
    return write_run(root / name, get_scenario(name, n_games=N_SLOTS), **kwargs)


def final_payoff_by_hand(label: str, seed: int) -> float:
    # 20 games per seed (10 ends x 2 slots): the last ceil(0.2 * 20) = 4 games are the ends k = 9 and 10
    return float(np.mean([ranked_payoff(seed, label, k, 0, 0) for k in (9, 10)]))


def assert_png(path: Path) -> None:
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_MAGIC, path
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100, path
    assert float(np.ptp(img[..., :3])) > 0.1, f"{path} is blank"


@pytest.fixture
def hetero(tmp_path: Path) -> Path:
    return scenario_run(tmp_path, "fp-hetero-payoff", jain=lambda s, k: 0.3 + 0.01 * s, done=(0, 1, 2, 3))


# ---------------------------------------------------------------------------------------------- loading
def test_load_run_tables_seeds_and_flags(hetero: Path) -> None:
    run = load_run(hetero)
    assert run.seeds == (0, 1, 2, 3, 4)
    assert run.incomplete == (4,), "seed 4 has no done.json: included but flagged"
    assert run.missing == ()
    assert run.labels == ("SHT", "CUR", "DRA"), "ordered by lowest seat"
    assert run.learners == ("sht0", "sht1", "cur0", "cur1", "dra0", "dra1")
    assert run.signals == ("payoff",)
    assert run.scenario == "fp-hetero-payoff"
    n_rows = 5 * N_ENDS * N_SLOTS * 6
    assert all(run.games[c].shape == (n_rows,) for c in GAME_COLUMNS)
    assert run.games["step"].dtype == np.int64 and run.games["game_payoff"].dtype == np.float64
    assert run.games["label"].dtype.kind == "U"
    assert np.isnan(run.games["intrinsic_reward"][run.games["label"] == "SHT"]).all()
    assert np.isnan(run.games["forward_loss"][run.games["label"] == "SHT"]).all(), "empty field -> NaN"
    assert set(run.train["key"].tolist()) == {"loss", "intrinsic_reward", "train/forward_loss"}
    assert run.label_of("cur1") == "CUR"


def test_seed_without_games_is_missing_not_an_error(tmp_path: Path) -> None:
    folder = scenario_run(tmp_path, "fp-all-dra-payoff", seeds=(0, 1, 2))
    meta = json.loads((folder / RUN_FILE).read_text())
    meta["seeds"] = [0, 1, 2, 7]  # seed 7 not started yet
    (folder / RUN_FILE).write_text(json.dumps(meta))
    run = load_run(folder)
    assert run.seeds == (0, 1, 2) and run.missing == (7,)


def test_final_window_by_step() -> None:
    games = {
        "seed": np.zeros(5, dtype=np.int64),
        "slot": np.array([0, 0, 0, 1, 1]),
        "game": np.array([0, 1, 2, 0, 1]),
        "step": np.array([100, 200, 300, 150, 250]),
    }
    assert final_window(games, 0.2).tolist() == [False, False, True, False, False]
    # ceil(0.5 * 5) = 3 last games: steps 200, 250, 300
    assert final_window(games, 0.5).tolist() == [False, True, True, False, True]
    with pytest.raises(ValueError, match="fraction"):
        final_window(games, 0.0)


def test_final_figures_match_hand_computation(hetero: Path) -> None:
    run = load_run(hetero)
    per = final_per_seed(run, "game_payoff")
    for label in ("DRA", "CUR", "SHT"):
        assert per[label] == pytest.approx({s: final_payoff_by_hand(label, s) for s in range(5)})
    table = final_figures(run)
    dra = table["DRA"]["game_payoff"]
    values = np.array([final_payoff_by_hand("DRA", s) for s in range(5)])
    assert dra.iqm == pytest.approx(iqm(values))
    assert dra.ci == pytest.approx(bootstrap_ci(values, stat="iqm"))
    assert dra.mean == pytest.approx(values.mean())
    assert dra.n_seeds == 5 and dra.flagged == (4,)
    assert table["SHT"]["jain"].values == pytest.approx({s: 0.3 + 0.01 * s for s in range(5)})
    # welfare: sum of the 6 payoffs; per game 2*(10+20+30) + 6*(0.1 s + k)
    assert table["CUR"]["welfare"].values[2] == pytest.approx(120.0 + 6 * (0.2 + 9.5))
    assert table["DRA"]["bankruptcies"].values[0] == pytest.approx(0.5)  # k % 2 for k = 9, 10
    assert table["DRA"]["wins"].values[0] == pytest.approx(4.5)  # seats 4 and 5
    assert table["CUR"]["intrinsic_reward"].values[0] == pytest.approx(np.mean([0.5 / 9, 0.5 / 10]))
    assert table["DRA"]["forward_loss"].values[1] == pytest.approx(np.mean([2.0 / 9, 2.0 / 10]))
    assert table["SHT"]["intrinsic_reward"].n_seeds == 0 and math.isnan(table["SHT"]["intrinsic_reward"].iqm)
    assert set(table) == {"SHT", "CUR", "DRA"} and set(table["DRA"]) == set(METRICS)
    every = final_per_seed(run, "game_payoff", by="all")["all"]
    assert every[0] == pytest.approx(np.mean([final_payoff_by_hand(lab, 0) for lab in BASE]))
    by_learner = final_per_seed(run, "mean_price", by="learner")
    assert by_learner["dra1"][3] == pytest.approx(1.5)


def test_curiosity_falls_back_on_train_csv(tmp_path: Path) -> None:
    run = load_run(scenario_run(tmp_path, "fp-hetero-payoff", curiosity_in_games=False))
    per = final_per_seed(run, "intrinsic_reward")
    # train.csv: 10 updates, the last ceil(0.2 * 10) = 2 (k = 9, 10), value 3 / k
    assert per["DRA"][0] == pytest.approx(np.mean([3.0 / 9, 3.0 / 10]))
    assert per["SHT"] == {}
    assert per["CUR"][2] == pytest.approx(np.mean([3.0 / 9, 3.0 / 10]))
    loss = final_per_seed(run, "forward_loss")
    assert loss["DRA"][1] == pytest.approx(np.mean([4.0 / 9, 4.0 / 10])), "key train/forward_loss"
    c = curve(run, "forward_loss", "CUR")
    assert len(c) == N_ENDS and c.mean[0] == pytest.approx(4.0)
    assert len(curve(run, "loss", "SHT", source="train")) == N_ENDS


def test_aggregate_and_difference() -> None:
    a = aggregate({0: 1.0, 1: 2.0, 2: float("nan"), 3: 4.0}, incomplete=(3, 9))
    assert a.values == {0: 1.0, 1: 2.0, 3: 4.0} and a.flagged == (3,)
    assert a.iqm == pytest.approx(iqm(np.array([1.0, 2.0, 4.0])))
    paired = difference({0: 3.0, 1: 5.0, 2: 4.0}, {0: 1.0, 1: 2.0, 2: 2.0})
    assert paired.paired and paired.n == 3 and paired.mean == pytest.approx(7.0 / 3.0)
    assert paired.ci == pytest.approx(bootstrap_ci(np.array([2.0, 3.0, 2.0]), stat="mean"))
    unpaired = difference({0: 3.0, 1: 5.0, 2: 4.0}, {10: 1.0, 11: 2.0, 12: 1.5})
    assert not unpaired.paired and unpaired.n == 3 and unpaired.mean == pytest.approx(4.0 - 1.5)
    assert 1.0 <= unpaired.ci[0] <= unpaired.mean <= unpaired.ci[1] <= 4.0
    # From one or two values a bootstrap CI would only be their range: none is given.
    two = difference({0: 3.0, 1: 5.0, 2: 4.0}, {10: 1.0, 11: 2.0})
    assert two.n == 2 and two.mean == pytest.approx(2.5) and all(np.isnan(two.ci))
    assert (
        all(np.isnan(aggregate({0: 1.0, 1: 2.0}).ci))
        and not np.isnan(aggregate({0: 1.0, 1: 2.0, 2: 3.0}).ci).any()
    )
    assert difference({}, {0: 1.0}).n == 0


def test_curve_bins_over_steps_and_seeds(hetero: Path) -> None:
    run = load_run(hetero)
    c = curve(run, "game_payoff", "DRA")
    assert len(c) == N_ENDS, "10 distinct steps <= 20 bins: one point per step"
    assert c.step.tolist() == [GAME_LENGTH * k for k in range(1, N_ENDS + 1)]
    seed_offsets = np.array([0.1 * s for s in range(5)])
    assert c.mean == pytest.approx(30.0 + seed_offsets.mean() + np.arange(1, N_ENDS + 1))
    assert (c.low <= c.mean + 1e-12).all() and (c.mean <= c.high + 1e-12).all()
    assert (c.high - c.low > 0).all() and (c.n_seeds == 5).all()
    coarse = curve(run, "game_payoff", "DRA", n_bins=5)
    assert len(coarse) == 5 and coarse.mean[0] == pytest.approx(30.0 + seed_offsets.mean() + 1.5)
    jain = curve(run, "jain")
    assert jain.mean == pytest.approx(np.full(N_ENDS, 0.32))
    with pytest.raises(ValueError, match="label='PPO'"):
        curve(run, "game_payoff", "PPO")


# ---------------------------------------------------------------------------------------------- plots and reports
def test_no_curiosity_plot_without_curiosity_statistics(tmp_path: Path) -> None:
    # (every PNG of a run is checked in test_write_report_train)
    sht = load_run(scenario_run(tmp_path, "fp-all-sht-payoff", seeds=(0,)))
    assert plot_curiosity(sht, tmp_path / "none.png") is None, "SHT has no curiosity module"
    assert not (tmp_path / "none.png").exists()


def test_write_report_train(tmp_path: Path) -> None:
    folder = scenario_run(tmp_path, "fp-hetero-payoff", seeds=(0, 1, 2), done=(0, 1))
    live = folder / "seed_2" / "train.csv"
    live.write_text(live.read_text() + "2,1650,dra0")  # seed 2 is still running; 140 rows + header above
    path = write_report(folder)
    assert path == folder / "report.md"
    text = path.read_text()
    values = np.array([final_payoff_by_hand("DRA", s) for s in range(3)])
    low, high = bootstrap_ci(values, stat="iqm")
    cell = f"{iqm(values):.2f} [{low:.2f}, {high:.2f}]"
    assert any(line.startswith("| DRA | " + cell) for line in text.splitlines()), text
    assert "| SHT |" in text and "| CUR |" in text and "| all agents |" in text
    assert "fp-hetero-payoff" in text and "sb3-draco train fp-hetero-payoff" in text
    assert "Unfinished seeds" in text and "2 (unfinished)" in text
    assert "seed_2/train.csv, line 142: incomplete last row of an unfinished seed, left out" in text
    for name in ("payoff", "payoff_per_learner", "jain", "welfare", "curiosity"):
        assert f"(plots/{name}.png)" in text
        assert_png(folder / "plots" / f"{name}.png")
    assert len(list((folder / "plots").iterdir())) == 5
    with (folder / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == SUMMARY_COLUMNS
    assert len(rows) == 4 * len(METRICS) + 5  # SHT, CUR, DRA, all; the reference row's performance figures
    dra = next(r for r in rows if r["label"] == "DRA" and r["metric"] == "game_payoff")
    assert float(dra["iqm"]) == pytest.approx(iqm(values)) and dra["n_seeds"] == "3"
    assert float(dra["ci_low"]) == pytest.approx(low) and float(dra["ci_high"]) == pytest.approx(high)
    assert dra["unfinished"] == "2" and dra["per_seed"].startswith("0:")
    sht = next(r for r in rows if r["label"] == "SHT" and r["metric"] == "intrinsic_reward")
    assert sht["n_seeds"] == "0" and sht["iqm"] == "nan"
    assert write_report(folder).read_text() == text, "re-running gives the same report"


def test_write_report_compare(tmp_path: Path) -> None:
    base = get_scenario("fp-hetero-payoff", n_games=N_SLOTS)
    root = tmp_path / "cmp"
    pops = {
        "all-dra": homogeneous_population(base, "draco2-dra"),
        "mixed": mixed_population(base, ["draco2-dra", "draco2-cur"]),
    }

    def pay(seed: int, label: str, k: int, slot: int, seat: int) -> float:
        return BASE[label] + seed + (5.0 if seat % 2 == 0 else 0.0)

    for name, spec in pops.items():
        write_run(root / name, spec, seeds=(0, 1, 2), payoff=pay)
    meta = {
        "kind": "compare",
        "scenario": "fp-hetero-payoff",
        "populations": [*pops, "all-sht"],  # all-sht not started yet
        "seeds": [0, 1, 2],
    }
    (root / RUN_FILE).write_text(json.dumps(meta))
    cmp = load_compare(root)
    assert population_roles(cmp) == {"all-dra": "homogeneous", "mixed": "mixed"}
    assert cmp.missing == ("all-sht",)
    text = write_report(root).read_text()
    assert "**not started yet** (left out): `all-sht`" in text
    assert "Homogeneous vs mixed" in text and "(plots/compare.png)" in text
    # DRA: all seats in all-dra (mean 30 + seed + 2.5), mixed: DRA on even seats (30 + seed + 5)
    dra_line = next(line for line in text.splitlines() if line.startswith("| DRA | 33.50"))
    assert "2.500 [2.500, 2.500] (paired, n=3)" in dra_line
    cur_line = next(line for line in text.splitlines() if line.startswith("| CUR | n/a | 21.00"))
    assert cur_line.endswith("| n/a |"), "CUR has no homogeneous population here"
    assert_png(root / "plots" / "compare.png")
    for name in pops:
        assert (root / name / "report.md").is_file()
        assert_png(root / name / "plots" / "payoff.png")
    with (root / "summary.csv").open() as fh:
        assert {r["population"] for r in csv.DictReader(fh)} == set(pops)
    assert_tables_rectangular(text)
    # A comparison whose mixed population has not run yet: the table has no mixed columns, and stays well-formed.
    (root / RUN_FILE).write_text(json.dumps({**meta, "populations": ["all-dra"]}))
    shutil.rmtree(root / "mixed")
    assert_tables_rectangular(write_report(root).read_text())


def assert_tables_rectangular(markdown: str) -> None:
    """Every Markdown table has as many cells in each row as its header."""
    widths: list[int] = []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|"):
            widths.append(line.strip().strip("|").count("|") + 1)
        elif widths:
            assert len(set(widths)) == 1, f"a table has rows of {sorted(set(widths))} cells"
            widths = []


def test_compare_signals(tmp_path: Path) -> None:
    pay = scenario_run(
        tmp_path,
        "fp-all-dra-payoff",
        seeds=(0, 1, 2),
        payoff=lambda s, lab, k, sl, se: 10.0 + s,
        jain=lambda s, k: 0.4,
    )
    fair = scenario_run(
        tmp_path,
        "fp-all-dra-fairness",
        seeds=(0, 1, 2),
        payoff=lambda s, lab, k, sl, se: 15.0 + s,
        jain=lambda s, k: 0.9,
    )
    path = compare_signals(pay, fair, tmp_path / "signals")
    text = path.read_text()
    assert path.name == "signals.md"
    lo, hi = bootstrap_ci(np.array([10.0, 11.0, 12.0]), stat="iqm")
    pay_cell = f"11.00 [{lo:.2f}, {hi:.2f}]"
    fair_cell = f"16.00 [{lo + 5:.2f}, {hi + 5:.2f}]"
    expected = f"| DRA | payoff per game | {pay_cell} | {fair_cell} | 5.000 [5.000, 5.000] (paired, n=3) |"
    assert expected in text, text
    assert "| DRA | Jain index | 0.400 [0.400, 0.400] | 0.900 [0.900, 0.900] | 0.500 [0.500, 0.500]" in text
    assert_png(tmp_path / "signals" / "plots" / "signals.png")
    assert_png(tmp_path / "signals" / "plots" / "signal_curves.png")
    with (tmp_path / "signals" / "signals.csv").open() as fh:
        pops = {r["population"] for r in csv.DictReader(fh)}
    assert pops == {"payoff:fp-all-dra-payoff", "fairness:fp-all-dra-fairness"}


# ---------------------------------------------------------------------------------------------- claims
def build_claim_runs(
    root: Path,
    seeds: Sequence[int] = (0, 1, 2),
    hetero_payoff: PayoffFn = ranked_payoff,
    jain_hetero: float = 0.4,
    dra_payoff: tuple[float, float] = (10.0, 20.0),  # payoff signal, fairness signal
    dra_jain: tuple[float, float] = (0.5, 0.9),
    games: Sequence[str] = ("fp", "sp"),
) -> dict[str, Path]:
    runs = {}
    for g in games:
        runs[f"{g}-hetero-payoff"] = scenario_run(
            root,
            f"{g}-hetero-payoff",
            seeds=seeds,
            payoff=hetero_payoff,
            jain=lambda s, k: jain_hetero + 0.01 * s,
        )
        for signal, p, j in zip(("payoff", "fairness"), dra_payoff, dra_jain):
            runs[f"{g}-all-dra-{signal}"] = scenario_run(
                root,
                f"{g}-all-dra-{signal}",
                seeds=seeds,
                payoff=lambda s, lab, k, sl, se, p=p: p + 0.2 * s + 0.1 * se,
                jain=lambda s, k, j=j: j + 0.01 * s,
            )
    return runs


def verdicts(results: Sequence[ClaimResult]) -> dict[str, str]:
    return {leaf.claim: leaf.verdict for r in results for leaf in (r, *r.leaves)}


def test_claims_supported(tmp_path: Path) -> None:
    runs = build_claim_runs(tmp_path, seeds=(0, 1, 2, 3))
    assert find_runs(tmp_path) == runs
    results = evaluate_claims(find_runs(tmp_path))
    assert [r.claim for r in results] == ["C1", "C2", "C3", "C4"]
    assert set(verdicts(results).values()) == {"supported"}, verdicts(results)
    c1a = results[0].parts[0]
    assert c1a.claim == "C1a" and c1a.n_seeds == 4 and c1a.difference is not None and c1a.difference.paired
    assert c1a.a is not None and c1a.a.values == pytest.approx(
        {s: final_payoff_by_hand("DRA", s) for s in range(4)}
    )
    assert c1a.a.iqm == pytest.approx(iqm(np.array(list(c1a.a.values.values()))))
    assert c1a.difference.mean == pytest.approx(10.0) and c1a.difference.ci == pytest.approx((10.0, 10.0))
    c2 = results[1]
    assert c2.difference is not None and c2.difference.mean == pytest.approx(0.9 - 0.4)
    assert [leaf.claim for leaf in results[3].leaves] == ["C4/C1a", "C4/C1b", "C4/C2", "C4/C3a", "C4/C3b"]
    md = write_claims_markdown(results)
    assert "| C1 |" in md and "**supported**" in md and "| C4/C3b |" in md and "Verdict rule" in md
    assert "10.00 [10.00, 10.00]" in md and "4 (paired)" in md
    assert json.loads(claims_json(results))[0]["parts"][0]["claim"] == "C1a"


def test_claims_not_supported_for_reversed_data(tmp_path: Path) -> None:
    def reversed_payoff(seed: int, label: str, k: int, slot: int, seat: int) -> float:
        return 40.0 - BASE[label] + 0.1 * seed + k  # SHT > CUR > DRA

    results = evaluate_claims(
        build_claim_runs(
            tmp_path,
            hetero_payoff=reversed_payoff,
            jain_hetero=0.95,
            dra_payoff=(20.0, 10.0),
            dra_jain=(0.9, 0.5),
        )
    )
    v = verdicts(results)
    assert v["C1"] == v["C1a"] == v["C1b"] == "not supported"
    assert v["C2"] == "not supported" and v["C3"] == v["C3a"] == v["C3b"] == "not supported"
    assert v["C4"] == "not supported"
    assert "below 0" in results[0].parts[0].reason


def test_claims_inconclusive_for_overlapping_data(tmp_path: Path) -> None:
    signs = {0: 1.0, 1: -1.0, 2: 0.5}

    def noisy(seed: int, label: str, k: int, slot: int, seat: int) -> float:
        # DRA - CUR alternates in sign over seeds; CUR clearly above SHT
        return {"DRA": 20.0 + 8.0 * signs[seed], "CUR": 20.0, "SHT": 5.0}[label] + k

    results = evaluate_claims(build_claim_runs(tmp_path, hetero_payoff=noisy, games=("fp",)))
    v = verdicts(results)
    assert v["C1a"] == "inconclusive" and v["C1b"] == "supported" and v["C1"] == "inconclusive"
    assert "contains 0" in results[0].parts[0].reason
    assert v["C4"] == "inconclusive" and "not given: sp-hetero-payoff" in results[3].parts[0].reason


def test_claims_inconclusive_with_fewer_than_three_seeds(tmp_path: Path) -> None:
    runs = build_claim_runs(tmp_path, seeds=(0, 1), games=("fp",))
    (runs["fp-hetero-payoff"] / "seed_1" / "done.json").unlink()
    results = evaluate_claims(runs)
    v = verdicts(results)
    assert v["C1a"] == v["C1b"] == v["C2"] == v["C3a"] == v["C3b"] == "inconclusive"
    assert f"at least {MIN_SEEDS} needed" in results[0].parts[0].reason
    assert results[0].parts[0].difference is not None and np.isnan(results[0].parts[0].difference.ci).all()
    assert results[0].parts[0].a is not None and results[0].parts[0].a.flagged == (1,)
    assert "- C1a: A = {0: 39.50, 1*: 39.60}" in write_claims_markdown(results)


def test_claims_pairing_and_input_checks(tmp_path: Path) -> None:
    het = scenario_run(tmp_path, "fp-hetero-payoff", seeds=(0, 1, 2))
    fair = scenario_run(tmp_path, "fp-all-dra-fairness", seeds=(10, 11, 12, 13), jain=lambda s, k: 0.9)
    c2 = claim_c2(het, fair)
    assert c2.difference is not None and not c2.difference.paired, "different seeds: unpaired bootstrap"
    assert c2.verdict == "supported" and c2.n_seeds == 3
    with pytest.raises(ValueError, match="must use the payoff signal"):
        claim_c1(fair)
    with pytest.raises(ValueError, match=r"exactly \['DRA'\]"):
        claim_c3(het, fair)
    pay_sp = scenario_run(tmp_path, "sp-all-dra-payoff", seeds=(0, 1, 2))
    with pytest.raises(ValueError, match="is a run of the scenario 'sp-all-dra-payoff'"):
        evaluate_claims({"fp-all-dra-payoff": pay_sp})
    c4 = claim_c4(None, pay_sp, None)
    assert c4.verdict == "inconclusive" and c4.parts[2].reason == "run(s) not given: sp-all-dra-fairness"
    one = directional_claim("X", "a > b", {0: 2.0, 1: 3.0, 2: 4.0}, {0: 2.0, 1: 3.0, 2: 4.0})
    assert one.verdict == "inconclusive", "a difference of exactly 0 is not on the claimed side"


# ---------------------------------------------------------------------------------------------- bad folders
def test_not_a_run_folder(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_run(tmp_path / "nope")
    with pytest.raises(ValueError, match="not a run folder"):
        write_report(tmp_path)
    (tmp_path / RUN_FILE).write_text("{not json")
    with pytest.raises(ValueError, match=r"run.json: cannot be read as JSON"):
        load_run(tmp_path)
    (tmp_path / RUN_FILE).write_text(json.dumps({"kind": "sweep", "seeds": [0]}))
    with pytest.raises(ValueError, match="kind='sweep' is invalid"):
        load_run(tmp_path)
    (tmp_path / RUN_FILE).write_text(json.dumps({"kind": "train", "seeds": []}))
    with pytest.raises(ValueError, match=r"seeds=.* is invalid"):
        load_run(tmp_path)
    (tmp_path / RUN_FILE).write_text(json.dumps({"kind": "compare", "populations": ["a"]}))
    with pytest.raises(ValueError, match="load_compare"):
        load_run(tmp_path)
    with pytest.raises(ValueError, match=r"lists the population\(s\) 'a', but none of their run folders"):
        load_compare(tmp_path)
    (tmp_path / RUN_FILE).write_text(json.dumps({"kind": "train", "seeds": [0]}))
    with pytest.raises(ValueError, match="none of the seeds"):
        load_run(tmp_path)


def _rewrite_games(folder: Path, seed: int, edit: Callable[[list[list[str]]], None]) -> Path:
    path = folder / seed_dir_name(seed) / "games.csv"
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    edit(rows)
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return path


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda rows: rows.__setitem__(0, [c for c in rows[0] if c != "jain"]),
            r"lacks the column\(s\) \['jain'\]",
        ),
        (
            lambda rows: rows[2].__setitem__(GAME_COLUMNS.index("game_payoff"), "abc"),
            r"line 3, column 'game_payoff'",
        ),
        (
            lambda rows: rows[1].__setitem__(GAME_COLUMNS.index("wins"), "1.5"),
            r"line 2, column 'wins'.*integer",
        ),
        (
            lambda rows: rows[1].__setitem__(GAME_COLUMNS.index("welfare"), "inf"),
            r"column 'welfare'.*not finite",
        ),
        (
            lambda rows: rows[1].__setitem__(GAME_COLUMNS.index("game_payoff"), ""),
            r"column 'game_payoff'.*not finite",
        ),
        (lambda rows: rows[1].__setitem__(GAME_COLUMNS.index("seed"), "5"), r"line 2: column 'seed' is 5"),
        (lambda rows: rows[3].pop(), r"line 4: 20 fields, but the header has 21 columns"),
        (lambda rows: rows.clear(), r"games.csv is empty"),
    ],
)
def test_malformed_games_csv(tmp_path: Path, edit: Callable[[list[list[str]]], None], match: str) -> None:
    folder = scenario_run(tmp_path, "fp-all-dra-payoff", seeds=(0, 1))
    path = _rewrite_games(folder, 1, edit)
    with pytest.raises(ValueError, match=match) as info:
        load_run(folder)
    assert str(path) in str(info.value)


def test_finished_seed_without_games_is_an_error(tmp_path: Path) -> None:
    folder = scenario_run(tmp_path, "fp-all-dra-payoff", seeds=(0, 1))
    (folder / "seed_1" / "games.csv").unlink()
    with pytest.raises(ValueError, match=r"seed_1/games.csv does not exist, but .*done.json"):
        load_run(folder)
    (folder / "seed_1" / "done.json").unlink()
    assert load_run(folder).missing == (1,), "an unfinished seed may not have games yet"
    (folder / "seed_0" / "train.csv").write_text("seed,step\n0,1\n")
    with pytest.raises(ValueError, match=r"train.csv: the header lacks"):
        load_run(folder)


def test_unfinished_seed_may_end_in_a_cut_off_row(tmp_path: Path) -> None:
    folder = scenario_run(tmp_path, "fp-all-dra-payoff", seeds=(0, 1), done=(0,))
    live = folder / "seed_1" / "games.csv"
    live.write_text(live.read_text() + "1,1650,0,10,0,dra0")  # the runner is writing this row
    run = load_run(folder)
    assert run.games["seed"].size == 2 * N_ENDS * N_SLOTS * 6
    assert run.incomplete == (1,) and any(
        "seed_1/games.csv, line 122: incomplete last row" in w for w in run.warnings
    )
    finished = folder / "seed_0" / "games.csv"
    finished.write_text(finished.read_text() + "0,1650,0")
    with pytest.raises(ValueError, match=r"seed_0/games.csv, line 122: 3 fields"):
        load_run(folder)


def test_quoted_fields_are_read_with_the_csv_module(tmp_path: Path) -> None:
    folder = scenario_run(tmp_path, "fp-all-dra-payoff", seeds=(0, 1))
    col = GAME_COLUMNS.index("algo")

    def quote(rows: list[list[str]]) -> None:
        for row in rows[1:]:
            row[col] = "frozen:/models/a,b.zip"

    _rewrite_games(folder, 1, quote)
    run = load_run(folder)
    assert set(run.games["algo"][run.games["seed"] == 1].tolist()) == {"frozen:/models/a,b.zip"}
    assert final_per_seed(run, "game_payoff")["DRA"] == pytest.approx(
        {s: final_payoff_by_hand("DRA", s) for s in (0, 1)}
    )
    _rewrite_games(folder, 1, lambda rows: rows[5].__setitem__(GAME_COLUMNS.index("wins"), "x"))
    with pytest.raises(ValueError, match=r"seed_1/games.csv, line 6, column 'wins': 'x' is not a number"):
        load_run(folder)
