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
Writes <out>/summary.json, summary.csv, costs.png and learning_curves.png (checkpoints); --no-plots
writes the two summaries only.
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

Outside policies (docs/benchmark.md, "Bring your own agent"): --policy NAME=SPEC, repeatable, where SPEC
is an SB3 zip of any algorithm (read from the zip, or --algo), an RL Zoo log folder, a package.module:callable
(observation -> action, or a zero-argument factory of one), or a train.py run folder; --env ID scores on any
registered SDDC-* id. Every input is scored or rejected with one line saying why (exit 2 before any work for
inputs that cannot be resolved, exit 1 if one fails while scored). A policy whose metadata names another env
id or T is an error unless --force. Loading a zip (--trust-pickles) or a callable runs code (docs/security.md).
With --policy and no --runs, no runs are scored.

Example: python evaluate.py --runs runs --out results/eval --episodes 1000
         python evaluate.py --policy mine=models/a2c.zip --trust-pickles --env SDDC-ArmForklift-Paper-v0
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import sys
from functools import partial
from pathlib import Path

from baselines.cli import (
    OneLineParser,
    add_certificate_options,
    certificate_choice,
    die,
    nonnegative_int,
    one_line,
    positive_int,
    seed_int,
)

#: ``fail(message)``: print one ``evaluate.py: error: message`` line (the message names the flag) and exit 2.
fail = partial(die, "evaluate.py")


def build_parser() -> argparse.ArgumentParser:
    """The CLI (``--help`` documents every option)."""
    p = OneLineParser(prog="evaluate.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--runs",
        type=Path,
        default=None,
        help="train.py output root (default runs/, none with --policy; missing or empty: references only)",
    )
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="NAME=SPEC",
        help="an outside policy to score (repeatable): SB3 .zip, RL Zoo folder, package.module:callable, or train.py run folder",
    )
    p.add_argument("--env", default=None, metavar="ID", help="registered env id to score on (default: the --profile's arm-forklift id)")
    p.add_argument("--algo", default=None, help="the SB3 / sb3-contrib algorithm of the --policy zips (default: read from each zip)")
    p.add_argument("--force", action="store_true", help="score a --policy on an env (id, T) other than the one it was trained on")
    p.add_argument("--episodes", type=positive_int, default=1000, help="Monte Carlo episodes per policy (default 1000, vectorised)")
    add_certificate_options(
        p,
        norm_help="certificate norm (default: the profile's)",
        obs_mode_help="observation mode of the reference policies and of --policy callables without an obs_mode attribute "
        "(runs and zips use their own; default forklift)",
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
    p.add_argument(
        "--no-plots",
        action="store_true",
        help="write summary.json and summary.csv only, no PNG figures (the same numbers; the figures take a few seconds)",
    )
    p.set_defaults(profile=None)  # --env fixes the profile; --profile given beside it must agree
    return p


def resolve_policies(args: argparse.Namespace, env_id: str, profile: str) -> list[tuple[object, str]]:
    """Resolve every ``--policy`` (before any work): print one line per rejection and exit 2 if there is one.

    :param args: the parsed command line.
    :param env_id: the evaluation env id.
    :param profile: its certificate profile.
    :return: ``(spec, obs mode)`` per input.
    """
    from baselines.scoring.envs import env_instance
    from baselines.scoring.outside import canonical_algo, split_policy_arg
    from baselines.scoring.resolve import Resolution, resolve_policy

    if args.algo is not None:
        try:
            canonical_algo(args.algo)
        except ValueError as exc:
            fail(f"--algo: {exc}")
    if not args.policy:
        return []
    instance = env_instance(env_id, args.T, args.constants, profile, args.norm)
    res = Resolution(env_id, instance, args.obs_mode, args.algo, args.force, args.trust_pickles)
    out, rejected = [], []
    for text in args.policy:
        try:
            name, spec = split_policy_arg(text)
            out.append(resolve_policy(name, spec, res))
        except ValueError as exc:
            rejected.append(f"evaluate.py: error: --policy {text}: rejected, {one_line(exc)}")
    for line in rejected:
        print(line, file=sys.stderr)
    if rejected:
        raise SystemExit(2)
    return out


def main(argv: list[str] | None = None) -> int:
    """Parse, validate (exit 2 with one line on bad input), evaluate, print the table."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.episodes < 2:
        fail(f"--episodes: must be an integer >= 2, got {args.episodes}")
    if args.curve_episodes < 0 or args.curve_episodes == 1:
        fail(f"--curve-episodes: must be 0 or >= 2, got {args.curve_episodes}")
    if args.runs is None and not args.policy:
        args.runs = Path("runs")
    if args.runs is not None and args.runs.exists() and not args.runs.is_dir():
        fail(f"--runs: {args.runs} is not a folder")
    from baselines.scoring.envs import resolve_env

    try:
        ev = resolve_env(args.env, args.profile, args.T, args.constants, args.norm)
    except ValueError as exc:
        fail(str(exc))
    from baselines.jobs.ray_backend import check_backend, probe_address

    try:
        check_backend(args.backend, args.address)
        if args.address is not None:
            probe_address(args.address)  # before any work: an unreachable cluster is one line within 30 s
    except ValueError as exc:
        fail(str(exc))
    import torch

    torch.set_num_threads(1)
    policies = resolve_policies(args, ev.env_id, ev.profile)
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
            **{**certificate_choice(args), "profile": ev.profile},
            backend=args.backend,
            address=args.address,
            workers=args.workers,
            trust_pickles=args.trust_pickles,
            env_id=ev.env_id,
            policies=policies,  # type: ignore[arg-type]
            plots=not args.no_plots,
        )
    except ValueError as exc:
        fail(str(exc))
    for line in summary.get("problems", []):
        print(f"evaluate.py: {line}", file=sys.stderr)
    print_table(summary)
    figures = "" if args.no_plots else ", costs.png" + (", learning_curves.png" if summary["learning_curves"] else "")
    print(f"wrote {args.out}/summary.json, summary.csv{figures}")
    scored = {p["name"] for p in summary["policies"]}
    return 1 if any(spec.name not in scored for spec, _ in policies) else 0  # type: ignore[attr-defined]


if __name__ == "__main__":
    sys.exit(main())
