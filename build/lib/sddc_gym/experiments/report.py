"""The markdown report of the paper reproduction (``paper-reproduction.md``): header, claims table, one section per item."""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Sequence
from pathlib import Path

from .common import Section, cell
from .settings import PROFILE, Settings

#: Project documents the sections link to as ``{doc:NAME}``.
DOCS = ("certificate.md",)


def git_commit() -> str:
    """Short commit of the working tree, or ``unknown`` (e.g. outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5, cwd=Path(__file__).resolve().parent
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def header(settings: Settings, wall: float, command: str, backend: str) -> list[str]:
    """The lines before the claims table: provenance, model and profile, how to reproduce.

    :param settings: the settings used.
    :param wall: total wall time (s).
    :param command: the command line that produced the report.
    :param backend: Monte Carlo backend used.
    """
    size = "QUICK settings - sizes reduced, not the documented run" if settings.quick else "full settings"
    return [
        "# Reproduction of the paper's simulation results (Section VI)",
        "",
        f"Produced by `{command}` ({size}). Wall time **{wall:.0f} s** ({wall / 60:.1f} min) on {os.cpu_count()} cores "
        f"({platform.processor() or platform.machine()}), commit `{git_commit()}`, Monte Carlo backend `{backend}`. CSV data "
        "behind every figure are written next to the figures in the `--out` folder (default `results/paper/`, not committed).",
        "",
        "Model: [docs/model.md](model.md), the project's own model document. Its section 8 lists where the paper "
        "contradicts itself; in particular (8.6) the Monte Carlo section and the co-design figures imply different certificate "
        "constants, so trends, not numbers, are reproduced. Verdicts below are computed by the script from the numbers in this file.",
        "",
        f"Certificate: every certificate value and oracle instance here uses the profile `{PROFILE}` (the paper's constants "
        "L1 = L2 = 5, gamma1 = w_bar = 1; norms `aggregated` and `paper`), not the project's default `proven` profile: this "
        "file reproduces the paper, it does not certify the arm.",
        "",
        "Reproduce: `python -m sddc_gym.experiments.paper --out results/paper/ --docs` (this file and `docs/figures/paper/*.png`); "
        "`--quick` runs every item at reduced sizes (the test suite, `tests/test_experiments.py`); `--items 1,2,2b` selects items; "
        "`--help` lists the options.",
        "",
    ]


def link_doc(name: str, in_docs: bool) -> str:
    """A reference to ``docs/NAME``: a relative link inside ``docs/``, plain text elsewhere (the ``--out`` copy).

    :param name: file name in ``docs/``.
    :param in_docs: whether the report is written into ``docs/``.
    """
    return f"[docs/{name}]({name})" if in_docs else f"`docs/{name}`"


def render_section(s: Section, figure_prefix: str) -> list[str]:
    """One item: title, body with figures and document links resolved, its CSV files.

    :param s: the item.
    :param figure_prefix: relative path prefix of the figures (``""`` or ``"figures/paper/"``).
    """
    body = s.body
    for name in s.figures:
        body = body.replace("{fig:" + name + "}", f"![{name}]({figure_prefix}{name})")
    for name in DOCS:
        body = body.replace("{doc:" + name + "}", link_doc(name, bool(figure_prefix)))
    return [f"## {s.title}", "", body, "", "Data: " + ", ".join(f"`{c}`" for c in s.csvs) + ".", ""]


def render_report(sections: Sequence[Section], settings: Settings, figure_prefix: str, wall: float, command: str, backend: str) -> str:
    """The markdown report.

    :param sections: the items, in order.
    :param settings: the settings used.
    :param figure_prefix: relative path prefix of the figures (``""`` next to them, ``"figures/paper/"`` in ``docs/``).
    :param wall: total wall time (s).
    :param command: the command line that produced it.
    :param backend: Monte Carlo backend used.
    """
    lines = header(settings, wall, command, backend) + ["## Claims", "", "| claim | verdict | evidence |", "| --- | --- | --- |"]
    for s in sections:
        for claim, verdict, evidence in s.claims:
            lines.append(f"| {cell(claim)} | **{cell(verdict)}** | {cell(evidence)} |")
    lines += ["", "Wall time per item: " + ", ".join(f"{s.title.split(' ')[0]} {s.seconds:.0f} s" for s in sections) + ".", ""]
    for s in sections:
        lines += render_section(s, figure_prefix)
    return "\n".join(lines) + "\n"
