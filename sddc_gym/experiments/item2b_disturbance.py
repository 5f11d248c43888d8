"""Item 2b: bounded disturbance (Theorems 3.3 / 3.4): E|x(t)| and Pr(|x(t)| > r_safe) against the Markov bound."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from .common import Claim, Column, Item, Tables, fmt, md_table, run_paths, save_figure
from .montecarlo import bar, window_stats
from .settings import REFERENCES, Settings

#: ``|S| |Omega_p|``: the extra factor of the theorem's own probability bound (2 forklift states x 2 power levels).
THEOREM_FACTOR = 4


def levels(settings: Settings) -> tuple[float, ...]:
    """``M_w`` values run: 0 (for reference) and the settings' disturbances.

    :param settings: ``disturbances``.
    """
    return (0.0,) + tuple(settings.disturbances)


def data(settings: Settings, progress: bool, shared: Tables) -> Tables:
    """Monte Carlo of both references at every ``M_w`` under the policy of item 1.

    :param settings: sizes.
    :param progress: show a progress bar.
    :param shared: unused (protocol of :class:`~.common.Item`).
    :return: ``series`` (per reference, M_w, t: mean norm, fraction outside, Markov bound) and ``summary`` (per reference and M_w).
    """
    series, rows = [], []
    r = settings.r_safe
    with bar(len(REFERENCES) * len(levels(settings)), "item 2b: disturbance Monte Carlo", progress) as pb:
        for ref_name, params in REFERENCES:
            for Mw in levels(settings):
                b = run_paths(settings, settings.mc_stay, settings.T_mc, params, disturbance=Mw)
                norm = b.error_norm
                mean_t = norm.mean(axis=0)
                frac_t = (norm > r).mean(axis=0)
                markov_t = mean_t / r
                series.append(
                    pd.DataFrame(
                        {
                            "reference": ref_name,
                            "M_w": Mw,
                            "t": b.time,
                            "mean_norm": mean_t,
                            "frac_outside": frac_t,
                            "markov_bound": markov_t,
                        }
                    )
                )
                st = window_stats(b.time, norm, settings.window, r)
                last = b.time >= b.time[-1] - settings.window - 1e-12
                rows.append(
                    {
                        "reference": ref_name,
                        "M_w": Mw,
                        "mean_last": st.mean_last,
                        "mean_prev": st.mean_prev,
                        "settled": bool(st.finite and abs(st.mean_last - st.mean_prev) <= 0.1 * max(st.mean_prev, 1e-12)),
                        "frac_last": float(frac_t[last].mean()),
                        "markov_last": float(markov_t[last].mean()),
                        "below_markov": bool(np.all(frac_t <= markov_t + 1e-12)),
                        "max_last": st.max_last,
                        "theorem_bound": THEOREM_FACTOR * float(markov_t[last].mean()),
                    }
                )
                pb.update()
    return {"series": pd.concat(series, ignore_index=True), "summary": pd.DataFrame(rows)}


def plot(tables: Tables, settings: Settings, out: Path) -> list[str]:
    """Mean norm and fraction outside vs the Markov bound against time, per reference and ``M_w``.

    :param tables: from :func:`data`.
    :param settings: sizes (title).
    :param out: output folder.
    """
    sdf = tables["series"]
    lv = levels(settings)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    cmap = plt.get_cmap("viridis")
    for i, (ref_name, _) in enumerate(REFERENCES):
        for j, Mw in enumerate(lv):
            d = sdf[(sdf["reference"] == ref_name) & (sdf["M_w"] == Mw)]
            c = cmap(j / max(len(lv) - 1, 1))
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
    return [save_figure(fig, out, "disturbance.png", settings.quick)]


def claims(tables: Tables, settings: Settings) -> list[Claim]:
    """Claims 2b-i (bounded in expectation, growing with M_w) and 2b-ii (below the Markov bound).

    :param tables: from :func:`data`.
    :param settings: unused (protocol of :class:`~.common.Item`).
    """
    df = tables["summary"]
    per_ref = []
    for ref_name, _ in REFERENCES:
        d = df[df["reference"] == ref_name].sort_values("M_w")
        grows = bool(np.all(np.diff(d["mean_last"]) > 0))  # including the step from M_w = 0
        pos = d[d["M_w"] > 0]  # the claim is about M_w > 0 (at M_w = 0 the constant reference converges to 0)
        per_ref.append((ref_name, grows and bool(pos["settled"].all()), bool(pos["below_markov"].all()), d))
    worst = df[df["M_w"] > 0]
    return [
        (
            "2b-i. With M_w > 0, E|x(t)| settles to a level that grows with M_w (asymptotically bounded in expectation)",
            "holds" if all(ok for _, ok, _, _ in per_ref) else "does not hold",
            "; ".join(
                f"{n}: late mean abs(x)_inf = "
                + ", ".join(f"{fmt(v, 3)}" for v in d["mean_last"])
                + " for M_w = "
                + ", ".join(fmt(v, 3) for v in d["M_w"])
                + (" (settled, increasing)" if ok else " (NOT settled/increasing)")
                for n, ok, _, d in per_ref
            )
            + ". With the sinusoid the M_w = 0 level is the O(T) residual, not 0.",
        ),
        (
            "2b-ii. The fraction of paths outside the safe set stays below the Markov-inequality bound (stochastically safe in probability)",
            "holds" if all(m for _, _, m, _ in per_ref) else "does not hold",
            "at every t and M_w; late fraction outside / Markov bound E|x|_inf/r: "
            + ", ".join(f"{fmt(f_, 2)}/{fmt(m, 2)}" for f_, m in zip(worst["frac_last"], worst["markov_last"]))
            + ". Note: for the empirical distribution Markov's inequality cannot fail, so this checks the bookkeeping; the "
            "informative content is that the bound is finite and small for small M_w (vacuous, >= 1, once E|x| >= r). "
            f"The theorem's own bound carries an extra factor abs(S) abs(Omega_p) = {THEOREM_FACTOR}.",
        ),
    ]


def body(tables: Tables, settings: Settings) -> str:
    """Setup, figure and the summary table.

    :param tables: from :func:`data`.
    :param settings: sizes.
    """
    cols: list[Column] = [
        "reference",
        ("M_w", "M_w"),
        ("mean_prev", "E abs(x)_inf, window before"),
        ("mean_last", f"E abs(x)_inf, last {settings.window:g} s"),
        ("settled", "settled (10 %)"),
        ("frac_last", "Pr(abs(x)_inf > r), last window"),
        ("markov_last", "Markov bound E abs(x)/r"),
        ("theorem_bound", "x abs(S) abs(Omega_p)"),
        ("below_markov", "fraction <= bound at every t"),
        ("max_last", "max abs(x)_inf, last window"),
    ]
    return (
        f"Policy of item 1 (Pr(stay|s1) = {settings.mc_stay[0]:g}, Pr(stay|s2) = {settings.mc_stay[1]:g}, high power), "
        f"T = {settings.T_mc:g} s (below the paper-constant MATI, the hypothesis of Theorems 3.3/3.4), torque disturbance "
        f"w uniform on [-M_w, M_w]^2, constant over each interval, M_w in {list(settings.disturbances)} (and 0 for reference), "
        f"{settings.n_paths} paths, both references. 'Settled': late-window mean within 10 % of the window before.\n\n"
        "{fig:disturbance.png}\n\n" + md_table(tables["summary"], cols, 3)
    )


ITEM = Item.of_module(
    __name__,
    key="2b",
    title="2b. Bounded disturbance (Theorems 3.3 and 3.4)",
    csvs={"series": "disturbance_series.csv", "summary": "disturbance_summary.csv"},
)
