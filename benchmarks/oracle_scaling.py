"""Scaling benchmark of the co-design oracle: seconds to a relative gap of 1e-4 per instance and method.

Per instance and per method (``mccormick``, ``ggp``, ``scip``, ``auto``), one after the other in one
process: the seconds ``solve`` takes to close the gap (``--rel-gap``, default 1e-4), or the gap it
reaches within ``--time-limit`` (default 600 s). Rows are appended to ``OUT.csv`` as they finish
(atomically: temp file + rename), so an interrupted run resumes where it stopped (rows already in
the file are skipped); ``OUT.md`` (table) is rewritten after every row and ``OUT.png`` (log-log seconds
vs N, one line per method and target gap, the relative gap written next to runs that did not close, the
fitted growth exponent in the legend) at the end. Each row also records the process (CPU) time of the
solve, the peak RSS of the process so far, and ``cost_check``: the incumbent's cost re-computed here by an
exact policy evaluation independent of the oracle (``d = (1 - alpha) (I - alpha P_pi^T)^{-1} D0``, a dense
linear solve), minus the reported cost. Several ``--rel-gap`` values can share one CSV (the key includes it).

Instances: ``--instances random``: ``random_instance(N, 3, 3, seed, tightness=0.5, norm="next_state")``
for ``N`` in ``--sizes`` (default 2..15); ``--instances ladder``: the factory rungs
``sddc_gym.factory.rung_instance(n)`` for ``n`` in ``sddc_gym.factory.RUNGS``.

Usage: ``python benchmarks/oracle_scaling.py [--instances random|ladder] [--sizes 2,3,4] [--methods scip,auto]
[--time-limit 600] [--seed 0] [--out results/oracle_scaling]``
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sddc_gym.codesign import random_instance, solve

METHODS = ("mccormick", "ggp", "scip", "auto")
FIELDS = (
    "instances",
    "name",
    "N",
    "M",
    "L",
    "norm",
    "seed",
    "method",
    "method_used",
    "status",
    "seconds",
    "nodes",
    "cost",
    "lower_bound",
    "rel_gap",
    "target_gap",
    "time_limit",
    "cpu_seconds",
    "peak_rss_mb",
    "cost_check",
)


def instances(kind: str, sizes: Sequence[int] | None, seed: int) -> Iterator[tuple[str, int, Any]]:
    """The benchmark's instances as ``(name, N, instance)``, built lazily.

    :param kind: ``"random"`` or ``"ladder"``.
    :param sizes: state counts (random) or rungs (ladder); ``None``: the defaults.
    :param seed: seed of the random instances.
    """
    if kind == "random":
        for n in sizes or range(2, 16):
            yield f"random N={n} seed={seed}", n, random_instance(n, 3, 3, seed, tightness=0.5, norm="next_state")
    else:
        from sddc_gym.factory import RUNGS, rung_instance  # another package; only this branch needs it

        for n in sizes or RUNGS:
            yield f"factory rung {n}", n, rung_instance(n)


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temp file in the same folder and a rename."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_rows(path: Path) -> list[dict[str, str]]:
    """Rows already in the CSV (empty if none)."""
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    """The whole CSV, atomically."""
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS)
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in FIELDS})
    _write_atomic(path, buf.getvalue())


def exact_cost(inst: Any, pi: Any, u: Any) -> float:
    """``J(pi, u)`` by a dense linear solve of the occupation measure, independent of the oracle's evaluation.

    :param inst: the instance.
    :param pi: forklift policy ``(N, M)``.
    :param u: power policy ``(N, L)``.
    """
    import numpy as np

    P_pi = np.einsum("sa,ast->st", pi, inst.P)
    d = (1.0 - inst.alpha) * np.linalg.solve(np.eye(inst.n_states) - inst.alpha * P_pi.T, inst.mdp.initial)
    return float(d @ ((pi * inst.mdp.cost).sum(axis=1) + inst.weight * (u @ inst.channel.power_cost)))


def run_one(kind: str, name: str, n: int, inst: Any, method: str, seed: int, rel_gap: float, time_limit: float) -> dict[str, Any]:
    """One ``solve`` run; returns its row."""
    import resource
    import time

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy "solution may be inaccurate" inside GGP nodes
        cpu = time.process_time()
        res = solve(inst, method=method, rel_gap=rel_gap, time_limit=time_limit)
        cpu = time.process_time() - cpu
    check = "" if res.cost is None else f"{exact_cost(inst, res.forklift_policy, res.power_policy) - res.cost:.2e}"
    gap = (res.gap / abs(res.cost)) if res.cost not in (None, 0.0) and res.gap is not None else float("nan")
    return {
        "instances": kind,
        "name": name,
        "N": n,
        "M": inst.n_actions,
        "L": inst.n_levels,
        "norm": inst.norm,
        "seed": seed,
        "method": method,
        "method_used": res.method,
        "status": res.status,
        "seconds": f"{res.seconds:.3f}",
        "nodes": res.nodes,
        "cost": "" if res.cost is None else repr(res.cost),
        "lower_bound": "" if res.lower_bound is None else repr(res.lower_bound),
        "rel_gap": f"{gap:.3g}",
        "target_gap": rel_gap,
        "time_limit": time_limit,
        "cpu_seconds": f"{cpu:.3f}",
        "peak_rss_mb": f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f}",
        "cost_check": check,
    }


def _series(rows: list[dict[str, str]], methods: Sequence[str]) -> list[tuple[str, str]]:
    """The ``(method, target gap)`` pairs present in ``rows``, methods in the given order, gaps descending."""
    gaps = sorted({r["target_gap"] for r in rows}, key=float, reverse=True)
    return [(m, g) for m in methods for g in gaps if any(r["method"] == m and r["target_gap"] == g for r in rows)]


def _label(method: str, gap: str, several: bool) -> str:
    return f"{method} {float(gap):.0e}" if several else method


def markdown(rows: list[dict[str, str]], methods: Sequence[str]) -> str:
    """One line per instance, one column per method (and target gap, when several): seconds (CPU seconds,
    nodes), or ``gap G after S s`` when not closed."""
    names: dict[str, str] = {}
    cells: dict[tuple[str, str, str], str] = {}
    for r in rows:
        names.setdefault(r["name"], r["N"])
        used = f" ({r['method_used']})" if r["method"] == "auto" else ""
        cpu = f", cpu {float(r['cpu_seconds']):.1f} s" if r.get("cpu_seconds") else ""
        extra = f" ({r['nodes']} nodes{cpu})"
        if r["status"] == "optimal":
            cells[r["name"], r["method"], r["target_gap"]] = f"{float(r['seconds']):.2f} s{used}{extra}"
        elif r["status"] == "infeasible":
            cells[r["name"], r["method"], r["target_gap"]] = "infeasible"
        else:
            cells[r["name"], r["method"], r["target_gap"]] = f"gap {float(r['rel_gap']):.1e} after {float(r['seconds']):.0f} s{used}{extra}"
    series = _series(rows, methods)
    several = len({g for _, g in series}) > 1
    heads = [_label(m, g, several) for m, g in series]
    lines = ["| instance | N | " + " | ".join(heads) + " |", "|---|---|" + "---|" * len(heads)]
    for name, n in names.items():
        lines.append(f"| {name} | {n} | " + " | ".join(cells.get((name, m, g), "-") for m, g in series) + " |")
    fits = [
        f"{_label(m, g, several)}: {e:.2f} (CPU {growth_exponent(rows, m, g, 'cpu_seconds') or float('nan'):.2f})"
        for m, g in series
        if (e := growth_exponent(rows, m, g)) is not None
    ]
    if fits:
        lines.append("")
        lines.append(
            "Fitted growth exponent b of seconds ~ a N^b (least squares in log-log over the closed runs; wall, and CPU in brackets): "
            + "; ".join(fits)
            + "."
        )
    return "\n".join(lines) + "\n"


def growth_exponent(rows: list[dict[str, str]], method: str, gap: str, key: str = "seconds") -> float | None:
    """Slope of log(seconds) against log(N) over the runs of ``method`` at ``gap`` that closed (``None``: fewer than 2 sizes).

    :param rows: the CSV rows.
    :param method: the method.
    :param gap: the target gap, as written in the CSV.
    :param key: the column of the time: ``"seconds"`` (wall) or ``"cpu_seconds"``.
    """
    import numpy as np

    rs = [r for r in rows if r["method"] == method and r["target_gap"] == gap and r["status"] == "optimal" and r.get(key)]
    ns = np.array([float(r["N"]) for r in rs])
    if np.unique(ns).size < 2:
        return None
    ts = np.array([max(float(r[key]), 1e-3) for r in rs])
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def plot(rows: list[dict[str, str]], methods: Sequence[str], path: Path) -> None:
    """Log-log seconds vs N per method; runs that did not close are hollow and annotated with their gap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(7, 4.5))
    series = _series(rows, methods)
    several = len({g for _, g in series}) > 1
    for i, (m, g) in enumerate(series):
        rs = sorted(
            (r for r in rows if r["method"] == m and r["target_gap"] == g and r["status"] != "infeasible"), key=lambda r: int(r["N"])
        )
        if not rs:
            continue
        xs, ys = [int(r["N"]) for r in rs], [max(float(r["seconds"]), 1e-3) for r in rs]
        e = growth_exponent(rows, m, g)
        label = _label(m, g, several) + (f" (N^{e:.1f} fit)" if e is not None else "")
        (line,) = ax.plot(xs, ys, marker="o", label=label, linestyle="-" if i % 2 == 0 or not several else "--")
        for x, y, r in zip(xs, ys, rs):
            if r["status"] != "optimal":
                ax.plot([x], [y], marker="o", mfc="white", color=line.get_color())
                # one label row per method, so runs of two methods stopped at the same limit stay readable
                ax.annotate(
                    f"gap {float(r['rel_gap']):.0e}", (x, y), textcoords="offset points", xytext=(2, -8 - 10 * i), fontsize=7, rotation=-30
                )
    ax.set_xscale("log")
    ax.set_yscale("log")
    sizes = sorted({int(r["N"]) for r in rows})
    ax.set_xticks(sizes, [str(n) for n in sizes])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.set_xlabel("states N")
    gaps = ", ".join(f"{float(g):.0e}" for g in sorted({g for _, g in series}, key=float, reverse=True))
    ax.set_ylabel(f"seconds to rel. gap {gaps} (hollow: limit, gap shown)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".png")
    os.close(fd)
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", choices=("random", "ladder"), default="random")
    ap.add_argument("--sizes", default=None, help="comma-separated N (random) or rungs (ladder); default: all")
    ap.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated subset of {METHODS}")
    ap.add_argument("--time-limit", type=float, default=600.0, help="seconds per run (default 600)")
    ap.add_argument("--rel-gap", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random instances")
    ap.add_argument("--out", type=Path, default=Path("results/oracle_scaling"), help="output stem: OUT.csv, OUT.md, OUT.png")
    args = ap.parse_args(argv)
    try:
        args.sizes = None if args.sizes is None else [int(x) for x in args.sizes.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--sizes: must be comma-separated integers, got {args.sizes!r}")
    args.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in args.methods if m not in METHODS]
    if bad or not args.methods:
        ap.error(f"--methods: must be a comma-separated subset of {METHODS}, got {bad or args.methods}")
    if not (math.isfinite(args.time_limit) and args.time_limit >= 0):
        ap.error(f"--time-limit: must be a finite number >= 0, got {args.time_limit}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (resumable); returns the exit code."""
    args = _parse(argv)
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    csv_path, md_path, png_path = out.with_suffix(".csv"), out.with_suffix(".md"), out.with_suffix(".png")
    rows = read_rows(csv_path)
    done = {(r["instances"], r["name"], r["method"], float(r["time_limit"]), float(r["target_gap"])) for r in rows}
    for name, n, inst in instances(args.instances, args.sizes, args.seed):
        for m in args.methods:
            if (args.instances, name, m, args.time_limit, args.rel_gap) in done:
                continue
            row = run_one(args.instances, name, n, inst, m, args.seed, args.rel_gap, args.time_limit)
            rows.append({k: str(v) for k, v in row.items()})
            write_rows(csv_path, rows)
            _write_atomic(md_path, markdown(rows, args.methods))
            print(
                f"{name:24s} {m:10s} {row['method_used']:10s} {row['status']:8s} {row['seconds']:>9s} s  gap {row['rel_gap']}", flush=True
            )
    _write_atomic(md_path, markdown(rows, args.methods))
    plot(rows, args.methods, png_path)
    print(markdown(rows, args.methods))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
