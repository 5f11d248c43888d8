"""Score trained runs and the reference policies on the same seeded episodes.

References: oracle (co-design optimum), separation worst-case and sequential (docs/model.md
section 6), always-high-power with the unconstrained forklift, uniformly random.
Per policy: Monte Carlo J (95% CI), exact J where the policy is stationary in the forklift
state, regret vs the oracle (absolute, %), kappa of the (marginal) stationary policy vs the
certificate's threshold and certified yes/no, the certificate's ultimate bound B on E|x|_inf,
the measured late mean of |x|_inf (last 2 s of each 8 s episode), rate of episodes with a safety
violation, rate of divergence. The certificate profile (--profile, default proven) fixes the
constants, norm, bound level and default T; at a T where nothing is certifiable there is no
oracle and every policy is scored with certified false.
Writes <out>/summary.json, summary.csv, costs.png and learning_curves.png (checkpoints).
A missing or empty --runs scores the references alone. An interrupted run is scored from its
newest checkpoint; one whose writer was killed (manifest still running, lock of a process that is
gone) is marked "interrupted (stale lock)".
Nothing in a run folder runs code: each policy is rebuilt from the run's config.yaml and only the
zip's policy.pth is read (torch weights-only; the zip's pickled data is never read); a zip whose
weights do not fit is skipped with a problem line. --trust-pickles loads whole SB3 zips instead.
A run whose manifest.json is unreadable, or whose files differ from the SHA-256 the manifest
recorded, is reported "damaged" in a problem line and never scored (train.py --overwrite replaces it).
Per-run work (scoring, learning curve) can run in parallel: --workers N local processes, or
--backend ray (a local Ray with --workers CPUs, or the cluster at --address; the ray extra);
same seeds, same numbers as the sequential default.

Example: python evaluate.py --runs runs --out results/eval --episodes 1000
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import sys
from functools import partial
from pathlib import Path

from baselines.cli import OneLineParser, add_certificate_options, certificate_choice, die, nonnegative_int, positive_int, seed_int

#: ``fail(message)``: print one ``evaluate.py: error: message`` line (the message names the flag) and exit 2.
fail = partial(die, "evaluate.py")


def build_parser() -> argparse.ArgumentParser:
    """The CLI (``--help`` documents every option)."""
    p = OneLineParser(prog="evaluate.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--runs", type=Path, default=Path("runs"), help="train.py output root (default runs/; missing or empty: references only)"
    )
    p.add_argument("--episodes", type=positive_int, default=1000, help="Monte Carlo episodes per policy (default 1000, vectorised)")
    add_certificate_options(
        p,
        norm_help="certificate norm (default: the profile's)",
        obs_mode_help="observation mode for the reference policies (runs use their own; default forklift)",
    )
    p.add_argument("--out", type=Path, default=Path("results/eval"), help="output folder (default results/eval)")
    p.add_argument("--seed", type=seed_int, default=0, help="base seed of the episodes, in 0..2**32-1 (default 0)")
    p.add_argument(
        "--curve-episodes",
        type=nonnegative_int,
        default=200,
        help="episodes per checkpoint for the learning curves (default 200; 0 = none)",
    )
    p.add_argument("--batch", type=positive_int, default=1000, help="episodes simulated together (default 1000)")
    p.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="where per-run scoring executes: local processes (default) or Ray (the ray extra)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address: an opt-in to the network, probed for 30 s before any work, one line on failure; "
        "default: a local Ray on 127.0.0.1 only, no dashboard (docs/security.md); only with --backend ray",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="runs scored in parallel (processes, or CPUs of the local Ray; default 1: in this process)",
    )
    p.add_argument(
        "--trust-pickles",
        action="store_true",
        help="load the runs' model zips with SB3's load, which unpickles the objects inside (a pickle can run any "
        "code: only for run folders you trust); default: rebuild each policy from its config.yaml, read weights only",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, validate (exit 2 with one line on bad input), evaluate, print the table."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.episodes < 2:
        fail(f"--episodes: must be an integer >= 2, got {args.episodes}")
    if args.curve_episodes < 0 or args.curve_episodes == 1:
        fail(f"--curve-episodes: must be 0 or >= 2, got {args.curve_episodes}")
    if args.runs.exists() and not args.runs.is_dir():
        fail(f"--runs: {args.runs} is not a folder")
    from baselines.jobs.ray_backend import check_backend, probe_address

    try:
        check_backend(args.backend, args.address)
        if args.address is not None:
            probe_address(args.address)  # before any work: an unreachable cluster is one line within 30 s
    except ValueError as exc:
        fail(str(exc))
    import torch

    torch.set_num_threads(1)
    from baselines.jobs.pipeline import evaluate_all
    from baselines.scoring.report import print_table

    try:
        summary = evaluate_all(
            args.runs,
            args.out,
            episodes=args.episodes,
            seed=args.seed,
            curve_episodes=args.curve_episodes,
            batch=args.batch,
            progress=not args.no_progress,
            **certificate_choice(args),
            backend=args.backend,
            address=args.address,
            workers=args.workers,
            trust_pickles=args.trust_pickles,
        )
    except ValueError as exc:
        fail(str(exc))
    for line in summary.get("problems", []):
        print(f"evaluate.py: {line}", file=sys.stderr)
    print_table(summary)
    print(f"wrote {args.out}/summary.json, summary.csv, costs.png" + (", learning_curves.png" if summary["learning_curves"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
