"""Item 2: sufficient (certificate) vs empirical ("necessary") MATI (Fig. 3b) for Pr(stay | s1) in 0.2 .. 1.0."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..arm import ArmParameters
from ..certificate import SafetyConstants, get_profile, kappa, mati
from ..certificate.estimate import estimate_constants
from .common import Claim, Column, Item, Tables, fmt, kappa_args, md_table, monotone, run_paths, save_figure
from .montecarlo import TrialOutcome, bar, converge_test, necessary_mati, settle_test
from .settings import CONSTANT, NORMS, PROFILE, SINUSOID, Settings

#: The two tests of the search, with the reference each is run on.
TESTS: dict[str, ArmParameters] = {"settle": SINUSOID, "converge": CONSTANT}


class _Evaluator:
    """``T -> TrialOutcome`` of one test at one policy (an object, not a closure over loop variables).

    :param settings: sizes and test thresholds.
    :param stay: ``(Pr(stay | s1), Pr(stay | s2))``.
    :param test_name: ``"settle"`` or ``"converge"``.
    """

    def __init__(self, settings: Settings, stay: tuple[float, float], test_name: str) -> None:
        self.settings, self.stay, self.test_name = settings, stay, test_name

    def __call__(self, T: float) -> TrialOutcome:
        s = self.settings
        b = run_paths(s, self.stay, T, TESTS[self.test_name])
        if self.test_name == "settle":
            return settle_test(b.time, b.error_norm, T, s.window, s.r_safe, s.growth)
        return converge_test(b.time, b.error_norm, T, s.window, s.converge_tol)


def sufficient_row(u1: float, constants: SafetyConstants, est: SafetyConstants) -> dict[str, Any]:
    """kappa and the sufficient MATI of the policy ``(u1, 1 - u1)`` in both norms, paper and estimated constants.

    :param u1: ``Pr(stay | s1)``.
    :param constants: the paper profile's constants.
    :param est: the constants estimated for the arm.
    """
    stay = (u1, round(1.0 - u1, 10))
    row: dict[str, Any] = {"stay_s1": u1, "stay_s2": stay[1]}
    for norm in NORMS:
        k = kappa(*kappa_args(stay), norm)
        row[f"kappa_{norm}"] = k
        row[f"Ts_{norm}"] = mati(k, constants)
        row[f"Ts_est_{norm}"] = mati(k, est)
    return row


def data(settings: Settings, progress: bool, shared: Tables) -> Tables:
    """Estimate the constants, then per policy the sufficient MATI and the necessary MATI of both tests.

    :param settings: sizes and grids.
    :param progress: show a progress bar.
    :param shared: unused (protocol of :class:`~.common.Item`).
    :return: ``mati`` (one row per policy), ``search`` (every evaluated T) and ``constants`` (one row: the estimate).
    """
    est = estimate_constants(n_samples=settings.constants_samples).constants
    constants = get_profile(PROFILE).constants
    rows, search_rows = [], []
    with bar(None, "item 2: MATI search (Fig. 3b)", progress) as pb:
        for u1 in settings.stay_grid:
            row = sufficient_row(u1, constants, est)
            for test_name in TESTS:
                pb.set_postfix_str(f"u1={u1:g} {test_name}")
                res = necessary_mati(
                    _Evaluator(settings, (u1, row["stay_s2"]), test_name),
                    settings.T_start,
                    settings.T_step,
                    settings.T_refine,
                    settings.T_max,
                    pb.update,
                )
                row[f"Tn_{test_name}"] = res.T_necessary
                row[f"fail_{test_name}"] = res.first_failure
                for o in res.outcomes:
                    search_rows.append(
                        {
                            "stay_s1": u1,
                            "test": test_name,
                            "T": o.T,
                            "passed": o.passed,
                            "reason": o.reason,
                            "finite": o.stats.finite,
                            "max_last": o.stats.max_last,
                            "max_prev": o.stats.max_prev,
                            "mean_last": o.stats.mean_last,
                            "mean_prev": o.stats.mean_prev,
                            "frac_unsafe_last": o.stats.frac_unsafe_last,
                        }
                    )
                ts, te = row["Ts_aggregated"], row["Ts_est_aggregated"]
                row[f"ratio_{test_name}"] = row[f"Tn_{test_name}"] / ts if ts > 0 else float("inf")
                row[f"ratio_est_{test_name}"] = row[f"Tn_{test_name}"] / te if te > 0 else float("nan")
            rows.append(row)
    est_row = {"L1": est.L1, "L2": est.L2, "gamma1": est.gamma1, "w_bar": est.w_bar, "n_samples": settings.constants_samples}
    return {"mati": pd.DataFrame(rows), "search": pd.DataFrame(search_rows), "constants": pd.DataFrame([est_row])}


def plot(tables: Tables, settings: Settings, out: Path) -> list[str]:
    """Fig. 3b (MATI and conservatism factor against Pr(stay | s1)) and the search's test statistic against T.

    :param tables: from :func:`data`.
    :param settings: grids and thresholds.
    :param out: output folder.
    """
    df, sdf = tables["mati"], tables["search"]
    u1s = df["stay_s1"].to_numpy()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.semilogy(u1s, df["Ts_aggregated"], "r*", ms=11, ls="-", lw=0.8, label="sufficient $T_s$, paper constants")
    ax.semilogy(u1s, df["Ts_est_aggregated"], "r*", mfc="none", ms=11, ls=":", lw=0.8, label="sufficient $T_s$, estimated constants")
    ax.semilogy(u1s, df["Tn_settle"], "bs", ms=8, ls="-", lw=0.8, label="necessary $T_n$, sinusoid (settle test)")
    ax.semilogy(u1s, df["Tn_converge"], "bs", mfc="none", ms=8, ls="--", lw=0.8, label="necessary $T_n$, constant ref. (converge test)")
    ax.set_xlabel("Pr(stay | s1)  (Pr(stay | s2) = 1 - Pr(stay | s1))")
    ax.set_ylabel("MATI [s]")
    ax.set_title("Fig. 3b: sufficient vs necessary MATI (aggregated norm, high power)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 0.19))
    ax2.plot(u1s, df["ratio_settle"], "bs-", label="$T_n / T_s$ (settle, paper const.)")
    ax2.plot(u1s, df["ratio_converge"], "bs--", mfc="none", label="$T_n / T_s$ (converge, paper const.)")
    ax2.axhline(5.0, color="k", ls=":", lw=1, label="paper: about 5")
    ax2.set_xlabel("Pr(stay | s1)")
    ax2.set_ylabel("conservatism factor")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    ax2.set_title("conservatism of the certificate", fontsize=10)
    names = [save_figure(fig, out, "fig3b_mati.png", settings.quick)]

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, (test_name, thr, title) in zip(
        axes,
        (
            ("settle", settings.r_safe, "sinusoid: max over paths, last window"),
            ("converge", settings.converge_tol, "constant reference: max over paths, last window"),
        ),
    ):
        for u1 in settings.stay_grid:
            d = sdf[(sdf["stay_s1"] == u1) & (sdf["test"] == test_name)].sort_values("T")
            y = np.where(np.isfinite(d["max_last"]), d["max_last"], 1e6)
            ax.semilogy(d["T"], y, "o-", ms=3, label=f"Pr(stay|s1) = {u1:g}")
        ax.axhline(thr, color="k", ls=":", lw=1, label="threshold")
        ax.set_xlabel("T [s]")
        ax.set_ylabel(r"max $|x|_\infty$ over last window (1e6 = diverged)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    names.append(save_figure(fig, out, "fig3b_search.png", settings.quick))
    return names


def about_five(ratio: float) -> bool:
    """The paper's "about 5 times conservative", read as within a factor 2 of 5.

    :param ratio: ``T_n / T_s``.
    """
    return 2.5 <= ratio <= 10.0


def conservatism_verdict(medians: dict[str, float]) -> str:
    """Verdict of claim 2-i from the median ``T_n / T_s`` per (constants, test) combination.

    :param medians: ``{"paper constants, sinusoid": ..., "estimated constants, constant ref.": ...}``.
    """
    ok = [k for k, v in medians.items() if about_five(v)]
    if len(ok) == len(medians):
        return "holds"
    if not ok:
        return "does not hold"
    if not any(k.startswith("paper") for k in ok):
        return "does not hold with the paper constants; holds with " + " and ".join(ok)
    return "partly holds (" + ", ".join(ok) + ")"


def growth_verdict(ts_inc: bool, necessary: dict[str, bool]) -> str:
    """Verdict of claim 2-ii: does the MATI grow with Pr(stay | s1)?

    :param ts_inc: the sufficient MATI is non-decreasing.
    :param necessary: ``{test label: non-decreasing}`` for the necessary MATI.
    """
    nec = [name for name, inc in necessary.items() if inc]
    if ts_inc and len(nec) == len(necessary):
        return "holds"
    if nec and not ts_inc:
        return "does not hold for the sufficient MATI; holds for the necessary MATI (" + ", ".join(nec) + ")"
    return "partly holds" if nec or ts_inc else "does not hold"


def claims(tables: Tables, settings: Settings) -> list[Claim]:
    """Claims 2-i (about 5 times conservative), 2-ii (MATI grows with Pr(stay | s1)), 2-iii (paper norm mode).

    :param tables: from :func:`data`.
    :param settings: unused (protocol of :class:`~.common.Item`).
    """
    df = tables["mati"]
    r_set, r_con = df["ratio_settle"].to_numpy(), df["ratio_converge"].to_numpy()
    med_set, med_con = float(np.median(r_set)), float(np.median(r_con))
    medians = {
        "paper constants, sinusoid": med_set,
        "paper constants, constant ref.": med_con,
        "estimated constants, sinusoid": float(np.median(df["ratio_est_settle"])),
        "estimated constants, constant ref.": float(np.median(df["ratio_est_converge"])),
    }
    te = df["Ts_est_aggregated"]
    ts_inc, tn_inc, tsin_inc = monotone(df["Ts_aggregated"]), monotone(df["Tn_converge"]), monotone(df["Tn_settle"])
    u1s = df["stay_s1"].to_numpy()
    return [
        (
            "2-i. The sufficient MATI is about 5 times conservative",
            conservatism_verdict(medians),
            f"median T_n/T_s (paper constants, aggregated) = {fmt(med_set, 3)} (sinusoid settle test; range "
            f"{fmt(r_set.min(), 3)}-{fmt(r_set.max(), 3)}), {fmt(med_con, 3)} (constant-reference convergence test; range "
            f"{fmt(r_con.min(), 3)}-{fmt(r_con.max(), 3)}); 'about 5' read as 2.5-10. With the estimated constants the "
            f"sufficient MATI is {fmt(te.min(), 3)}-{fmt(te.max(), 3)} s, i.e. {fmt(medians['estimated constants, constant ref.'], 3)}x "
            f"(constant ref.) / {fmt(medians['estimated constants, sinusoid'], 3)}x (sinusoid) conservative. The factor "
            "depends on the constants, which docs/model.md, section 8.6 says differ from the paper's.",
        ),
        (
            "2-ii. The MATI grows with Pr(stay | s1)",
            growth_verdict(ts_inc, {"constant ref.": tn_inc, "sinusoid": tsin_inc}),
            f"sufficient (aggregated): {', '.join(fmt(v, 3) for v in df['Ts_aggregated'])} s for Pr(stay|s1) = "
            f"{', '.join(fmt(v, 2) for v in u1s)}: {'non-decreasing' if ts_inc else 'NOT monotone'} - with Pr(stay|s2) = "
            "1 - Pr(stay|s1) both rows of P_pi are equal, so kappa = 0.5 max(u1, 1 - u1) (inf-norm of a rank-one matrix) "
            f"is symmetric about 0.5; necessary (constant ref.): {', '.join(fmt(v, 3) for v in df['Tn_converge'])} s "
            f"({'non-decreasing' if tn_inc else 'not monotone'}); necessary (sinusoid): "
            f"{', '.join(fmt(v, 3) for v in df['Tn_settle'])} s ({'non-decreasing' if tsin_inc else 'not monotone'}).",
        ),
        (
            "2-iii. Paper norm mode",
            "differs because kappa >= 1" if bool(np.all(df["kappa_paper"] >= 1.0)) else "partly holds (kappa < 1 somewhere)",
            f"kappa_paper = {', '.join(fmt(v, 3) for v in df['kappa_paper'])} (>= 0.9 for every policy on this grid), so the "
            "printed Theorem 3.1 certifies nothing: MATI = 0 for every policy (with any constants).",
        ),
    ]


def body(tables: Tables, settings: Settings) -> str:
    """Setup, the constants, the search procedure, figures and the table.

    :param tables: from :func:`data`.
    :param settings: grids.
    """
    est = tables["constants"].iloc[0]
    cols: list[Column] = [
        "stay_s1",
        "stay_s2",
        ("kappa_aggregated", "kappa (aggr.)"),
        ("kappa_paper", "kappa (paper)"),
        ("Ts_aggregated", "T_s paper const."),
        ("Ts_est_aggregated", "T_s estimated"),
        ("Ts_paper", "T_s paper mode"),
        ("Tn_settle", "T_n sinusoid"),
        ("fail_settle", "first fail sinusoid"),
        ("Tn_converge", "T_n constant"),
        ("fail_converge", "first fail constant"),
        ("ratio_settle", "T_n/T_s sinusoid"),
        ("ratio_converge", "T_n/T_s constant"),
    ]
    w = f"{settings.window:g}"
    return (
        f"Policies: Pr(stay|s1) in {list(settings.stay_grid)}, Pr(stay|s2) = 1 - Pr(stay|s1), high power everywhere. "
        f"Sufficient MATI T_s = tau*(kappa) with the constants of profile `{PROFILE}` (the paper's L1 = L2 = 5, "
        "gamma1 = w_bar = 1) and with the constants estimated for the arm. Estimated constants: "
        f"L1 = {est['L1']:.3f}, L2 = {est['L2']:.3f}, gamma1 = {est['gamma1']:.3f}, w_bar = {est['w_bar']:.3f} "
        f"(`sddc_gym.certificate.estimate.estimate_constants(n_samples={int(est['n_samples'])})`).\n\n"
        "**Necessary MATI search** (the paper's procedure: increase T until the paths fail): "
        f"coarse grid T = {settings.T_start:g}, {settings.T_start + settings.T_step:g}, ... (step {settings.T_step:g}) up to the "
        f"first failure, then step {settings.T_refine:g} from the last pass; T_n is the last T that passed before the first failure. "
        f"Every T reuses the same seed ({settings.seed}) and {settings.n_paths} paths over 0-{settings.seconds:g} s. Two tests:\n\n"
        "* *sinusoid (paper's reference), settle test*: x cannot converge to 0 (O(T) residual), so a T passes iff every path "
        f"stays finite, the max over paths of abs(x)_inf over the last {w} s is <= r_safe = {settings.r_safe:g}, and the "
        f"mean over paths of abs(x)_inf over the last {w} s is <= {settings.growth:g} x its value over the "
        f"{w} s before (settled, not growing);\n"
        "* *constant reference (frequency 0), convergence test*: a T passes iff every path stays finite, the max over paths of "
        f"abs(x)_inf over the last {w} s is <= {settings.converge_tol:g} and below its value over the window before "
        "(still decaying).\n\n"
        "{fig:fig3b_mati.png}\n\n" + md_table(tables["mati"], cols, 3) + "\n\n"
        "The test statistic against T (the search's evaluations):\n\n{fig:fig3b_search.png}\n"
    )


ITEM = Item.of_module(
    __name__,
    key="2",
    title="2. Sufficient vs necessary MATI (Fig. 3b)",
    csvs={"mati": "fig3b_mati.csv", "search": "fig3b_search.csv", "constants": "fig3b_estimated_constants.csv"},
)
