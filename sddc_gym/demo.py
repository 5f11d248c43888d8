"""``make demo``: the arm over the default SDDC channel under the paper's Monte Carlo policy.

Simulates 8 s at T = 0.05 with Pr(stay | s1) = 0.6, Pr(stay | s2) = 0.4 and high power
everywhere, prints tracking-error statistics and the certificate (kappa, xi(T), MATI),
and saves a plot of the tracking error under ``results/``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rich.console import Console
from rich.table import Table

from .arm import LoopConfig
from .certificate import SafetyConstants, kappa, mati, xi
from .channel import paper_channel
from .forklift import paper_two_state, stay_policy
from .simulation import simulate_paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--paths", type=int, default=1000, help="Monte Carlo sample paths (default 1000)")
    parser.add_argument("--T", type=float, default=0.05, help="transmission interval in seconds (default 0.05)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder (default results/)")
    args = parser.parse_args(argv)
    console = Console()
    mdp, channel = paper_two_state(), paper_channel()
    pi = stay_policy(0.6, 0.4)
    u = np.array([[0.0, 1.0], [0.0, 1.0]])
    constants = SafetyConstants()
    started = time.perf_counter()
    try:
        loop = LoopConfig(T=args.T)
        paths = simulate_paths(mdp, channel, pi, u, n_paths=args.paths, loop=loop, seed=args.seed, progress=True)
    except ValueError as exc:
        console.print(f"[red]error:[/red] {exc}")
        return 2
    elapsed = time.perf_counter() - started

    k_agg = kappa(mdp.transitions, channel.outage, pi, u, "aggregated")
    k_pap = kappa(mdp.transitions, channel.outage, pi, u, "paper")
    cert = Table(title=f"Certificate (L1={constants.L1:g}, L2={constants.L2:g}, gamma1={constants.gamma1:g}, w_bar={constants.w_bar:g})")
    for col in ("norm mode", "kappa", f"xi(T={args.T:g})", "MATI [s]", "certified"):
        cert.add_column(col)
    xi_T = xi(args.T, constants)
    for name, k in (("aggregated", k_agg), ("paper", k_pap)):
        cert.add_row(name, f"{k:.4f}", f"{xi_T:.4f}", f"{mati(k, constants):.4f}", "yes" if k <= xi_T else "no")
    console.print(cert)

    norm = paths.error_norm
    stats = Table(title=f"Tracking error |x(t)|_inf over {args.paths} paths, T={args.T:g} s ({elapsed:.1f} s wall)")
    for col in ("t [s]", "mean", "max", "paths outside r=0.5"):
        stats.add_column(col, justify="right")
    for t_show in (0.0, 1.0, 2.0, 4.0, 6.0, 8.0):
        k = min(int(round(t_show / args.T)), len(paths.time) - 1)
        stats.add_row(f"{paths.time[k]:.2f}", f"{norm[:, k].mean():.4f}", f"{norm[:, k].max():.4f}", f"{np.mean(norm[:, k] > 0.5):.3f}")
    console.print(stats)
    console.print(f"delivery rate {paths.delivered.mean():.3f}; time in shadow region {np.mean(paths.forklift_state == 1):.3f}")

    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    labels = ["$q_1 - q_{d,1}$ [rad]", "$q_2 - q_{d,2}$ [rad]", r"$\dot q_1 - \dot q_{d,1}$ [rad/s]", r"$\dot q_2 - \dot q_{d,2}$ [rad/s]"]
    for i, ax in enumerate(axes.T.flat):
        e = paths.error[:, :, i]
        ax.fill_between(paths.time, e.min(axis=0), e.max(axis=0), color="tab:blue", alpha=0.25, label="min-max over paths")
        ax.plot(paths.time, np.median(e, axis=0), color="tab:blue", lw=1, label="median")
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Tracking error, {args.paths} paths, T={args.T:g} s, Pr(stay|s1)=0.6, Pr(stay|s2)=0.4, high power")
    fig.tight_layout()
    path = args.out / "demo_tracking_error.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    console.print(f"plot saved to {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
