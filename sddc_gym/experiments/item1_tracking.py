"""Item 1: almost-sure safety (Fig. 3a): max/min over paths of each tracking-error component against time."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..certificate import get_profile, kappa, mati
from ..simulation import PathBundle
from .common import Claim, Column, Item, Tables, fmt, kappa_args, md_table, run_paths, save_figure
from .montecarlo import bar, window_stats
from .settings import PROFILE, REFERENCES, Settings

COMPONENT_LABELS = ("$e_1 = q_1 - q_{d,1}$ [rad]", "$e_2 = q_2 - q_{d,2}$ [rad]", r"$\dot e_1$ [rad/s]", r"$\dot e_2$ [rad/s]")


def envelope(bundle: PathBundle) -> np.ndarray:
    """Per component, ``max(|max_p x_i(t)|, |min_p x_i(t)|)``, shape ``(K + 1, 4)`` (inf once non-finite).

    :param bundle: sampled paths.
    """
    with np.errstate(invalid="ignore"):
        e = np.maximum(np.abs(np.max(bundle.error, axis=0)), np.abs(np.min(bundle.error, axis=0)))
    return np.where(np.isfinite(e), e, np.inf)


def summarize(name: str, b: PathBundle, settings: Settings) -> dict[str, object]:
    """One row of the summary table: envelope at 0 and late, late norms, safety, delivery, convergence.

    :param name: reference name.
    :param b: its paths.
    :param settings: window and ``r_safe``.
    """
    env = envelope(b)
    norm = b.error_norm
    st = window_stats(b.time, norm, settings.window, settings.r_safe)
    last = b.time >= b.time[-1] - settings.window - 1e-12
    ratio = float(np.max(env[last]) / np.max(env[0]))
    return {
        "reference": name,
        "env0": float(np.max(env[0])),
        "env_last": float(np.max(env[last])),
        "ratio": ratio,
        "mean_last": st.mean_last,
        "max_end": float(norm[:, -1].max()),
        "mean_end": float(norm[:, -1].mean()),
        "ever_unsafe": float(np.mean(norm.max(axis=1) > settings.r_safe)),
        "delivery": float(b.delivered.mean()),
        "shadow": float(np.mean(b.forklift_state == 1)),
        "converged": bool(ratio <= 0.1 and st.max_last < st.max_prev),
    }


def data(settings: Settings, progress: bool, shared: Tables) -> Tables:
    """Monte Carlo of both references under the item's policy.

    :param settings: sizes.
    :param progress: show a progress bar.
    :param shared: unused (protocol of :class:`~.common.Item`).
    :return: ``series`` (per time: max/min per component, mean/max norm, per reference) and ``summary`` (one row per reference).
    """
    series: dict[str, np.ndarray] = {}
    rows = []
    with bar(len(REFERENCES), "item 1: Monte Carlo (Fig. 3a)", progress) as pb:
        for name, params in REFERENCES:
            b = run_paths(settings, settings.mc_stay, settings.T_mc, params)
            norm = b.error_norm
            series["t"] = b.time
            for i in range(4):
                series[f"{name}_max_x{i + 1}"] = b.error[:, :, i].max(axis=0)
                series[f"{name}_min_x{i + 1}"] = b.error[:, :, i].min(axis=0)
            series[f"{name}_mean_norm"] = norm.mean(axis=0)
            series[f"{name}_max_norm"] = norm.max(axis=0)
            rows.append(summarize(name, b, settings))
            pb.update()
    return {"series": pd.DataFrame(series), "summary": pd.DataFrame(rows)}


def plot(tables: Tables, settings: Settings, out: Path) -> list[str]:
    """Fig. 3a per reference (2 x 2 components) and the norm envelope of both.

    :param tables: from :func:`data`.
    :param settings: sizes (titles).
    :param out: output folder.
    """
    s = tables["series"]
    t = s["t"].to_numpy()
    names = []
    for name, _ in REFERENCES:
        fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
        for i, ax in enumerate(axes.T.flat):
            ax.plot(t, s[f"{name}_max_x{i + 1}"], color="tab:blue", lw=1.2, label="max over paths")
            ax.plot(t, s[f"{name}_min_x{i + 1}"], color="tab:red", lw=1.2, label="min over paths")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(COMPONENT_LABELS[i])
            ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        axes[0, 0].legend(fontsize=8, loc="upper right")
        ref = "sinusoidal reference (paper)" if name == "sinusoid" else "constant reference (frequency 0)"
        fig.suptitle(
            f"Fig. 3a: tracking error, {settings.n_paths} paths, T = {settings.T_mc:g} s, "
            f"Pr(stay|s1) = {settings.mc_stay[0]:g}, Pr(stay|s2) = {settings.mc_stay[1]:g}, high power\n{ref}",
            fontsize=10,
        )
        names.append(save_figure(fig, out, f"fig3a_{name}.png", settings.quick))

    fig, ax = plt.subplots(figsize=(8, 4))
    for (name, _), color in zip(REFERENCES, ("tab:blue", "tab:green")):
        ax.semilogy(t, s[f"{name}_max_norm"], color=color, lw=1.2, label=f"{name}: max over paths")
        ax.semilogy(t, s[f"{name}_mean_norm"], color=color, lw=1.2, ls="--", label=f"{name}: mean over paths")
    ax.axhline(settings.r_safe, color="k", ls=":", lw=1, label="r_safe")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$|x(t)|_\infty$")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"|x|_inf over {settings.n_paths} paths (T = {settings.T_mc:g} s): sinusoidal vs constant reference", fontsize=10)
    names.append(save_figure(fig, out, "fig3a_envelope.png", settings.quick))
    return names


def claims(tables: Tables, settings: Settings) -> list[Claim]:
    """Claims 1 (sinusoid: no convergence to zero, bounded instead) and 1' (constant reference converges).

    :param tables: from :func:`data`.
    :param settings: window and ``r_safe`` (evidence text).
    """
    summary = tables["summary"].set_index("reference")
    sin, con = summary.loc["sinusoid"], summary.loc["constant"]
    return [
        (
            "1. Max and min over paths of each error component converge to zero (paper's sinusoidal reference)",
            "holds" if sin["converged"] else "does not hold",
            f"the envelope settles instead: max over paths of the component envelope over the last {settings.window:g} s is "
            f"{fmt(sin['env_last'], 3)} vs {fmt(sin['env0'], 3)} at t = 0; mean |x|_inf = {fmt(sin['mean_last'], 3)}. "
            "Differs because the reference moves and the controller holds the last measurement (sample-and-hold): "
            "even with every packet delivered the error keeps an O(T) residual; the paths stay bounded "
            f"({fmt(100 * sin['ever_unsafe'], 2)} % ever leave |x|_inf <= {settings.r_safe:g}).",
        ),
        (
            "1'. Same, constant reference (frequency 0), where convergence to zero is meaningful",
            "holds" if con["converged"] else "does not hold",
            f"envelope {fmt(con['env0'], 3)} at t = 0 -> {fmt(con['env_last'], 3)} over the last {settings.window:g} s "
            f"(ratio {fmt(con['ratio'], 3)}; criterion: ratio <= 0.1 and still decreasing).",
        ),
    ]


def body(tables: Tables, settings: Settings) -> str:
    """Setup, certificate check of ``T``, figures and the summary table.

    :param tables: from :func:`data`.
    :param settings: sizes.
    """
    cols: list[Column] = [
        "reference",
        ("env0", "envelope at t=0"),
        ("env_last", f"envelope, last {settings.window:g} s"),
        ("mean_last", f"mean abs(x)_inf, last {settings.window:g} s"),
        ("max_end", "max abs(x)_inf at t_end"),
        ("mean_end", "mean abs(x)_inf at t_end"),
        ("ever_unsafe", "fraction ever outside safe set"),
        ("delivery", "delivery rate"),
        ("shadow", "time in s2"),
        ("converged", "converged"),
    ]
    k_agg = kappa(*kappa_args(settings.mc_stay), "aggregated")
    constants = get_profile(PROFILE).constants
    return (
        f"{settings.n_paths} paths over 0-{settings.seconds:g} s, T = {settings.T_mc:g} s, Pr(stay|s1) = {settings.mc_stay[0]:g}, "
        f"Pr(stay|s2) = {settings.mc_stay[1]:g}, high power everywhere; x(0) uniform in +-0.05 around the reference, "
        f"held measurement correct at t = 0. Certificate (profile `{PROFILE}`: paper constants, aggregated norm): "
        f"kappa = {k_agg:.3f}, MATI = {mati(k_agg, constants):.4f} s >= T, so T = {settings.T_mc:g} is certified as the paper states.\n\n"
        "{fig:fig3a_sinusoid.png}\n\n{fig:fig3a_constant.png}\n\n{fig:fig3a_envelope.png}\n\n"
        "The *envelope* of a component is max(abs(max over paths), abs(min over paths)).\n\n" + md_table(tables["summary"], cols, 3)
    )


ITEM = Item.of_module(
    __name__, key="1", title="1. Almost-sure safety (Fig. 3a)", csvs={"series": "fig3a_tracking_error.csv", "summary": "fig3a_summary.csv"}
)
