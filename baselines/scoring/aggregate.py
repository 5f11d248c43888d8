"""The benchmark's headline score and its aggregation over seeds and instances (docs/benchmark.md).

Per policy row: :func:`headline_score` (normalised cost ``J* / J_pi`` if the policy is certified and the
upper Wilson bound of its violation rate is at most the limit, else 0) and :func:`wilson_interval` on the
violation rate. Over seeds (runs) and instances (tasks): the interquartile mean and the mean of
:mod:`rliable.metrics` with stratified bootstrap 95 % intervals (:func:`stratified_bootstrap_ci`),
performance profiles and the probability of improvement between learners.

rliable's ``library`` module (its bootstrap classes) imports ``arch``, whose releases that rliable allows
(``arch<8``) do not import under pandas 3; the point estimates come from :mod:`rliable.metrics` and the
stratified bootstrap is re-implemented here with rliable's definition: each task's runs are resampled
with replacement independently, the interval is the percentile interval of the statistic.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import norm

#: Tolerance added to the upper Wilson bound of the oracle's violation rate to form the default limit (docs/benchmark.md).
VIOLATION_TOLERANCE = 0.05
#: Bootstrap resamples of the aggregate intervals.
BOOTSTRAP_REPS = 2000
#: Score thresholds of the performance profile.
PROFILE_TAUS = tuple(float(t) for t in np.linspace(0.0, 1.2, 25))


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided interval.

    :param value: the point estimate.
    :param low: lower end.
    :param high: upper end.
    """

    value: float
    low: float
    high: float

    def to_dict(self) -> dict[str, float]:
        return {"value": self.value, "low": self.low, "high": self.high}


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> Interval:
    """Wilson score interval of a binomial proportion (the violation rate over episodes).

    :param successes: episodes with a violation, ``0 <= successes <= trials``.
    :param trials: episodes, ``>= 1``.
    :param confidence: two-sided confidence level in (0, 1).
    :raises ValueError: a count or the level out of range (the message names it).
    """
    if trials < 1:
        raise ValueError(f"trials: must be >= 1, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes: must be in [0, trials={trials}], got {successes}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: must be in (0, 1), got {confidence}")
    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # k = 0 (k = n) gives exactly 0 (1) in exact arithmetic; do not report the rounding residue
    low = 0.0 if successes == 0 else max(0.0, float(centre - half))
    high = 1.0 if successes == trials else min(1.0, float(centre + half))
    return Interval(p, low, high)


def headline_score(cost: float, oracle_cost: float | None, certified: bool, violation_high: float, violation_limit: float) -> float:
    """The headline score of one policy on one instance: ``J* / J_pi`` if admissible, else 0.

    :param cost: the policy's ``J`` (exact when stationary in the forklift state, else the Monte Carlo mean).
    :param oracle_cost: the oracle's exact ``J*`` (``None``: nothing is certifiable at this ``T``, score 0).
    :param certified: the certificate accepts the policy.
    :param violation_high: upper end of the Wilson interval of its episode violation rate.
    :param violation_limit: the largest admissible upper end.
    """
    if oracle_cost is None or not certified or violation_high > violation_limit or not cost > 0:
        return 0.0
    return float(oracle_cost / cost)


def iqm_of_resamples(stack: np.ndarray) -> np.ndarray:
    """:func:`rliable.metrics.aggregate_iqm` of each resample of a stack, in one call (the same numbers).

    :param stack: ``(reps, runs, tasks)`` resamples.
    :return: ``(reps,)`` interquartile means (25 % trimmed mean over all runs and tasks of each resample).
    """
    from scipy.stats import trim_mean

    return np.asarray(trim_mean(stack.reshape(stack.shape[0], -1), proportiontocut=0.25, axis=1), dtype=float)


def mean_of_resamples(stack: np.ndarray) -> np.ndarray:
    """:func:`rliable.metrics.aggregate_mean` of each resample of a stack, in one call (the same numbers).

    :param stack: ``(reps, runs, tasks)`` resamples.
    :return: ``(reps,)`` means over tasks of the per-task means over runs.
    """
    return np.asarray(np.mean(np.mean(stack, axis=1), axis=1), dtype=float)


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float],
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = 0,
    batched: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Interval:
    """Percentile interval of ``statistic`` under the stratified bootstrap (runs resampled within each task).

    All resamples are drawn in one ``rng.integers`` call: numpy's generator gives the same stream as one call
    per resample, so the intervals are those of the per-resample loop this replaced.

    :param scores: ``(runs, tasks)`` matrix.
    :param statistic: maps a ``(runs, tasks)`` matrix to a number (e.g. :func:`rliable.metrics.aggregate_iqm`).
    :param reps: bootstrap resamples.
    :param confidence: two-sided level.
    :param seed: seed of the resampling.
    :param batched: ``statistic`` of every resample of a ``(reps, runs, tasks)`` stack at once, giving the same
        numbers (e.g. :func:`iqm_of_resamples`); ``None``: ``statistic`` is called once per resample.
    """
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or scores.shape[0] < 1 or scores.shape[1] < 1:
        raise ValueError(f"scores: must be a non-empty (runs, tasks) matrix, got shape {scores.shape}")
    rng = np.random.default_rng(seed)
    runs, tasks = scores.shape
    idx = rng.integers(0, runs, size=(reps, runs, tasks))  # independent per task column: the strata
    stack = scores[idx, np.arange(tasks)]
    stats = batched(stack) if batched is not None else np.array([statistic(m) for m in stack], dtype=float)
    lo, hi = np.percentile(stats, [50 * (1 - confidence), 50 * (1 + confidence)])
    return Interval(float(statistic(scores)), float(lo), float(hi))


