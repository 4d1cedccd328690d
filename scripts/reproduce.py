"""Reproduce the paper's claims C1-C4 (``docs/reproduction.md``): train every scenario they need, then evaluate.

Runs, with the same seeds and budget each: fp-hetero-payoff, fp-all-dra-payoff, fp-all-dra-fairness,
sp-hetero-payoff, sp-all-dra-payoff, sp-all-dra-fairness, and fp-hetero-payoff under ``rules="original"`` (3 seeds).
Each scenario is one ``sb3-draco train`` run folder under ``--out``; ``--workers`` of them run at once (one
process each). Interrupted runs are resumed (checkpoints every 500 steps). At the end the claims are evaluated
(``sb3_draco.population.claims``) and written to ``OUT/claims.md`` / ``claims.json``, with the
payoff-vs-fairness comparison plots.

Every DRACO2 learner uses ``preset="paper"`` (the paper's settings; ``--draco2-preset none``: the library's
defaults).

Run: ``python scripts/reproduce.py [--seeds 5] [--original-seeds 3] [--steps 1500] [--n-games 16] [--workers 2]
[--out runs/reproduction] [--draco2-preset paper]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

SCENARIOS = (
    ("fp-hetero-payoff", "paper"),
    ("fp-all-dra-fairness", "paper"),
    ("fp-all-dra-payoff", "paper"),
    ("sp-hetero-payoff", "paper"),
    ("sp-all-dra-fairness", "paper"),
    ("sp-all-dra-payoff", "paper"),
    ("fp-hetero-payoff", "original"),
)


def _preset_files(name: str, args: argparse.Namespace) -> list[str]:
    """``--hyperparams`` files that give every DRACO2 learner of the scenario ``preset=args.draco2_preset``."""
    if args.draco2_preset == "none":
        return []
    import yaml

    from sb3_draco.population import get_scenario

    files = []
    for algo in sorted({ls.algo for ls in get_scenario(name).learners if ls.algo.startswith("draco2")}):
        path = Path(args.out) / "presets" / f"{algo}-{args.draco2_preset}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump({"algo": algo, "hyperparams": {"preset": args.draco2_preset}}))
        files += ["--hyperparams", str(path)]
    return files


def _train(name: str, rules: str, args: argparse.Namespace) -> int:
    folder = Path(args.out) / (name if rules == "paper" else f"{name}-original")
    cmd = [sys.executable, "-m", "sb3_draco.cli", "train", "--scenario", name, "--rules", rules]
    cmd += _preset_files(name, args)
    # The original-rules run only shows how far the two rule sets lie apart: fewer seeds suffice.
    seeds = args.seeds if rules == "paper" else min(args.seeds, args.original_seeds)
    cmd += ["--steps", str(args.steps), "--seeds", str(seeds), "--n-games", str(args.n_games)]
    cmd += ["--checkpoint-every", "500", "--quiet", "--no-tensorboard"]
    cmd += ["--resume", str(folder)] if (folder / "run.json").is_file() else ["--out", str(folder)]
    log = folder.with_suffix(".log")
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as fh:
        print(f"start {folder.name}: {' '.join(cmd)}", flush=True)
        code = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT)
    print(f"done  {folder.name}: exit {code}", flush=True)
    return code


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--n-games", type=int, default=16)
    parser.add_argument("--original-seeds", type=int, default=3, help="seeds of the rules='original' run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="runs/reproduction")
    parser.add_argument(
        "--draco2-preset",
        default="paper",
        help="DRACO2 preset of every DRACO2 learner ('paper': the paper's settings; 'none': the library defaults)",
    )
    args = parser.parse_args()
    from sb3_draco.draco2.presets import PRESETS

    if args.draco2_preset != "none" and args.draco2_preset not in PRESETS:
        parser.error(
            f"--draco2-preset must be one of {sorted(PRESETS)} or 'none', got {args.draco2_preset!r}"
        )
    with ThreadPoolExecutor(args.workers) as pool:
        codes = list(pool.map(lambda sr: _train(sr[0], sr[1], args), SCENARIOS))
    if any(codes):
        print(f"some runs failed (exit codes {codes}); see the .log files in {args.out}", file=sys.stderr)
        return 1
    from sb3_draco.population.claims import claims_json, evaluate_claims, find_runs, write_claims_markdown
    from sb3_draco.population.report import compare_signals

    out = Path(args.out)
    runs = find_runs(out)
    results = evaluate_claims(runs)
    (out / "claims.md").write_text(write_claims_markdown(results), encoding="utf-8")
    (out / "claims.json").write_text(claims_json(results), encoding="utf-8")
    for game in ("fp", "sp"):
        compare_signals(
            runs[f"{game}-all-dra-payoff"], runs[f"{game}-all-dra-fairness"], out / f"{game}-signals"
        )
    print((out / "claims.md").read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
