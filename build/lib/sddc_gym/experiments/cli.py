"""Run the paper reproduction: the selected items, their CSVs and figures, and the report(s); the command line."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from ..cli_support import OneLineParser, nonnegative_int, positive_int
from ..simulation import INTEGRATORS, check_backend
from . import item1_tracking, item2_mati, item2b_disturbance, item3_bounds, item4_codesign, item5_fading
from .common import Item, Section, Tables
from .report import render_report
from .settings import Settings, full_settings, quick_settings

#: The items in report order (item 5 reuses item 4's T sweep when both run).
ITEMS: tuple[Item, ...] = tuple(
    m.ITEM for m in (item1_tracking, item2_mati, item2b_disturbance, item3_bounds, item4_codesign, item5_fading)
)
ITEM_KEYS: tuple[str, ...] = tuple(item.key for item in ITEMS)

DESCRIPTION = """Reproduce the paper's Section VI ("Simulation Results") and write a report.

Items (numbering of the issue):

1. almost-sure safety (Fig. 3a): max/min over 1000 Monte Carlo paths of each tracking-error
   component, T = 0.05, Pr(stay | s1) = 0.6, Pr(stay | s2) = 0.4, high power;
2. sufficient vs empirical ("necessary") MATI (Fig. 3b) for Pr(stay | s1) in 0.2 .. 1.0;
   2b. bounded disturbance (Theorems 3.3 / 3.4);
3. branch-and-bound convergence (Fig. 4);
4. optimal policies against T (Fig. 5), both norm modes;
5. co-design against separation (Fig. 6), both norm modes.

Every certificate and oracle instance uses the certificate profile "paper" (the paper's constants).
Every item writes its PNG figure(s) and the CSV data behind them into --out, and the report
paper-reproduction.md (figures by relative path) next to them. --docs PATH also writes the report
to PATH with the figures copied to PATH/../figures/paper/. --quick runs every item at reduced sizes
(the test suite runs it).
"""


def run_item(item: Item, settings: Settings, out: Path, progress: bool, shared: Tables) -> Section:
    """Compute one item, write its CSVs and figures into ``out``, judge its claims.

    :param item: the item.
    :param settings: sizes and grids.
    :param out: output folder.
    :param progress: progress bars.
    :param shared: tables shared between items.
    """
    t0 = time.perf_counter()
    tables = item.data(settings, progress, shared)
    for name, csv in item.csvs.items():
        tables[name].to_csv(out / csv, index=False, float_format="%.10g")
    sec = Section(
        item.title,
        body=item.body(tables, settings),
        claims=item.claims(tables, settings),
        figures=item.plot(tables, settings, out),
        csvs=list(item.csvs.values()),
    )
    sec.seconds = time.perf_counter() - t0
    return sec


def run(settings: Settings, out: Path, docs: Path | None, progress: bool, items: Sequence[str], command: str) -> Path:
    """Run the selected items, write figures, CSVs and the report(s).

    :param settings: sizes and grids.
    :param out: output folder (created).
    :param docs: also write the report here (figures copied to ``docs.parent / figures/paper``), or ``None``.
    :param progress: progress bars.
    :param items: subset of :data:`ITEM_KEYS`.
    :param command: the command line, for the report.
    :return: path of the report in ``out``.
    """
    out.mkdir(parents=True, exist_ok=True)
    backend = check_backend(settings.backend)  # before any item runs
    t0 = time.perf_counter()
    shared: Tables = {}
    sections = [run_item(item, settings, out, progress, shared) for item in ITEMS if item.key in items]
    wall = time.perf_counter() - t0
    report = out / "paper-reproduction.md"
    report.write_text(render_report(sections, settings, "", wall, command, backend))
    if docs is not None:
        fig_dir = docs.parent / "figures" / "paper"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for s in sections:
            for name in s.figures:
                shutil.copyfile(out / name, fig_dir / name)
        docs.write_text(render_report(sections, settings, "figures/paper/", wall, command, backend))
    return report


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m sddc_gym.experiments.paper``."""
    p = OneLineParser(
        prog="python -m sddc_gym.experiments.paper", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--quick", action="store_true", help="reduced sizes (the test suite's run; not the documented one)")
    p.add_argument(
        "--out", type=Path, default=Path("results/paper"), help="output folder for PNG, CSV and the report (default results/paper/)"
    )
    p.add_argument(
        "--docs",
        type=Path,
        nargs="?",
        const=Path("docs/paper-reproduction.md"),
        default=None,
        help="also write the report to this markdown file (default docs/paper-reproduction.md) and copy the "
        "figures to figures/paper/ next to it",
    )
    p.add_argument("--items", default=",".join(ITEM_KEYS), help=f"comma-separated subset of {','.join(ITEM_KEYS)} (default all)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of every Monte Carlo run (default 0)")
    p.add_argument("--paths", type=positive_int, default=None, help="override the number of Monte Carlo paths")
    p.add_argument(
        "--backend",
        choices=INTEGRATORS,
        default="compiled",
        help="arm integrator of the Monte Carlo paths (all run through the native vector env): the compiled "
        "numba kernel (default) or the numpy closed forms (the test oracle; slower, same paths to round-off)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (see ``--help``).

    :param argv: arguments (default ``sys.argv[1:]``).
    :return: exit status (0 ok, 2 bad arguments).
    """
    p = parser()
    args = p.parse_args(argv)
    items = tuple(i.strip() for i in args.items.split(",") if i.strip())
    bad = [i for i in items if i not in ITEM_KEYS]
    if bad or not items:
        p.error(f"--items: unknown item(s) {bad}; choose from {','.join(ITEM_KEYS)}")
    settings = replace(quick_settings() if args.quick else full_settings(), seed=args.seed, backend=args.backend)
    if args.paths is not None:
        settings = replace(settings, n_paths=args.paths)
    command = "python -m sddc_gym.experiments.paper " + " ".join(argv if argv is not None else sys.argv[1:])
    try:
        report = run(settings, args.out, args.docs, not args.no_progress, items, command.strip())
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"report written to {report}" + (f" and {args.docs}" if args.docs else ""))
    return 0
