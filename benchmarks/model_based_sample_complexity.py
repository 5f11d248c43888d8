"""Sample complexity of the model-based certified learner: env steps until its design is within 5 % / 1 % of J*.

One run per (instance, seed) with the shipped config (``baselines/configs/model-based.yaml``: 8 envs, a
pessimistic solve every 2048 env steps); after every solve the design is scored on the TRUE instance
(exact ``J``, exact ``kappa_next``, certified or not). Reported per run: the first step count at which
the regret is ``<= 5 %`` and ``<= 1 %`` (and whether every later design stays there), whether every
design was certified, and the CPU seconds.

With ``--synthetic-steps N1 N2 ...`` nothing is trained: for each ``N`` the counts are drawn as ``N`` steps of
uniform exploration would give them in expectation (states from the stationary law of the uniform policy's
chain, then actions, levels, next states and outages from the true instance; no temporal correlation, each cost
seen once), and the learner's own pessimistic solve (:func:`baselines.learners.model_based.pessimistic_design`,
its default ``delta``, ``prior``, ``margin`` and oracle time limit) is scored on the true instance. This is the
limit of the confidence sets alone: what any learner planning on them reaches after ``N`` well-spread steps.
``--exact theta`` (or ``P``) replaces that part of the sets by the true values, to see which widths cost what.

With ``--counts-of RUN ...`` nothing is trained either: the same pessimistic solve plans on the counts a trained
``ppo-certificate-mf`` or ``model-based`` run saved at its newest resume point (``RUN`` is a ``train.py`` run
folder; its instance from its ``config.yaml``), so the learner's own exploration is scored against uniform
exploration of the same length. Reported beside it: the fewest packets sent at a cell the oracle's power policy
uses, and the uniform count per cell.

Example: python benchmarks/model_based_sample_complexity.py --instances paper 2 --seeds 0 1 2 \
             --max-steps 100000 --n-steps 1024 --out results/model_based_sample_complexity.json
         python benchmarks/model_based_sample_complexity.py --instances paper 2 4 8 \
             --synthetic-steps 20480 61440 204800 1000000 --out results/pessimism_by_steps.json
         python benchmarks/model_based_sample_complexity.py --counts-of runs_mf/ppo-certificate-mf/0
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _instance(name: str) -> Any:
    from baselines.config.envs import make_instance
    from sddc_gym.factory.rungs import rung_instance

    return rung_instance(int(name)) if name.isdigit() else make_instance()  # "paper" or a rung size


def run_one(name: str, seed: int, max_steps: int, n_envs: int, n_steps: int | None = None) -> dict[str, Any]:
    """Train one run and score every design it produced on the true instance.

    :param name: ``"paper"`` or a rung size.
    :param seed: the run's seed.
    :param max_steps: env steps.
    :param n_envs: sub-envs.
    :param n_steps: steps per sub-env between two solves (``None``: the config's).
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from baselines.config.envs import make_train_env
    from baselines.config.schema import load_config
    from baselines.learners.registry import build_learner
    from sddc_gym.certificate import CERT_TOL
    from sddc_gym.codesign import solve

    torch.set_num_threads(1)
    inst = _instance(name)
    j_star = float(solve(inst).cost)
    curve: list[dict[str, Any]] = []

    def record(model: Any) -> None:
        d = model.design
        if d is None:
            return
        j = float(inst.cost(d.forklift_policy, d.power_policy))
        k = float(inst.kappa(d.forklift_policy, d.power_policy))
        row = dict(steps=int(model.num_timesteps), J=j, regret=(j - j_star) / abs(j_star), kappa=k, kappa_bound=d.kappa_bound)
        row["certified"] = bool(k <= inst.threshold + CERT_TOL)
        curve.append(row)

    class Recorder(BaseCallback):
        def _on_rollout_start(self) -> None:
            record(self.model)

        def _on_step(self) -> bool:
            return True

    cfg = load_config("model-based").replace(n_envs=n_envs)
    if n_steps is not None:
        cfg = cfg.with_hyperparams(n_steps=n_steps)
    env = make_train_env(inst, n_envs, "forklift", seed=seed)
    model = build_learner("model-based", env, cfg, inst, "forklift", seed=seed)
    cpu = time.process_time()
    model.learn(max_steps, callback=Recorder())
    record(model)
    cpu = time.process_time() - cpu

    def first(level: float) -> tuple[int | None, bool]:
        hits = [i for i, r in enumerate(curve) if r["regret"] <= level]
        if not hits:
            return None, False
        return curve[hits[0]]["steps"], all(r["regret"] <= level for r in curve[hits[0] :])

    s5, stay5 = first(0.05)
    s1, stay1 = first(0.01)
    return dict(
        instance=name,
        seed=seed,
        J_star=j_star,
        threshold=inst.threshold,
        steps_5=s5,
        stays_5=stay5,
        steps_1=s1,
        stays_1=stay1,
        all_certified=all(r["certified"] for r in curve),
        final=curve[-1],
        cpu_seconds=cpu,
        curve=curve,
    )


def uniform_counts(inst: Any, steps: int, rng: Any) -> Any:
    """Counts of ``steps`` steps of uniform exploration, drawn from its stationary visitation (module docstring).

    :param inst: the true instance.
    :param steps: steps, ``>= 1``.
    :param rng: a numpy ``Generator``.
    """
    import numpy as np

    from baselines.learners.model_estimate import ModelCounts

    P = inst.mdp.transitions  # (M, N, N)
    m, n, _ = P.shape
    levels = inst.n_levels
    chain = P.mean(axis=0)  # the uniform policy's chain
    w, vecs = np.linalg.eig(chain.T)
    d = np.abs(np.real(vecs[:, np.argmin(np.abs(w - 1.0))]))
    counts = ModelCounts(n, m, levels)
    per_state = rng.multinomial(steps, d / d.sum())
    for s in range(n):
        for a, k in enumerate(rng.multinomial(per_state[s], np.full(m, 1.0 / m))):
            counts.trans[a, s] = rng.multinomial(k, P[a, s])
        tries = rng.multinomial(per_state[s], np.full(levels, 1.0 / levels))
        counts.tries[s], counts.outage[s] = tries, rng.binomial(tries, inst.theta[s])
    counts.initial[:] = rng.multinomial(max(1, steps // 1000), inst.mdp.initial)
    counts.cost_sum[:] = inst.mdp.cost[:, :, None] + inst.weight * inst.channel.power_cost[None, None, :]
    counts.cost_n[:] = 1.0
    return counts


def exact_part(conf: Any, inst: Any, part: str | None) -> Any:
    """``conf`` with the outage bound (``"theta"``) or the transition box (``"P"``) replaced by the true values.

    :param conf: the confidence model.
    :param inst: the true instance.
    :param part: ``None`` (``conf`` unchanged), ``"theta"`` or ``"P"``.
    """
    from dataclasses import replace

    import numpy as np

    if part == "theta":
        return replace(conf, theta_hi=np.asarray(inst.theta, dtype=float))
    if part == "P":
        return replace(conf, P_lo=np.array(inst.mdp.transitions, dtype=float), P_hi=np.array(inst.mdp.transitions, dtype=float))
    return conf


def planned_row(conf: Any, inst: Any, j_star: float, time_limit: float | None = None) -> dict[str, Any]:
    """The learner's pessimistic design on ``conf`` (its defaults), scored on the true instance ``inst``.

    :param conf: the confidence model.
    :param inst: the true instance.
    :param j_star: the oracle's cost on ``inst``.
    :param time_limit: seconds per oracle solve (``None``: the learner's default).
    :return: ``J``, ``J_est``, ``regret``, ``kappa``, ``kappa_bound``, ``threshold``, ``certified``, ``cpu_seconds``.
    """
    from baselines.learners.model_based import pessimistic_design
    from baselines.learners.registry import ModelBasedOptions
    from sddc_gym.certificate import CERT_TOL

    opt = ModelBasedOptions()
    rhs = dict(T=inst.T, safety=inst.safety, norm=inst.norm, bound_level=inst.bound_level, r_safe=inst.r_safe)
    cpu = time.process_time()
    d = pessimistic_design(conf, inst.threshold, inst.alpha, rhs, opt.margin, opt.oracle_time_limit if time_limit is None else time_limit)
    j, k = float(inst.cost(d.forklift_policy, d.power_policy)), float(inst.kappa(d.forklift_policy, d.power_policy))
    return dict(
        J=j, J_est=d.J_est, regret=(j - j_star) / abs(j_star), kappa=k, kappa_bound=d.kappa_bound, threshold=inst.threshold,
        certified=bool(k <= inst.threshold + CERT_TOL), cpu_seconds=time.process_time() - cpu,
    )  # fmt: skip


def synthetic_one(
    name: str, seed: int, steps_grid: list[int], limits: list[float] | None = None, exact: str | None = None
) -> list[dict[str, Any]]:
    """The learner's pessimistic design from :func:`uniform_counts`, scored on the true instance, per step count.

    :param name: ``"paper"`` or a rung size.
    :param seed: seed of the counts.
    :param steps_grid: step counts, each ``>= 1``.
    :param limits: seconds per oracle solve, one row each on the same counts (``None``: the learner's default).
    :param exact: ``"theta"`` or ``"P"``: that part of the sets is the true value (:func:`exact_part`).
    """
    import numpy as np

    from baselines.learners.model_estimate import confidence_model
    from baselines.learners.registry import ModelBasedOptions
    from sddc_gym.codesign import solve

    opt = ModelBasedOptions()
    inst = _instance(name)
    j_star = float(solve(inst).cost)
    rng = np.random.default_rng(seed)
    rows = []
    for steps in steps_grid:
        conf = exact_part(confidence_model(uniform_counts(inst, steps, rng), opt.delta, opt.prior, opt.anytime), inst, exact)
        for limit in limits or [opt.oracle_time_limit]:  # the same counts for every limit
            row = planned_row(conf, inst, j_star, limit)
            rows.append(dict(instance=name, seed=seed, steps=steps, oracle_time_limit=limit, J_star=j_star, **row, exact=exact))
    return rows


def counts_one(run_dir: Path) -> dict[str, Any]:
    """The pessimistic design planned on a trained run's own counts (newest resume point), scored on the true instance.

    :param run_dir: a ``train.py`` run folder of a learner that keeps counts.
    :raises ValueError: one line: no config, no resume point, or no counts in it.
    """
    import numpy as np
    import yaml

    from baselines.jobs.resume import load_state, newest_resume_point, pair_paths
    from baselines.jobs.runs import read_manifest
    from baselines.jobs.training import RunSpec, spec_instance
    from baselines.learners.model_estimate import ModelCounts, confidence_model
    from baselines.learners.registry import ModelBasedOptions
    from sddc_gym.codesign import solve

    if not (run_dir / "config.yaml").is_file():
        raise ValueError(f"--counts-of: {run_dir} has no config.yaml (not a train.py run folder)")
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    point = newest_resume_point(run_dir, read_manifest(run_dir))
    if point is None:
        raise ValueError(f"--counts-of: {run_dir} has no complete resume point")
    state = load_state(pair_paths(run_dir, int(point["steps"]))[1])
    if "counts" not in (state.get("algo") or {}):
        raise ValueError(f"--counts-of: {run_dir}: its learner ({cfg.get('algo')}) keeps no counts")
    counts = ModelCounts.from_dict(state["algo"]["counts"])
    keys = ("T", "constants", "profile", "norm", "rung", "ladder")
    inst = spec_instance(RunSpec(algo=str(cfg["algo"]), seed=int(cfg["seed"]), out=".", **{k: cfg[k] for k in keys if k in cfg}))
    opt = ModelBasedOptions()
    oracle = solve(inst)
    row = planned_row(confidence_model(counts, opt.delta, opt.prior, opt.anytime), inst, float(oracle.cost))
    used = np.asarray(oracle.power_policy) > 1e-6
    return dict(
        run=str(run_dir), steps=int(counts.tries.sum()), J_star=float(oracle.cost), **row,
        fewest_tries_used=int(counts.tries[used].min()), uniform_tries=float(counts.tries.sum() / counts.tries.size),
    )  # fmt: skip


def save_rows(out: Path | None, rows: list[dict[str, Any]]) -> None:
    """Rewrite the JSON of the rows so far, atomically (``out`` ``None``: nothing).

    :param out: the ``--out`` file.
    :param rows: the rows.
    """
    from sddc_gym.files import atomic_write_text

    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, json.dumps(rows, indent=1))


def main(argv: list[str] | None = None) -> int:
    """Parse, run, print the table and write the JSON."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--instances", nargs="+", default=["paper"], help="paper and/or rung sizes (2 4 8 ...)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--max-steps", type=int, default=300_000)
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--n-steps", type=int, default=None, help="steps per sub-env between two solves (default: the config's)")
    p.add_argument("--out", type=Path, default=None, help="JSON file (default: none)")
    p.add_argument("--synthetic-steps", type=int, nargs="+", default=None, help="no training: counts of N uniform steps")
    p.add_argument("--exact", choices=("theta", "P"), default=None, help="with --synthetic-steps: that part of the sets is the true value")
    p.add_argument("--counts-of", type=Path, nargs="+", default=None, metavar="RUN", help="no training: plan on these runs' own counts")
    p.add_argument(
        "--oracle-time-limit",
        type=float,
        nargs="+",
        default=None,
        help="with --synthetic-steps: seconds per solve, a row each (default: the learner's)",
    )
    args = p.parse_args(argv)

    if args.synthetic_steps is not None and args.counts_of is not None:
        p.error("--synthetic-steps and --counts-of: give one of them")
    if args.exact is not None and args.synthetic_steps is None:
        p.error("--exact: only with --synthetic-steps")
    if args.synthetic_steps is not None:
        return synthetic_main(args)
    if args.counts_of is not None:
        return counts_main(args)
    rows = []
    for name in args.instances:
        for seed in args.seeds:
            r = run_one(name, seed, args.max_steps, args.n_envs, args.n_steps)
            rows.append(r)
            f = r["final"]
            print(
                f"{name} seed {seed}: 5% at {r['steps_5']} (stays {r['stays_5']}), 1% at {r['steps_1']} (stays {r['stays_1']}), "
                f"final regret {100 * f['regret']:.2f}% kappa {f['kappa']:.4f} <= {r['threshold']:.4f}: all certified {r['all_certified']}, "
                f"cpu {r['cpu_seconds']:.0f} s",
                flush=True,
            )
            save_rows(args.out, rows)
    return 0


def synthetic_main(args: argparse.Namespace) -> int:
    """``--synthetic-steps``: one table row per instance, seed and step count; the JSON rewritten after each row.

    :param args: the parsed arguments.
    """

    if min(args.synthetic_steps) < 1:
        raise SystemExit(f"--synthetic-steps: each must be >= 1, got {args.synthetic_steps}")
    limits = args.oracle_time_limit
    if limits is not None and not all(t > 0 and t < float("inf") for t in limits):
        raise SystemExit(f"--oracle-time-limit: each must be a finite number of seconds > 0, got {limits}")
    rows: list[dict[str, Any]] = []
    print(
        "| instance | seed | steps | limit s | J_est | regret | certified (true kappa <= threshold) | CPU s |\n|---|---|---:|---:|---:|---:|---|---:|"
    )
    for name in args.instances:
        for seed in args.seeds:
            for r in synthetic_one(name, seed, args.synthetic_steps, limits, args.exact):
                rows.append(r)
                cert = f"{'yes' if r['certified'] else 'NO'} ({r['kappa']:.4f} <= {r['threshold']:.4f})"
                print(
                    f"| {name} | {seed} | {r['steps']} | {r['oracle_time_limit']:g} | {r['J_est']:.6f} | {100 * r['regret']:.2f} % | {cert} "
                    f"| {r['cpu_seconds']:.1f} |",
                    flush=True,
                )
                save_rows(args.out, rows)
    return 0


def counts_main(args: argparse.Namespace) -> int:
    """``--counts-of``: one table row per run folder; the JSON rewritten after each row.

    :param args: the parsed arguments.
    """
    rows: list[dict[str, Any]] = []
    print("| run | steps | regret | certified (true kappa <= threshold) | fewest packets at a cell the oracle uses | uniform per cell |")
    print("|---|---:|---:|---|---:|---:|")
    for run_dir in args.counts_of:
        try:
            r = counts_one(run_dir)
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
        rows.append(r)
        cert = f"{'yes' if r['certified'] else 'NO'} ({r['kappa']:.4f} <= {r['threshold']:.4f})"
        print(
            f"| {run_dir} | {r['steps']} | {100 * r['regret']:.2f} % | {cert} | {r['fewest_tries_used']} | {r['uniform_tries']:.0f} |",
            flush=True,
        )
        save_rows(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
