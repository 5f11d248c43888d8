"""Shared pieces of the paper reproduction: the item protocol, table formatting, figure saving, the paper's problem.

Every item module (``item1_tracking`` ... ``item5_fading``) exposes ``ITEM``, an :class:`Item` made of
four plain functions: ``data`` (runs the experiment, returns named DataFrames), ``plot`` (figures
from those tables), ``claims`` (verdicts from those tables) and ``body`` (markdown from those tables).
Only ``data`` computes; the other three are pure functions of the tables, so they can be rerun on
saved CSVs.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: the reproduction only writes PNG files
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..arm import ArmParameters, LoopConfig
from ..certificate import NormMode
from ..channel import SDDCChannel, paper_channel
from ..codesign import CodesignInstance, paper_instance
from ..forklift import FiniteMDP, paper_two_state, stay_policy
from ..simulation import PathBundle, simulate_paths
from .settings import HIGH_POWER, PROFILE, Settings

DPI = 110
#: Resolution of the ``--quick`` run's figures (the test suite's run; never published): a third of the pixels.
QUICK_DPI = 60
#: Named tables of one item (each is written as one CSV).
Tables = dict[str, pd.DataFrame]
#: ``(claim, verdict, evidence)``, one row of the report's claims table.
Claim = tuple[str, str, str]
#: A column of :func:`md_table`: ``(key, header)``, or a key of :data:`HEADERS` alone.
Column = str | tuple[str, str]


@dataclass(frozen=True)
class Item:
    """One paper item: how to compute it, draw it, judge it and describe it.

    :param key: CLI id (``--items``), e.g. ``"2b"``.
    :param title: section title.
    :param csvs: ``{table name: CSV file name}`` of the tables :attr:`data` returns (written in this order).
    :param data: ``(settings, progress, shared) -> tables``; ``shared`` carries tables between items (the T sweep of item 4 for item 5).
    :param plot: ``(tables, settings, out) -> PNG names`` written into ``out``.
    :param claims: ``(tables, settings) -> claims``.
    :param body: ``(tables, settings) -> markdown`` (figures as ``{fig:NAME}`` placeholders).
    """

    key: str
    title: str
    csvs: dict[str, str]
    data: Callable[[Settings, bool, Tables], Tables]
    plot: Callable[[Tables, Settings, Path], list[str]]
    claims: Callable[[Tables, Settings], list[Claim]]
    body: Callable[[Tables, Settings], str]

    @classmethod
    def of_module(cls, module: str, key: str, title: str, csvs: dict[str, str]) -> Item:
        """The item whose four functions are the module's own ``data``, ``plot``, ``claims`` and ``body``.

        Called at the end of an item module (``ITEM = Item.of_module(__name__, ...)``), so every item names
        its functions the same way and registers only what differs: key, title and CSV files.

        :param module: the item module's ``__name__`` (being imported: its functions are already defined).
        :param key: CLI id.
        :param title: section title.
        :param csvs: ``{table name: CSV file name}``.
        """
        m = sys.modules[module]
        return cls(key, title, csvs, data=m.data, plot=m.plot, claims=m.claims, body=m.body)


@dataclass
class Section:
    """One rendered item of the report.

    :param title: section title.
    :param body: markdown body (figures referenced as ``{fig:NAME}`` placeholders).
    :param claims: rows of the claims table.
    :param figures: PNG file names written into the output folder.
    :param csvs: CSV file names written into the output folder.
    :param seconds: wall time of the item.
    """

    title: str
    body: str = ""
    claims: list[Claim] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    csvs: list[str] = field(default_factory=list)
    seconds: float = 0.0


# --- formatting -----------------------------------------------------------------------------------


def fmt(v: Any, digits: int = 4) -> str:
    """Format a number for a markdown table (``-`` for None/NaN, ``inf`` kept).

    :param v: the value.
    :param digits: significant digits.
    """
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, str):
        return v
    v = float(v)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


def cell(text: str) -> str:
    """Escape a markdown table cell (pipes).

    :param text: cell text.
    """
    return str(text).replace("|", "\\|")


#: The header of each column several items' tables show (the oracle's result and the reference), written once:
#: a table names such a column by its key alone.
HEADERS: dict[str, str] = {
    "reference": "reference",
    "norm": "norm",
    "T": "T",
    "xi": "xi(T)",
    "status": "status",
    "cost": "J*",
    "kappa": "kappa",
    "stay_s1": "Pr(stay|s1)",
    "stay_s2": "Pr(stay|s2)",
    "pH_s1": "Pr(pH|s1)",
    "pH_s2": "Pr(pH|s2)",
}


def md_table(rows: pd.DataFrame | Sequence[dict[str, Any]], columns: Sequence[Column], digits: int = 4) -> str:
    """A markdown table.

    :param rows: a DataFrame or one dict per row (missing keys and NaN print as ``-``).
    :param columns: ``(key, header)`` pairs, or a key of :data:`HEADERS` alone (its shared header).
    :param digits: significant digits of numbers.
    """
    pairs = [(c, HEADERS[c]) if isinstance(c, str) else c for c in columns]
    records = rows.to_dict("records") if isinstance(rows, pd.DataFrame) else rows
    head = "| " + " | ".join(cell(h) for _, h in pairs) + " |"
    sep = "| " + " | ".join("---" for _ in pairs) + " |"
    lines = [head, sep]
    for r in records:
        lines.append("| " + " | ".join(cell(fmt(r.get(k), digits)) for k, _ in pairs) + " |")
    return "\n".join(lines)


def save_figure(fig: plt.Figure, out: Path, name: str, quick: bool = False) -> str:
    """Lay out a figure (``tight_layout``), save it into ``out`` and close it.

    :param fig: the figure.
    :param out: output folder.
    :param name: PNG file name.
    :param quick: the ``--quick`` run's figure (the test suite's, never published): no ``tight_layout`` (it draws
        the figure once more to measure its text, about a third of the drawing time) and :data:`QUICK_DPI`. The
        full run's figures are laid out and saved as before.
    :return: ``name``.
    """
    if not quick:
        fig.tight_layout()
    fig.savefig(out / name, dpi=QUICK_DPI if quick else DPI)
    plt.close(fig)
    return name


def monotone(values: Sequence[float], increasing: bool = True, tol: float = 1e-9) -> bool:
    """Whether ``values`` is non-decreasing (or non-increasing) up to ``tol``; ``False`` for fewer than 2 values.

    :param values: the sequence (None and NaN dropped).
    :param increasing: direction.
    :param tol: slack.
    """
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size < 2:
        return False
    d = np.diff(v)
    return bool(np.all(d >= -tol)) if increasing else bool(np.all(d <= tol))


def numeric(df: pd.DataFrame, key: str) -> np.ndarray:
    """Column ``key`` as floats (NaN where missing or not a number, all NaN if the column is absent).

    :param df: a table.
    :param key: column name.
    """
    if key not in df:
        return np.full(len(df), np.nan)
    return pd.to_numeric(df[key], errors="coerce").to_numpy(dtype=float)


# --- the paper's problem ----------------------------------------------------------------------------


def paper_problem() -> tuple[FiniteMDP, SDDCChannel]:
    """The paper's forklift MDP and channel."""
    return paper_two_state(), paper_channel()


