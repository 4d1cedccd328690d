"""Command line interface ``sb3-draco``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from sb3_draco.experiments.single_seat import ALGORITHMS, SingleSeatExperiment


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-draco", description="DRACO2 for Stable-Baselines3.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser(
        "run",
        help="main job: one learning seat of the paper's FP game, DRACO2 variants vs PPO and A2C; "
        "writes CSV, plots and a report",
    )
    run.add_argument(
        "--algos", default=",".join(SingleSeatExperiment.algos), help=f"from {sorted(ALGORITHMS)}"
    )
    run.add_argument("--seeds", type=int, default=len(SingleSeatExperiment.seeds), help="number of seeds")
    run.add_argument("--steps", type=int, default=SingleSeatExperiment.steps, help="decisions per run")
    run.add_argument("--n-envs", type=int, default=SingleSeatExperiment.n_envs)
    run.add_argument("--out", default=None, help="run folder (default: runs/<time>-single-seat)")
    report = sub.add_parser("report", help="re-draw the plots and the report of a run folder")
    report.add_argument("run_dir")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            from sb3_draco.experiments.report import write_report

            exp = SingleSeatExperiment(
                algos=tuple(a.strip() for a in args.algos.split(",") if a.strip()),
                seeds=tuple(range(args.seeds)),
                steps=args.steps,
                n_envs=args.n_envs,
            )
            out = Path(args.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-single-seat")
            exp.run(out)
            report = write_report(out)
            print(f"run folder: {out.resolve()}\nreport: {report.resolve()}")
        elif args.command == "report":
            from sb3_draco.experiments.report import write_report

            print(f"report: {write_report(args.run_dir).resolve()}")
    except (ValueError, FileNotFoundError) as exc:
        print(f"sb3-draco: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
