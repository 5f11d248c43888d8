"""Benchmark of the co-design oracle: seconds and nodes to relative gap 1e-4.

Methods, in the same run: our fast McCormick-LP B&B (``mccormick``), our GGP B&B
(the paper's method, ``ggp``, capped by ``--ggp-time``) and SCIP (pyscipopt, the
nonconvex QCQP, ``solve(method="scip")`` through ``benchmarks/scip_reference.py``).

Cases: the paper instance in the paper profile (printed ``aggregated`` norm, T = 0.02 ... 0.09),
the paper instance in the proven profile (``lifted``: the ``next_state`` rows, T = 0.015, bound level), and random
instances with N = 3, 4, 5 in the ``aggregated`` and ``next_state`` norms (``--paper-mode`` adds the
printed ``paper`` norm).

Usage: ``python benchmarks/oracle.py [--ggp-time 30] [--paper-mode] [--quick] [--markdown]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scip_reference import scip_instance

from sddc_gym.codesign import paper_instance, random_instance, solve


def run_case(name: str, inst, ggp_time: float) -> dict:
    """Solve one instance with the three methods; returns a row of the table."""
    row = {"case": name, "norm": inst.norm, "T": inst.T}
    t = time.perf_counter()
    f = solve(inst, method="mccormick", rel_gap=1e-4)
    row["mc_s"], row["mc_nodes"], row["mc_status"], row["cost"] = time.perf_counter() - t, f.nodes, f.status, f.cost
    if f.status == "infeasible":
        row.update(ggp_s=float("nan"), ggp_nodes=0, ggp_gap="-", scip_s=float("nan"), scip_nodes=0, scip_obj=None)
    else:
        t = time.perf_counter()
        g = solve(inst, method="ggp", rel_gap=1e-4, time_limit=ggp_time)
        row["ggp_s"], row["ggp_nodes"] = time.perf_counter() - t, g.nodes
        row["ggp_gap"] = f"{g.gap / abs(g.cost):.1e}" if g.status == "limit" else "closed"
    obj, dual, _, _, nodes, secs, status = scip_instance(inst, rel_gap=1e-4)
    row["scip_s"], row["scip_nodes"], row["scip_obj"] = secs, nodes, obj
    if f.status == "infeasible":
        row["scip_status"] = status
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ggp-time", type=float, default=30.0, help="time cap of the GGP runs (s)")
    ap.add_argument("--paper-mode", action="store_true", help="also run the paper instance in norm mode 'paper'")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--quick", action="store_true", help="a few cases only (smoke test)")
    args = ap.parse_args()
    cases = []
    for norm in ("aggregated",) + (("paper",) if args.paper_mode else ()):
        for k in (5,) if args.quick else range(2, 10):
            T = k / 100
            cases.append((f"paper T={T:.2f}", paper_instance(T=T, norm=norm, profile="paper")))
    cases.append(("paper (proven profile)", paper_instance()))
    for n in (3,) if args.quick else (3, 4, 5):
        for norm in ("aggregated", "next_state") + (("paper",) if args.paper_mode else ()):
            cases.append((f"random N={n} M=3 L=3", random_instance(n, 3, 3, seed=n, norm=norm)))
    rows = [run_case(name, inst, args.ggp_time) for name, inst in cases]
    head = "| case | norm | status | J* | mccormick s | nodes | GGP s | nodes | GGP rel. gap | SCIP s | nodes | SCIP obj |"
    print(head)
    print("|---" * 12 + "|")
    for r in rows:
        cost = "-" if r["cost"] is None else f"{r['cost']:.6f}"
        scip_obj = "-" if r["scip_obj"] is None else f"{r['scip_obj']:.6f}"
        ggp_s = "-" if r["ggp_s"] != r["ggp_s"] else f"{r['ggp_s']:.2f}"
        print(
            f"| {r['case']} | {r['norm']} | {r['mc_status']} | {cost} | {r['mc_s']:.3f} | {r['mc_nodes']} | {ggp_s} | {r['ggp_nodes']} | "
            f"{r['ggp_gap']} | {r['scip_s']:.3f} | {r['scip_nodes']} | {scip_obj} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
