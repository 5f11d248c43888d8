"""Prove the lifted bound along the reference and write its proof record (docs/certificate.md, section 12).

The mathematics, every number checked in ``arb``, is :mod:`sddc_gym.certificate.validated.lifted`;
this module bisects the certified threshold ``kappa*`` at each ``T`` and records what the proof used:

    python -m sddc_gym.certificate.lifted --T 0.01 --region 0.5 --out sddc_gym/data/lifted_proof_T0.01_r0.5.json
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from .validated.lifted import DECAY_RATES, certified_bound, exit_probability_bound, phase_cells
from .validated.second_order import prove_second_order_gain


def prove_at(
    T: float,
    L2nd: float,
    region: float,
    level: float,
    cells: int = 32,
    tol: float = 0.02,
    episode: float = 8.0,
    rates: tuple[float, ...] = DECAY_RATES,
) -> dict[str, Any]:
    """Bisect the certified threshold ``kappa*`` (``B <= level``) at one ``T`` and record the proof's numbers.

    :param T: the interval.
    :param L2nd: the proven second-order gain over the region.
    :param region: the region's radius.
    :param level: the bound level ``b``.
    :param cells: phase cells.
    :param tol: bisection tolerance on ``kappa``.
    :param episode: episode length (s) for the exit-probability bound.
    :param rates: the decay grid's rates (1/s; :data:`.validated.lifted.DECAY_RATES` for the shipped records).
    """
    cds = phase_cells(T, cells)
    rec: dict[str, Any] = {
        "T": T,
        "region": region,
        "L2nd_proven": L2nd,
        "cells": cells,
        "level": level,
        "delta_max": max(c.delta for c in cds),
        "beta_max": max(c.beta for c in cds),
        "decay_rates": list(rates),
    }
    at = {k: certified_bound(cds, L2nd, T, k, region, rates) for k in (0.0, 0.1)}
    rec["B_kappa_0"] = at[0.0][0].B if at[0.0] else math.inf
    rec["B_kappa_0.1"] = at[0.1][0].B if at[0.1] else math.inf
    lo, hi, best = 0.1, 1.0, at[0.1]
    if best is None or level < best[0].B:
        rec["kappa_star"] = None
        return rec
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        r = certified_bound(cds, L2nd, T, mid, region, rates)
        if r is not None and level >= r[0].B:
            lo, best = mid, r
        else:
            hi = mid
    b, sol = best
    x0 = np.zeros(8)  # the controller starts with a correct measurement: eh = x at the start; V0 for x(0) = 0
    steps = int(round(episode / T))
    rec.update(
        kappa_star=lo,
        B_at_kappa_star=b.B,
        omega_x=b.omega_x,
        zeta_x=b.zeta_x,
        V_limit=b.V_limit,
        decay=sol.decay,
        gamma=sol.gamma,
        lambda_region=b.lambda_region,
        exit_probability_bound=exit_probability_bound(float(x0 @ sol.P @ x0), sol.gamma, steps, b.lambda_region),
        episode_steps=steps,
        P=sol.P.tolist(),
        taus=[[ci, k, mode, v] for (ci, k, mode), v in sol.taus.items()],
        gain=sol.gain,
        gron=sol.gron,
    )
    return rec


COMMAND = "python -m sddc_gym.certificate.lifted"


def main(argv: list[str] | None = None) -> int:
    """Prove the second-order gain, then ``kappa*`` at each ``T``; write the proof record (JSON)."""
    import argparse
    import json
    import time
    import warnings
    from pathlib import Path

    from ..files import atomic_write_text

    p = argparse.ArgumentParser(description="The lifted bound along the reference (docs/certificate.md, section 12).")
    p.add_argument("--T", type=float, nargs="+", default=[0.02])
    p.add_argument("--region", type=float, default=0.125)
    p.add_argument("--level", type=float, default=0.125)
    p.add_argument("--cells", type=int, default=32)
    p.add_argument("--boxes", type=int, default=40_000)
    p.add_argument("--tol", type=float, default=0.05, help="bisection tolerance on kappa*")
    p.add_argument(
        "--decay-rates",
        type=float,
        nargs="+",
        default=list(DECAY_RATES),
        metavar="SIGMA",
        help="the decay grid's rates in 1/s, decay exp(-sigma T) (default: the shipped records' 0.3 0.6 0.9)",
    )
    p.add_argument("--out", type=Path, default=Path("sddc_gym/data/lifted_proof.json"))
    args = p.parse_args(argv)
    if not all(math.isfinite(r) and r > 0 for r in args.decay_rates):
        p.error(f"--decay-rates: every rate must be a finite number > 0 (1/s), got {args.decay_rates}")
    given = sys.argv[1:] if argv is None else argv
    warnings.filterwarnings("ignore", module="cvxpy")
    t0 = time.process_time()
    gain = prove_second_order_gain(args.region, max_boxes=args.boxes, tolerance=0.1)
    record: dict[str, Any] = {
        "command": " ".join([COMMAND, *given]),  # the record says how it was made
        "region": {
            "radius": args.region,
            "definition": "|x|_inf <= r and |eh|_inf <= r (eh = held measurement minus the current reference)",
        },
        "second_order_gain": {"proven": gain.proven, "witness": gain.witness, "boxes": gain.boxes, "converged": gain.converged},
        "proofs": [],
    }
    for T in args.T:
        rec = prove_at(T, gain.proven, args.region, args.level, cells=args.cells, tol=args.tol, rates=tuple(args.decay_rates))
        record["proofs"].append(rec)
        print({k: v for k, v in rec.items() if k not in ("P", "taus", "gain", "gron")}, flush=True)
    record["cpu_seconds"] = round(time.process_time() - t0, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
