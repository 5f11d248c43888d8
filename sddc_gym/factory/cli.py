"""``python -m sddc_gym.factory``: regenerate the rung instances, draw the floors, print the rung table.

* ``generate [--version V ...] [--out DIR] [--check]``: write ``N{n}.json`` for every rung of every ladder
  version (default: the package data folder ``sddc_gym/data/factory``, version ``V > 0`` in its ``v{V}``
  sub-folder); ``--check`` writes nothing and exits 1 if a file differs.
* ``plot [--out DIR]``: draw ``factory_N{n}.png`` for every rung (default ``docs/figures``).
* ``table [--version V] [--solve SECONDS]``: the docs/factory.md table (markdown); ``--solve`` also runs the
  oracle (``sddc_gym.codesign.solve``, default method) with that time limit per rung.

Bad arguments exit 2 with one line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..files import atomic_write_text, ensure_folder
from .floor import FactoryFloor
from .instance import calibrate, factory_instance
from .rungs import LADDER_PROFILES, RUNGS, VERSIONS, rung_file, rung_floor, rung_path


def instance_document(floor: FactoryFloor, version: int = 0) -> dict[str, Any]:
    """The JSON object shipped for a floor: the instance file (docs/model.md, section 7) plus ``name`` and ``description``.

    :param floor: the floor.
    :param version: the ladder version (its certificate profile: :data:`~.rungs.LADDER_PROFILES`).
    """
    inst = factory_instance(floor, LADDER_PROFILES[version])
    desc = (
        f"factory floor {floor.width}x{floor.height}, K={floor.n_forklifts} forklift(s) on routes of {list(floor.route_lengths)} cells, "
        f"AP {list(floor.ap)}, arm {list(floor.arm)}; "
        + (f"ladder v{version} (profile {inst.profile}); " if version else "")  # v0's files predate versions: unchanged
        + "regenerate with `python -m sddc_gym.factory generate` (docs/factory.md)"
    )
    return {"name": floor.name, "description": desc, **inst.to_dict()}


def dump_document(doc: dict[str, Any]) -> str:
    """One top-level key per line (readable diffs, compact arrays).

    :param doc: a JSON object.
    """
    return "{\n" + ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in doc.items()) + "\n}\n"


def _generate(out: Path | None, check: bool, versions: Sequence[int] = VERSIONS) -> int:
    stale = []
    for v, n in ((v, n) for v in versions for n in RUNGS):
        path = rung_path(n, v) if out is None else out / rung_file(n, v)
        text = dump_document(instance_document(rung_floor(n), v))
        if check:
            if not path.is_file() or path.read_text() != text:
                stale.append(str(path))
            continue
        ensure_folder(path.parent)
        atomic_write_text(path, text)
        print(f"wrote {path}")
    if stale:
        print(f"stale: {', '.join(stale)} (run `python -m sddc_gym.factory generate`)")
        return 1
    return 0


def _plot(out: Path) -> int:
    from .plot import draw_floor

    for n in RUNGS:
        floor = rung_floor(n)
        inst = factory_instance(floor)
        title = f"{floor.name}: N={inst.n_states}, K={floor.n_forklifts}, M={inst.n_actions}, L={inst.n_levels}, T={inst.T:g} s"
        path = out / f"factory_N{n}.png"
        draw_floor(floor, title, path)
        print(f"wrote {path}")
    return 0


def _table(solve_seconds: float | None, version: int = 0) -> int:
    cols = "| N | K | M | L | T (s) | threshold | least kappa | kappa of unconstrained optimum | V_mdp + lambda min c_p |"
    if solve_seconds is not None:
        cols += f" oracle J (solve, {solve_seconds:g} s) |"
    print(cols)
    print("|" + "---|" * (cols.count("|") - 1))
    for n in RUNGS:
        floor = rung_floor(n)
        inst = factory_instance(floor, LADDER_PROFILES[version])
        cal = calibrate(inst)
        row = (
            f"| {n} | {floor.n_forklifts} | {inst.n_actions} | {inst.n_levels} | {inst.T:g} | {cal.threshold:.4f} | "
            f"{cal.least_kappa:.4f} | {cal.free_kappa:.4f} | {cal.cheap_bound:.4f} |"
        )
        if solve_seconds is not None:
            from ..codesign import solve

            t0 = time.perf_counter()
            res = solve(inst, time_limit=solve_seconds)
            took = time.perf_counter() - t0
            if res.status == "optimal":
                row += f" {res.cost:.6f} ({took:.1f} s) |"
            else:
                row += f" open after {took:.0f} s: {res.lower_bound:.4f} <= J <= {res.cost:.4f} |"
        print(row, flush=True)
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sddc_gym.factory", description="Factory-floor co-design rungs (docs/factory.md).")
    sub = ap.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="write the rung instance JSON files")
    g.add_argument("--out", type=Path, default=None, help="folder (default: the package data folder)")
    g.add_argument("--check", action="store_true", help="write nothing; exit 1 if a shipped file differs")
    g.add_argument("--version", type=int, nargs="+", choices=VERSIONS, default=list(VERSIONS), help="ladder versions (default: all)")
    p = sub.add_parser("plot", help="draw the floor plans")
    p.add_argument("--out", type=Path, default=Path("docs/figures"), help="folder (default docs/figures)")
    t = sub.add_parser("table", help="print the rung table (markdown)")
    t.add_argument("--solve", type=float, default=None, metavar="SECONDS", help="also solve each rung with this time limit")
    t.add_argument("--version", type=int, choices=VERSIONS, default=0, help="ladder version (default 0)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code.

    :param argv: arguments (default ``sys.argv[1:]``).
    """
    args = _parser().parse_args(argv)
    try:
        if args.command == "generate":
            if args.out is not None and args.check and not args.out.is_dir():
                raise ValueError(f"--out: {args.out} is not a folder (--check compares files already there)")
            if args.out is not None and not args.check:
                ensure_folder(args.out)  # missing parents are created, as train.py and evaluate.py do
            return _generate(args.out, args.check, args.version)
        if args.command == "plot":
            ensure_folder(args.out)
            return _plot(args.out)
        if args.solve is not None and not (args.solve > 0 and args.solve < float("inf")):
            raise ValueError(f"--solve: must be a finite number of seconds > 0, got {args.solve}")
        return _table(args.solve, args.version)
    except ValueError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
