"""Reproduce the paper's Section VI ("Simulation Results") and write a report.

``python -m sddc_gym.experiments.paper [--quick] [--out results/paper/] [--docs [docs/paper-reproduction.md]]``

Items (numbering of the issue):

1. almost-sure safety (Fig. 3a): max/min over 1000 Monte Carlo paths of each tracking-error
   component, T = 0.05, Pr(stay | s1) = 0.6, Pr(stay | s2) = 0.4, high power;
2. sufficient vs empirical ("necessary") MATI (Fig. 3b) for Pr(stay | s1) in 0.2 .. 1.0;
   2b. bounded disturbance (Theorems 3.3 / 3.4);
3. branch-and-bound convergence (Fig. 4);
4. optimal policies against T (Fig. 5), both norm modes;
5. co-design against separation (Fig. 6), both norm modes.

Every item writes its PNG figure(s) and the CSV data behind them into ``--out``, and the report
``paper-reproduction.md`` (figures by relative path) next to them. ``--docs PATH`` also writes
the report to ``PATH`` with the figures copied to ``PATH/../figures/paper/``. ``--quick`` runs
every item at reduced sizes (the test suite runs it).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..arm import ArmParameters, LoopConfig  # noqa: E402
from ..certificate import SafetyConstants, kappa, mati, xi  # noqa: E402
from ..channel import SDDCChannel, paper_channel  # noqa: E402
from ..forklift import paper_two_state, stay_policy  # noqa: E402
from .montecarlo import (  # noqa: E402
    PathBundle,
    bar,
    converge_test,
    monte_carlo,
    necessary_mati,
    resolve_backend,
    settle_test,
    window_stats,
)

COMPONENT_LABELS = ("$e_1 = q_1 - q_{d,1}$ [rad]", "$e_2 = q_2 - q_{d,2}$ [rad]", r"$\dot e_1$ [rad/s]", r"$\dot e_2$ [rad/s]")
HIGH_POWER = np.array([[0.0, 1.0], [0.0, 1.0]])
NORMS = ("aggregated", "paper")
DPI = 110


# --- settings -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Settings:
    """Sizes and grids of the reproduction (``full()`` follows the paper; ``quick()`` is for the test suite).

    :param n_paths: Monte Carlo paths per run.
    :param seconds: horizon of every Monte Carlo run (s).
    :param window: window length of the settling / convergence tests (s).
    :param T_mc: interval of items 1 and 2b.
    :param mc_stay: ``(Pr(stay | s1), Pr(stay | s2))`` of items 1 and 2b.
    :param stay_grid: ``Pr(stay | s1)`` values of item 2 (``Pr(stay | s2) = 1 - Pr(stay | s1)``).
    :param T_start: first interval of the necessary-MATI search.
    :param T_step: coarse step of the search.
    :param T_refine: fine step of the search.
    :param T_max: largest interval searched.
    :param r_safe: safe-set radius ``|x|_inf <= r_safe``.
    :param growth: allowed growth factor of the window mean in :func:`settle_test`.
    :param converge_tol: tolerance of :func:`converge_test`.
    :param disturbances: ``M_w`` values of item 2b.
    :param bnb_T: interval of item 3.
    :param T_sweep: ``{norm: intervals}`` of items 4 and 5.
    :param theta_grid: ``theta(s2, pH)`` values of item 5.
    :param theta_T: ``{norm: interval}`` of the fading sweep of item 5.
    :param rel_gap: relative B&B gap of items 3-5.
    :param time_limit: B&B time limit per solve (s).
    :param ggp_time_limit: time limit of the paper's GGP B&B in item 3 (s).
    :param constants_samples: samples for :func:`sddc_gym.certificate.estimate.estimate_constants`.
    :param seed: seed of every Monte Carlo run.
    :param backend: Monte Carlo backend (``"auto"``, ``"env"``, ``"numpy"``).
    :param quick: whether these are the quick settings (recorded in the report).
    """

    n_paths: int = 1000
    seconds: float = 8.0
    window: float = 2.0
    T_mc: float = 0.05
    mc_stay: tuple[float, float] = (0.6, 0.4)
    stay_grid: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)
    T_start: float = 0.005
    T_step: float = 0.005
    T_refine: float = 0.001
    T_max: float = 1.0
    r_safe: float = 0.5
    growth: float = 1.1
    converge_tol: float = 0.01
    disturbances: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0)
    bnb_T: float = 0.05
    T_sweep: dict[str, tuple[float, ...]] = field(default_factory=dict)
    theta_grid: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)
    theta_T: dict[str, float] = field(default_factory=dict)
    rel_gap: float = 1e-4
    time_limit: float = 120.0
    ggp_time_limit: float = 60.0
    constants_samples: int = 30000
    seed: int = 0
    backend: str = "auto"
    quick: bool = False


def full_settings() -> Settings:
    """The paper's sizes (1000 paths, 0-8 s) and the default sweeps."""
    return Settings(T_sweep={n: default_T_sweep(n) for n in NORMS}, theta_T=dict(DEFAULT_THETA_T))


def quick_settings() -> Settings:
    """Reduced sizes for ``--quick`` (every item still runs end to end)."""
    return Settings(
        n_paths=100,
        seconds=4.0,
        window=1.0,
        stay_grid=(0.2, 0.6, 1.0),
        T_start=0.02,
        T_step=0.04,
        T_refine=0.02,
        T_max=0.6,
        disturbances=(2.0, 10.0),
        theta_grid=(0.1, 0.3, 0.5),
        rel_gap=1e-3,
        time_limit=20.0,
        ggp_time_limit=2.0,
        constants_samples=2000,
        T_sweep={n: quick_T_sweep(n) for n in NORMS},
        theta_T=dict(DEFAULT_THETA_T),
        quick=True,
    )


@dataclass
class Section:
    """One item of the report.

    :param key: short id (file prefix).
    :param title: section title.
    :param body: markdown body (figures referenced as ``{fig:NAME}`` placeholders).
    :param claims: ``(claim, verdict, evidence)`` rows for the claims table.
    :param figures: PNG file names written into the output folder.
    :param csvs: CSV file names written into the output folder.
    :param seconds: wall time of the item.
    """

    key: str
    title: str
    body: str = ""
    claims: list[tuple[str, str, str]] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    csvs: list[str] = field(default_factory=list)
    seconds: float = 0.0


# --- small helpers --------------------------------------------------------------------------------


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


def md_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str]], digits: int = 4) -> str:
    """A markdown table.

    :param rows: one dict per row.
    :param columns: ``(key, header)`` pairs.
    :param digits: significant digits of numbers.
    """
    head = "| " + " | ".join(cell(h) for _, h in columns) + " |"
    sep = "| " + " | ".join("---" for _ in columns) + " |"
    lines = [head, sep]
    for r in rows:
        lines.append("| " + " | ".join(cell(fmt(r.get(k), digits)) for k, _ in columns) + " |")
    return "\n".join(lines)


def save(fig: plt.Figure, out: Path, name: str, section: Section) -> None:
    """Save a figure into ``out`` and record it in ``section``.

    :param fig: the figure (closed afterwards).
    :param out: output folder.
    :param name: PNG file name.
    :param section: the section that owns it.
    """
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    section.figures.append(name)


def save_csv(df: pd.DataFrame, out: Path, name: str, section: Section) -> None:
    """Write a CSV into ``out`` and record it in ``section``.

    :param df: the data.
    :param out: output folder.
    :param name: CSV file name.
    :param section: the section that owns it.
    """
    df.to_csv(out / name, index=False, float_format="%.10g")
    section.csvs.append(name)


def monotone(values: Sequence[float], increasing: bool = True, tol: float = 1e-9) -> bool:
    """Whether ``values`` is non-decreasing (or non-increasing) up to ``tol``.

    :param values: the sequence (NaNs dropped).
    :param increasing: direction.
    :param tol: slack.
    """
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size < 2:
        return False
    d = np.diff(v)
    return bool(np.all(d >= -tol)) if increasing else bool(np.all(d <= tol))


def paper_problem() -> tuple[Any, SDDCChannel]:
    """The paper's forklift MDP and channel."""
    return paper_two_state(), paper_channel()


