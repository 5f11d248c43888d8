"""McCormick B&B before/after: a baseline copy of ``sddc_gym/codesign`` and this checkout's, side by side in one process.

Both packages solve the same random dense instances (``random_instance(N, 3, 3, seed, tightness=0.5,
norm="next_state")``, ``rel_gap=1e-4``), alternating per instance so that load on a shared machine hits
both alike. The baseline is loaded as ``sddc_gym.codesign_baseline`` (its relative imports resolve to this
checkout's ``sddc_gym`` for everything outside ``codesign``)::

    git archive <rev> sddc_gym/codesign | tar -x -C /tmp/base
    python benchmarks/mccormick_speed.py --baseline /tmp/base/sddc_gym/codesign --sizes 4 6 --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType

import sddc_gym.codesign as current


def load_baseline(path: Path) -> ModuleType:
    """Import the package at ``path`` as ``sddc_gym.codesign_baseline``.

    :param path: a ``codesign`` package directory.
    """
    name = "sddc_gym.codesign_baseline"
    spec = importlib.util.spec_from_file_location(name, path / "__init__.py", submodule_search_locations=[str(path)])
    if spec is None or spec.loader is None:
        raise ValueError(f"--baseline: no package at {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def run(pkg: ModuleType, n: int, seed: int, time_limit: float, max_nodes: int | None = None) -> tuple[float, int, float, str]:
    """``(seconds, nodes, relative gap, status)`` of one solve.

    :param pkg: a codesign package.
    :param n: forklift states.
    :param seed: instance seed.
    :param time_limit: seconds.
    :param max_nodes: node limit (None: the solver's default); unlike the time limit, the same on any load.
    """
    inst = pkg.random_instance(n, 3, 3, seed, tightness=0.5, norm="next_state")
    kw = {} if max_nodes is None else {"max_nodes": max_nodes}
    t = time.perf_counter()
    r = pkg.solve(inst, rel_gap=1e-4, time_limit=time_limit, **kw)
    return time.perf_counter() - t, r.nodes, r.gap / max(abs(r.cost), 1e-12), r.status


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="a baseline sddc_gym/codesign directory")
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 6])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--time-limit", type=float, default=120.0)
    ap.add_argument("--max-nodes", type=int, default=None, help="node limit per solve (default: the solver's)")
    args = ap.parse_args(argv)
    base = load_baseline(args.baseline)
    print("| N | seed | before: s, nodes, rel gap | after: s, nodes, rel gap |")
    print("|---|---|---|---|")
    for n in args.sizes:
        for seed in args.seeds:
            b = run(base, n, seed, args.time_limit, args.max_nodes)
            a = run(current, n, seed, args.time_limit, args.max_nodes)
            cells = [f"{t:.1f} s, {k}, {g:.1e}" + ("" if st == "optimal" else f" ({st})") for t, k, g, st in (b, a)]
            print(f"| {n} | {seed} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
