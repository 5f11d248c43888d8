"""Item 4: optimal policies against T (Fig. 5), both norm modes; and the violation rate of the certified oracle."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..arm import LoopConfig
from ..codesign import solve
from ..simulation import simulate_statistics
from .common import Claim, Column, Item, Tables, fmt, md_table, monotone, numeric, oracle_instance, paper_problem, save_figure
from .oracle import shared_T_sweep
from .settings import NORMS, PROFILE, VIOLATION_T, Settings


def violation_rates(settings: Settings) -> pd.DataFrame:
    """Per norm: the certified oracle's design at :data:`VIOLATION_T` and the fraction of its paths that leave the safe set.

    The certificate of the ``paper`` profile bounds a mean late in time, not the chance that an
    episode leaves the safe set; this measures that chance for the design the oracle certifies.

    :param settings: sizes, seed, ``r_safe``, gap.
    """
    mdp, channel = paper_problem()
    rows = []
    for norm in NORMS:
        res = solve(oracle_instance(VIOLATION_T, norm), rel_gap=settings.rel_gap, time_limit=settings.time_limit)
        row = {
            "norm": norm,
            "T": VIOLATION_T,
            "status": res.status,
            "kappa": res.kappa,
            "xi": res.xi,
            "n_paths": settings.n_paths,
            "seconds": settings.seconds,
        }
        if res.forklift_policy is not None:
            pi, u = np.asarray(res.forklift_policy), np.asarray(res.power_policy)
            stats = simulate_statistics(
                mdp,
                channel,
                pi,
                u,
                n_paths=settings.n_paths,
                seconds=settings.seconds,
                late_seconds=settings.window,
                loop=LoopConfig(T=VIOLATION_T),
                seed=settings.seed,
                backend=settings.backend,
            )
            row.update(
                {
                    "stay_s2": pi[1, 0],
                    "pH_s2": u[1, -1],
                    "violation_rate": float(stats.violated(settings.r_safe).mean()),
                    "late_mean": float(np.mean(stats.late_mean)),
                }
            )
        rows.append(row)
    return pd.DataFrame(rows)


def data(settings: Settings, progress: bool, shared: Tables) -> Tables:
    """The T sweep (shared with item 5) and the violation rate of the certified designs.

    :param settings: ``T_sweep`` and Monte Carlo sizes.
    :param progress: show a progress bar.
    :param shared: receives ``T_sweep`` for item 5.
    :return: ``T_sweep`` (per norm and T) and ``violation`` (per norm).
    """
    return {"T_sweep": shared_T_sweep(settings, progress, shared, "item 4: T sweep (Fig. 5)"), "violation": violation_rates(settings)}


def plot(tables: Tables, settings: Settings, out: Path) -> list[str]:
    """Fig. 5: optimal Pr(stay | s2) and Pr(pH | s2) against T, per norm (slack points circled, infeasible T shaded).

    :param tables: from :func:`data`.
    :param settings: unused (protocol of :class:`~.common.Item`).
    :param out: output folder.
    """
    df = tables["T_sweep"]
    fig, axes = plt.subplots(2, len(NORMS), figsize=(11, 6), sharex="col")
    for j, norm in enumerate(NORMS):
        d = df[(df["norm"] == norm) & (df["status"] != "infeasible")]
        inf_T = df[(df["norm"] == norm) & (df["status"] == "infeasible")]["T"]
        for i, (key, label, style) in enumerate((("stay_s2", "Pr(stay | s2)", "r*"), ("pH_s2", "Pr(pH | s2)", "bs"))):
            ax = axes[i, j]
            ax.plot(d["T"], d[key], style, ls="-", lw=0.8, ms=6)
            slack = d[~d["active"].astype(bool)]
            if len(slack):
                ax.plot(slack["T"], slack[key], "o", mfc="none", mec="gray", ms=11, label="constraint slack")
            if key == "pH_s2":
                ax.plot(d["T"], d["pH_s1"], color="gray", ls=":", marker=".", lw=0.8, label="Pr(pH | s1) (for reference)")
            if len(inf_T):
                t_feas = float(numeric(df[df["norm"] == norm], "largest_feasible_T")[0])
                ax.axvspan(
                    t_feas,
                    float(df[df["norm"] == norm]["T"].max()) * 1.02,
                    color="gray",
                    alpha=0.15,
                    label=f"infeasible (T > {t_feas:.4f})",
                )
            ax.set_ylabel(label)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
        axes[0, j].set_title(f"Fig. 5: optimal policy at s2, norm = {norm}", fontsize=10)
        axes[1, j].set_xlabel("T [s]")
    return [save_figure(fig, out, "fig5_policies.png", settings.quick)]


def monotone_pieces(act: pd.DataFrame) -> str:
    """Where Pr(stay | s2) is monotone, split by whether high power in s2 has saturated (Pr(pH | s2) = 1).

    :param act: active-constraint sweep rows sorted by T.
    """
    parts = []
    for name, d in (("while Pr(pH|s2) < 1", act[act["pH_s2"] < 1 - 1e-6]), ("once Pr(pH|s2) = 1", act[act["pH_s2"] >= 1 - 1e-6])):
        if len(d) >= 2:
            v = d["stay_s2"].tolist()
            trend = (
                "non-increasing"
                if monotone(v, increasing=False, tol=1e-3)
                else "non-decreasing"
                if monotone(v, increasing=True, tol=1e-3)
                else "not monotone"
            )
            parts.append(f"{name} (T = {fmt(d['T'].min(), 3)}-{fmt(d['T'].max(), 3)}) it is {trend}")
    return ("Not monotone over the whole range: " + "; ".join(parts) + ". ") if parts else "Not monotone. "


def claims(tables: Tables, settings: Settings) -> list[Claim]:
    """Claims 4 per norm: optimal Pr(stay | s2) decreases and Pr(pH | s2) increases with T (where the constraint is active).

    :param tables: from :func:`data`.
    :param settings: unused (protocol of :class:`~.common.Item`).
    """
    df = tables["T_sweep"]
    out = []
    for norm in NORMS:
        d = df[(df["norm"] == norm) & (df["status"] == "optimal")]
        act = d[d["active"].astype(bool)]
        dec = monotone(act["stay_s2"].tolist(), increasing=False, tol=1e-3)
        inc = monotone(act["pH_s2"].tolist(), increasing=True, tol=1e-3)
        first_inf = df[(df["norm"] == norm) & (df["status"] == "infeasible")]["T"]
        out.append(
            (
                f"4 ({norm}). Optimal Pr(stay | s2) decreases with T",
                "holds" if dec else "does not hold",
                f"over the {len(act)} T values where the constraint is active ({fmt(act['T'].min(), 3)}-{fmt(act['T'].max(), 3)} s): "
                f"Pr(stay|s2) = {', '.join(fmt(v, 2) for v in act['stay_s2'])}. "
                + ("" if dec else monotone_pieces(act))
                + f"Infeasible from T = {fmt(first_inf.min() if len(first_inf) else float('nan'), 3)} s (largest feasible T = "
                f"{fmt(d['largest_feasible_T'].iloc[0] if len(d) else float('nan'), 4)}).",
            )
        )
        out.append(
            (
                f"4 ({norm}). Optimal Pr(pH | s2) increases with T",
                "holds" if inc else "does not hold",
                f"Pr(pH|s2) = {', '.join(fmt(v, 2) for v in act['pH_s2'])} over the same T values.",
            )
        )
    return out


def violation_sentence(v: pd.DataFrame, settings: Settings) -> str:
    """The report's sentence that the ``paper`` profile is no guarantee for this arm, with the measured violation rates.

    :param v: the ``violation`` table.
    :param settings: ``r_safe`` and sizes.
    """
    rates = "; ".join(
        f"{r['norm']}: {fmt(100 * r['violation_rate'], 3)} %"
        for r in v.to_dict("records")
        if "violation_rate" in r and np.isfinite(r["violation_rate"])
    )
    return (
        f"**The `{PROFILE}` profile is not a guarantee for this arm**: the design the oracle certifies at T = {VIOLATION_T:g} s "
        f"leaves the safe set abs(x)_inf <= {settings.r_safe:g} in {rates} of {settings.n_paths} episodes of {settings.seconds:g} s "
        "(sinusoidal reference); the certificate bounds a late-time mean, not that chance. For the profile that is a "
        "guarantee (`proven`) and what exactly it guarantees, see {doc:certificate.md}."
    )


def body(tables: Tables, settings: Settings) -> str:
    """Setup, why this T range, the violation sentence, figure and the sweep table.

    :param tables: from :func:`data`.
    :param settings: ``T_sweep``, gap.
    """
    cols: list[Column] = [
        "norm",
        "T",
        "xi",
        "status",
        "cost",
        "stay_s1",
        "stay_s2",
        "pH_s1",
        "pH_s2",
        "kappa",
        ("active", "active"),
        ("d_s2", "d(s2)"),
    ]
    v_cols: list[Column] = [
        "norm",
        "T",
        "status",
        "kappa",
        "xi",
        "stay_s2",
        "pH_s2",
        ("violation_rate", "episodes leaving the safe set"),
        ("late_mean", "E abs(x)_inf, late"),
    ]
    ta, tp = settings.T_sweep["aggregated"], settings.T_sweep["paper"]
    return (
        f"Co-design optimum over a T sweep in both norm modes (`solve`, default method, rel_gap = {settings.rel_gap:g}, "
        f"profile `{PROFILE}`). **T range**: the paper's 0.01-0.03 s comes from different constants (docs/model.md, section 8.6); "
        "with the paper profile's constants the interesting range is where the constraint is active, up to where co-design "
        f"turns infeasible, so the sweep is T in {{{', '.join(fmt(t, 3) for t in ta[:2])}, ..., {fmt(ta[-1], 3)}}} (aggregated) "
        f"and {{{', '.join(fmt(t, 3) for t in tp[:2])}, ..., {fmt(tp[-1], 3)}}} (paper). Circles mark T where the constraint "
        "is slack (the unconstrained optimum is certified); shading marks infeasible T. Pr(stay|s1) is the policy at s1 "
        "(where d(s1) > 0).\n\n"
        + violation_sentence(tables["violation"], settings)
        + "\n\n"
        + md_table(tables["violation"], v_cols, 4)
        + "\n\n"
        "{fig:fig5_policies.png}\n\n<details><summary>all sweep points</summary>\n\n"
        + md_table(tables["T_sweep"], cols, 4)
        + "\n\n</details>"
    )


ITEM = Item.of_module(
    __name__,
    key="4",
    title="4. Optimal policies against T (Fig. 5)",
    csvs={"T_sweep": "fig5_fig6a_T_sweep.csv", "violation": "fig5_violation_rate.csv"},
)
