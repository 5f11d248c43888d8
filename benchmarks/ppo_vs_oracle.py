"""Benchmark (not in the test suite): every baseline, 3 seeds, against the oracle.

Trains ppo, ppo-penalty, ppo-lagrangian and ppo-certificate at a fixed budget (default
60000 steps per run, obs mode forklift, T = 0.05, configs from baselines/configs), evaluates
all runs and the references on the same 1000 seeded episodes, and reports per baseline:
regret % vs the oracle (mean, std, min, max over seeds), the fraction of certified seeds, the
episode violation rate (mean), and the wall time per run (mean). Goal for ppo-certificate:
within 5% of the oracle's J and certified on all seeds.

Writes <out>/bench.json and the evaluate outputs under <out>/eval.

Example: python benchmarks/ppo_vs_oracle.py --workers 2
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.config.schema import ALGOS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS), help="baselines (default all)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default 0 1 2)")
    p.add_argument("--timesteps", type=int, default=60_000, help="steps per run (default 60000)")
    p.add_argument("--workers", type=int, default=2, help="parallel training processes (default 2)")
    p.add_argument("--episodes", type=int, default=1000, help="evaluation episodes (default 1000)")
    p.add_argument("--obs-mode", choices=("forklift", "full"), default="forklift", help="observation mode (default forklift)")
    p.add_argument("--out", type=Path, default=Path("results/bench"), help="output folder (default results/bench)")
    p.add_argument("--skip-training", action="store_true", help="evaluate the runs already in <out>/runs")
    args = p.parse_args(argv)
    if args.timesteps < 1 or args.workers < 1 or args.episodes < 2:
        p.error("--timesteps, --workers must be >= 1 and --episodes >= 2")
    import torch

    torch.set_num_threads(1)
    from baselines.jobs.pipeline import evaluate_all
    from baselines.jobs.training import RunSpec, train_many

    runs = args.out / "runs"
    started = time.perf_counter()
    train_seconds: dict[str, list[float]] = {}
    if not args.skip_training:
        specs = [
            RunSpec(algo=a, seed=s, out=str(runs), timesteps=args.timesteps, obs_mode=args.obs_mode, progress=False)
            for a in args.algos
            for s in args.seeds
        ]
        for r in train_many(specs, workers=args.workers):
            train_seconds.setdefault(r["algo"], []).append(r["seconds"])
            print(f"{r['algo']}/{r['seed']}: {r['seconds']:.1f} s", flush=True)
    t_train = time.perf_counter() - started
    summary = evaluate_all(runs, args.out / "eval", obs_mode=args.obs_mode, episodes=args.episodes, curve_episodes=200, progress=False)
    rows = {}
    for algo in args.algos:
        ps = [q for q in summary["policies"] if q.get("algo") == algo]
        if not ps:
            continue
        reg = np.array([q["regret_pct"] for q in ps])
        rows[algo] = {
            "seeds": [q["seed"] for q in ps],
            "regret_pct": reg.tolist(),
            "regret_pct_mean": float(reg.mean()),
            "regret_pct_std": float(reg.std(ddof=1)) if len(reg) > 1 else 0.0,
            "regret_pct_min": float(reg.min()),
            "regret_pct_max": float(reg.max()),
            "certified_fraction": float(np.mean([q["certified"] for q in ps])),
            "kappa": [q["kappa"] for q in ps],
            "violation_rate_mean": float(np.mean([q["violation_rate"] for q in ps])),
            "diverged_rate_mean": float(np.mean([q["diverged_rate"] for q in ps])),
            "train_seconds_mean": float(np.mean(train_seconds[algo])) if algo in train_seconds else None,
            "goal_met": bool(all(q["certified"] and q["regret_pct"] <= 5.0 for q in ps)),
        }
    refs = {
        q["name"]: {"regret_pct": q["regret_pct"], "certified": q["certified"], "violation_rate": q["violation_rate"]}
        for q in summary["policies"]
        if q.get("kind") == "reference"
    }
    out = {
        "timesteps": args.timesteps,
        "seeds": args.seeds,
        "obs_mode": args.obs_mode,
        "episodes": args.episodes,
        "xi": summary["xi"],
        "oracle_cost": summary["oracle_cost"],
        "baselines": rows,
        "references": refs,
        "wall_seconds_training": t_train,
        "wall_seconds_total": time.perf_counter() - started,
    }
    (args.out / "bench.json").write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"oracle J = {summary['oracle_cost']:.4f}, xi = {summary['xi']:.4f}; {args.timesteps} steps x {len(args.seeds)} seeds, obs mode {args.obs_mode}"
    )
    print(f"{'baseline':<16} {'regret % mean':>13} {'std':>6} {'min':>7} {'max':>7} {'certified':>9} {'viol.':>6} {'s/run':>6} goal")
    for algo, r in rows.items():
        ts = f"{r['train_seconds_mean']:.0f}" if r["train_seconds_mean"] is not None else "-"
        print(
            f"{algo:<16} {r['regret_pct_mean']:>13.2f} {r['regret_pct_std']:>6.2f} {r['regret_pct_min']:>7.2f} {r['regret_pct_max']:>7.2f} "
            f"{r['certified_fraction']:>9.2f} {r['violation_rate_mean']:>6.3f} {ts:>6} {'yes' if r['goal_met'] else 'no'}"
        )
    print(f"wall time: training {t_train:.0f} s, total {out['wall_seconds_total']:.0f} s -> {args.out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
