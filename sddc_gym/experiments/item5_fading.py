"""Item 5: co-design against separation (Fig. 6) over T and over the fading theta(s2, pH), both norm modes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..channel import paper_channel
from .common import Claim, Column, Item, Tables, fmt, md_table, monotone, numeric, oracle_instance, save_figure
from .montecarlo import bar
from .oracle import shared_T_sweep, solve_point, with_fading
from .settings import NORMS, Settings

#: The two sweeps of Fig. 6: ``(table, x column, name in the claims)``.
SWEEPS = (("T_sweep", "T", "T"), ("fading", "theta_s2_pH", "fading"))


def data(settings: Settings, progress: bool, shared: Tables) -> Tables:
    """The T sweep (from item 4 if it ran) and the fading sweep at ``theta_T[norm]``.

    :param settings: grids.
    :param progress: show a progress bar.
    :param shared: may hold item 4's ``T_sweep``.
    :return: ``fading`` (per norm and theta) and ``T_sweep``.
    """
    T_rows = shared_T_sweep(settings, progress, shared, "item 5: T sweep (Fig. 6a)")
    rows = []
    with bar(len(NORMS) * len(settings.theta_grid), "item 5: fading sweep (Fig. 6b)", progress) as pb:
        for norm in NORMS:
            for th in settings.theta_grid:
                r = solve_point(with_fading(oracle_instance(settings.theta_T[norm], norm), th), settings)
                r["theta_s2_pH"] = th
                rows.append(r)
                pb.update()
    return {"fading": pd.DataFrame(rows), "T_sweep": T_rows}


def plot(tables: Tables, settings: Settings, out: Path) -> list[str]:
    """Fig. 6: optimal cost of co-design, separation and sequential over T (top) and theta (bottom), per norm.

    :param tables: from :func:`data`.
    :param settings: ``theta_T`` (titles).
    :param out: output folder.
    """
    fig, axes = plt.subplots(2, len(NORMS), figsize=(11, 7.5))
    for j, norm in enumerate(NORMS):
        for i, (table, xkey, _) in enumerate(SWEEPS):
            ax = axes[i, j]
            d = tables[table][tables[table]["norm"] == norm].sort_values(xkey)
            for key, label, style in (
                ("cost", "co-design", "r*--"),
                ("sep_cost", "separation (worst case)", "bs--"),
                ("seq_cost", "sequential", "g^:"),
            ):
                ax.plot(d[xkey], numeric(d, key), style, ms=5, label=label)
            ax.set_xlabel("T [s]" if i == 0 else "theta(s2, pH)")
            ax.set_ylabel("optimal cost J")
            where = f"theta(s2,pH) = {paper_channel().outage[1, -1]:g}" if i == 0 else f"T = {settings.theta_T[norm]:g}"
            ax.set_title(f"Fig. 6{'ab'[i]}: norm = {norm}, {where}", fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    return [save_figure(fig, out, "fig6_codesign_vs_separation.png", settings.quick)]


def _first(d: pd.DataFrame, key: str) -> float:
    """First non-missing value of column ``key`` (NaN if none).

    :param d: a sweep table.
    :param key: column name.
    """
    v = numeric(d, key)
    v = v[np.isfinite(v)]
    return float(v[0]) if v.size else float("nan")


def compare(d: pd.DataFrame, xkey: str) -> dict[str, Any]:
    """Co-design against separation and sequential along one sweep of one norm.

    :param d: the sweep rows of one norm, sorted by ``xkey``.
    :param xkey: the swept column.
    """
    co, sp, sq = numeric(d, "cost"), numeric(d, "sep_cost"), numeric(d, "seq_cost")
    x = d[xkey].to_numpy(dtype=float)
    both, both_seq = np.isfinite(co) & np.isfinite(sp), np.isfinite(co) & np.isfinite(sq)
    gap = sp[both] - co[both]
    sep_inf, co_inf = x[~np.isfinite(sp)], x[~np.isfinite(co)]
    return {
        "points": len(x),
        "both_feasible": int(both.sum()),
        "cheaper": bool(np.all(co[both] <= sp[both] + 1e-7)) and bool(np.all(co[both_seq] <= sq[both_seq] + 1e-7)),
        "gap": gap,
        "x_both": x[both],
        "gap_min": gap.min() if gap.size else None,
        "gap_max": gap.max() if gap.size else None,
        "grows": monotone(gap.tolist(), increasing=True, tol=1e-6),
        "sep_infeasible_from": sep_inf.min() if sep_inf.size else None,
        "co_infeasible_from": co_inf.min() if co_inf.size else None,
    }


def comparisons(tables: Tables) -> list[dict[str, Any]]:
    """:func:`compare` for every norm and sweep, labelled (the summary table of the section).

    :param tables: from :func:`data`.
    """
    out = []
    for norm in NORMS:
        for table, xkey, what in SWEEPS:
            d = tables[table][tables[table]["norm"] == norm].sort_values(xkey)
            out.append({"norm": norm, "sweep": what, "xkey": xkey, "rows": d, **compare(d, xkey)})
    return out


def claims(tables: Tables, settings: Settings) -> list[Claim]:
    """Claims 5 per norm and sweep: co-design is cheaper, the gap grows; over T, separation turns infeasible first.

    :param tables: from :func:`data`.
    :param settings: unused (protocol of :class:`~.common.Item`).
    """
    out = []
    for c in comparisons(tables):
        norm, what, gap = c["norm"], c["sweep"], c["gap"]
        out.append(
            (
                f"5 ({norm}, {what}). Co-design is always cheaper than separation (and sequential)",
                "holds" if c["cheaper"] else "does not hold",
                f"{c['both_feasible']} of {c['points']} points with both feasible; gap J_sep - J_co from {fmt(c['gap_min'], 3)} "
                f"to {fmt(c['gap_max'], 3)}.",
            )
        )
        out.append(
            (
                f"5 ({norm}, {what}). The gap grows with {'T' if what == 'T' else 'fading theta(s2, pH)'}",
                "holds" if c["grows"] else "does not hold",
                "gap = " + ", ".join(f"{fmt(g, 3)}" for g in gap) + f" at {c['xkey']} = " + ", ".join(fmt(v, 3) for v in c["x_both"]) + ".",
            )
        )
        if what == "T":
            s_from = np.inf if c["sep_infeasible_from"] is None else c["sep_infeasible_from"]
            c_from = np.inf if c["co_infeasible_from"] is None else c["co_infeasible_from"]
            d = c["rows"]
            out.append(
                (
                    f"5 ({norm}). Separation becomes infeasible at a smaller T than co-design",
                    "holds" if s_from < c_from else "does not hold",
                    f"separation infeasible from T = {fmt(s_from, 3)}, co-design from T = {fmt(c_from, 3)} on the grid; exact "
                    f"largest feasible T: separation {fmt(_first(d, 'sep_largest_feasible_T'), 4)}, sequential "
                    f"{fmt(_first(d, 'seq_largest_feasible_T'), 4)}, co-design {fmt(_first(d, 'largest_feasible_T'), 4)}.",
                )
            )
    return out


def body(tables: Tables, settings: Settings) -> str:
    """Setup, figure, the comparison summary and the fading table.

    :param tables: from :func:`data`.
    :param settings: grids.
    """
    cols: list[Column] = [
        "norm",
        ("sweep", "sweep"),
        ("points", "points"),
        ("both_feasible", "both feasible"),
        ("cheaper", "co-design cheaper"),
        ("gap_min", "min gap"),
        ("gap_max", "max gap"),
        ("grows", "gap non-decreasing"),
        ("sep_infeasible_from", "separation infeasible from"),
        ("co_infeasible_from", "co-design infeasible from"),
    ]
    th_cols: list[Column] = [
        "norm",
        ("theta_s2_pH", "theta(s2,pH)"),
        "T",
        ("status", "co-design"),
        ("cost", "J co-design"),
        ("sep_status", "separation"),
        ("sep_cost", "J separation"),
        ("seq_status", "sequential"),
        ("seq_cost", "J sequential"),
    ]
    return (
        "Optimal cost of co-design, separation (forklift alone, then the worst-case radio LP, docs/model.md 6) and sequential "
        "(radio best response to the separated forklift) over the T sweep of item 4 and over theta(s2, pH) in "
        f"{list(settings.theta_grid)} at T = {settings.theta_T['aggregated']:g} (aggregated) / {settings.theta_T['paper']:g} "
        "(paper); these T are chosen so that separation is still feasible for theta(s2, pH) up to 0.5. Missing markers are "
        "infeasible designs.\n\n{fig:fig6_codesign_vs_separation.png}\n\n"
        + md_table(comparisons(tables), cols, 4)
        + "\n\nFading sweep:\n\n"
        + md_table(tables["fading"], th_cols, 5)
    )


ITEM = Item.of_module(
    __name__,
    key="5",
    title="5. Co-design against separation (Fig. 6)",
    csvs={"fading": "fig6b_fading_sweep.csv", "T_sweep": "fig5_fig6a_T_sweep.csv"},
)