def oracle_instance(T: float, norm: NormMode) -> CodesignInstance:
    """The paper's co-design instance under the ``paper`` profile (the reproduction never uses the project default).

    :param T: transmission interval.
    :param norm: ``"aggregated"`` or ``"paper"``.
    """
    return paper_instance(T=float(T), norm=norm, profile=PROFILE)


def kappa_args(stay: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(transitions, outage, pi, u)`` for :func:`sddc_gym.certificate.kappa` under ``stay`` and high power.

    :param stay: ``(Pr(stay | s1), Pr(stay | s2))``.
    """
    mdp, channel = paper_problem()
    return mdp.transitions, channel.outage, stay_policy(*stay), HIGH_POWER


def run_paths(
    settings: Settings, stay: tuple[float, float], T: float, params: ArmParameters = ArmParameters(), disturbance: float = 0.0
) -> PathBundle:
    """One Monte Carlo run of the paper's loop under ``stay`` and high power everywhere.

    :param settings: sizes, seed, backend.
    :param stay: ``(Pr(stay | s1), Pr(stay | s2))``.
    :param T: transmission interval.
    :param params: arm parameters (reference).
    :param disturbance: ``M_w``.
    """
    mdp, channel = paper_problem()
    loop = LoopConfig(T=T, disturbance=disturbance)
    return simulate_paths(
        mdp,
        channel,
        stay_policy(*stay),
        HIGH_POWER,
        settings.n_paths,
        settings.seconds,
        loop,
        params,
        seed=settings.seed,
        backend=settings.backend,
    )
