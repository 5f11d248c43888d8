"""Outputs of ``evaluate.py``: the table, ``summary.json``, ``summary.csv`` and the PNG plots."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rich.console import Console
from rich.table import Table

from sddc_gym.files import atomic_write_text

CSV_KEYS = (
    "name",
    "cost_mean",
    "cost_ci95",
    "exact_cost",
    "regret",
    "regret_pct",
    "kappa",
    "certified",
    "ex_bound",
    "ex_late",
    "ex_late_ci95",
    "violation_rate",
    "diverged_rate",
    "violation_step_rate",
    "kappa_source",
    "kappa_marginal",
    "kappa_marginal_uniform",
    "certifiable",
    "cert_reason",
    "score",
)


#: The mark after ``kappa`` per ``kappa_source`` (the table's footnote explains them).
_KAPPA_MARK = {"exact": "", "contexts": "^", "marginal": "*"}


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def print_table(summary: dict[str, Any], console: Console | None = None) -> None:
    """Print the evaluation table.

    :param summary: the ``summary.json`` object.
    :param console: a rich console (default: a new one).
    """
    console = console or Console(width=160)
    oracle = "none (nothing certifiable)" if summary.get("oracle_cost") is None else f"{summary['oracle_cost']:.4f}"
    title = (
        f"profile {summary.get('profile', '-')} ({summary.get('norm', '-')} norm), T={summary['T']:g} s, "
        f"threshold={summary.get('threshold', summary['xi']):.4f}, oracle J={oracle}, {summary['episodes']} episodes"
    )
    t = Table(title=title)
    for col in (
        "policy",
        "J (MC)",
        "+-95%",
        "J exact",
        "regret",
        "regret %",
        "kappa",
        "cert.",
        "B",
        "E|x| late",
        "+-95%",
        "viol. ep.",
        "diverged",
        "score",
    ):
        t.add_column(col, justify="right" if col != "policy" else "left")
    for p in summary["policies"]:
        t.add_row(
            p["name"],
            _fmt(p["cost_mean"]),
            _fmt(p["cost_ci95"]),
            _fmt(p["exact_cost"]),
            _fmt(p["regret"]),
            _fmt(p["regret_pct"], 2),
            _fmt(p["kappa"]) + _KAPPA_MARK.get(p["kappa_source"], "*"),
            "n/c" if p.get("certifiable") is False else _fmt(p["certified"]),
            _fmt(p.get("ex_bound")),
            _fmt(p.get("ex_late")),
            _fmt(p.get("ex_late_ci95")),
            _fmt(p["violation_rate"], 3),
            _fmt(p["diverged_rate"], 3),
            _fmt(p.get("score")),
        )
    console.print(t)
    console.print(
        "kappa: exact tables (policy stationary in the forklift state); kappa^: at the worst of the policy's finitely many contexts "
        "(sees more than the forklift state); kappa*: the larger marginal's, for information only. "
        "cert.: kappa <= threshold; n/c: not certifiable, the proof does not cover the policy (reason in summary.json, cert_reason). "
        "B: the certificate's ultimate bound on E|x|_inf (certified, sound norm only). "
        "E|x| late: measured mean of |x|_inf over the last 2 s of the episodes. viol. ep.: episodes with >= 1 violation. "
        "score: J*/J if certified and the violation rate's upper Wilson bound is within the limit, else 0 (docs/benchmark.md)."
    )
    reasons: dict[str, list[str]] = {}
    for p in summary["policies"]:
        if p.get("certifiable") is False:
            reasons.setdefault(str(p.get("cert_reason")), []).append(p["name"])
    for reason, names in reasons.items():  # one line per reason, not per seed
        console.print(f"n/c ({', '.join(names)}): {reason}")


def write_json(summary: dict[str, Any], path: Path) -> None:
    """Write ``summary.json`` atomically (a reader never sees half a file).

    :param summary: the summary object.
    :param path: destination.
    """
    atomic_write_text(path, json.dumps(summary, indent=2) + "\n")


def write_csv(summary: dict[str, Any], path: Path) -> None:
    """Write ``summary.csv`` (one row per policy) atomically.

    :param summary: the summary object.
    :param path: destination.
    """
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(CSV_KEYS), extrasaction="ignore")
    w.writeheader()
    for p in summary["policies"]:
        w.writerow({k: p.get(k) for k in CSV_KEYS})
    atomic_write_text(path, buf.getvalue())


def plot_costs(summary: dict[str, Any], path: Path) -> None:
    """Bar chart of the Monte Carlo cost (95% CI) with the oracle and separation lines; certified bars are green."""
    pols = summary["policies"]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.75 * len(pols) + 2), 4.2))
    x = np.arange(len(pols))
    colors = ["tab:green" if p["certified"] else "tab:red" for p in pols]
    ax.bar(x, [p["cost_mean"] for p in pols], yerr=[p["cost_ci95"] for p in pols], color=colors, alpha=0.8, capsize=3)
    if summary.get("oracle_cost") is not None:
        ax.axhline(summary["oracle_cost"], color="k", ls="--", lw=1.2, label=f"oracle J = {summary['oracle_cost']:.3f}")
    sep = next((p for p in pols if p["name"] == "separation_worst_case"), None)
    if sep is not None:
        ax.axhline(sep["exact_cost"], color="tab:purple", ls=":", lw=1.5, label=f"separation J = {sep['exact_cost']:.3f}")
    ax.set_xticks(x, [p["name"] for p in pols], rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("J (Monte Carlo, 95% CI)")
    ax.set_title(
        f"Cost per policy (green: certified, kappa <= {summary.get('threshold', summary['xi']):.3f}; {summary.get('profile', '')} profile, T = {summary['T']:g} s)",
        fontsize=10,
    )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def curve_bands(summary: dict[str, Any], reps: int = 2000) -> dict[str, dict[str, Any]]:
    """Per baseline, the learning curve over seeds: mean, IQM and a 95 % interval per checkpoint.

    Seeds are grouped by the run name's ``algo`` part, on the checkpoints every seed has. With two or more seeds
    the interval is the percentile bootstrap of the mean over seeds (seeds resampled with replacement,
    :func:`~baselines.scoring.aggregate.stratified_bootstrap_ci` with one task, ``reps`` resamples, seed 0) and
    the IQM is rliable's ``aggregate_iqm``; with one seed it is that checkpoint's Monte Carlo 95 % interval.

    :param summary: the summary (its ``learning_curves``).
    :param reps: bootstrap resamples.
    :return: ``{algo: {"seeds", "timesteps", "mean", "iqm", "low", "high", "band"}}`` (``band``: ``"bootstrap"`` or ``"monte_carlo"``).
    """
    from rliable import metrics

    from .aggregate import mean_of_resamples, stratified_bootstrap_ci

    by_algo: dict[str, list[dict[str, Any]]] = {}
    for name, c in summary.get("learning_curves", {}).items():
        by_algo.setdefault(name.split("/")[0], []).append(c)
    out: dict[str, dict[str, Any]] = {}
    for algo, cs in by_algo.items():
        steps = sorted(set.intersection(*[set(c["timesteps"]) for c in cs]))
        if not steps:
            continue
        vals = np.array([[dict(zip(c["timesteps"], c["cost_mean"]))[t] for t in steps] for c in cs])  # (seeds, steps)
        mean = vals.mean(axis=0)
        if len(cs) > 1:
            cis = [
                stratified_bootstrap_ci(vals[:, j : j + 1], metrics.aggregate_mean, reps, batched=mean_of_resamples)
                for j in range(len(steps))
            ]
            low, high, band = [ci.low for ci in cis], [ci.high for ci in cis], "bootstrap"
            iqm = [float(metrics.aggregate_iqm(vals[:, j : j + 1])) for j in range(len(steps))]
        else:
            half = np.array([dict(zip(cs[0]["timesteps"], cs[0]["cost_ci95"]))[t] for t in steps], dtype=float)
            low, high, band, iqm = (mean - half).tolist(), (mean + half).tolist(), "monte_carlo", mean.tolist()
        out[algo] = {"seeds": len(cs), "timesteps": steps, "mean": mean.tolist(), "iqm": iqm, "low": low, "high": high, "band": band}
    return out


def plot_learning_curves(summary: dict[str, Any], path: Path) -> None:
    """Monte Carlo J of the checkpoints vs timesteps per baseline: mean over seeds with its 95 % band
    (:func:`curve_bands`: bootstrap over seeds, or the Monte Carlo interval of a single seed), IQM dashed, oracle line."""
    bands = summary.get("learning_curve_bands") or curve_bands(summary)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for algo, b in bands.items():
        n = b["seeds"]
        what = "bootstrap 95 % band" if b["band"] == "bootstrap" else "Monte Carlo 95 % band"
        line = ax.plot(b["timesteps"], b["mean"], marker="o", ms=3, label=f"{algo} ({n} seed{'s' if n > 1 else ''}, mean, {what})")[0]
        ax.fill_between(b["timesteps"], b["low"], b["high"], color=line.get_color(), alpha=0.2)
        if n > 1:
            ax.plot(b["timesteps"], b["iqm"], ls="--", lw=1, color=line.get_color(), label=f"{algo} IQM")
    if summary.get("oracle_cost") is not None:
        ax.axhline(summary["oracle_cost"], color="k", ls="--", lw=1.2, label="oracle")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("J (Monte Carlo)")
    ax.set_title("Learning curves (mean over seeds, 95 % interval)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
