"""Command line interface ``sb3-draco``."""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sb3-draco", description=__doc__)
    parser.parse_args(argv)
    return 0