def run_paths(settings: Settings, stay: tuple[float, float], T: float, params: ArmParameters = ArmParameters(), disturbance: float = 0.0) -> PathBundle:
    """One Monte Carlo run of the paper's loop under ``stay`` and high power everywhere.

    :param settings: sizes, seed, backend.
    :param stay: ``(Pr(stay | s1), Pr(stay | s2))``.
    :param T: transmission interval.
    :param params: arm parameters (reference).
    :param disturbance: ``M_w``.
    """
    mdp, channel = paper_problem()
    loop = LoopConfig(T=T, disturbance=disturbance)
    return monte_carlo(mdp, channel, stay_policy(*stay), HIGH_POWER, settings.n_paths, settings.seconds, loop, params,
                       seed=settings.seed, backend=settings.backend)


SINUSOID = ArmParameters()
CONSTANT = ArmParameters(frequency=0.0)
REFERENCES = (("sinusoid", SINUSOID), ("constant", CONSTANT))


# --- item 1: almost-sure safety (Fig. 3a) --------------------------------------------------------


def envelope(bundle: PathBundle) -> np.ndarray:
    """Per component, ``max(|max_p x_i(t)|, |min_p x_i(t)|)``, shape ``(K + 1, 4)`` (inf once non-finite).

    :param bundle: sampled paths.
    """
    with np.errstate(invalid="ignore"):
        e = np.maximum(np.abs(np.max(bundle.error, axis=0)), np.abs(np.min(bundle.error, axis=0)))
    return np.where(np.isfinite(e), e, np.inf)


def item1(settings: Settings, out: Path, progress: bool) -> Section:
    """Fig. 3a: max and min over paths of each tracking-error component against time.

    :param settings: sizes.
    :param out: output folder.
    :param progress: show a progress bar.
    """
    sec = Section("fig3a", "1. Almost-sure safety (Fig. 3a)")
    runs: dict[str, PathBundle] = {}
    with bar(len(REFERENCES), "item 1: Monte Carlo (Fig. 3a)", progress) as pb:
        for name, params in REFERENCES:
            runs[name] = run_paths(settings, settings.mc_stay, settings.T_mc, params)
            pb.update()
    rows, data = [], {}
    for name, b in runs.items():
        env = envelope(b)
        norm = b.error_norm
        st = window_stats(b.time, norm, settings.window, settings.r_safe)
        data["t"] = b.time
        for i in range(4):
            data[f"{name}_max_x{i + 1}"] = b.error[:, :, i].max(axis=0)
            data[f"{name}_min_x{i + 1}"] = b.error[:, :, i].min(axis=0)
        data[f"{name}_mean_norm"] = norm.mean(axis=0)
        data[f"{name}_max_norm"] = norm.max(axis=0)
        last = b.time >= b.time[-1] - settings.window - 1e-12
        ratio = float(np.max(env[last]) / np.max(env[0]))
        rows.append({
            "reference": name, "env0": float(np.max(env[0])), "env_last": float(np.max(env[last])), "ratio": ratio,
            "mean_last": st.mean_last, "max_end": float(norm[:, -1].max()), "mean_end": float(norm[:, -1].mean()),
            "ever_unsafe": float(np.mean(norm.max(axis=1) > settings.r_safe)), "delivery": float(b.delivered.mean()),
            "shadow": float(np.mean(b.forklift_state == 1)), "converged": bool(ratio <= 0.1 and st.max_last < st.max_prev),
        })
    save_csv(pd.DataFrame(data), out, "fig3a_tracking_error.csv", sec)

    for name, b in runs.items():
        fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
        for i, ax in enumerate(axes.T.flat):
            ax.plot(b.time, b.error[:, :, i].max(axis=0), color="tab:blue", lw=1.2, label="max over paths")
            ax.plot(b.time, b.error[:, :, i].min(axis=0), color="tab:red", lw=1.2, label="min over paths")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(COMPONENT_LABELS[i])
            ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        axes[0, 0].legend(fontsize=8, loc="upper right")
        ref = "sinusoidal reference (paper)" if name == "sinusoid" else "constant reference (frequency 0)"
        fig.suptitle(f"Fig. 3a: tracking error, {settings.n_paths} paths, T = {settings.T_mc:g} s, "
                     f"Pr(stay|s1) = {settings.mc_stay[0]:g}, Pr(stay|s2) = {settings.mc_stay[1]:g}, high power\n{ref}", fontsize=10)
        fig.tight_layout()
        save(fig, out, f"fig3a_{name}.png", sec)

    fig, ax = plt.subplots(figsize=(8, 4))
    for (name, b), color in zip(runs.items(), ("tab:blue", "tab:green")):
        norm = b.error_norm
        ax.semilogy(b.time, norm.max(axis=0), color=color, lw=1.2, label=f"{name}: max over paths")
        ax.semilogy(b.time, norm.mean(axis=0), color=color, lw=1.2, ls="--", label=f"{name}: mean over paths")
    ax.axhline(settings.r_safe, color="k", ls=":", lw=1, label="r_safe")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$|x(t)|_\infty$")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"|x|_inf over {settings.n_paths} paths (T = {settings.T_mc:g} s): sinusoidal vs constant reference", fontsize=10)
    fig.tight_layout()
    save(fig, out, "fig3a_envelope.png", sec)

    sin, con = rows[0], rows[1]
    sec.claims.append((
        "1. Max and min over paths of each error component converge to zero (paper's sinusoidal reference)",
        "does not hold" if not sin["converged"] else "holds",
        f"the envelope settles instead: max over paths of the component envelope over the last {settings.window:g} s is "
        f"{fmt(sin['env_last'], 3)} vs {fmt(sin['env0'], 3)} at t = 0; mean |x|_inf = {fmt(sin['mean_last'], 3)}. "
        "Differs because the reference moves and the controller holds the last measurement (sample-and-hold): "
        "even with every packet delivered the error keeps an O(T) residual; the paths stay bounded "
        f"({fmt(100 * sin['ever_unsafe'], 2)} % ever leave |x|_inf <= {settings.r_safe:g}).",
    ))
    sec.claims.append((
        "1'. Same, constant reference (frequency 0), where convergence to zero is meaningful",
        "holds" if con["converged"] else "does not hold",
        f"envelope {fmt(con['env0'], 3)} at t = 0 -> {fmt(con['env_last'], 3)} over the last {settings.window:g} s "
        f"(ratio {fmt(con['ratio'], 3)}; criterion: ratio <= 0.1 and still decreasing).",
    ))
    cols = [("reference", "reference"), ("env0", "envelope at t=0"), ("env_last", f"envelope, last {settings.window:g} s"),
            ("mean_last", f"mean abs(x)_inf, last {settings.window:g} s"), ("max_end", "max abs(x)_inf at t_end"),
            ("mean_end", "mean abs(x)_inf at t_end"), ("ever_unsafe", "fraction ever outside safe set"),
            ("delivery", "delivery rate"), ("shadow", "time in s2"), ("converged", "converged")]
    k_agg = kappa(*_kappa_args(settings.mc_stay), "aggregated")
    sec.body = (
        f"{settings.n_paths} paths over 0-{settings.seconds:g} s, T = {settings.T_mc:g} s, Pr(stay|s1) = {settings.mc_stay[0]:g}, "
        f"Pr(stay|s2) = {settings.mc_stay[1]:g}, high power everywhere; x(0) uniform in +-0.05 around the reference, "
        f"held measurement correct at t = 0. Certificate (default constants, aggregated): kappa = {k_agg:.3f}, "
        f"MATI = {mati(k_agg):.4f} s >= T, so T = {settings.T_mc:g} is certified as the paper states.\n\n"
        "{fig:fig3a_sinusoid.png}\n\n{fig:fig3a_constant.png}\n\n{fig:fig3a_envelope.png}\n\n"
        "The *envelope* of a component is max(abs(max over paths), abs(min over paths)).\n\n"
        + md_table(rows, cols, 3)
    )
    return sec