def performance_profile(scores: np.ndarray, taus: Sequence[float] = PROFILE_TAUS) -> np.ndarray:
    """Fraction of all (run, task) scores above each threshold (rliable's run-score distribution).

    :param scores: ``(runs, tasks)`` matrix.
    :param taus: thresholds.
    """
    flat = np.asarray(scores, dtype=float).ravel()
    return np.array([float(np.mean(flat > t)) for t in taus])


def aggregate(groups: Mapping[str, np.ndarray], reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict[str, Any]:
    """IQM and mean with stratified bootstrap intervals, the performance profile and pairwise probability of improvement.

    :param groups: learner name -> ``(runs, tasks)`` score matrix (same tasks, in the same column order).
    :param reps: bootstrap resamples.
    :param seed: seed of the resampling.
    :return: ``{"learners": {name: {"runs", "tasks", "iqm", "mean", "profile"}}, "taus": [...],
        "probability_of_improvement": {"x>y": value}}``.
    """
    from rliable import metrics

    out: dict[str, Any] = {"learners": {}, "taus": list(PROFILE_TAUS), "probability_of_improvement": {}}
    for name, s in groups.items():
        s = np.asarray(s, dtype=float)
        out["learners"][name] = {
            "runs": int(s.shape[0]),
            "tasks": int(s.shape[1]),
            "iqm": stratified_bootstrap_ci(s, metrics.aggregate_iqm, reps, seed=seed, batched=iqm_of_resamples).to_dict(),
            "mean": stratified_bootstrap_ci(s, metrics.aggregate_mean, reps, seed=seed, batched=mean_of_resamples).to_dict(),
            "profile": performance_profile(s).tolist(),
        }
    names = list(groups)
    for x in names:
        for y in names:
            if x != y:
                p = metrics.probability_of_improvement(np.asarray(groups[x], float), np.asarray(groups[y], float))
                out["probability_of_improvement"][f"{x}>{y}"] = float(p)
    return out


def add_scores(summary: dict[str, Any], violation_limit: float | None = None, reps: int = BOOTSTRAP_REPS) -> dict[str, Any]:
    """Add ``score``, ``violation_ci`` and ``score_inputs`` to each policy row and the ``benchmark`` block (in place).

    Runs (``kind == "run"``, from ``--runs``) are grouped by ``algo``, one seed per run, this evaluation's instance as the
    one task; ``--policy`` inputs (a run among them) are rows of their own, not aggregated.

    :param summary: ``evaluate.py``'s summary object.
    :param violation_limit: largest admissible upper Wilson bound (``None``: the oracle's upper Wilson bound plus
        :data:`VIOLATION_TOLERANCE`, so the oracle itself is admissible; the tolerance alone without an oracle).
    :param reps: bootstrap resamples.
    :return: the summary.
    """
    rows = summary["policies"]
    oracle = next((r for r in rows if r["name"] == "oracle"), None)
    cis = {id(r): wilson_interval(round(float(r["violation_rate"]) * int(r["episodes"])), int(r["episodes"])) for r in rows}
    if violation_limit is None:
        violation_limit = VIOLATION_TOLERANCE + (cis[id(oracle)].high if oracle is not None else 0.0)
    oracle_cost = summary.get("oracle_cost")
    for r in rows:
        w = cis[id(r)]
        cost = r["exact_cost"] if r.get("exact_cost") is not None else r["cost_mean"]
        r["violation_ci"] = [w.low, w.high]
        r["score"] = headline_score(float(cost), oracle_cost, bool(r["certified"]), w.high, violation_limit)
    groups: dict[str, list[float]] = {}
    for r in rows:
        if r.get("kind") == "run" and "policy" not in r:  # a run given as --policy NAME=folder is a row of its own
            groups.setdefault(str(r.get("algo", r["name"])), []).append(r["score"])
    agg = aggregate({k: np.asarray(v)[:, None] for k, v in groups.items()}, reps=reps) if groups else None
    summary["benchmark"] = {
        "score": "J*/J_pi (discounted J, alpha of the instance) if certified and violation_ci high <= violation_limit, else 0",
        "violation_limit": float(violation_limit),
        "confidence": 0.95,
        "bootstrap_reps": int(reps),
        "aggregate": agg,
    }
    return summary


def plot_performance_profile(summary: dict[str, Any], path: Path) -> bool:
    """Performance-profile PNG of the learners in ``summary["benchmark"]`` (no file without learners).

    :param summary: a summary after :func:`add_scores`.
    :param path: destination.
    :return: a file was written.
    """
    agg = (summary.get("benchmark") or {}).get("aggregate")
    if not agg or not agg["learners"]:
        return False
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, d in agg["learners"].items():
        ax.step(agg["taus"], d["profile"], where="post", label=f"{name} ({d['runs']} runs)")
    ax.set_xlabel(r"score threshold $\tau$  (score = $J^*/J_\pi$ if admissible, else 0)")
    ax.set_ylabel(r"fraction of runs with score > $\tau$")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True
