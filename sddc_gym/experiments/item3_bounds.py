"""Item 3: branch-and-bound convergence (Fig. 4): lower and upper bounds against iteration, both norms, every method."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..codesign import METHODS, solve
from .common import Claim, Column, Item, Tables, fmt, md_table, monotone, oracle_instance, save_figure
from .montecarlo import bar
from .settings import NORMS, PROFILE, Settings


def data(settings: Settings, progress: bool, shared: Tables) -> Tables:
    """Solve ``oracle_instance(bnb_T, norm)`` with every method and keep the per-iteration bounds.

    :param settings: ``bnb_T``, gap, time limits.
    :param progress: show a progress bar.
    :param shared: unused (protocol of :class:`~.common.Item`).
    :return: ``bounds`` (per norm, method, iteration) and ``summary`` (per norm and method).
    """
    rows, hist = [], []
    with bar(len(NORMS) * len(METHODS), "item 3: branch and bound (Fig. 4)", progress) as pb:
        for norm in NORMS:
            for m in METHODS:
                limit = settings.ggp_time_limit if m == "ggp" else settings.time_limit
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # cvxpy "solution may be inaccurate" inside the GGP nodes
                    res = solve(oracle_instance(settings.bnb_T, norm), method=m, rel_gap=settings.rel_gap, time_limit=limit)
                lb, ub = res.history.get("lower_bound", []), res.history.get("upper_bound", [])
                hist += [
                    {"norm": norm, "method": m, "iteration": i, "lower_bound": a, "upper_bound": b} for i, (a, b) in enumerate(zip(lb, ub))
                ]
                lb_arr, ub_arr = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
                fin = np.isfinite(ub_arr)
                rows.append(
                    {
                        "norm": norm,
                        "method": m,
                        "status": res.status,
                        "cost": res.cost,
                        "lower_bound": res.lower_bound,
                        "gap": res.gap,
                        "iterations": len(lb),
                        "nodes": res.nodes,
                        "seconds": res.seconds,
                        "eps": res.eps,
                        "lb_monotone": monotone(lb_arr.tolist()) if lb_arr.size > 1 else True,
                        "ub_monotone": monotone(ub_arr[fin].tolist(), increasing=False) if fin.sum() > 1 else True,
                        "first_gap": float(ub_arr[0] - lb_arr[0]) if lb_arr.size and np.isfinite(ub_arr[0]) else float("nan"),
                        "pi_stay_s2": None if res.forklift_policy is None else float(np.asarray(res.forklift_policy)[1, 0]),
                        "pH_s2": None if res.power_policy is None else float(np.asarray(res.power_policy)[1, -1]),
                        "kappa": res.kappa,
                        "xi": res.xi,
                    }
                )
                pb.update()
    bounds = pd.DataFrame(hist, columns=["norm", "method", "iteration", "lower_bound", "upper_bound"])
    return {"bounds": bounds, "summary": pd.DataFrame(rows)}


def plot(tables: Tables, settings: Settings, out: Path) -> list[str]:
    """Fig. 4: bounds against iteration (log scale), one panel per norm.

    :param tables: from :func:`data`.
    :param settings: ``bnb_T`` (title).
    :param out: output folder.
    """
    hdf, df = tables["bounds"], tables["summary"]
    fig, axes = plt.subplots(1, len(NORMS), figsize=(11, 4.2))
    for ax, norm in zip(np.atleast_1d(axes), NORMS):
        for m, color in zip(METHODS, ("tab:blue", "tab:green", "tab:purple")):
            d = hdf[(hdf["norm"] == norm) & (hdf["method"] == m)]
            if len(d) == 0:
                continue
            ax.plot(d["iteration"] + 1, d["lower_bound"], color=color, ls="--", label=f"{m}: lower bound")
            ax.plot(d["iteration"] + 1, d["upper_bound"], color=color, ls="-", lw=1, label=f"{m}: upper bound")
        r = df[df["norm"] == norm]
        opt = float(r["cost"].min()) if r["cost"].notna().any() else float("nan")
        ax.axhline(opt, color="tab:red", ls="--", lw=1, label=f"optimum {opt:.5f}")
        ax.set_xscale("log")
        ax.set_xlabel("iteration (log scale)")
        ax.set_ylabel("J")
        ax.set_title(f"Fig. 4: B&B bounds, norm = {norm}, T = {settings.bnb_T:g}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return [save_figure(fig, out, "fig4_bounds.png", settings.quick)]


def claims(tables: Tables, settings: Settings) -> list[Claim]:
    """Claim 3 per method: both bounds converge to the optimum (optimal status, monotone bounds).

    :param tables: from :func:`data`.
    :param settings: ``ggp_time_limit`` (evidence text).
    """
    df = tables["summary"]
    out = []
    for m in METHODS:
        mr = df[df["method"] == m].to_dict("records")
        ok = all(r["status"] == "optimal" and r["lb_monotone"] and r["ub_monotone"] for r in mr)
        label = "the paper's GGP B&B" if m == "ggp" else "McCormick-LP B&B"
        out.append(
            (
                f"3 ({m}). Lower and upper bounds converge to the optimum (Fig. 4), {label}",
                "holds" if ok else "does not hold",
                "; ".join(
                    f"{r['norm']}: {r['status']} after {r['iterations']} iterations ({r['nodes']} nodes, "
                    f"{fmt(r['seconds'], 2)} s), J = {fmt(r['cost'], 6)}, LB = {fmt(r['lower_bound'], 6)}, gap {fmt(r['gap'], 2)}, "
                    f"LB {'non-decreasing' if r['lb_monotone'] else 'NOT monotone'}, UB {'non-increasing' if r['ub_monotone'] else 'NOT monotone'}"
                    for r in mr
                )
                + (f" (time limit {settings.ggp_time_limit:g} s per solve)" if m == "ggp" else ""),
            )
        )
    return out


def body(tables: Tables, settings: Settings) -> str:
    """Setup, why this T, figure and the summary table.

    :param tables: from :func:`data`.
    :param settings: ``bnb_T``, gap.
    """
    cols: list[Column] = [
        "norm",
        ("method", "method"),
        "status",
        "cost",
        ("lower_bound", "LB"),
        ("gap", "gap"),
        ("iterations", "iterations"),
        ("nodes", "nodes"),
        ("seconds", "seconds"),
        ("eps", "eps floor"),
        ("pi_stay_s2", "Pr(stay|s2)"),
        "pH_s2",
        "kappa",
        "xi",
    ]
    return (
        f'`solve(paper_instance(T={settings.bnb_T:g}, norm, profile="{PROFILE}"), method=m, rel_gap={settings.rel_gap:g})` '
        f"for every method ({', '.join(METHODS)}) in both norm modes; the bounds are the solver's per-iteration history "
        "(global lower bound of the open nodes, incumbent upper bound). The paper's caption says T = 0.01; with the paper "
        "profile's constants the constraint is slack at T = 0.01 in mode aggregated (the unconstrained optimum is certified), "
        f"so the profile's T = {settings.bnb_T:g} is used.\n\n{{fig:fig4_bounds.png}}\n\n" + md_table(tables["summary"], cols, 6)
    )


ITEM = Item.of_module(
    __name__, key="3", title="3. Branch-and-bound convergence (Fig. 4)", csvs={"bounds": "fig4_bounds.csv", "summary": "fig4_summary.csv"}
)
