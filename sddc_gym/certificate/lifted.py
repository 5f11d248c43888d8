"""Prove the lifted bound along the reference and write its proof record (docs/certificate.md, section 12).

The mathematics, every number checked in ``arb``, is :mod:`sddc_gym.certificate.validated.lifted`;
this module bisects the certified threshold ``kappa*`` at each ``T`` and records what the proof used:

    python -m sddc_gym.certificate.lifted --T 0.01 --region 0.5 --out sddc_gym/data/lifted_proof_T0.01_r0.5.json

or proves given outage bounds, each at the largest 3-significant-digit ``T`` of a range that certifies it (the
factory ladder v1's record, docs/factory.md, section 2.1):

    python -m sddc_gym.certificate.lifted --region 0.5 --kappa 0.1752 0.6777 --search-T 0.003 0.03 --out rungs.json
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from .validated.lifted import DECAY_RATES, certified_bound, exit_probability_bound, phase_cells
from .validated.second_order import prove_second_order_gain


def _header(cds: list[Any], T: float, L2nd: float, region: float, level: float, cells: int, rates: tuple[float, ...]) -> dict[str, Any]:
    return {
        "T": T,
        "region": region,
        "L2nd_proven": L2nd,
        "cells": cells,
        "level": level,
        "delta_max": max(c.delta for c in cds),
        "beta_max": max(c.beta for c in cds),
        "decay_rates": list(rates),
    }


def _finish(rec: dict[str, Any], kappa: float, best: tuple[Any, Any], T: float, episode: float) -> dict[str, Any]:
    b, sol = best
    x0 = np.zeros(8)  # the controller starts with a correct measurement: eh = x at the start; V0 for x(0) = 0
    steps = int(round(episode / T))
    rec.update(
        kappa_star=kappa,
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
    rec = _header(cds, T, L2nd, region, level, cells, rates)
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
    return _finish(rec, lo, best, T, episode)


def prove_kappa_at(
    T: float,
    kappa: float,
    L2nd: float,
    region: float,
    level: float,
    cells: int = 32,
    episode: float = 8.0,
    rates: tuple[float, ...] = DECAY_RATES,
) -> dict[str, Any]:
    """Prove ``B <= level`` at one ``T`` for the given outage bound (no bisection): the record's ``kappa*`` is
    ``kappa`` if the least checked ``B`` over the decay grid meets the level, else ``None``.

    :param T: the interval.
    :param kappa: the outage bound to certify.
    :param L2nd: the proven second-order gain over the region.
    :param region: the region's radius.
    :param level: the bound level ``b``.
    :param cells: phase cells.
    :param episode: episode length (s) for the exit-probability bound.
    :param rates: the decay grid's rates (1/s).
    """
    cds = phase_cells(T, cells)
    rec = _header(cds, T, L2nd, region, level, cells, rates)
    rec["target_kappa"] = kappa
    best = certified_bound(cds, L2nd, T, kappa, region, rates)
    rec["B_at_target"] = best[0].B if best else math.inf
    if best is None or level < best[0].B:
        rec["kappa_star"] = None
        return rec
    return _finish(rec, kappa, best, T, episode)


def significant_grid(lo: float, hi: float, digits: int = 3) -> list[float]:
    """Every number with ``digits`` significant digits in ``[lo, hi]``, ascending (the intervals the search may return).

    :param lo: lower end, ``> 0``.
    :param hi: upper end, ``>= lo``.
    :param digits: significant digits, ``>= 1``.
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"T range: must satisfy 0 < lo <= hi, got ({lo}, {hi})")
    if isinstance(digits, bool) or not isinstance(digits, int) or digits < 1:
        raise ValueError(f"digits: must be an integer >= 1, got {digits!r}")
    out: set[float] = set()
    for e in range(math.floor(math.log10(lo)), math.floor(math.log10(hi)) + 1):
        for m in range(10 ** (digits - 1), 10**digits):
            x = float(f"{m}e{e - digits + 1}")
            if lo <= x <= hi:
                out.add(x)
    return sorted(out)


def _certifies(T: float, kappa: float, L2nd: float, region: float, level: float, cells: int, rates: tuple[float, ...]) -> bool:
    cds = phase_cells(T, cells)
    # one rate at a time: the first that certifies ends the test (each checked bound is valid on its own)
    return any((r := certified_bound(cds, L2nd, T, kappa, region, (s,))) is not None and level >= r[0].B for s in rates)


def largest_T_for(
    kappa: float,
    L2nd: float,
    region: float,
    level: float,
    T_range: tuple[float, float],
    digits: int = 3,
    cells: int = 32,
    rates: tuple[float, ...] = DECAY_RATES,
) -> float | None:
    """The largest ``T`` with ``digits`` significant digits in ``T_range`` at which ``kappa`` is certified (``B <= level``),
    found by bisection on :func:`significant_grid`, or ``None`` if its lower end is not certified.

    The bisection takes certifiability to fall once with ``T``; where it does not, it returns a certified
    ``T`` that may not be the largest. Whatever it returns is proven again by :func:`prove_kappa_at`.

    :param kappa: the outage bound.
    :param L2nd: the proven second-order gain over the region.
    :param region: the region's radius.
    :param level: the bound level ``b``.
    :param T_range: ``(lo, hi)``, the intervals searched (s).
    :param digits: significant digits of the returned ``T``.
    :param cells: phase cells.
    :param rates: the decay grid's rates (1/s).
    """
    grid = significant_grid(*T_range, digits=digits)
    if not grid:
        raise ValueError(f"T range: {T_range} holds no number with {digits} significant digits")

    def ok(T: float) -> bool:
        return _certifies(T, kappa, L2nd, region, level, cells, rates)

    if not ok(grid[0]):
        return None
    if ok(grid[-1]):
        return grid[-1]
    lo, hi = 0, len(grid) - 1  # grid[lo] certifies, grid[hi] does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if ok(grid[mid]) else (lo, mid)
    return grid[lo]