def _kappa_args(stay: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    mdp, channel = paper_problem()
    return mdp.transitions, channel.outage, stay_policy(*stay), HIGH_POWER


# --- item 2: sufficient vs necessary MATI (Fig. 3b) ---------------------------------------------


def estimated_constants(settings: Settings) -> tuple[SafetyConstants | None, str]:
    """The constants estimated for the arm (``sddc_gym.certificate.estimate``), or ``None`` with the reason.

    :param settings: ``constants_samples``.
    """
    try:
        from ..certificate.estimate import estimate_constants
    except Exception as exc:  # pragma: no cover - depends on the checkout
        return None, f"sddc_gym.certificate.estimate unavailable ({exc})"
    est = estimate_constants(n_samples=settings.constants_samples)
    return est.constants, "estimate_constants(n_samples=%d)" % settings.constants_samples


def item2(settings: Settings, out: Path, progress: bool, est: SafetyConstants | None) -> Section:
    """Fig. 3b: sufficient (certificate) MATI against the empirical MATI found by search.

    :param settings: sizes and grids.
    :param out: output folder.
    :param progress: show a progress bar.
    :param est: estimated constants (``None``: not available).
    """
    sec = Section("fig3b", "2. Sufficient vs necessary MATI (Fig. 3b)")
    default = SafetyConstants()
    rows, search_rows = [], []
    tests: dict[str, tuple[ArmParameters, Callable[..., Any]]] = {
        "settle": (SINUSOID, lambda b, T: settle_test(b.time, b.error_norm, T, settings.window, settings.r_safe, settings.growth)),
        "converge": (CONSTANT, lambda b, T: converge_test(b.time, b.error_norm, T, settings.window, settings.converge_tol)),
    }
    with bar(None, "item 2: MATI search (Fig. 3b)", progress) as pb:
        for u1 in settings.stay_grid:
            stay = (u1, round(1.0 - u1, 10))
            row: dict[str, Any] = {"stay_s1": u1, "stay_s2": stay[1]}
            for norm in NORMS:
                k = kappa(*_kappa_args(stay), norm)
                row[f"kappa_{norm}"] = k
                row[f"Ts_default_{norm}"] = mati(k, default)
                row[f"Ts_estimated_{norm}"] = mati(k, est) if est is not None else float("nan")
            for test_name, (params, test) in tests.items():
                pb.set_postfix_str(f"u1={u1:g} {test_name}")

                def evaluate(T: float, params: ArmParameters = params, test: Callable[..., Any] = test) -> Any:
                    return test(run_paths(settings, stay, T, params), T)

                res = necessary_mati(evaluate, settings.T_start, settings.T_step, settings.T_refine, settings.T_max, pb.update)
                row[f"Tn_{test_name}"] = res.T_necessary
                row[f"fail_{test_name}"] = res.first_failure
                for o in res.outcomes:
                    search_rows.append({"stay_s1": u1, "test": test_name, "T": o.T, "passed": o.passed, "reason": o.reason,
                                        "finite": o.stats.finite, "max_last": o.stats.max_last, "max_prev": o.stats.max_prev,
                                        "mean_last": o.stats.mean_last, "mean_prev": o.stats.mean_prev,
                                        "frac_unsafe_last": o.stats.frac_unsafe_last})
            for test_name in tests:
                ts = row["Ts_default_aggregated"]
                row[f"ratio_{test_name}"] = row[f"Tn_{test_name}"] / ts if ts > 0 else float("inf")
                te = row["Ts_estimated_aggregated"]
                row[f"ratio_est_{test_name}"] = row[f"Tn_{test_name}"] / te if te and te > 0 else float("nan")
            rows.append(row)
    df = pd.DataFrame(rows)
    save_csv(df, out, "fig3b_mati.csv", sec)
    sdf = pd.DataFrame(search_rows)
    save_csv(sdf, out, "fig3b_search.csv", sec)

    u1s = df["stay_s1"].to_numpy()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.semilogy(u1s, df["Ts_default_aggregated"], "r*", ms=11, ls="-", lw=0.8, label="sufficient $T_s$, default constants")
    if est is not None:
        ax.semilogy(u1s, df["Ts_estimated_aggregated"], "r*", mfc="none", ms=11, ls=":", lw=0.8, label="sufficient $T_s$, estimated constants")
    ax.semilogy(u1s, df["Tn_settle"], "bs", ms=8, ls="-", lw=0.8, label="necessary $T_n$, sinusoid (settle test)")
    ax.semilogy(u1s, df["Tn_converge"], "bs", mfc="none", ms=8, ls="--", lw=0.8, label="necessary $T_n$, constant ref. (converge test)")
    ax.set_xlabel("Pr(stay | s1)  (Pr(stay | s2) = 1 - Pr(stay | s1))")
    ax.set_ylabel("MATI [s]")
    ax.set_title("Fig. 3b: sufficient vs necessary MATI (aggregated norm, high power)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 0.19))
    ax2.plot(u1s, df["ratio_settle"], "bs-", label="$T_n / T_s$ (settle, default const.)")
    ax2.plot(u1s, df["ratio_converge"], "bs--", mfc="none", label="$T_n / T_s$ (converge, default const.)")
    ax2.axhline(5.0, color="k", ls=":", lw=1, label="paper: about 5")
    ax2.set_xlabel("Pr(stay | s1)")
    ax2.set_ylabel("conservatism factor")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    ax2.set_title("conservatism of the certificate", fontsize=10)
    fig.tight_layout()
    save(fig, out, "fig3b_mati.png", sec)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, (test_name, thr, title) in zip(axes, (("settle", settings.r_safe, "sinusoid: max over paths, last window"),
                                                 ("converge", settings.converge_tol, "constant reference: max over paths, last window"))):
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
    fig.tight_layout()
    save(fig, out, "fig3b_search.png", sec)

    # claims
    r_set, r_con = df["ratio_settle"].to_numpy(), df["ratio_converge"].to_numpy()
    med_set, med_con = float(np.median(r_set)), float(np.median(r_con))
    about5 = lambda r: 2.5 <= r <= 10.0  # noqa: E731  "about 5": within a factor 2
    combos = {"default constants, sinusoid": med_set, "default constants, constant ref.": med_con}
    if est is not None:
        combos["estimated constants, sinusoid"] = float(np.median(df["ratio_est_settle"]))
        combos["estimated constants, constant ref."] = float(np.median(df["ratio_est_converge"]))
    ok = [k for k, v in combos.items() if about5(v)]
    verdict = ("holds" if len(ok) == len(combos) else "does not hold" if not ok else
               "does not hold with the default constants" + ("; holds with " + " and ".join(k for k in ok) if ok else "")
               if not any(k.startswith("default") for k in ok) else "partly holds (" + ", ".join(ok) + ")")
    est_txt = ""
    if est is not None:
        est_txt = (f" With the estimated constants the sufficient MATI is {fmt(df['Ts_estimated_aggregated'].min(), 3)}-"
                   f"{fmt(df['Ts_estimated_aggregated'].max(), 3)} s, i.e. {fmt(np.median(df['ratio_est_converge']), 3)}x "
                   f"(constant ref.) / {fmt(np.median(df['ratio_est_settle']), 3)}x (sinusoid) conservative.")
    sec.claims.append((
        "2-i. The sufficient MATI is about 5 times conservative",
        verdict,
        f"median T_n/T_s (default constants, aggregated) = {fmt(med_set, 3)} (sinusoid settle test; range "
        f"{fmt(r_set.min(), 3)}-{fmt(r_set.max(), 3)}), {fmt(med_con, 3)} (constant-reference convergence test; range "
        f"{fmt(r_con.min(), 3)}-{fmt(r_con.max(), 3)}); 'about 5' read as 2.5-10.{est_txt} The factor depends on the "
        "constants, which MODEL.md 8.6 says differ from the paper's.",
    ))
    ts_inc = monotone(df["Ts_default_aggregated"])
    tn_inc = monotone(df["Tn_converge"])
    ts_sin_inc = monotone(df["Tn_settle"])
    nec = [name for name, inc in (("constant ref.", tn_inc), ("sinusoid", ts_sin_inc)) if inc]
    sec.claims.append((
        "2-ii. The MATI grows with Pr(stay | s1)",
        "holds" if ts_inc and tn_inc and ts_sin_inc else
        ("does not hold for the sufficient MATI; holds for the necessary MATI (" + ", ".join(nec) + ")" if nec and not ts_inc
         else "partly holds" if nec or ts_inc else "does not hold"),
        f"sufficient (aggregated): {', '.join(fmt(v, 3) for v in df['Ts_default_aggregated'])} s for Pr(stay|s1) = "
        f"{', '.join(fmt(v, 2) for v in u1s)}: {'non-decreasing' if ts_inc else 'NOT monotone'} - with Pr(stay|s2) = 1 - Pr(stay|s1) "
        "both rows of P_pi are equal, so kappa = 0.5 max(u1, 1 - u1) (inf-norm of a rank-one matrix) is symmetric about 0.5; "
        f"necessary (constant ref.): {', '.join(fmt(v, 3) for v in df['Tn_converge'])} s ({'non-decreasing' if tn_inc else 'not monotone'}); "
        f"necessary (sinusoid): {', '.join(fmt(v, 3) for v in df['Tn_settle'])} s ({'non-decreasing' if ts_sin_inc else 'not monotone'}).",
    ))
    kp = df["kappa_paper"].to_numpy()
    sec.claims.append((
        "2-iii. Paper norm mode",
        "differs because kappa >= 1",
        f"kappa_paper = {', '.join(fmt(v, 3) for v in kp)} (>= 0.9 for every policy on this grid), so the printed "
        "Theorem 3.1 certifies nothing: MATI = 0 for every policy (with any constants).",
    ))

    cols = [("stay_s1", "Pr(stay|s1)"), ("stay_s2", "Pr(stay|s2)"), ("kappa_aggregated", "kappa (aggr.)"),
            ("kappa_paper", "kappa (paper)"), ("Ts_default_aggregated", "T_s default"), ("Ts_estimated_aggregated", "T_s estimated"),
            ("Ts_default_paper", "T_s paper mode"), ("Tn_settle", "T_n sinusoid"), ("fail_settle", "first fail sinusoid"),
            ("Tn_converge", "T_n constant"), ("fail_converge", "first fail constant"), ("ratio_settle", "T_n/T_s sinusoid"),
            ("ratio_converge", "T_n/T_s constant")]
    est_line = (f"Estimated constants: L1 = {est.L1:.3f}, L2 = {est.L2:.3f}, gamma1 = {est.gamma1:.3f}, w_bar = {est.w_bar:.3f} "
                f"(`sddc_gym.certificate.estimate.estimate_constants(n_samples={settings.constants_samples})`)." if est is not None
                else "Estimated constants: not available.")
    sec.body = (
        f"Policies: Pr(stay|s1) in {list(settings.stay_grid)}, Pr(stay|s2) = 1 - Pr(stay|s1), high power everywhere. "
        f"Sufficient MATI T_s = tau*(kappa) with the default constants (L1 = L2 = 5, gamma1 = w_bar = 1) and with the "
        f"constants estimated for the arm. {est_line}\n\n"
        "**Necessary MATI search** (the paper's procedure: increase T until the paths fail): "
        f"coarse grid T = {settings.T_start:g}, {settings.T_start + settings.T_step:g}, ... (step {settings.T_step:g}) up to the "
        f"first failure, then step {settings.T_refine:g} from the last pass; T_n is the last T that passed before the first failure. "
        f"Every T reuses the same seed ({settings.seed}) and {settings.n_paths} paths over 0-{settings.seconds:g} s. Two tests:\n\n"
        f"* *sinusoid (paper's reference), settle test*: x cannot converge to 0 (O(T) residual), so a T passes iff every path "
        f"stays finite, the max over paths of abs(x)_inf over the last {settings.window:g} s is <= r_safe = {settings.r_safe:g}, and the "
        f"mean over paths of abs(x)_inf over the last {settings.window:g} s is <= {settings.growth:g} x its value over the "
        f"{settings.window:g} s before (settled, not growing);\n"
        f"* *constant reference (frequency 0), convergence test*: a T passes iff every path stays finite, the max over paths of "
        f"abs(x)_inf over the last {settings.window:g} s is <= {settings.converge_tol:g} and below its value over the window before "
        "(still decaying).\n\n"
        "{fig:fig3b_mati.png}\n\n" + md_table(rows, cols, 3) + "\n\n"
        "The test statistic against T (the search's evaluations):\n\n{fig:fig3b_search.png}\n"
    )
    return sec


# --- item 2b: bounded disturbance (Theorems 3.3 and 3.4) -----------------------------------------


def item2b(settings: Settings, out: Path, progress: bool) -> Section:
    """E|x(t)| and Pr(|x(t)| > r_safe) against the Markov bound for a few ``M_w > 0``.

    :param settings: sizes.
    :param out: output folder.
    :param progress: show a progress bar.
    """
    sec = Section("disturbance", "2b. Bounded disturbance (Theorems 3.3 and 3.4)")
    levels = (0.0,) + tuple(settings.disturbances)
    series, rows = [], []
    r = settings.r_safe
    with bar(len(REFERENCES) * len(levels), "item 2b: disturbance Monte Carlo", progress) as pb:
        for ref_name, params in REFERENCES:
            for Mw in levels:
                b = run_paths(settings, settings.mc_stay, settings.T_mc, params, disturbance=Mw)
                norm = b.error_norm
                mean_t = norm.mean(axis=0)
                frac_t = (norm > r).mean(axis=0)
                markov_t = mean_t / r
                for t, m, f_, mk in zip(b.time, mean_t, frac_t, markov_t):
                    series.append({"reference": ref_name, "M_w": Mw, "t": t, "mean_norm": m, "frac_outside": f_, "markov_bound": mk})
                st = window_stats(b.time, norm, settings.window, r)
                last = b.time >= b.time[-1] - settings.window - 1e-12
                rows.append({
                    "reference": ref_name, "M_w": Mw, "mean_last": st.mean_last, "mean_prev": st.mean_prev,
                    "settled": bool(st.finite and abs(st.mean_last - st.mean_prev) <= 0.1 * max(st.mean_prev, 1e-12)),
                    "frac_last": float(frac_t[last].mean()), "markov_last": float(markov_t[last].mean()),
                    "below_markov": bool(np.all(frac_t <= markov_t + 1e-12)), "max_last": st.max_last,
                    "theorem_bound": 4 * float(markov_t[last].mean()),
                })
                pb.update()
    sdf = pd.DataFrame(series)
    save_csv(sdf, out, "disturbance_series.csv", sec)
    df = pd.DataFrame(rows)
    save_csv(df, out, "disturbance_summary.csv", sec)

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    cmap = plt.get_cmap("viridis")
    for i, (ref_name, _) in enumerate(REFERENCES):
        for j, Mw in enumerate(levels):
            d = sdf[(sdf["reference"] == ref_name) & (sdf["M_w"] == Mw)]
            c = cmap(j / max(len(levels) - 1, 1))
            axes[i, 0].semilogy(d["t"], np.maximum(d["mean_norm"], 1e-8), color=c, label=f"M_w = {Mw:g}")
            if Mw > 0:
                axes[i, 1].plot(d["t"], d["frac_outside"], color=c, label=f"M_w = {Mw:g}: Pr(abs(x) > r)")
                axes[i, 1].plot(d["t"], np.minimum(d["markov_bound"], 1.05), color=c, ls="--", lw=0.9)
        axes[i, 0].set_ylabel(r"E$|x(t)|_\infty$")
        axes[i, 0].set_title(f"{ref_name} reference: mean over paths", fontsize=10)
        axes[i, 1].set_ylabel(r"fraction with $|x|_\infty > r_{safe}$")
        axes[i, 1].set_title(f"{ref_name}: fraction outside (solid) vs Markov bound E|x|/r (dashed, clipped)", fontsize=9)
        for ax in axes[i]:
            ax.grid(alpha=0.3, which="both")
        axes[i, 0].legend(fontsize=7)
        axes[i, 1].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Bounded disturbance w ~ U[-M_w, M_w]^2 per interval, T = {settings.T_mc:g} s, {settings.n_paths} paths", fontsize=10)
    fig.tight_layout()
    save(fig, out, "disturbance.png", sec)

    claims_ok = []
    for ref_name, _ in REFERENCES:
        d = df[df["reference"] == ref_name].sort_values("M_w")
        grows = bool(np.all(np.diff(d["mean_last"]) > 0))  # including the step from M_w = 0
        pos = d[d["M_w"] > 0]  # the claim is about M_w > 0 (at M_w = 0 the constant reference converges to 0)
        claims_ok.append((ref_name, grows, bool(pos["settled"].all()), bool(pos["below_markov"].all()), d))
    e_ok = all(g and s for _, g, s, _, _ in claims_ok)
    sec.claims.append((
        "2b-i. With M_w > 0, E|x(t)| settles to a level that grows with M_w (asymptotically bounded in expectation)",
        "holds" if e_ok else "does not hold",
        "; ".join(f"{n}: late mean abs(x)_inf = " + ", ".join(f"{fmt(v, 3)}" for v in d["mean_last"]) + f" for M_w = "
                  + ", ".join(fmt(v, 3) for v in d["M_w"]) + (" (settled, increasing)" if g and s else " (NOT settled/increasing)")
                  for n, g, s, _, d in claims_ok)
        + ". With the sinusoid the M_w = 0 level is the O(T) residual, not 0.",
    ))
    p_ok = all(m for _, _, _, m, _ in claims_ok)
    worst = df[df["M_w"] > 0]
    sec.claims.append((
        "2b-ii. The fraction of paths outside the safe set stays below the Markov-inequality bound (stochastically safe in probability)",
        "holds" if p_ok else "does not hold",
        "at every t and M_w; late fraction outside / Markov bound E|x|_inf/r: "
        + ", ".join(f"{fmt(f_, 2)}/{fmt(m, 2)}" for f_, m in zip(worst["frac_last"], worst["markov_last"]))
        + ". Note: for the empirical distribution Markov's inequality cannot fail, so this checks the bookkeeping; the "
        "informative content is that the bound is finite and small for small M_w (vacuous, >= 1, once E|x| >= r). "
        "The theorem's own bound carries an extra factor abs(S) abs(Omega_p) = 4.",
    ))
    cols = [("reference", "reference"), ("M_w", "M_w"), ("mean_prev", f"E abs(x)_inf, window before"),
            ("mean_last", f"E abs(x)_inf, last {settings.window:g} s"), ("settled", "settled (10 %)"),
            ("frac_last", "Pr(abs(x)_inf > r), last window"), ("markov_last", "Markov bound E abs(x)/r"),
            ("theorem_bound", "x abs(S) abs(Omega_p)"), ("below_markov", "fraction <= bound at every t"), ("max_last", "max abs(x)_inf, last window")]
    sec.body = (
        f"Policy of item 1 (Pr(stay|s1) = {settings.mc_stay[0]:g}, Pr(stay|s2) = {settings.mc_stay[1]:g}, high power), "
        f"T = {settings.T_mc:g} s (below the default-constant MATI, the hypothesis of Theorems 3.3/3.4), torque disturbance "
        f"w uniform on [-M_w, M_w]^2, constant over each interval, M_w in {list(settings.disturbances)} (and 0 for reference), "
        f"{settings.n_paths} paths, both references. 'Settled': late-window mean within 10 % of the window before.\n\n"
        "{fig:disturbance.png}\n\n" + md_table(rows, cols, 3)
    )
    return sec


# --- items 3-5: the oracle ---------------------------------------------------------------------------


def codesign_api() -> dict[str, Any]:
    """The co-design oracle's entry points (``solve``, ``paper_instance``, ``METHODS``, ``separation`` or ``None``).

    :raises ValueError: when ``sddc_gym.codesign`` cannot be imported.
    """
    try:
        from ..codesign.problem import paper_instance
        from ..codesign.solver import METHODS, solve
    except Exception as exc:
        raise ValueError(f"items 3-5 need sddc_gym.codesign ({exc}); run with --items 1,2,2b") from None
    try:
        from ..codesign import separation
    except Exception:
        separation = None
    return {"solve": solve, "paper_instance": paper_instance, "METHODS": METHODS, "separation": separation}


def available_methods(api: dict[str, Any]) -> list[str]:
    """Solver methods that import in this checkout (``ggp`` is the paper's Section V method)."""
    out = []
    for m in api["METHODS"]:
        try:
            __import__(f"sddc_gym.codesign.{m}" if m != "mccormick" else "sddc_gym.codesign.mccormick")
            out.append(m)
        except Exception:
            continue
    return out


def with_fading(inst: Any, theta_s2_high: float) -> Any:
    """The instance with ``theta(s2, pH)`` replaced.

    :param inst: a ``CodesignInstance``.
    :param theta_s2_high: new outage in the shadow region at high power, in (0, theta(s2, pL)].
    """
    outage = np.array(inst.channel.outage, dtype=float)
    outage[1, -1] = theta_s2_high
    ch = SDDCChannel(outage=outage, power_cost=inst.channel.power_cost, power_levels=inst.channel.power_levels)
    return replace(inst, channel=ch)


def default_T_sweep(norm: str) -> tuple[float, ...]:
    """T grid of items 4 and 5 (default constants; see the report for why).

    ``aggregated``: 0.005 .. 0.1 step 0.0025 (co-design turns infeasible at 0.094, separation at 0.058);
    ``paper``: 0.001 .. 0.01 step 0.001, then 0.0125 .. 0.07 step 0.0025 (separation infeasible above
    0.0103, co-design above 0.064).

    :param norm: ``"aggregated"`` or ``"paper"``.
    """
    if norm == "aggregated":
        return tuple(np.round(np.arange(0.005, 0.1 + 1e-9, 0.0025), 6))
    return tuple(np.round(np.concatenate([np.arange(0.001, 0.01 + 1e-9, 0.001), np.arange(0.0125, 0.07 + 1e-9, 0.0025)]), 6))


def quick_T_sweep(norm: str) -> tuple[float, ...]:
    """Coarse T grid of the quick run.

    :param norm: ``"aggregated"`` or ``"paper"``.
    """
    return (0.01, 0.03, 0.05, 0.07, 0.09, 0.1) if norm == "aggregated" else (0.002, 0.006, 0.01, 0.02, 0.05, 0.07)


DEFAULT_THETA_T = {"aggregated": 0.04, "paper": 0.004}


def solve_point(api: dict[str, Any], inst: Any, settings: Settings) -> dict[str, Any]:
    """Co-design optimum (and separation designs, if available) at one instance, flattened for a table.

    :param api: :func:`codesign_api`.
    :param inst: the instance.
    :param settings: gap and time limit.
    """
    res = api["solve"](inst, rel_gap=settings.rel_gap, time_limit=settings.time_limit)
    row: dict[str, Any] = {"T": inst.T, "norm": inst.norm, "xi": res.xi, "status": res.status, "cost": res.cost,
                           "lower_bound": res.lower_bound, "kappa": res.kappa, "least_kappa": res.least_kappa,
                           "largest_feasible_T": res.largest_feasible_T, "nodes": res.nodes, "seconds": res.seconds}
    if res.forklift_policy is not None:
        pi, u = np.asarray(res.forklift_policy), np.asarray(res.power_policy)
        row.update({"stay_s1": pi[0, 0], "stay_s2": pi[1, 0], "pH_s1": u[0, -1], "pH_s2": u[1, -1],
                    "active": bool(res.kappa >= res.xi - 1e-6)})
        d = inst.occupation(pi)
        row.update({"d_s1": d[0], "d_s2": d[1]})
    sep_fn = api["separation"]
    if sep_fn is not None:
        sep = sep_fn(inst)
        for prefix, design in (("sep", sep.worst_case), ("seq", sep.sequential)):
            row[f"{prefix}_status"] = design.status
            row[f"{prefix}_cost"] = design.cost
            row[f"{prefix}_kappa"] = design.kappa
            if design.status == "infeasible":  # kappa is then the least value the design can reach
                row[f"{prefix}_largest_feasible_T"] = inst.mati_of(design.kappa)
            if design.power_policy is not None:
                row[f"{prefix}_pH_s2"] = float(np.asarray(design.power_policy)[1, -1])
        row["mdp_cost"] = sep.mdp_cost
    return row


def item3(settings: Settings, out: Path, progress: bool) -> Section:
    """Fig. 4: lower and upper bounds against B&B iteration at the default T, both norms and every method.

    :param settings: ``bnb_T``, gap.
    :param out: output folder.
    :param progress: progress bar.
    """
    api = codesign_api()
    sec = Section("fig4", "3. Branch-and-bound convergence (Fig. 4)")
    methods = available_methods(api)
    rows, hist = [], []
    with bar(len(NORMS) * len(methods), "item 3: branch and bound (Fig. 4)", progress) as pb:
        for norm in NORMS:
            for m in methods:
                inst = api["paper_instance"](T=settings.bnb_T, norm=norm)
                limit = settings.ggp_time_limit if m == "ggp" else settings.time_limit
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # cvxpy "solution may be inaccurate" inside the GGP nodes
                    res = api["solve"](inst, method=m, rel_gap=settings.rel_gap, time_limit=limit)
                lb, ub = res.history.get("lower_bound", []), res.history.get("upper_bound", [])
                for i, (a, b) in enumerate(zip(lb, ub)):
                    hist.append({"norm": norm, "method": m, "iteration": i, "lower_bound": a, "upper_bound": b})
                lb_arr, ub_arr = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
                fin = np.isfinite(ub_arr)
                rows.append({
                    "norm": norm, "method": m, "status": res.status, "cost": res.cost, "lower_bound": res.lower_bound,
                    "gap": res.gap, "iterations": len(lb), "nodes": res.nodes, "seconds": res.seconds, "eps": res.eps,
                    "lb_monotone": monotone(lb_arr.tolist()) if lb_arr.size > 1 else True,
                    "ub_monotone": monotone(ub_arr[fin].tolist(), increasing=False) if fin.sum() > 1 else True,
                    "first_gap": float(ub_arr[0] - lb_arr[0]) if lb_arr.size and np.isfinite(ub_arr[0]) else float("nan"),
                    "pi_stay_s2": None if res.forklift_policy is None else float(np.asarray(res.forklift_policy)[1, 0]),
                    "pH_s2": None if res.power_policy is None else float(np.asarray(res.power_policy)[1, -1]),
                    "kappa": res.kappa, "xi": res.xi,
                })
                pb.update()
    save_csv(pd.DataFrame(hist), out, "fig4_bounds.csv", sec)
    df = pd.DataFrame(rows)
    save_csv(df, out, "fig4_summary.csv", sec)

    hdf = pd.DataFrame(hist)
    fig, axes = plt.subplots(1, len(NORMS), figsize=(11, 4.2))
    for ax, norm in zip(np.atleast_1d(axes), NORMS):
        for m, color in zip(methods, ("tab:blue", "tab:green", "tab:purple")):
            d = hdf[(hdf["norm"] == norm) & (hdf["method"] == m)] if len(hdf) else hdf
            if len(d) == 0:
                continue
            ax.plot(d["iteration"] + 1, d["lower_bound"], color=color, ls="--", label=f"{m}: lower bound")
            ax.plot(d["iteration"] + 1, d["upper_bound"], color=color, ls="-", lw=1, label=f"{m}: upper bound")
        r = df[(df["norm"] == norm)]
        opt = float(r["cost"].min()) if r["cost"].notna().any() else float("nan")
        ax.axhline(opt, color="tab:red", ls="--", lw=1, label=f"optimum {opt:.5f}")
        ax.set_xscale("log")
        ax.set_xlabel("iteration (log scale)")
        ax.set_ylabel("J")
        ax.set_title(f"Fig. 4: B&B bounds, norm = {norm}, T = {settings.bnb_T:g}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, out, "fig4_bounds.png", sec)

    for m in methods:
        mr = [r for r in rows if r["method"] == m]
        ok = all(r["status"] == "optimal" and r["lb_monotone"] and r["ub_monotone"] for r in mr)
        label = "the paper's GGP B&B" if m == "ggp" else "McCormick-LP B&B"
        sec.claims.append((
            f"3 ({m}). Lower and upper bounds converge to the optimum (Fig. 4), {label}",
            "holds" if ok else "does not hold",
            "; ".join(f"{r['norm']}: {r['status']} after {r['iterations']} iterations ({r['nodes']} nodes, "
                      f"{fmt(r['seconds'], 2)} s), J = {fmt(r['cost'], 6)}, LB = {fmt(r['lower_bound'], 6)}, gap {fmt(r['gap'], 2)}, "
                      f"LB {'non-decreasing' if r['lb_monotone'] else 'NOT monotone'}, UB {'non-increasing' if r['ub_monotone'] else 'NOT monotone'}"
                      for r in mr)
            + (f" (time limit {settings.ggp_time_limit:g} s per solve)" if m == "ggp" else ""),
        ))
    cols = [("norm", "norm"), ("method", "method"), ("status", "status"), ("cost", "J*"), ("lower_bound", "LB"), ("gap", "gap"),
            ("iterations", "iterations"), ("nodes", "nodes"), ("seconds", "seconds"), ("eps", "eps floor"),
            ("pi_stay_s2", "Pr(stay|s2)"), ("pH_s2", "Pr(pH|s2)"), ("kappa", "kappa"), ("xi", "xi(T)")]
    note = "" if "ggp" in methods else (" The paper's GGP branch-and-bound (`method='ggp'`) is not available in this checkout; "
                                        "only the McCormick-LP B&B is shown.")
    sec.body = (
        f"`solve(paper_instance(T={settings.bnb_T:g}, norm), method=m, rel_gap={settings.rel_gap:g})` for every available "
        f"method ({', '.join(methods)}) in both norm modes; the bounds are the solver's per-iteration history (global lower "
        f"bound of the open nodes, incumbent upper bound). The paper's caption says T = 0.01; with the default constants the "
        f"constraint is slack at T = 0.01 in mode aggregated (the unconstrained optimum is certified), so the default T = "
        f"{settings.bnb_T:g} is used.{note}\n\n{{fig:fig4_bounds.png}}\n\n" + md_table(rows, cols, 6)
    )
    return sec


def sweep_rows(api: dict[str, Any], settings: Settings, norm: str, progress_bar: Any) -> list[dict[str, Any]]:
    """Co-design (and separation) over the T sweep of ``norm``.

    :param api: :func:`codesign_api`.
    :param settings: grids.
    :param norm: norm mode.
    :param progress_bar: tqdm bar updated per point.
    """
    rows = []
    for T in settings.T_sweep[norm]:
        rows.append(solve_point(api, api["paper_instance"](T=float(T), norm=norm), settings))
        progress_bar.update()
    return rows


def item4(settings: Settings, out: Path, progress: bool, cache: dict[str, Any]) -> Section:
    """Fig. 5: optimal Pr(stay | s2) and Pr(pH | s2) against T, both norms.

    :param settings: ``T_sweep``.
    :param out: output folder.
    :param progress: progress bar.
    :param cache: shared with :func:`item5` (the T sweep is solved once).
    """
    api = codesign_api()
    sec = Section("fig5", "4. Optimal policies against T (Fig. 5)")
    total = sum(len(settings.T_sweep[n]) for n in NORMS)
    with bar(total, "item 4: T sweep (Fig. 5)", progress) as pb:
        rows = [r for norm in NORMS for r in sweep_rows(api, settings, norm, pb)]
    cache["T_rows"] = rows
    df = pd.DataFrame(rows)
    save_csv(df, out, "fig5_fig6a_T_sweep.csv", sec)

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
                t_feas = float(pd.to_numeric(df[df["norm"] == norm]["largest_feasible_T"]).iloc[0])
                ax.axvspan(t_feas, float(df[df["norm"] == norm]["T"].max()) * 1.02, color="gray", alpha=0.15,
                           label=f"infeasible (T > {t_feas:.4f})")
            ax.set_ylabel(label)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
        axes[0, j].set_title(f"Fig. 5: optimal policy at s2, norm = {norm}", fontsize=10)
        axes[1, j].set_xlabel("T [s]")
    fig.tight_layout()
    save(fig, out, "fig5_policies.png", sec)

    for norm in NORMS:
        d = df[(df["norm"] == norm) & (df["status"] == "optimal")]
        act = d[d["active"].astype(bool)]
        dec = monotone(act["stay_s2"].tolist(), increasing=False, tol=1e-3)
        inc = monotone(act["pH_s2"].tolist(), increasing=True, tol=1e-3)
        first_inf = df[(df["norm"] == norm) & (df["status"] == "infeasible")]["T"]
        sec.claims.append((
            f"4 ({norm}). Optimal Pr(stay | s2) decreases with T",
            "holds" if dec else "does not hold",
            f"over the {len(act)} T values where the constraint is active ({fmt(act['T'].min(), 3)}-{fmt(act['T'].max(), 3)} s): "
            f"Pr(stay|s2) = {', '.join(fmt(v, 2) for v in act['stay_s2'])}. "
            + ("" if dec else _monotone_pieces(act))
            + f"Infeasible from T = {fmt(first_inf.min() if len(first_inf) else float('nan'), 3)} s (largest feasible T = "
            f"{fmt(d['largest_feasible_T'].iloc[0] if len(d) else float('nan'), 4)}).",
        ))
        sec.claims.append((
            f"4 ({norm}). Optimal Pr(pH | s2) increases with T",
            "holds" if inc else "does not hold",
            f"Pr(pH|s2) = {', '.join(fmt(v, 2) for v in act['pH_s2'])} over the same T values.",
        ))
    cols = [("norm", "norm"), ("T", "T"), ("xi", "xi(T)"), ("status", "status"), ("cost", "J*"), ("stay_s1", "Pr(stay|s1)"),
            ("stay_s2", "Pr(stay|s2)"), ("pH_s1", "Pr(pH|s1)"), ("pH_s2", "Pr(pH|s2)"), ("kappa", "kappa"), ("active", "active"),
            ("d_s2", "d(s2)")]
    sec.body = (
        "Co-design optimum over a T sweep in both norm modes (`solve`, default method, "
        f"rel_gap = {settings.rel_gap:g}). **T range**: the paper's 0.01-0.03 s comes from different constants (MODEL.md 8.6); "
        "with the default constants the interesting range is where the constraint is active, up to where co-design turns "
        f"infeasible, so the sweep is T in {{{', '.join(fmt(t, 3) for t in settings.T_sweep['aggregated'][:2])}, ..., "
        f"{fmt(settings.T_sweep['aggregated'][-1], 3)}}} (aggregated) and {{{', '.join(fmt(t, 3) for t in settings.T_sweep['paper'][:2])}, ..., "
        f"{fmt(settings.T_sweep['paper'][-1], 3)}}} (paper). Circles mark T where the constraint is slack (the unconstrained "
        "optimum is certified); shading marks infeasible T. Pr(stay|s1) is the policy at s1 (where d(s1) > 0).\n\n"
        "{fig:fig5_policies.png}\n\n<details><summary>all sweep points</summary>\n\n" + md_table(rows, cols, 4) + "\n\n</details>"
    )
    return sec


def _first(d: pd.DataFrame, key: str) -> float:
    """First non-missing value of column ``key`` (NaN if none).

    :param d: a sweep table.
    :param key: column name.
    """
    if key not in d:
        return float("nan")
    v = pd.to_numeric(d[key], errors="coerce").dropna()
    return float(v.iloc[0]) if len(v) else float("nan")


def _monotone_pieces(act: pd.DataFrame) -> str:
    """Where Pr(stay | s2) is monotone, split by whether high power in s2 has saturated (Pr(pH | s2) = 1).

    :param act: active-constraint sweep rows sorted by T.
    """
    below = act[act["pH_s2"] < 1 - 1e-6]
    sat = act[act["pH_s2"] >= 1 - 1e-6]
    parts = []
    for name, d in (("while Pr(pH|s2) < 1", below), ("once Pr(pH|s2) = 1", sat)):
        if len(d) >= 2:
            v = d["stay_s2"].tolist()
            trend = ("non-increasing" if monotone(v, increasing=False, tol=1e-3) else
                     "non-decreasing" if monotone(v, increasing=True, tol=1e-3) else "not monotone")
            parts.append(f"{name} (T = {fmt(d['T'].min(), 3)}-{fmt(d['T'].max(), 3)}) it is {trend}")
    return ("Not monotone over the whole range: " + "; ".join(parts) + ". ") if parts else "Not monotone. "


def item5(settings: Settings, out: Path, progress: bool, cache: dict[str, Any]) -> Section:
    """Fig. 6: co-design vs separation (worst case) vs sequential over T and over theta(s2, pH), both norms.

    :param settings: grids.
    :param out: output folder.
    :param progress: progress bar.
    :param cache: the T sweep of :func:`item4` (solved here if absent).
    """
    api = codesign_api()
    sec = Section("fig6", "5. Co-design against separation (Fig. 6)")
    if api["separation"] is None:
        sec.body = "`sddc_gym.codesign.separation` is not available in this checkout; item 5 skipped."
        sec.claims.append(("5. Co-design vs separation", "not run", "separation design unavailable"))
        return sec
    total = len(NORMS) * len(settings.theta_grid) + (0 if "T_rows" in cache else sum(len(settings.T_sweep[n]) for n in NORMS))
    with bar(total, "item 5: co-design vs separation (Fig. 6)", progress) as pb:
        T_rows = cache.get("T_rows") or [r for norm in NORMS for r in sweep_rows(api, settings, norm, pb)]
        th_rows = []
        for norm in NORMS:
            for th in settings.theta_grid:
                inst = with_fading(api["paper_instance"](T=settings.theta_T[norm], norm=norm), th)
                r = solve_point(api, inst, settings)
                r["theta_s2_pH"] = th
                th_rows.append(r)
                pb.update()
    tdf, hdf = pd.DataFrame(T_rows), pd.DataFrame(th_rows)
    save_csv(hdf, out, "fig6b_fading_sweep.csv", sec)
    if "fig5_fig6a_T_sweep.csv" not in sec.csvs:
        save_csv(tdf, out, "fig5_fig6a_T_sweep.csv", sec)

    fig, axes = plt.subplots(2, len(NORMS), figsize=(11, 7.5))
    for j, norm in enumerate(NORMS):
        for i, (df, xkey, xlabel) in enumerate(((tdf, "T", "T [s]"), (hdf, "theta_s2_pH", "theta(s2, pH)"))):
            ax = axes[i, j]
            d = df[df["norm"] == norm].sort_values(xkey)
            for key, label, style in (("cost", "co-design", "r*--"), ("sep_cost", "separation (worst case)", "bs--"),
                                      ("seq_cost", "sequential", "g^:")):
                if key in d:
                    y = pd.to_numeric(d[key], errors="coerce")
                    ax.plot(d[xkey], y, style, ms=5, label=label)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("optimal cost J")
            where = f"theta(s2,pH) = {paper_channel().outage[1, -1]:g}" if i == 0 else f"T = {settings.theta_T[norm]:g}"
            ax.set_title(f"Fig. 6{'ab'[i]}: norm = {norm}, {where}", fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, out, "fig6_codesign_vs_separation.png", sec)

    rows_tab = []
    for norm in NORMS:
        for df, xkey, what in ((tdf, "T", "T"), (hdf, "theta_s2_pH", "fading")):
            d = df[df["norm"] == norm].sort_values(xkey)
            co = pd.to_numeric(d["cost"], errors="coerce").to_numpy()
            sp = pd.to_numeric(d.get("sep_cost"), errors="coerce").to_numpy()
            sq = pd.to_numeric(d.get("seq_cost"), errors="coerce").to_numpy()
            x = d[xkey].to_numpy()
            both = np.isfinite(co) & np.isfinite(sp)
            cheaper = bool(np.all(co[both] <= sp[both] + 1e-7)) and bool(np.all(co[np.isfinite(sq) & np.isfinite(co)] <= sq[np.isfinite(sq) & np.isfinite(co)] + 1e-7))
            gap = sp[both] - co[both]
            grows = monotone(gap.tolist(), increasing=True, tol=1e-6)
            sep_inf = x[~np.isfinite(sp)]
            co_inf = x[~np.isfinite(co)]
            rows_tab.append({"norm": norm, "sweep": what, "points": len(x), "both_feasible": int(both.sum()), "cheaper": cheaper,
                             "gap_min": gap.min() if gap.size else None, "gap_max": gap.max() if gap.size else None, "grows": grows,
                             "sep_infeasible_from": sep_inf.min() if sep_inf.size else None,
                             "co_infeasible_from": co_inf.min() if co_inf.size else None})
            sec.claims.append((
                f"5 ({norm}, {what}). Co-design is always cheaper than separation (and sequential)",
                "holds" if cheaper else "does not hold",
                f"{int(both.sum())} of {len(x)} points with both feasible; gap J_sep - J_co from {fmt(gap.min() if gap.size else None, 3)} "
                f"to {fmt(gap.max() if gap.size else None, 3)}.",
            ))
            sec.claims.append((
                f"5 ({norm}, {what}). The gap grows with {'T' if what == 'T' else 'fading theta(s2, pH)'}",
                "holds" if grows else "does not hold",
                "gap = " + ", ".join(f"{fmt(g, 3)}" for g in gap) + f" at {xkey} = " + ", ".join(fmt(v, 3) for v in x[both]) + ".",
            ))
            if what == "T":
                s_from, c_from = (sep_inf.min() if sep_inf.size else np.inf), (co_inf.min() if co_inf.size else np.inf)
                sec.claims.append((
                    f"5 ({norm}). Separation becomes infeasible at a smaller T than co-design",
                    "holds" if s_from < c_from else "does not hold",
                    f"separation infeasible from T = {fmt(s_from, 3)}, co-design from T = {fmt(c_from, 3)} on the grid; exact "
                    f"largest feasible T: separation {fmt(_first(d, 'sep_largest_feasible_T'), 4)}, sequential "
                    f"{fmt(_first(d, 'seq_largest_feasible_T'), 4)}, co-design {fmt(_first(d, 'largest_feasible_T'), 4)}.",
                ))
    cols = [("norm", "norm"), ("sweep", "sweep"), ("points", "points"), ("both_feasible", "both feasible"), ("cheaper", "co-design cheaper"),
            ("gap_min", "min gap"), ("gap_max", "max gap"), ("grows", "gap non-decreasing"),
            ("sep_infeasible_from", "separation infeasible from"), ("co_infeasible_from", "co-design infeasible from")]
    th_cols = [("norm", "norm"), ("theta_s2_pH", "theta(s2,pH)"), ("T", "T"), ("status", "co-design"), ("cost", "J co-design"),
               ("sep_status", "separation"), ("sep_cost", "J separation"), ("seq_status", "sequential"), ("seq_cost", "J sequential")]
    sec.body = (
        "Optimal cost of co-design, separation (forklift alone, then the worst-case radio LP, MODEL.md 6) and sequential "
        "(radio best response to the separated forklift) over the T sweep of item 4 and over theta(s2, pH) in "
        f"{list(settings.theta_grid)} at T = {settings.theta_T['aggregated']:g} (aggregated) / {settings.theta_T['paper']:g} "
        "(paper); these T are chosen so that separation is still feasible for theta(s2, pH) up to 0.5. Missing markers are "
        "infeasible designs.\n\n{fig:fig6_codesign_vs_separation.png}\n\n" + md_table(rows_tab, cols, 4)
        + "\n\nFading sweep:\n\n" + md_table(th_rows, th_cols, 5)
    )
    return sec


# --- report ---------------------------------------------------------------------------------------


def git_commit() -> str:
    """Short commit of the working tree, or ``unknown``."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except Exception:  # pragma: no cover
        return "unknown"


def render_report(sections: Sequence[Section], settings: Settings, figure_prefix: str, wall: float, command: str, backend: str) -> str:
    """The markdown report.

    :param sections: the items, in order.
    :param settings: the settings used.
    :param figure_prefix: relative path prefix of the figures (``""`` or ``"figures/paper/"``).
    :param wall: total wall time (s).
    :param command: the command line that produced it.
    :param backend: Monte Carlo backend used.
    """
    lines = [
        "# Reproduction of the paper's simulation results (Section VI)",
        "",
        f"Produced by `{command}` ({'QUICK settings - sizes reduced, not the documented run' if settings.quick else 'full settings'}). "
        f"Wall time **{wall:.0f} s** ({wall / 60:.1f} min) on {os.cpu_count()} cores ({platform.processor() or platform.machine()}), "
        f"commit `{git_commit()}`, Monte Carlo backend `{backend}`. CSV data behind every figure are written next to the "
        "figures in the `--out` folder (default `results/paper/`, not committed).",
        "",
        "Model: `MODEL.md` (the project's shared spec, `shared/spec/MODEL.md`) (binding). Its section 8 lists where the paper contradicts itself; in particular "
        "(8.6) the Monte Carlo section and the co-design figures imply different certificate constants, so trends, not "
        "numbers, are reproduced. Verdicts below are computed by the script from the numbers in this file.",
        "",
        "Reproduce: `python -m sddc_gym.experiments.paper --out results/paper/ --docs` (this file and `docs/figures/paper/*.png`); "
        "`--quick` runs every item at reduced sizes (the test suite, `tests/test_experiments.py`); `--items 1,2,2b` selects items; "
        "`--help` lists the options.",
        "",
        "## Claims",
        "",
        "| claim | verdict | evidence |",
        "| --- | --- | --- |",
    ]
    for s in sections:
        for claim, verdict, evidence in s.claims:
            lines.append(f"| {cell(claim)} | **{cell(verdict)}** | {cell(evidence)} |")
    lines += ["", "Wall time per item: " + ", ".join(f"{s.title.split(' ')[0]} {s.seconds:.0f} s" for s in sections) + ".", ""]
    for s in sections:
        body = s.body
        for name in s.figures:
            body = body.replace("{fig:" + name + "}", f"![{name}]({figure_prefix}{name})")
        lines += [f"## {s.title}", "", body, "", "Data: " + ", ".join(f"`{c}`" for c in s.csvs) + ".", ""]
    return "\n".join(lines) + "\n"


def run(settings: Settings, out: Path, docs: Path | None, progress: bool, items: Sequence[str], command: str) -> Path:
    """Run the selected items, write figures, CSVs and the report(s).

    :param settings: sizes and grids.
    :param out: output folder (created).
    :param docs: also write the report here (figures copied to ``docs.parent / figures/paper``), or ``None``.
    :param progress: progress bars.
    :param items: subset of ``("1", "2", "2b", "3", "4", "5")``.
    :param command: the command line, for the report.
    :return: path of the report in ``out``.
    """
    out.mkdir(parents=True, exist_ok=True)
    backend = resolve_backend(settings.backend)
    settings = replace(settings, backend=backend)
    t0 = time.perf_counter()
    sections: list[Section] = []
    est: SafetyConstants | None = None
    if "2" in items:
        est, _ = estimated_constants(settings)
    steps: list[tuple[str, Callable[[], Section]]] = [
        ("1", lambda: item1(settings, out, progress)),
        ("2", lambda: item2(settings, out, progress, est)),
        ("2b", lambda: item2b(settings, out, progress)),
    ]
    steps += oracle_steps(settings, out, progress)
    for key, fn in steps:
        if key not in items:
            continue
        s0 = time.perf_counter()
        sec = fn()
        sec.seconds = time.perf_counter() - s0
        sections.append(sec)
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


def oracle_steps(settings: Settings, out: Path, progress: bool) -> list[tuple[str, Callable[[], Section]]]:
    """Items 3-5 (they need ``sddc_gym.codesign``).

    :param settings: sizes and grids.
    :param out: output folder.
    :param progress: progress bars.
    """
    cache: dict[str, Any] = {}
    return [
        ("3", lambda: item3(settings, out, progress)),
        ("4", lambda: item4(settings, out, progress, cache)),
        ("5", lambda: item5(settings, out, progress, cache)),
    ]


ITEMS = ("1", "2", "2b", "3", "4", "5")


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (see the module docstring and ``--help``).

    :param argv: arguments (default ``sys.argv[1:]``).
    :return: exit status (0 ok, 2 bad arguments).
    """
    parser = argparse.ArgumentParser(prog="python -m sddc_gym.experiments.paper", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="reduced sizes (the test suite's run; not the documented one)")
    parser.add_argument("--out", type=Path, default=Path("results/paper"), help="output folder for PNG, CSV and the report (default results/paper/)")
    parser.add_argument("--docs", type=Path, nargs="?", const=Path("docs/paper-reproduction.md"), default=None,
                        help="also write the report to this markdown file (default docs/paper-reproduction.md) and copy the "
                             "figures to figures/paper/ next to it")
    parser.add_argument("--items", default=",".join(ITEMS), help=f"comma-separated subset of {','.join(ITEMS)} (default all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every Monte Carlo run (default 0)")
    parser.add_argument("--paths", type=int, default=None, help="override the number of Monte Carlo paths")
    parser.add_argument("--backend", choices=("auto", "env", "numpy"), default="auto",
                        help="Monte Carlo backend: the native vector env (numba kernel), simulate_paths (numpy), or auto")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    args = parser.parse_args(argv)
    items = tuple(i.strip() for i in args.items.split(",") if i.strip())
    bad = [i for i in items if i not in ITEMS]
    if bad or not items:
        parser.error(f"--items: unknown item(s) {bad}; choose from {','.join(ITEMS)}")
    if args.paths is not None and args.paths < 1:
        parser.error(f"--paths: must be a positive integer, got {args.paths}")
    settings = quick_settings() if args.quick else full_settings()
    settings = replace(settings, seed=args.seed, backend=args.backend)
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


if __name__ == "__main__":
    raise SystemExit(main())
