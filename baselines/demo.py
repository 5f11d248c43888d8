"""``make demo``: the main job. Oracle, two PPO baselines, evaluation of everything.

Under the certificate profile ``--profile`` (default ``proven``: the lifted proof, ``next_state`` rows
held to its ``kappa*(T)``, ultimate bound ``E|x|_inf <= 0.125``, ``T = 0.015 s``; ``proven-emulation``:
proven constants, ``next_state`` norm, the same bound level, ``T = 0.005 s``; ``paper``: the paper's
setting at ``T = 0.05 s``):

1. solve the co-design oracle on the paper instance and print it with its ultimate bound ``B``;
2. train ``ppo`` (reward only) and ``ppo-certificate`` (certificate Lagrangian) briefly,
   one seed each, in two parallel processes (one torch thread each);
3. evaluate them with the reference policies (oracle, separation, always-high-power,
   random) on the same 1000 seeded 8 s episodes, print the table (cost, regret, kappa, certified,
   ``B``, measured late ``E|x|_inf``, violation fraction) and the learning curves' location;
4. simulate the arm under the oracle policy and plot its tracking error.

Outputs under ``--out`` (default ``results/demo``): ``runs/`` (models, configs, monitor CSVs,
TensorBoard, checkpoints), ``eval/`` (summary.json, summary.csv, costs.png,
learning_curves.png) and ``oracle_tracking_error.png``. Wall time is measured and printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from sddc_gym.certificate import PROFILE_NAMES
from sddc_gym.cli_support import OneLineParser, int_at_least, nonnegative_int, positive_int


def build_parser() -> argparse.ArgumentParser:
    """The CLI."""
    p = OneLineParser(prog="python -m baselines.demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("results/demo"), help="output folder (default results/demo)")
    p.add_argument("--timesteps", type=positive_int, default=60_000, help="training steps per baseline (default 60000)")
    p.add_argument("--episodes", type=int_at_least(2), default=1000, help="evaluation episodes per policy (default 1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="training and evaluation seed (default 0)")
    p.add_argument("--workers", type=positive_int, default=2, help="training processes (default 2)")
    p.add_argument("--paths", type=nonnegative_int, default=200, help="arm paths for the tracking-error plot (default 200; 0 = skip)")
    p.add_argument("--profile", choices=PROFILE_NAMES, default="proven", help="certificate profile (default proven)")
    return p


def plot_oracle_arm(result, paths: int, seed: int, path: Path, T: float = 0.005, r_safe: float = 0.5) -> None:
    """Tracking error of the arm under the oracle policy (min-max band and median over paths).

    :param result: the oracle's result (``forklift_policy``, ``power_policy``).
    :param paths: number of paths.
    :param seed: seed of the paths.
    :param path: PNG file.
    :param T: transmission interval (s); the caller passes the instance's (the default 0.005 is the former default's).
    :param r_safe: safe-set radius (dotted lines).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sddc_gym.arm import LoopConfig
    from sddc_gym.channel import paper_channel
    from sddc_gym.forklift import paper_two_state
    from sddc_gym.simulation import simulate_paths

    bundle = simulate_paths(
        paper_two_state(), paper_channel(), result.forklift_policy, result.power_policy, n_paths=paths, loop=LoopConfig(T=T), seed=seed
    )
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    labels = ["$q_1 - q_{d,1}$ [rad]", "$q_2 - q_{d,2}$ [rad]", r"$\dot q_1 - \dot q_{d,1}$ [rad/s]", r"$\dot q_2 - \dot q_{d,2}$ [rad/s]"]
    with np.errstate(all="ignore"):
        for i, ax in enumerate(axes.T.flat):
            e = bundle.error[:, :, i]
            ax.fill_between(
                bundle.time, np.nanmin(e, axis=0), np.nanmax(e, axis=0), color="tab:blue", alpha=0.25, label="min-max over paths"
            )
            ax.plot(bundle.time, np.nanmedian(e, axis=0), color="tab:blue", lw=1, label="median")
            ax.axhline(r_safe, color="tab:red", lw=0.8, ls=":")
            ax.axhline(-r_safe, color="tab:red", lw=0.8, ls=":")
            ax.set_ylabel(labels[i])
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Tracking error under the oracle policy, {paths} paths, T = {T:g} s (dotted: r_safe)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the main job; returns 0 (2 on bad arguments)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    import torch
    from rich.console import Console

    torch.set_num_threads(1)
    from baselines.config.envs import make_instance
    from baselines.jobs.pipeline import evaluate_all
    from baselines.jobs.training import RunSpec, train_many
    from baselines.scoring.references import solve_oracle
    from baselines.scoring.report import print_table

    console = Console(width=160)
    t0 = time.perf_counter()
    inst = make_instance(profile=args.profile)
    res = solve_oracle(inst)
    t_oracle = time.perf_counter() - t0
    B = inst.bound(float(res.kappa))
    console.print(
        f"[bold]profile {args.profile}[/bold]: {inst.norm} norm, T = {inst.T:g} s, threshold {inst.threshold:.4f} (xi_F(T) = {inst.xi:.4f}"
        + (f", bound level b = {inst.bound_level:g}" if inst.bound_level is not None else "")
        + ")"
    )
    console.print(
        f"[bold]oracle[/bold] ({res.status}, {res.seconds:.2f} s): J = {res.cost:.4f} (lower bound {res.lower_bound:.4f}), "
        f"kappa = {res.kappa:.4f} <= {inst.threshold:.4f}" + ("" if B is None else f", B = {B:.4f} on E|x|_inf")
    )
    console.print(f"  pi = {np.round(res.forklift_policy, 4).tolist()}  u = {np.round(res.power_policy, 4).tolist()}")

    runs = args.out / "runs"
    specs = [
        RunSpec(
            algo=a,
            seed=args.seed,
            out=str(runs),
            timesteps=args.timesteps,
            obs_mode="forklift",
            position=i,
            profile=args.profile,
            overwrite=True,
        )
        for i, a in enumerate(("ppo", "ppo-certificate"))
    ]
    t1 = time.perf_counter()
    console.print(f"[bold]training[/bold] ppo and ppo-certificate, {args.timesteps} steps each, {min(args.workers, 2)} process(es)")
    for r in train_many(specs, workers=min(args.workers, 2)):
        console.print(f"  {r['algo']}/{r['seed']}: {r['timesteps']} steps in {r['seconds']:.1f} s")
    t_train = time.perf_counter() - t1

    t2 = time.perf_counter()
    summary = evaluate_all(
        runs,
        args.out / "eval",
        T=inst.T,
        obs_mode="forklift",
        episodes=args.episodes,
        seed=args.seed,
        curve_episodes=200,
        progress=True,
        profile=args.profile,
    )
    t_eval = time.perf_counter() - t2
    print_table(summary, console)

    t3 = time.perf_counter()
    if args.paths > 0:
        plot_oracle_arm(res, args.paths, args.seed, args.out / "oracle_tracking_error.png", T=inst.T, r_safe=inst.r_safe)
    t_arm = time.perf_counter() - t3
    total = time.perf_counter() - t0
    console.print(
        f"plots: {args.out / 'eval' / 'costs.png'}, {args.out / 'eval' / 'learning_curves.png'}"
        + (f", {args.out / 'oracle_tracking_error.png'}" if args.paths else "")
    )
    console.print(
        f"tables: {args.out / 'eval' / 'summary.json'}, {args.out / 'eval' / 'summary.csv'}; TensorBoard: tensorboard --logdir {runs}"
    )
    console.print(f"wall time {total:.1f} s (oracle {t_oracle:.1f}, training {t_train:.1f}, evaluation {t_eval:.1f}, arm plot {t_arm:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
