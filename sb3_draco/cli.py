"""Command line interface ``sb3-draco``: run, train, compare, report, tune, equilibrium."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

#: The main job (``sb3-draco run`` / ``make demo``): DRACO2, PPO and A2C learners side by side in the paper's
#: first-price game (two seats each), sized to take about a minute on 2 cores.
MAIN_JOB: dict[str, Any] = {
    "scenario": "fp-hetero-payoff",
    "algos": ("draco2-dra", "ppo", "a2c"),
    "name": "fp-demo-mixed",
    "seeds": 2,
    "steps": 900,
    "n_games": 8,
}

#: What ``sb3-draco run`` suggests at its end: the real experiments.
NEXT_STEPS = (
    "next, a real experiment (tens of minutes per seed on 2 cores):",
    "  sb3-draco train --scenario fp-hetero-payoff --steps 3000 --seeds 5 --out runs/hetero",
    "  sb3-draco compare --algos draco2,ppo,a2c,sac,td3 --seeds 5 --out runs/compare",
    "(docs/population.md lists the scenarios and the population YAML format)",
)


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
        help="torch intra-op threads (default: OMP_NUM_THREADS when set, else every available core; the learners "
        "take turns)",
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-draco", description="DRACO2 for Stable-Baselines3.")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help=f"main job: {', '.join(MAIN_JOB['algos'])} in one game ({MAIN_JOB['seeds']} seeds x "
        f"{MAIN_JOB['steps']} steps x {MAIN_JOB['n_games']} games); writes CSV, plots and a report",
    )
    run.add_argument("--out", default=None, help=f"run folder (default runs/<time>-{MAIN_JOB['name']})")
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


def _given(parser: argparse.ArgumentParser, tokens: list[str]) -> set[str]:
    """The destinations of the options written out in ``tokens`` (argparse's unique prefixes included)."""
    options = {o: a.dest for a in parser._actions for o in a.option_strings if o.startswith("--")}
    out = set()
    for token in tokens:
        if not token.startswith("--"):
            continue
        name = token.split("=", 1)[0]
        matches = [o for o in options if o == name] or [o for o in options if o.startswith(name)]
        if len(matches) == 1:
            out.add(options[matches[0]])
    return out


def _take_stored(args: argparse.Namespace, given: set[str], stored: dict[str, Any], run_dir: str) -> None:
    """
    Fill ``args`` with the values of the resumed run; a flag given explicitly must agree with them.

    :param stored: destination -> (value in ``run.json``, how an explicit flag's value is compared)
    """
    for dest, value in stored.items():
        mine = getattr(args, dest)
        if dest == "seeds" and isinstance(value, list):
            mine_cmp: Any = list(range(mine)) if isinstance(mine, int) else mine
        elif dest == "algos" and isinstance(mine, str):
            mine_cmp = _algos(mine)
        else:
            mine_cmp = mine
        if dest in given and mine_cmp != value:
            flag = "--" + dest.replace("_", "-")
            raise ValueError(
                f"--resume {run_dir!r}: {flag} {mine!r} conflicts with the run's {dest}={value!r} (run.json); "
                "drop the flag to continue the run as it was started (nothing was changed)"
            )
        setattr(args, dest, value)


def _algos(text: str) -> list[str]:
    from sb3_draco.population.learners import ALIASES, algorithm_entry

    algos = [ALIASES.get(a.strip(), a.strip()) for a in text.split(",") if a.strip()]
    for a in algos:
        algorithm_entry(a)
    return list(dict.fromkeys(algos))


def _read_resumed(args: argparse.Namespace) -> dict[str, Any]:
    """The ``run.json`` of ``--resume``, which must be a folder of this command's kind."""
    from sb3_draco.population.experiment import read_run

    data = read_run(args.resume)
    if data["kind"] != args.command:
        raise ValueError(
            f"--resume {args.resume!r} is a {data['kind']!r} folder: continue it with `sb3-draco {data['kind']} "
            f"--resume {args.resume}`"
        )
    return data


def _resume_train(args: argparse.Namespace, given: set[str]) -> None:
    data = _read_resumed(args)
    raw = data.get("population")
    pop: dict[str, Any] = raw if isinstance(raw, dict) else {}
    stored: dict[str, Any] = {"steps": data.get("steps"), "seeds": data.get("seeds")}
    if "checkpoint_every" in data:
        stored["checkpoint_every"] = data["checkpoint_every"]
    for dest in ("n_games", "history"):
        if dest in pop:
            stored[dest] = pop[dest]
    if isinstance(pop.get("config"), dict) and "rules" in pop["config"]:
        stored["rules"] = pop["config"]["rules"]
    _take_stored(args, given, stored, args.resume)


def _resume_compare(args: argparse.Namespace, given: set[str]) -> None:
    data = _read_resumed(args)
    stored: dict[str, Any] = {
        "steps": data.get("steps"),
        "seeds": data.get("seeds"),
        "algos": data.get("algos"),
    }
    for dest in ("n_games", "history", "rules"):
        if dest in data:
            stored[dest] = data[dest]
    name = str(data.get("scenario", args.scenario))
    if data.get("rules") == "original" and name.endswith("-original"):
        name = name[: -len("-original")]
    stored["scenario"] = name
    _take_stored(args, given, stored, args.resume)


def _spec_from_args(args: argparse.Namespace) -> Any:
    from sb3_draco.population import get_scenario, load_population
    from sb3_draco.population.experiment import spec_of_run
    from sb3_draco.population.overrides import apply_hyperparams_file
    from sb3_draco.population.validation import check_population

    if args.scenario and args.population:
        raise ValueError("give --scenario or --population, not both")
    if args.population:
        spec = load_population(args.population)
        check_population(spec, source=f"population file {args.population!r}")
    elif args.scenario:
        spec = get_scenario(args.scenario, n_games=args.n_games, history=args.history, rules=args.rules)
    elif args.resume:
        spec = spec_of_run(args.resume)
    else:
        raise ValueError("give --scenario NAME (see `sb3-draco train --list`) or --population FILE")
    for path in args.hyperparams:
        spec = apply_hyperparams_file(spec, path)
    return spec


def _seeds(args: argparse.Namespace) -> list[int]:
    return list(args.seeds) if isinstance(args.seeds, list) else list(range(args.seeds))


def _print_done(out: Path) -> None:
    from sb3_draco.population.report import write_report

    report = write_report(out)
    print(f"run folder: {out.resolve()}\nreport: {Path(report).resolve()}")


def _command(args: argparse.Namespace, given: set[str]) -> int:
    from sb3_draco.population.experiment import check_out_dir, compare_algorithms, train_population

    command = "sb3-draco " + " ".join(sys.argv[1:])
    if args.command == "run":
        from sb3_draco.population import get_scenario, mixed_population

        base = get_scenario(MAIN_JOB["scenario"], n_games=MAIN_JOB["n_games"])
        spec = mixed_population(base, MAIN_JOB["algos"]).replace(name=MAIN_JOB["name"])
        out = args.out_dir = Path(args.out) if args.out else _default_out(MAIN_JOB["name"])
        check_out_dir(out)
        args.resume_command = f"sb3-draco train --resume {out}"
        train_population(
            spec,
            seeds=range(MAIN_JOB["seeds"]),
            steps=MAIN_JOB["steps"],
            out_dir=out,
            progress=not args.quiet,
            tensorboard=False,
            command=command,
            torch_threads=args.torch_threads,
        )
        _print_done(out)
        print("\n".join(NEXT_STEPS))
    elif args.command == "train":
        if args.list:
            from sb3_draco.population import SCENARIOS

            print("\n".join(SCENARIOS))
            return 0
        if args.resume:
            _resume_train(args, given)
        spec = _spec_from_args(args)
        out = args.out_dir = Path(args.resume or args.out or _default_out(spec.name))
        if not args.resume:
            check_out_dir(out)
        args.resume_command = f"sb3-draco train --resume {out}"
        train_population(
            spec,
            seeds=_seeds(args),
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

        if args.resume:
            _resume_compare(args, given)
        algos = args.algos if isinstance(args.algos, list) else _algos(args.algos)
        base = get_scenario(args.scenario, n_games=args.n_games, history=args.history, rules=args.rules)
        out = args.out_dir = Path(args.resume or args.out or _default_out(f"compare-{args.scenario}"))
        if not args.resume:
            check_out_dir(out)
        args.resume_command = f"sb3-draco compare --resume {out}"
        compare_algorithms(
            base,
            algos,
            seeds=_seeds(args),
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


def _interrupted(args: argparse.Namespace) -> str:
    out = getattr(args, "out_dir", None)
    if out is None or not (Path(out) / "run.json").is_file():
        return "sb3-draco: interrupted before anything was written"
    from sb3_draco.population.experiment import kept_progress

    return f"sb3-draco: interrupted: {out} keeps {kept_progress(out)}; continue with: {args.resume_command}"


def main(argv: list[str] | None = None) -> int:
    """
    Entry point of ``sb3-draco``.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: exit code (0 success, 1 a learner failed, 2 bad input or a file system error, 130 interrupted)
    """
    tokens = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(tokens)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[args.command]
    from sb3_draco.population.hub import PopulationError

    try:
        return _command(args, _given(sub, tokens))
    except PopulationError as exc:
        print(f"sb3-draco: the run failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(_interrupted(args), file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:
        print(f"sb3-draco: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
