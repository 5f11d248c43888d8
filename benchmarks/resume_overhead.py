"""Cost of the resume points (docs/baselines.md, "Runs you can trust"): the time ``train_run`` spends in
:func:`baselines.jobs.resume.save_resume_point` (one per rollout boundary) against the whole run.

    OMP_NUM_THREADS=1 python benchmarks/resume_overhead.py                  # ppo, default config, 16384 steps
    OMP_NUM_THREADS=1 python benchmarks/resume_overhead.py --timesteps 4096 # smoke
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import baselines.jobs.training as training


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Train one run in a temporary folder, timing each resume point; print and return the totals.

    :param argv: ``--algo``, ``--timesteps``, ``--profile``.
    """
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="ppo")
    p.add_argument("--timesteps", type=int, default=16384)
    p.add_argument("--profile", default="paper")
    args = p.parse_args(argv)
    spent: list[float] = []
    original = training.save_resume_point

    def timed(*a: Any, **k: Any) -> int:
        t = time.perf_counter()
        out = original(*a, **k)
        spent.append(time.perf_counter() - t)
        return out

    training.save_resume_point = timed
    try:
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            training.train_run(
                training.RunSpec(algo=args.algo, seed=0, out=d, timesteps=args.timesteps, progress=False, profile=args.profile)
            )
            total = time.perf_counter() - t
    finally:
        training.save_resume_point = original
    res = {"run_s": total, "points": float(len(spent)), "points_s": sum(spent)}
    print(
        f"{args.algo}, {args.timesteps} steps: run {total:.2f} s, {len(spent)} resume points, {sum(spent):.3f} s in them "
        f"({100 * sum(spent) / total:.1f} %), {1000 * sum(spent) / max(len(spent), 1):.1f} ms each"
    )
    return res


if __name__ == "__main__":
    main()