COMMAND = "python -m sddc_gym.certificate.lifted"


def _check_args(p: Any, args: Any) -> None:
    """Refuse bad options in one line (``p.error``), before the gain proof's minutes."""
    if args.T is not None and not all(math.isfinite(T) and T > 0 for T in args.T):
        p.error(f"--T: every interval must be a finite number > 0 (s), got {args.T}")
    for name, value in (("--region", args.region), ("--level", args.level)):
        if not (math.isfinite(value) and value > 0):
            p.error(f"{name}: must be a finite number > 0, got {value}")
    for name, count in (("--cells", args.cells), ("--boxes", args.boxes)):
        if count < 1:
            p.error(f"{name}: must be an integer >= 1, got {count}")
    if not (math.isfinite(args.tol) and 0 < args.tol < 1):
        p.error(f"--tol: must be a number in (0, 1), got {args.tol}")
    if not all(math.isfinite(r) and r > 0 for r in args.decay_rates):
        p.error(f"--decay-rates: every rate must be a finite number > 0 (1/s), got {args.decay_rates}")
    if args.kappa is not None and not all(math.isfinite(k) and 0 <= k <= 1 for k in args.kappa):
        p.error(f"--kappa: every outage bound must be a number in [0, 1], got {args.kappa}")
    if args.search_T is not None:
        if args.kappa is None or args.T is not None:
            p.error("--search-T: needs --kappa and replaces --T (give one of --T and --search-T)")
        lo, hi = args.search_T
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            p.error(f"--search-T: must satisfy 0 < LO <= HI, got {args.search_T}")
        if not significant_grid(lo, hi):  # refused here, not after minutes of the gain proof
            p.error(f"--search-T: [{lo:g}, {hi:g}] holds no interval with 3 significant digits")


def main(argv: list[str] | None = None) -> int:
    """Prove the second-order gain, then ``kappa*`` at each ``T`` (or each ``--kappa``); write the proof record (JSON)."""
    import argparse
    import json
    import time
    import warnings
    from pathlib import Path

    from ..files import atomic_write_text

    p = argparse.ArgumentParser(description="The lifted bound along the reference (docs/certificate.md, section 12).")
    p.add_argument("--T", type=float, nargs="+", default=None, help="the intervals (s) to prove at (default 0.02)")
    p.add_argument(
        "--kappa",
        type=float,
        nargs="+",
        default=None,
        metavar="K",
        help="prove these outage bounds instead of bisecting kappa* (at each --T, or at the largest T of --search-T)",
    )
    p.add_argument(
        "--search-T",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="with --kappa: prove each at the largest T in [LO, HI] with 3 significant digits that certifies it",
    )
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
    _check_args(p, args)
    Ts = args.T if args.T is not None else [0.02]
    rates = tuple(args.decay_rates)
    given = sys.argv[1:] if argv is None else argv
    warnings.filterwarnings("ignore", module="cvxpy")
    # Clarabel's "inaccurate" solutions are harmless here: each one is checked in arb before it counts
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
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
        "complete": False,
    }
    common = {"cells": args.cells, "rates": rates}
    jobs: list[tuple[float | None, float | None]]  # (T, kappa); T None: search it
    if args.kappa is None:
        jobs = [(T, None) for T in Ts]
    elif args.search_T is None:
        jobs = [(T, k) for T in Ts for k in args.kappa]
    else:
        jobs = [(None, k) for k in args.kappa]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for T, kappa in jobs:
        if kappa is None:
            rec = prove_at(T, gain.proven, args.region, args.level, tol=args.tol, **common)  # type: ignore[arg-type]
        else:
            if T is None:
                T = largest_T_for(kappa, gain.proven, args.region, args.level, tuple(args.search_T), **common)
            if T is None:
                rec = {"T": None, "target_kappa": kappa, "kappa_star": None, "searched_T": list(args.search_T)}
            else:
                rec = prove_kappa_at(T, kappa, gain.proven, args.region, args.level, **common)
                if args.search_T is not None:
                    rec["searched_T"] = list(args.search_T)
        record["proofs"].append(rec)
        print({k: v for k, v in rec.items() if k not in ("P", "taus", "gain", "gron")}, flush=True)
        record["cpu_seconds"] = round(time.process_time() - t0, 1)
        atomic_write_text(args.out, json.dumps(record, indent=1) + "\n")  # a late failure keeps the proofs done
    record["complete"] = True
    atomic_write_text(args.out, json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
