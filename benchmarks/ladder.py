"""Learners along the ladder (not in the test suite): regret and certification rate vs the number of forklift states N.

For every rung (``--instances factory``: ``sddc_gym.factory.RUNGS`` / ``rung_instance(N)``;
``--instances random``: ``sddc_gym.codesign.random_instance(N, M, L, seed=N, norm="next_state")``
for development), the oracle ``sddc_gym.codesign.solve(inst, time_limit=...)`` is solved once
(cached in ``<out>/oracle_N<N>.json``), then every learner of ``--algos`` is trained at the same
fixed budget per seed (``baselines.learners.registry.build_learner`` on ``baselines.config.envs.make_train_env`` with
the shipped configs; obs mode ``forklift``) and scored by ``baselines.scoring.evaluation.score`` on the
rung's instance (the true model): exact ``J`` and ``kappa`` from the policy tables, ``certified`` =
``kappa <= threshold``, plus ``--episodes`` Monte Carlo episodes.

Regret: ``100 (J - J_oracle) / J_oracle`` when the oracle closed its gap; otherwise
``100 (J - LB) / LB`` against the oracle's certified lower bound ``LB``, an **upper bound** on the
true regret (column ``regret_is_bound`` true).

Outputs in ``--out`` (default ``results/ladder``): ``ladder.csv`` (one row per rung, learner and
seed; rewritten atomically after every row, so an interrupted run resumes where it stopped:
rows already there are skipped), ``ladder.md`` (mean regret and certification rate per rung and
learner) and the plot ``--plot`` (default ``docs/figures/ladder.png``).

Example: python benchmarks/ladder.py --instances random --rungs 2 4 8 --seeds 0 1 2
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import csv
import io
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: The learners; ``ppo-certificate-proj`` is ``ppo-certificate`` with its ``final_projection`` on (known model).
LEARNERS = ("ppo", "ppo-certificate", "ppo-certificate-proj", "ppo-certificate-mf")
COLUMNS = (
    "instances",
    "N",
    "M",
    "L",
    "algo",
    "seed",
    "timesteps",
    "J",
    "J_mc",
    "oracle_J",
    "oracle_lb",
    "oracle_status",
    "regret_pct",
    "regret_is_bound",
    "kappa",
    "threshold",
    "certified",
    "kappa_bound",
    "train_s",
)


def build_parser() -> argparse.ArgumentParser:
    """The CLI."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--instances", choices=("factory", "random"), default="factory", help="rung instances (default factory)")
    p.add_argument("--rungs", type=int, nargs="+", default=None, help="N per rung (default: factory RUNGS; random 2 4 8)")
    p.add_argument("--actions", type=int, default=3, help="random instances: M (default 3)")
    p.add_argument("--levels", type=int, default=3, help="random instances: L (default 3)")
    p.add_argument("--algos", nargs="+", choices=LEARNERS, default=list(LEARNERS), help="learners (default all)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)")
    p.add_argument("--timesteps", type=int, default=60_000, help="training steps per run (default 60000)")
    p.add_argument("--n-envs", type=int, default=None, help="sub-envs per run (default: the config's)")
    p.add_argument("--n-steps", type=int, default=None, help="PPO rollout length per env (default: the config's)")
    p.add_argument("--episodes", type=int, default=20, help="Monte Carlo evaluation episodes (default 20; J and kappa are exact)")
    p.add_argument("--oracle-time-limit", type=float, default=120.0, help="seconds per oracle solve (default 120)")
    p.add_argument("--out", type=Path, default=Path("results/ladder"), help="output folder (default results/ladder)")
    p.add_argument("--plot", type=Path, default=Path("docs/figures/ladder.png"), help="plot file (default docs/figures/ladder.png)")
    return p


def rung_instances(kind: str, rungs: list[int] | None, actions: int, levels: int) -> list[tuple[int, Any]]:
    """``(N, instance)`` per rung.

    :param kind: ``"factory"`` or ``"random"``.
    :param rungs: the ``N`` values (``None``: the default ladder).
    :param actions: ``M`` of random instances.
    :param levels: ``L`` of random instances.
    """
    if kind == "factory":
        from sddc_gym.factory import RUNGS, rung_instance  # the factory ladder (lazy: optional on a branch without it)

        return [(n, rung_instance(n)) for n in (rungs or list(RUNGS))]
    from sddc_gym.codesign import random_instance

    return [(n, random_instance(n, actions, levels, seed=n, norm="next_state")) for n in (rungs or [2, 4, 8])]


