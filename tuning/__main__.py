"""``python -m sb3_draco.tuning tune ...``: the ``tune`` subcommand on its own (the same as ``sb3-draco tune``)."""

from __future__ import annotations

import argparse
import sys

from sb3_draco.tuning.cli import add_tune_parser, run_tune


def main(argv: list[str] | None = None) -> int:
    """
    Parse ``argv`` (``tune ...``) and run one worker.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: the exit code
    """
    parser = argparse.ArgumentParser(prog="python -m sb3_draco.tuning")
    sub = parser.add_subparsers(dest="command", required=True)
    add_tune_parser(sub)
    args = parser.parse_args(argv)
    return run_tune(args)


if __name__ == "__main__":
    sys.exit(main())
