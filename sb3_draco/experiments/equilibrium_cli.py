"""``sb3-draco equilibrium``: the learner equilibrium checks (B6, B7, B9 and the self-play diagnostic B8) over
algorithms and seeds, with a report (CSV, Markdown, bid-function plots). See ``docs/equilibrium.md``.

Also runnable on its own: ``python -m sb3_draco.experiments.equilibrium_cli --check B7 --algos ppo``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_equilibrium_parser", "main", "parse_seeds", "run_equilibrium_cli"]

_PROG = "sb3-draco equilibrium"


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--check",
        default="B6,B7",
        help="comma-separated checks among B6, B7, B8 (self-play of 6 learners, a diagnostic), B9, or 'all' "
        "(default B6,B7)",
    )
    p.add_argument(
        "--algos",
        default="draco2-sht,draco2-cur,draco2-dra,ppo",
        help="comma-separated learners (default draco2-sht,draco2-cur,draco2-dra,ppo)",
    )
    p.add_argument("--seeds", default="0", help="seeds: '0,1,2' or a range '0-2' (default 0)")
    p.add_argument(
        "--steps",
        default=None,
        help="training steps per run, per learner for B8 (default: each check's budget, 100k for B6/B7/B8, 200k "
        "for B9)",
    )
    p.add_argument("--n-envs", default="8", help="parallel training games (default 8)")
    p.add_argument(
        "--n-eval",
        default=None,
        help="evaluation decisions per learner (default: 5000, for B8 20000 auctions)",
    )
    p.add_argument(
        "--default-hyperparams",
        action="store_true",
        help="use the registry's defaults instead of the calibrated CHECK_HYPERPARAMS",
    )
    p.add_argument("--out", default="runs/equilibrium", help="report folder (default runs/equilibrium)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_equilibrium_parser(subparsers: Any) -> argparse.ArgumentParser:
    """
    Add the ``equilibrium`` subcommand to an ``argparse`` subparsers object (``sb3-draco``'s).

    :param subparsers: the result of ``ArgumentParser.add_subparsers()``
    :return: the subcommand's parser
    """
    p = subparsers.add_parser(
        "equilibrium",
        help="equilibrium checks with learners (B6 SP, B7 FP, B8 FP self-play, B9 entry cutoff): slope, L2, "
        "eps_rel vs the BNE",
        description="Train one learner against scripted equilibrium opponents (B6, B7, B9), or six learners "
        "against each other (B8), and measure the distance to the Bayes-Nash equilibrium "
        "(docs/equilibrium.md).",
    )
    _configure(p)
    return p


def parse_seeds(text: str) -> list[int]:
    """
    Seeds from ``'0,1,2'``, ``'0-2'`` or a mix (``'0-2,5'``).

    :param text: the ``--seeds`` argument
    """
    seeds: list[int] = []
    for part in (s.strip() for s in str(text).split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            if sep:
                a, b = int(lo), int(hi)
                if b < a:
                    raise ValueError
                seeds.extend(range(a, b + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ValueError(
                f"--seeds={text!r} is invalid: must be integers >= 0, comma-separated, or ranges 'a-b' with a <= b"
            ) from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds={text!r} is invalid: must name at least one integer seed >= 0")
    return list(dict.fromkeys(seeds))


def _positive_int(name: str, text: Any, low: int = 1) -> int:
    try:
        value = int(str(text))
    except ValueError:
        raise ValueError(f"--{name}={text!r} is invalid: must be an integer >= {low}") from None
    if value < low:
        raise ValueError(f"--{name}={text!r} is invalid: must be an integer >= {low}")
    return value


def _plan(args: argparse.Namespace) -> tuple[list[str], list[str], list[int], int | None, int, int | None]:
    from sb3_draco.experiments.equilibrium import EQUILIBRIUM_CHECKS, canonical_algo, get_check
    from sb3_draco.experiments.selfplay import SELFPLAY_ALGOS, SELFPLAY_CHECK

    b8 = SELFPLAY_CHECK.name
    known = sorted([*EQUILIBRIUM_CHECKS, b8])
    text = str(args.check).strip()
    names = known if text.lower() == "all" else [c for c in text.split(",") if c.strip()]
    if not names:
        raise ValueError(f"--check={args.check!r} is invalid: must name one of {', '.join(known)}")
    checks = list(dict.fromkeys(b8 if c.strip().upper() == b8 else get_check(c).name for c in names))
    algos = [a.strip() for a in str(args.algos).split(",") if a.strip()]
    if not algos:
        raise ValueError(f"--algos={args.algos!r} is invalid: must name at least one learner")
    algos = list(dict.fromkeys(canonical_algo(a) for a in algos))
    if b8 in checks:
        bad = [a for a in algos if a not in SELFPLAY_ALGOS]
        if bad:
            raise ValueError(
                f"--algos={args.algos!r} is invalid for B8: {', '.join(bad)} has no B7 calibration; B8 runs "
                f"{', '.join(SELFPLAY_ALGOS)}"
            )
    seeds = parse_seeds(args.seeds)
    steps = None if args.steps is None else _positive_int("steps", args.steps)
    n_eval = None if args.n_eval is None else _positive_int("n-eval", args.n_eval, 2)
    return (checks, algos, seeds, steps, _positive_int("n-envs", args.n_envs), n_eval)


def run_equilibrium_cli(args: argparse.Namespace) -> int:
    """
    Run the checks of parsed arguments, write the report, print a summary.

    :param args: the namespace of :func:`add_equilibrium_parser`'s parser
    :return: 0 when every run passed, 1 when some criterion failed, 2 for bad input or a file system error
        (message on stderr), 130 interrupted; B8 is a diagnostic: its verdict does not change the exit code
    """
    from sb3_draco.population.experiment import check_out_dir

    try:
        checks, algos, seeds, steps, n_envs, n_eval = _plan(args)
        check_out_dir(args.out)
    except (ValueError, TypeError) as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 2
    try:
        return _run_checks(args, checks, algos, seeds, steps, n_envs, n_eval)
    except KeyboardInterrupt:
        print(
            f"{_PROG}: interrupted: {args.out} keeps the report of the runs that finished; run the same command "
            "again for the others (a run is not resumed midway)",
            file=sys.stderr,
        )
        return 130
    except OSError as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 2


def _run_checks(
    args: argparse.Namespace,
    checks: list[str],
    algos: list[str],
    seeds: list[int],
    steps: int | None,
    n_envs: int,
    n_eval: int | None,
) -> int:
    from tqdm.auto import tqdm

    from sb3_draco.experiments.equilibrium import (
        EQUILIBRIUM_CHECKS,
        EquilibriumResult,
        run_equilibrium_check,
        write_equilibrium_report,
    )
    from sb3_draco.experiments.selfplay import SELFPLAY_CHECK, SelfPlayResult, run_selfplay_check

    runs = [(c, a, s) for c in checks for a in algos for s in seeds]
    defaults = {
        **{c: x.default_steps for c, x in EQUILIBRIUM_CHECKS.items()},
        "B8": SELFPLAY_CHECK.default_steps,
    }
    budget = {c: steps if steps is not None else defaults[c] for c in checks}
    results: list[EquilibriumResult] = []
    selfplay: list[SelfPlayResult] = []
    with tqdm(total=sum(budget[c] for c, _, _ in runs), disable=args.quiet, unit="step") as bar:
        for check, algo, seed in runs:
            bar.set_description(f"{check} {algo} seed {seed}")
            base = bar.n

            def advance(done: int, base: int = base, total: int = budget[check]) -> None:
                bar.update(base + min(done, total) - bar.n)

            if check == SELFPLAY_CHECK.name:
                sp = run_selfplay_check(
                    algo,
                    budget[check],
                    seed,
                    n_games=n_envs,
                    n_eval=20_000 if n_eval is None else n_eval,
                    tuned=not args.default_hyperparams,
                    on_step=advance,
                )
                advance(budget[check])
                selfplay.append(sp)
                # rewritten after every run: an interrupted invocation keeps the report of the finished runs
                write_equilibrium_report(results, Path(args.out), selfplay=selfplay)
                ev = sp.evaluation
                bar.write(
                    f"{check} {algo} seed {seed}: mean slope {ev.mean_slope:.4f} ({ev.min_slope:.3f}-"
                    f"{ev.max_slope:.3f}), L2 {ev.mean_l2:.4f}, eps_rel {ev.mean_eps_rel:.4f}, revenue "
                    f"{ev.revenue:.4f} (BNE {ev.bne_revenue:.4f}): {ev.verdict} ({sp.wall_seconds:.0f} s)"
                )
                continue
            result = run_equilibrium_check(
                check,
                algo,
                budget[check],
                seed,
                n_envs=n_envs,
                n_eval=5000 if n_eval is None else n_eval,
                tuned=not args.default_hyperparams,
                on_step=advance,
            )
            advance(budget[check])
            results.append(result)
            write_equilibrium_report(results, Path(args.out), selfplay=selfplay)
            bar.write(
                f"{check} {algo} seed {seed}: slope {result.slope:.4f}, L2 {result.l2:.4f}, "
                f"eps_rel {result.eps_rel:.4f}, join {result.join_threshold:.4f}, "
                f"{'passed' if result.all_passed else 'FAILED'} ({result.wall_seconds:.0f} s)"
            )
    report = write_equilibrium_report(results, Path(args.out), selfplay=selfplay)
    print(f"report: {report.resolve()}")
    return 0 if all(r.all_passed for r in results) else 1


def main(argv: list[str] | None = None) -> int:
    """
    Stand-alone entry point (the same arguments as ``sb3-draco equilibrium``).

    :param argv: arguments (default ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(prog=_PROG, description="Equilibrium checks with learners.")
    _configure(parser)
    return run_equilibrium_cli(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