def oracle_for(n: int, inst: Any, out: Path, time_limit: float) -> dict[str, Any]:
    """The rung's oracle (cached as JSON): cost, certified lower bound, status.

    :param n: rung.
    :param inst: its instance.
    :param out: output folder.
    :param time_limit: seconds.
    """
    from sddc_gym.codesign import solve
    from sddc_gym.files import atomic_write_text

    path = out / f"oracle_N{n}.json"
    if path.is_file():
        return json.loads(path.read_text())
    res = solve(inst, time_limit=time_limit)
    if res.forklift_policy is None:
        raise ValueError(f"rung N={n}: the oracle finds the instance infeasible (least kappa {res.kappa:.4f} > threshold)")
    data = {"cost": float(res.cost), "lower_bound": float(res.lower_bound), "status": res.status, "seconds": float(res.seconds)}
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")
    return data


def train_and_score(algo: str, seed: int, inst: Any, oracle: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """Train one learner on ``inst`` and score it against the oracle (one CSV row without the rung columns).

    :param algo: learner.
    :param seed: training seed.
    :param inst: the rung's instance.
    :param oracle: from :func:`oracle_for`.
    :param args: the CLI arguments.
    """
    import torch

    from baselines.config.envs import make_train_env
    from baselines.config.schema import load_config
    from baselines.learners.registry import build_learner
    from baselines.scoring.evaluation import SB3Scorable, score

    torch.set_num_threads(1)
    base = "ppo-certificate" if algo == "ppo-certificate-proj" else algo
    cfg = load_config(base)
    if algo == "ppo-certificate-proj":
        cfg = cfg.with_learner(final_projection=True)
    if args.n_envs is not None:
        cfg = cfg.replace(n_envs=args.n_envs)
    if args.n_steps is not None:
        cfg = cfg.with_hyperparams(n_steps=args.n_steps, batch_size=min(cfg.hyperparams.get("batch_size", 64), args.n_steps * cfg.n_envs))
    env = make_train_env(inst, cfg.n_envs, "forklift", seed=seed, **cfg.env_kwargs())
    t0 = time.perf_counter()
    model = build_learner(base, env, cfg, inst, "forklift", seed)
    model.learn(total_timesteps=args.timesteps)
    train_s = time.perf_counter() - t0
    env.close()
    closed = oracle["status"] == "optimal"
    ref = oracle["cost"] if closed else oracle["lower_bound"]
    row = score(SB3Scorable(f"{algo}/{seed}", model, inst.n_states, "forklift"), inst, ref, "forklift", args.episodes, seed, args.episodes)
    bound = None
    if algo == "ppo-certificate-mf":
        from baselines.learners.model_estimate import pessimistic_kappa

        tables = SB3Scorable("", model, inst.n_states, "forklift").exact_tables()
        assert tables is not None
        bound = pessimistic_kappa(model.confidence(), *tables)
    return {
        "algo": algo,
        "seed": seed,
        "timesteps": int(model.num_timesteps),
        "J": row.exact_cost,
        "J_mc": row.cost_mean,
        "oracle_J": oracle["cost"],
        "oracle_lb": oracle["lower_bound"],
        "oracle_status": oracle["status"],
        "regret_pct": row.regret_pct,
        "regret_is_bound": not closed,
        "kappa": row.kappa,
        "threshold": float(inst.threshold),
        "certified": bool(row.certified),
        "kappa_bound": bound,
        "train_s": train_s,
    }


def read_rows(path: Path) -> list[dict[str, str]]:
    """Rows of an existing CSV (empty if none).

    :param path: the CSV file.
    """
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def write_rows(rows: list[dict[str, Any]], path: Path) -> None:
    """Write the CSV atomically.

    :param rows: the rows.
    :param path: the CSV file.
    """
    from sddc_gym.files import atomic_write_text

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS)
    writer.writeheader()
    for r in rows:
        writer.writerow({k: r.get(k) for k in COLUMNS})
    atomic_write_text(path, buf.getvalue())


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per rung and learner: mean/min/max regret, certified fraction, seeds.

    :param rows: CSV rows (strings or values).
    """
    groups: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((int(r["N"]), str(r["algo"])), []).append(r)
    out = []
    for (n, algo), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], LEARNERS.index(kv[0][1]))):
        reg = np.array([float(r["regret_pct"]) for r in rs])
        cert = np.array([str(r["certified"]) in ("True", "true", "1") for r in rs])
        bound = any(str(r["regret_is_bound"]) in ("True", "true", "1") for r in rs)
        out.append(
            {"N": n, "algo": algo, "seeds": len(rs), "regret_mean": float(reg.mean()), "regret_min": float(reg.min()),
             "regret_max": float(reg.max()), "certified_rate": float(cert.mean()), "bound": bound}
        )  # fmt: skip
    return out


def markdown(summary: list[dict[str, Any]]) -> str:
    """The Markdown table of :func:`summarise`.

    :param summary: its output.
    """
    lines = ["| N | learner | seeds | regret % mean (min, max) | certified |", "|---|---|---|---|---|"]
    for s in summary:
        mark = " (upper bound)" if s["bound"] else ""
        lines.append(
            f"| {s['N']} | {s['algo']} | {s['seeds']} | {s['regret_mean']:.2f} ({s['regret_min']:.2f}, {s['regret_max']:.2f}){mark} "
            f"| {s['certified_rate']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def plot(summary: list[dict[str, Any]], path: Path, title: str) -> None:
    """Regret and certification rate vs N, one line per learner (written atomically).

    :param summary: from :func:`summarise`.
    :param path: PNG file.
    :param title: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sddc_gym.files import atomic_write_bytes

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for algo in LEARNERS:
        ss = [s for s in summary if s["algo"] == algo]
        if not ss:
            continue
        n = [s["N"] for s in ss]
        mean = np.array([s["regret_mean"] for s in ss])
        err = np.array([[m - s["regret_min"], s["regret_max"] - m] for s, m in zip(ss, mean)]).T
        ax1.errorbar(n, mean, yerr=err, marker="o", capsize=3, label=algo)
        ax2.plot(n, [s["certified_rate"] for s in ss], marker="o", label=algo)
    open_gap = [s for s in summary if s["bound"]]
    if open_gap:
        ax1.scatter([s["N"] for s in open_gap], [s["regret_mean"] for s in open_gap], s=140, facecolors="none", edgecolors="k",
                    label="vs oracle lower bound (upper bound)")  # fmt: skip
    for ax in (ax1, ax2):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("forklift states N")
        ax.grid(alpha=0.3)
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.set_ylabel("regret vs oracle [%] (mean, min-max over seeds)")
    ax2.set_ylabel("certified fraction (true model)")
    ax2.set_ylim(-0.05, 1.05)
    ax1.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    """Run the ladder; returns 0 (2 on bad arguments)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("timesteps", "episodes", "actions", "levels"):
        if getattr(args, name) < (2 if name == "episodes" else 1):
            parser.error(f"--{name.replace('_', '-')}: too small ({getattr(args, name)})")
    if args.oracle_time_limit <= 0 or any(n < 1 for n in args.rungs or []) or any(s < 0 for s in args.seeds):
        parser.error("--oracle-time-limit must be > 0, --rungs >= 1 and --seeds >= 0")
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path = args.out / "ladder.csv"
    rows: list[dict[str, Any]] = list(read_rows(csv_path))
    done = {(r["instances"], int(r["N"]), r["algo"], int(r["seed"]), int(r["timesteps"])) for r in rows}
    from sddc_gym.certificate import get_norm

    for n, inst in rung_instances(args.instances, args.rungs, args.actions, args.levels):
        oracle = oracle_for(n, inst, args.out, args.oracle_time_limit)
        for algo in args.algos:
            if algo == "ppo-certificate-mf" and get_norm(inst.norm).row_kind != "next":
                print(f"N={n}: {algo} skipped (norm {inst.norm}; it bounds next_state only)")
                continue
            for seed in args.seeds:
                if any(k[:4] == (args.instances, n, algo, seed) and k[4] >= args.timesteps for k in done):
                    continue
                r = train_and_score(algo, seed, inst, oracle, args)
                r.update(instances=args.instances, N=n, M=inst.n_actions, L=inst.n_levels)
                rows.append(r)
                write_rows(rows, csv_path)
                print(
                    f"N={n} {algo}/{seed}: J {r['J']:.4f} regret {r['regret_pct']:.2f} % kappa {r['kappa']:.4f} certified {r['certified']}"
                )
    summary = summarise([r for r in rows if r["instances"] == args.instances])
    from sddc_gym.files import atomic_write_text

    table = markdown(summary)
    atomic_write_text(args.out / "ladder.md", table)
    print(table)
    plot(summary, args.plot, f"Learners along the ladder ({args.instances} instances, {args.timesteps} steps per run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
