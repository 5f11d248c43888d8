"""Score trained runs and the reference policies on the same seeded episodes.

References: oracle (co-design optimum), separation worst-case and sequential (MODEL.md
section 6), always-high-power with the unconstrained forklift, uniformly random.
Per policy: Monte Carlo J (95% CI), exact J where the policy is stationary in the forklift
state, regret vs the oracle (absolute, %), kappa of the (marginal) stationary policy vs xi(T)
and certified yes/no, rate of episodes with a safety violation, rate of divergence.
Writes <out>/summary.json, summary.csv, costs.png and learning_curves.png (checkpoints).
A missing or empty --runs scores the references alone.

Example: python evaluate.py --runs runs --out results/eval --episodes 1000
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import sys
from pathlib import Path

from baselines.envs import OBS_MODES


def build_parser() -> argparse.ArgumentParser:
    """The CLI (``--help`` documents every option)."""
    p = argparse.ArgumentParser(prog="evaluate.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=Path, default=Path("runs"), help="train.py output root (default runs/; missing or empty: references only)")
    p.add_argument("--episodes", type=int, default=1000, help="Monte Carlo episodes per policy (default 1000, vectorised)")
    p.add_argument("--T", type=float, default=0.05, help="transmission interval in seconds (default 0.05)")
    p.add_argument("--obs-mode", choices=OBS_MODES, default="forklift", help="observation mode for the reference policies (runs use their own; default forklift)")
    p.add_argument("--constants", choices=("default", "estimated"), default="default", help="certificate constants: MODEL.md defaults, or estimated for the arm (certifies only T < ~0.0156 s)")
    p.add_argument("--out", type=Path, default=Path("results/eval"), help="output folder (default results/eval)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the episodes (default 0)")
    p.add_argument("--curve-episodes", type=int, default=200, help="episodes per checkpoint for the learning curves (default 200; 0 = none)")
    p.add_argument("--batch", type=int, default=1000, help="episodes simulated together (default 1000)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, validate (exit 2 with one line on bad input), evaluate, print the table."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error(f"--episodes: must be an integer >= 2, got {args.episodes}")
    if args.batch < 1:
        parser.error(f"--batch: must be a positive integer, got {args.batch}")
    if args.curve_episodes < 0 or args.curve_episodes == 1:
        parser.error(f"--curve-episodes: must be 0 or >= 2, got {args.curve_episodes}")
    if args.seed < 0:
        parser.error(f"--seed: must be >= 0, got {args.seed}")
    if not (args.T > 0 and args.T < float("inf")):
        parser.error(f"--T: must be a positive number, got {args.T}")
    if args.runs.exists() and not args.runs.is_dir():
        parser.error(f"--runs: {args.runs} is not a folder")
    import torch

    torch.set_num_threads(1)
    from baselines.pipeline import evaluate_all
    from baselines.report import print_table

    try:
        summary = evaluate_all(args.runs, args.out, args.T, args.obs_mode, args.episodes, args.seed, args.curve_episodes, args.batch, progress=not args.no_progress, constants=args.constants)
    except ValueError as exc:
        parser.error(str(exc))
    print_table(summary)
    print(f"wrote {args.out}/summary.json, summary.csv, costs.png" + (", learning_curves.png" if summary["learning_curves"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
