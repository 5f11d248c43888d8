"""Train the SB3 baselines on SDDC-ArmForklift-v0 (paper instance), or a factory rung (--rung), one run per seed.

The certificate profile (--profile, default proven: the lifted proof, next_state rows held to its
kappa*(T) = 0.184, bound level b = 0.125, T = 0.015 s; proven-emulation: proven constants, next_state
norm, b = 0.125, T = 0.005 s; paper: the paper's constants, printed aggregated norm, T = 0.05 s) fixes
the instance ppo-certificate constrains; --T and --norm override its parts. --rung N (with --ladder V, default
0) trains on the shipped instance of factory rung N instead (SDDC-Factory-N<N>-v<V>), whose T, norm and
constants are its own: --T, --norm, --constants and --profile are then refused.

Each run writes runs/<algo>/<seed>/: model.zip, config.yaml (resolved), monitor.csv,
tb/ (TensorBoard: `tensorboard --logdir runs`), checkpoints/model_<steps>_steps.zip and
manifest.json (config, seed, steps done, package version, status running|done|interrupted).
Run folders appear atomically and are locked while written (the lock names pid, host and start
time; a lock from another host is treated as live); an existing run is never replaced without
--overwrite. A resume point (model + RNG, env, monitor and algorithm state) is saved at every
rollout boundary: --resume continues an interrupted or killed run from the newest one, with the
same final weights as a run never stopped (same seed and --timesteps), monitor.csv and
TensorBoard cut back to it first. Nothing read from a run folder is unpickled: --resume rebuilds the
model from the run's config and reads only its weights (torch weights-only) and the code-free resume
state; what only a pickle could restore is refused in one line unless --trust-pickles. The manifest
records the SHA-256 of every model, checkpoint and resume file: --resume refuses a damaged run
(unreadable manifest, mismatched file) in one line; only --overwrite replaces it. Ctrl-C finishes the rollout in progress, saves a resume point,
marks the run interrupted and exits 130.
Config: baselines/configs/<algo>.yaml (SB3 hyperparams: and the learner: options; unknown keys are
one-line errors; docs/baselines.md lists the defaults); gamma is forced to alpha = 0.8.
Every process uses one torch thread; --workers runs seeds in parallel: spawned processes
(--backend process, default) or Ray tasks (--backend ray: a local Ray with --workers CPUs, or the
cluster at --address; needs the ray extra). Both backends give the same weights for the same
seeds and write the same runs/ layout; a run that fails is reported (exit 1) and the others kept.

Example: python train.py --algo ppo-certificate --seeds 0 1 2 --workers 2 --timesteps 60000
         python train.py --algo ppo --seeds 0 1 --workers 2 --backend ray
         python train.py --algo ppo-certificate-mf --rung 32 --timesteps 1000000 --out runs_n32
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import sys
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from baselines.cli import OneLineParser, add_certificate_options, certificate_choice, check_writable, die, positive_int, seed_int
from baselines.learners.registry import ALGOS

if TYPE_CHECKING:
    from sddc_gym.model import CodesignInstance

#: ``fail(message)``: print one ``train.py: error: message`` line (the message names the flag) and exit 2.
fail = partial(die, "train.py")


def build_parser() -> argparse.ArgumentParser:
    """The CLI (``--help`` documents every option)."""
    p = OneLineParser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", required=True, choices=ALGOS, help="baseline to train")
    p.add_argument("--timesteps", type=positive_int, default=None, help="environment steps per run (default: the config's n_timesteps)")
    p.add_argument("--seeds", type=seed_int, nargs="+", default=[0], help="one run per seed, each in 0..2**32-1 (default: 0)")
    p.add_argument("--n-envs", type=positive_int, default=None, help="parallel sub-envs per run (default: the config's n_envs)")
    add_certificate_options(
        p,
        norm_help="certificate norm (default: the profile's; another norm drops the profile's bound level)",
        obs_mode_help="observation mode (default forklift: one-hot forklift state)",
    )
    p.add_argument(
        "--rung", type=positive_int, default=None, help="train on this factory rung's shipped instance (default: the paper instance)"
    )
    p.add_argument("--ladder", type=int, default=0, help="the factory ladder version of --rung (default 0: the -v0 ids)")
    p.add_argument("--config", type=Path, default=None, help="YAML hyperparameter file (default baselines/configs/<algo>.yaml)")
    p.add_argument("--out", type=Path, default=Path("runs"), help="output root (default runs/)")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="seeds trained in parallel (processes, or CPUs of the local Ray; default 1)"
    )
    p.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="where runs execute: local processes (default) or Ray (the ray extra)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (host:port, ray://host:port or auto): an opt-in to the network, probed for 30 s before any "
        "work, one line on failure; default: a local Ray on 127.0.0.1 only, no dashboard (docs/security.md); only with --backend ray",
    )
    p.add_argument("--checkpoint-freq", type=positive_int, default=None, help="timesteps between checkpoints (default: the config's)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue unfinished runs exactly from their newest resume point (monitor and TensorBoard cut back to it, then appended)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing runs (finished, interrupted or stale)")
    p.add_argument(
        "--trust-pickles",
        action="store_true",
        help="let --resume unpickle what only a pickle can restore (a resume state of an older version, a checkpoint "
        "without a resume point); a pickle can run any code: only for run folders you trust",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return p


def rung_of(args: argparse.Namespace) -> CodesignInstance:
    """The shipped instance of ``--rung`` on ``--ladder``; the certificate flags it fixes are refused.

    :param args: the parsed command line (``args.rung`` set).
    :raises ValueError: one line naming the flag.
    """
    from sddc_gym.certificate import DEFAULT_PROFILE
    from sddc_gym.factory.rungs import RUNGS, VERSIONS, rung_instance

    if args.rung not in RUNGS:
        raise ValueError(f"--rung: must be one of {', '.join(map(str, RUNGS))}, got {args.rung}")
    if args.ladder not in VERSIONS:
        raise ValueError(f"--ladder: must be one of {', '.join(map(str, VERSIONS))}, got {args.ladder}")
    given = [flag for flag, value in (("--T", args.T), ("--norm", args.norm)) if value is not None]
    given += ["--constants"] * (args.constants != "default") + ["--profile"] * (args.profile != DEFAULT_PROFILE)
    if given:
        raise ValueError(f"--rung: the rung's instance fixes its T, norm, constants and profile; drop {', '.join(given)}")
    return rung_instance(args.rung, args.ladder)


def main(argv: list[str] | None = None) -> int:
    """Parse, validate (exit 2 with one line on bad input) and train."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds):
        fail(f"--seeds: must be distinct non-negative integers, got {args.seeds}")
    if args.resume and args.overwrite:
        fail("--resume and --overwrite: choose one")
    if args.rung is None and args.ladder != 0:
        fail(f"--ladder: only with --rung, got --ladder {args.ladder}")
    from baselines.jobs.ray_backend import check_backend, probe_address

    try:
        check_backend(args.backend, args.address)
        if args.address is not None:
            probe_address(args.address)  # before any folder and the heavy imports: an unreachable cluster is one line within 30 s
    except ValueError as exc:
        fail(str(exc))
    from baselines.config.envs import certifiable, make_instance
    from baselines.config.schema import load_config
    from baselines.jobs.training import RunSpec, check_run_dir, train_many
    from baselines.learners.registry import check_hyperparams, learner
    from sddc_gym.codesign import least_kappa

    try:
        check_writable(args.out)
        cfg = load_config(args.algo, args.config)
        instance = rung_of(args) if args.rung is not None else make_instance(args.T, args.constants, args.profile, args.norm)
    except ValueError as exc:
        fail(str(exc))
    entry = learner(args.algo)
    if entry.norms is not None and instance.norm not in entry.norms:
        fail(f"--norm: {args.algo} bounds the {' or '.join(entry.norms)} certificate only, got {instance.norm}")
    if entry.certificate:
        ok, T_max = certifiable(instance)
        if not ok:
            fail(
                f"--T: the {args.profile} certificate ({instance.norm} norm) certifies no policy at T = {instance.T:g} s "
                f"(threshold {instance.threshold:.4f} < least kappa {least_kappa(instance)[0]:.4f}); the largest certifiable T is {T_max:.6g} s"
                + instance.certificate.form.intervals_note()
            )
    try:
        check_hyperparams(args.algo, cfg, instance, args.obs_mode)
    except ValueError as exc:
        fail(str(exc))
    specs = [
        RunSpec(
            algo=args.algo,
            seed=s,
            out=str(args.out),
            timesteps=args.timesteps,
            n_envs=args.n_envs,
            config_path=None if args.config is None else str(args.config),
            checkpoint_freq=args.checkpoint_freq,
            progress=not args.no_progress,
            **certificate_choice(args),
            rung=args.rung,
            ladder=args.ladder,
            resume=args.resume,
            overwrite=args.overwrite,
            trust_pickles=args.trust_pickles,
        )
        for s in args.seeds
    ]
    try:
        for spec in specs:
            check_run_dir(spec)
        results = train_many(specs, workers=min(args.workers, len(specs)), backend=args.backend, address=args.address, raise_on_error=False)
    except ValueError as exc:
        fail(str(exc).splitlines()[0])
    except KeyboardInterrupt:
        print(
            f"train.py: interrupted; the runs under {args.out} keep their last checkpoint (train.py ... --resume continues)",
            file=sys.stderr,
        )
        return 130
    for r in results:
        if r["status"] == "failed":
            print(f"train.py: {r['algo']}/{r['seed']}: failed after {r['timesteps']} steps: {r['error']} ({r['run_dir']})", file=sys.stderr)
        else:
            print(f"{r['algo']}/{r['seed']}: {r['status']} after {r['timesteps']} steps in {r['seconds']:.1f} s -> {r['run_dir']}")
    if any(r["status"] == "failed" for r in results):
        return 1
    return 130 if any(r["status"] == "interrupted" for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
