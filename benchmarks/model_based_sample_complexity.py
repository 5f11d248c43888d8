"""Sample complexity of the model-based certified learner: env steps until its design is within 5 % / 1 % of J*.

One run per (instance, seed) with the shipped config (``baselines/configs/model-based.yaml``: 8 envs, a
pessimistic solve every 2048 env steps); after every solve the design is scored on the TRUE instance
(exact ``J``, exact ``kappa_next``, certified or not). Reported per run: the first step count at which
the regret is ``<= 5 %`` and ``<= 1 %`` (and whether every later design stays there), whether every
design was certified, and the CPU seconds.

Example: python benchmarks/model_based_sample_complexity.py --instances paper 2 --seeds 0 1 2 \
             --max-steps 100000 --n-steps 1024 --out results/model_based_sample_complexity.json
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


def main(argv: list[str] | None = None) -> int:
    """Parse, run, print the table and write the JSON."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--instances", nargs="+", default=["paper"], help="paper and/or rung sizes (2 4 8 ...)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--max-steps", type=int, default=300_000)
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--n-steps", type=int, default=None, help="steps per sub-env between two solves (default: the config's)")
    p.add_argument("--out", type=Path, default=None, help="JSON file (default: none)")
    args = p.parse_args(argv)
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
            if args.out is not None:
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
