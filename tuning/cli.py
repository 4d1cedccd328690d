"""The ``tune`` subcommand: ``sb3-draco tune --scenario NAME --steps N --study NAME --storage URL --n-trials N``.

:func:`add_tune_parser` adds the subcommand to a parser's subparsers and :func:`run_tune` runs one worker.
This module imports nothing heavy at import time (Optuna, torch and SB3 are loaded by :func:`run_tune`), so
the main command line stays fast to start.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["add_tune_parser", "command_line", "run_tune"]

_EPILOG = """examples:
  sb3-draco tune --scenario fp-hetero-payoff --steps 10000 --n-trials 30
  sb3-draco tune --scenario fp-hetero-payoff --steps 10000 --n-trials 200 --study big \\
      --storage postgresql+psycopg2://user:password@dbhost:5432/optuna --worker-index 3
  optuna-dashboard sqlite:///runs/tune-fp-hetero-payoff-draco2-dra-payoff/tune.db
"""


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: must be >= 0")
    return value


def _pos_int(text: str) -> int:
    value = _nonneg_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: must be >= 1")
    return value


def _pos_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: must be > 0")
    return value


def add_tune_parser(subparsers: Any) -> argparse.ArgumentParser:
    """
    Add the ``tune`` subcommand (one worker of an Optuna study) to ``subparsers``.

    :param subparsers: the result of ``parser.add_subparsers(...)``
    :return: the subcommand's parser (its ``func`` default is :func:`run_tune`)
    """
    p = subparsers.add_parser(
        "tune",
        help="Optuna search of the backoff threshold, reward weights and learning hyperparameters "
        "(one worker; run several on the same --storage/--study to distribute)",
        description="One worker of an Optuna study: the tuned learner plays seat 0 of the scenario's game "
        "against a fixed field of scripted (or frozen) bidders; see docs/tuning.md.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g = p.add_argument_group("what is tuned")
    g.add_argument("--scenario", required=True, help="scenario name (gives the game), e.g. fp-hetero-payoff")
    g.add_argument("--algo", default="draco2-dra", help="learner of seat 0 (default draco2-dra)")
    g.add_argument("--steps", type=_pos_int, default=10_000, help="training steps per trial (default 10000)")
    g.add_argument("--objective", choices=("payoff", "fairness", "both"), default="payoff")
    g.add_argument("--space", default=None, metavar="FILE", help="YAML overrides of the default search space")
    g.add_argument(
        "--opponents",
        default=None,
        metavar="SPEC",
        help="fixed opponents of seats 1..n-1: comma list of scripted bidders (name[:k=v]) and frozen:<model.zip>, "
        "or a YAML list (default: random,random,linear_shading:k=0.5,linear_shading:k=0.8,truthful)",
    )
    g.add_argument("--n-games", type=_pos_int, default=8, help="parallel training games (default 8)")
    g.add_argument(
        "--history", type=_pos_int, default=16, help="history length when the space has no nu (16)"
    )
    g.add_argument("--rules", choices=("paper", "original"), default="paper")
    g = p.add_argument_group("evaluation and pruning")
    g.add_argument(
        "--eval-every", type=_pos_int, default=None, help="evaluate every N steps (default steps/4)"
    )
    g.add_argument("--eval-games", type=_pos_int, default=16, help="games per evaluation (default 16)")
    g.add_argument(
        "--deterministic-eval", action="store_true", help="evaluate the policy's mode, not samples"
    )
    g.add_argument("--sampler", choices=("auto", "tpe", "random", "nsga2"), default="auto")
    g.add_argument("--pruner", choices=("median", "halving", "hyperband", "none"), default="median")
    g.add_argument("--n-startup-trials", type=_nonneg_int, default=5, help="trials before TPE/median act (5)")
    g.add_argument(
        "--n-warmup-steps", type=_nonneg_int, default=None, help="median: no pruning before (steps/3)"
    )
    g.add_argument("--population-size", type=_pos_int, default=10, help="NSGA-II population (default 10)")
    g.add_argument(
        "--seed", type=_nonneg_int, default=0, help="study seed (trial and sampler seeds derive from it)"
    )
    g = p.add_argument_group("study, storage and workers")
    g.add_argument("--study", default=None, help="study name (default <scenario>-<algo>-<objective>)")
    g.add_argument("--storage", default=None, help="Optuna storage URL (default sqlite:///<out>/tune.db)")
    g.add_argument("--n-trials", type=_nonneg_int, default=20, help="GLOBAL trial budget across workers (20)")
    g.add_argument(
        "--max-worker-trials", type=_pos_int, default=None, help="at most N trials from this worker"
    )
    g.add_argument("--timeout", type=_pos_float, default=None, help="start no trial after this many seconds")
    g.add_argument("--worker-index", type=_nonneg_int, default=0, help="distinct per worker (sampler stream)")
    g.add_argument("--heartbeat-interval", type=_pos_int, default=60, help="seconds between heartbeats (60)")
    g.add_argument(
        "--grace-period", type=_pos_int, default=None, help="dead after this silence (2 x interval)"
    )
    g.add_argument("--max-retry", type=_nonneg_int, default=2, help="retries of a dead worker's trial (2)")
    g = p.add_argument_group("results")
    g.add_argument("--out", default=None, help="run folder (default runs/tune-<study>)")
    g.add_argument(
        "--export", default=None, metavar="FILE", help="best hyperparameters (default <out>/best.yaml)"
    )
    g.add_argument("--no-plots", action="store_true", help="do not write <out>/plots/*.png")
    p.set_defaults(func=run_tune)
    return p


def _error(message: str) -> int:
    print(f"sb3-draco tune: error: {message}", file=sys.stderr)
    return 2


def _not_interrupt(record: logging.LogRecord) -> bool:
    return not (record.exc_info and record.exc_info[0] is KeyboardInterrupt)


def _check_writable(target: Path, flag: str, folder: bool) -> None:
    """Raise a ``ValueError`` unless ``target`` (a folder, or a file when not ``folder``) can be written."""
    if target.exists() and target.is_dir() != folder:
        raise ValueError(
            f"{flag} {str(target)!r} is a {'file' if folder else 'folder'}: give a {'folder' if folder else 'file name'}"
        )
    parent = target if folder else target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{flag} {str(target)!r} lies under the file {str(parent)!r}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {str(target)!r}: the folder {str(parent)!r} is not writable")


def run_tune(args: argparse.Namespace) -> int:
    """
    Run one worker of the study described by the parsed arguments of :func:`add_tune_parser`.

    :param args: the parsed arguments
    :return: the exit code: 0 done, 2 bad input (message on stderr, no traceback); an error inside a trial
        (other than the NaN/inf and rejected hyperparameters that prune it) raises ``RuntimeError``
    """
    try:
        import optuna  # noqa: F401
    except ImportError:
        return _error("Optuna is not installed: pip install 'sb3-draco[tune]'")
    shown: dict[str, str] = {}
    restore = _remember_interrupts()
    try:
        return _run(args, shown)
    except KeyboardInterrupt:
        where = shown.get("storage", "its storage")
        print(
            f"sb3-draco tune: interrupted: the study keeps every finished trial in {where}; continue it with the "
            f"same command: {command_line(args)}",
            file=sys.stderr,
        )
        return 130
    except (ValueError, OSError) as exc:
        return _error(str(exc))
    finally:
        restore()


def _remember_interrupts() -> Callable[[], None]:
    """Make Ctrl-C set :data:`~sb3_draco.tuning.objective.STOP_REQUESTED` as well as raise
    ``KeyboardInterrupt``, so that an interrupt a library swallows still stops the trial at its next training
    step. Only in the main thread and where Python's own handler is installed (an ignored SIGINT stays ignored).

    :return: undoes it
    """
    from sb3_draco.tuning.objective import STOP_REQUESTED

    STOP_REQUESTED.clear()
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.default_int_handler:
        return lambda: None

    def on_interrupt(signum: int, frame: Any) -> None:
        STOP_REQUESTED.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_interrupt)

    def restore() -> None:
        signal.signal(signal.SIGINT, previous)

    return restore


def _run(args: argparse.Namespace, shown: dict[str, str]) -> int:
    import optuna
    import torch as th

    from sb3_draco.population.scenarios import scenario_config
    from sb3_draco.tuning.evaluation import parse_opponents
    from sb3_draco.tuning.export import best_trial, export_pareto, export_trial
    from sb3_draco.tuning.objective import TuneObjective, TuneSettings
    from sb3_draco.tuning.space import default_space, load_space
    from sb3_draco.tuning.storage import default_storage_url, make_storage
    from sb3_draco.tuning.study import make_pruner, make_sampler, open_study, run_worker, sampler_seed

    optuna.logging.set_verbosity(optuna.logging.WARNING)  # one line per trial comes from run_worker
    # Ctrl-C inside a trial is the user's, not a failure: Optuna would log it with a traceback.
    logging.getLogger("optuna.study._optimize").addFilter(_not_interrupt)
    config = scenario_config(args.scenario, args.rules)
    settings = TuneSettings(
        scenario=args.scenario,
        algo=args.algo,
        steps=args.steps,
        n_games=args.n_games,
        eval_every=args.eval_every or 0,
        eval_games=args.eval_games,
        objective=args.objective,
        opponents=tuple(parse_opponents(args.opponents, config)),
        history=args.history,
        seed=args.seed,
        deterministic_eval=args.deterministic_eval,
        rules=args.rules,
    )
    space = load_space(args.space, settings.algo) if args.space else default_space(settings.algo)
    study_name = args.study or f"{args.scenario}-{settings.algo}-{args.objective}"
    out = Path(args.out or f"runs/tune-{study_name}")
    _check_writable(out, "--out", folder=True)
    if args.export:
        _check_writable(Path(args.export), "--export", folder=False)
    url = args.storage or default_storage_url(out)
    storage = make_storage(
        url,
        heartbeat_interval=args.heartbeat_interval,
        grace_period=args.grace_period,
        max_retry=args.max_retry,
    )
    n_obj = len(settings.metrics)
    seed = sampler_seed(args.seed, args.worker_index)
    sampler = make_sampler(args.sampler, seed, n_obj, args.n_startup_trials, args.population_size)
    pruner = make_pruner(args.pruner, settings, args.n_startup_trials, args.n_warmup_steps)
    study = open_study(storage, study_name, settings, space, sampler, pruner)
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(1)  # workers share machines: one thread per trial

    def say(msg: str) -> None:
        print(f"[tune {study_name} w{args.worker_index}] {msg}", file=sys.stderr, flush=True)

    display = shown["storage"] = url if args.storage is None else _display(url)
    say(f"storage {display}, budget {args.n_trials} trials, {len(space.searched)} searched parameters")
    if n_obj > 1 and args.pruner != "none":
        say("multi-objective study: Optuna cannot prune it, the pruner is off")
    objective = TuneObjective(settings, space, worker_index=args.worker_index, command=command_line(args))
    try:
        report = run_worker(study, objective, args.n_trials, args.max_worker_trials, args.timeout, log=say)
    except (ValueError, FileNotFoundError) as exc:
        # Input was checked above: an error inside a trial is a bug, shown with its traceback (exit code 1).
        raise RuntimeError(f"a trial of study {study_name!r} failed: {type(exc).__name__}: {exc}") from exc

    summary: dict[str, Any] = {
        "study": study_name,
        "storage": display,
        "worker_trials": report.trials,
        "stopped_by": report.stopped_by,
        "n_trials": {s.name: 0 for s in optuna_states()},
    }
    for t in study.get_trials(deepcopy=False):
        summary["n_trials"][t.state.name] += 1
    try:
        best = best_trial(study)
    except ValueError as exc:
        say(str(exc))
        best = None
    if best is not None:
        export = Path(args.export) if args.export else out / "best.yaml"
        export_trial(study, best, export)
        summary.update(
            best_trial=best.number, best_values=best.values, best_params=best.params, export=str(export)
        )
        if n_obj > 1:
            summary["pareto_files"] = [str(p) for p in export_pareto(study, out / "pareto")]
    if not args.no_plots:
        from sb3_draco.tuning.plots import write_plots

        summary["plots"] = [str(p) for p in write_plots(study, out / "plots")]
    (out / f"summary-w{args.worker_index}.json").write_text(
        json.dumps(summary, indent=2, default=str), encoding="utf-8"
    )
    print(json.dumps(summary, indent=2, default=str))
    return 0


def command_line(args: argparse.Namespace) -> str:
    """
    The ``sb3-draco tune ...`` command of parsed arguments, every option spelled out (recorded in each trial;
    the storage URL with its password hidden).

    :param args: the parsed arguments of :func:`add_tune_parser`
    """
    parts = ["sb3-draco", "tune"]
    for key, value in sorted(vars(args).items()):
        if key in ("func", "command") or value is None or value is False or callable(value):
            continue
        flag = "--" + key.replace("_", "-")
        if key == "storage":  # never record a database password in the study or the exported file
            value = _display(str(value))
        parts.append(flag if value is True else f"{flag} {value}")
    return " ".join(parts)


def optuna_states() -> list[Any]:
    """Optuna's trial states (for the summary's counts)."""
    from optuna.trial import TrialState

    return list(TrialState)


def _display(url: str) -> str:
    from sb3_draco.tuning.storage import parse_storage

    return parse_storage(url).display
