"""Command line interface ``sb3-draco``: run, train, compare, report, tune, equilibrium."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

#: The main job (``sb3-draco run`` / ``make demo``): the paper's heterogeneous FP population with the payoff
#: signal, a few minutes on 2 cores.
MAIN_JOB: dict[str, Any] = {"scenario": "fp-hetero-payoff", "seeds": 2, "steps": 1500, "n_games": 16}


def _add_population_args(p: argparse.ArgumentParser, steps: int, seeds: int) -> None:
    p.add_argument("--steps", type=int, default=steps, help=f"engine steps per seed (default {steps})")
    p.add_argument("--seeds", type=int, default=seeds, help=f"number of seeds 0..K-1 (default {seeds})")
    p.add_argument("--n-games", type=int, default=16, help="parallel games (default 16)")
    p.add_argument(
        "--history", type=int, default=16, help="nu, past decisions in each observation (default 16)"
    )
    p.add_argument(
        "--rules", choices=("paper", "original"), default="paper", help="game rules (default paper)"
    )
    p.add_argument("--out", default=None, help="run folder (default runs/<time>-<scenario>)")
    p.add_argument("--checkpoint-every", type=int, default=None, help="checkpoint every N engine steps")
    p.add_argument("--no-tensorboard", action="store_true", help="do not write TensorBoard logs")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_threads_arg(p)


def _add_threads_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch intra-op threads (default: every available core; the learners take turns)",
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-draco", description="DRACO2 for Stable-Baselines3.")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help=f"main job: {MAIN_JOB['scenario']} ({MAIN_JOB['seeds']} seeds x {MAIN_JOB['steps']} steps x "
        f"{MAIN_JOB['n_games']} games); writes CSV, plots and a report",
    )
    run.add_argument("--out", default=None, help="run folder (default runs/<time>-fp-hetero-payoff)")
    run.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_threads_arg(run)

    train = sub.add_parser("train", help="train one population (a named scenario or a YAML file) over seeds")
    train.add_argument("--scenario", default=None, help="scenario name, e.g. fp-hetero-payoff (see --list)")
    train.add_argument("--population", default=None, help="population YAML file (instead of --scenario)")
    train.add_argument(
        "--hyperparams",
        action="append",
        default=[],
        help="tuned hyperparameters YAML (sb3-draco tune); repeatable",
    )
    train.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue an interrupted run")
    train.add_argument("--list", action="store_true", help="list the scenario names and exit")
    _add_population_args(train, steps=3000, seeds=5)

    compare = sub.add_parser(
        "compare",
        help="algorithms in homogeneous populations and in one mixed population, same budget and seeds",
    )
    compare.add_argument(
        "--algos", default="draco2,ppo,a2c,sac,td3,recurrentppo", help="comma-separated learners"
    )
    compare.add_argument(
        "--scenario", default="fp-hetero-payoff", help="gives the game (default fp-hetero-payoff)"
    )
    compare.add_argument(
        "--resume", default=None, metavar="RUN_DIR", help="continue an interrupted comparison"
    )
    _add_population_args(compare, steps=3000, seeds=3)

    report = sub.add_parser("report", help="re-draw the plots and the report of a run folder")
    report.add_argument("run_dir")

    try:
        from sb3_draco.tuning.cli import add_tune_parser

        add_tune_parser(sub)
    except ImportError:  # optuna is an extra: `pip install sb3-draco[tune]`
        tune = sub.add_parser("tune", help="Optuna search (needs the [tune] extra)")
        tune.set_defaults(missing_extra=True)
    try:
        from sb3_draco.experiments.equilibrium_cli import add_equilibrium_parser

        add_equilibrium_parser(sub)
    except ImportError:
        pass
    return parser


def _default_out(name: str) -> Path:
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{name.replace(':', '-')}"


def _spec_from_args(args: argparse.Namespace) -> Any:
    from sb3_draco.population import get_scenario, load_population
    from sb3_draco.population.experiment import spec_of_run
    from sb3_draco.population.overrides import apply_hyperparams_file

    if args.scenario and args.population:
        raise ValueError("give --scenario or --population, not both")
    if args.population:
        spec = load_population(args.population)
    elif args.scenario:
        spec = get_scenario(args.scenario, n_games=args.n_games, history=args.history, rules=args.rules)
    elif args.resume:
        spec = spec_of_run(args.resume)
    else:
        raise ValueError("give --scenario NAME (see `sb3-draco train --list`) or --population FILE")
    for path in args.hyperparams:
        spec = apply_hyperparams_file(spec, path)
    return spec


def _print_done(out: Path) -> None:
    from sb3_draco.population.report import write_report

    report = write_report(out)
    print(f"run folder: {out.resolve()}\nreport: {Path(report).resolve()}")


def _command(args: argparse.Namespace) -> int:
    from sb3_draco.population.experiment import compare_algorithms, train_population

    command = "sb3-draco " + " ".join(sys.argv[1:])
    if args.command == "run":
        from sb3_draco.population import get_scenario

        spec = get_scenario(MAIN_JOB["scenario"], n_games=MAIN_JOB["n_games"])
        out = Path(args.out) if args.out else _default_out(MAIN_JOB["scenario"])
        train_population(
            spec,
            seeds=range(MAIN_JOB["seeds"]),
            steps=MAIN_JOB["steps"],
            out_dir=out,
            progress=not args.quiet,
            command=command,
            torch_threads=args.torch_threads,
        )
        _print_done(out)
    elif args.command == "train":
        if args.list:
            from sb3_draco.population import SCENARIOS

            print("\n".join(SCENARIOS))
            return 0
        spec = _spec_from_args(args)
        out = Path(args.resume or args.out or _default_out(spec.name))
        train_population(
            spec,
            seeds=range(args.seeds),
            steps=args.steps,
            out_dir=out,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume is not None,
            progress=not args.quiet,
            tensorboard=not args.no_tensorboard,
            command=command,
            torch_threads=args.torch_threads,
        )
        _print_done(out)
    elif args.command == "compare":
        from sb3_draco.population import get_scenario
        from sb3_draco.population.learners import ALIASES, algorithm_entry

        algos = [ALIASES.get(a.strip(), a.strip()) for a in args.algos.split(",") if a.strip()]
        for a in algos:
            algorithm_entry(a)
        base = get_scenario(args.scenario, n_games=args.n_games, history=args.history, rules=args.rules)
        out = Path(args.resume or args.out or _default_out(f"compare-{args.scenario}"))
        compare_algorithms(
            base,
            algos,
            seeds=range(args.seeds),
            steps=args.steps,
            out_dir=out,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume is not None,
            progress=not args.quiet,
            tensorboard=not args.no_tensorboard,
            command=command,
            torch_threads=args.torch_threads,
        )
        _print_done(out)
    elif args.command == "report":
        from sb3_draco.population.report import write_report

        print(f"report: {Path(write_report(args.run_dir)).resolve()}")
    elif args.command == "tune":
        if getattr(args, "missing_extra", False):
            raise ValueError("`sb3-draco tune` needs Optuna: pip install 'sb3-draco[tune]'")
        from sb3_draco.tuning.cli import run_tune

        return int(run_tune(args))
    elif args.command == "equilibrium":
        from sb3_draco.experiments.equilibrium_cli import run_equilibrium_cli

        return int(run_equilibrium_cli(args))
    return 0


def main(argv: list[str] | None = None) -> int:
    """
    Entry point of ``sb3-draco``.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: exit code (0 success, 1 a learner failed, 2 bad input)
    """
    args = _parser().parse_args(argv)
    from sb3_draco.population.hub import PopulationError

    try:
        return _command(args)
    except PopulationError as exc:
        print(f"sb3-draco: the run failed: {exc}", file=sys.stderr)
        return 1
    except (ValueError, FileNotFoundError) as exc:
        print(f"sb3-draco: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
