"""Estimates of the forklift transitions ``P`` and the outage ``theta`` from a learner's own transitions, with confidence sets.

A model-free learner (:mod:`baselines.learners.ppo_certificate_mf`) does not read the instance's ``P`` and
``theta``; it counts what the environment shows it per step (``info``: ``forklift_state`` ``s``,
``forklift_action`` ``a``, ``power_level`` ``l``, ``next_forklift_state`` ``s'``, ``outage``) in
:class:`ModelCounts` and turns the counts into :class:`ConfidenceModel`:

* point estimates with a small prior (``prior`` pseudo-counts per cell: ``P_hat[a,s,s'] = (n[a,s,s'] + b)
  / (n[a,s] + N b)``, ``theta_hat[s,l] = (k[s,l] + b) / (n[s,l] + 2 b)``);
* per-entry Bernoulli bounds: ``theta_hi[s,l]`` one-sided upper, and ``P_lo[a,s,s'] <= P[a,s,s'] <=
  P_hi[a,s,s']`` per entry (a box per row, not an L1 ball: for near-deterministic rows the box is far
  tighter, e.g. ``0`` leaving transitions out of ``n`` give ``P_hi ~ ln(1/delta) / n`` instead of
  Weissman's ``sqrt(2 ln(2^N / delta) / n)``);
* **simultaneous and anytime**: the level ``delta`` (default 0.05) is split evenly over the
  ``N L`` outage cells and the ``2 M N N`` transition tails (union bound); per cell the bound is the
  beta-binomial mixture confidence sequence (:func:`mixture_bounds`), valid at all counts at once.
  The ``k``-th sample at a cell is a fresh draw of that cell's law whatever the learner did before
  (the "stack of samples" view of an MDP), so with probability ``>= 1 - delta`` every interval
  holds at every count, including the random, policy-dependent count the learner stops at.
  (``anytime=False``: Clopper-Pearson at a fixed count, valid only for a count fixed in advance.)

On that event the **pessimistic certificate** (``next_state`` norm) bounds the true one for every
policy pair at once: row ``s`` is ``sum_a pi[s,a] max_{q in box(a,s)} q . v`` with
``v[s'] = sum_l u[s',l] theta_hi[s',l]`` (true rows are ``sum_a pi[s,a] P[a,s] . theta_eff`` with
``P[a,s]`` in the box and ``theta_eff <= v``, all entries non-negative). The maximum of a linear
function over a box intersected with the simplex has a closed form (:func:`box_worst_case`): start
at the lower bounds and pour the remaining mass into the next states of highest ``v``, each up to
its upper bound.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.special import gammaln, xlog1py, xlogy
from scipy.stats import beta as beta_dist


def mixture_bounds(k: np.ndarray, n: np.ndarray, delta: float, upper: bool = True, iters: int = 60) -> np.ndarray:
    """Anytime bound of a Bernoulli mean from the beta-binomial mixture martingale (uniform prior).

    For the true ``p``, ``M_n(p) = B(k + 1, n - k + 1) / (p^k (1 - p)^(n - k))`` is a nonnegative
    martingale with ``M_0 = 1``, so by Ville's inequality ``P(exists n: M_n(p) >= 1 / delta) <= delta``
    (Robbins 1970; Howard et al. 2021, "Time-uniform, nonparametric, nonasymptotic confidence
    sequences"). The set ``{p: M_n(p) < 1 / delta}`` is an interval around ``k / n``; its end is found
    by bisection (``log M_n`` is convex in ``p``, least at ``k / n``).

    :param k: successes.
    :param n: trials.
    :param delta: level per entry (one side).
    :param upper: the upper end (else the lower end).
    :param iters: bisection steps (``2^-60``: exact in float64).
    """
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    if not upper:
        return 1.0 - mixture_bounds(n - k, n, delta, True, iters)
    log_mix = gammaln(k + 1.0) + gammaln(n - k + 1.0) - gammaln(n + 2.0)
    target = np.log(1.0 / np.asarray(delta, dtype=float))
    lo = np.where(n > 0, k / np.maximum(n, 1.0), 0.0)
    hi = np.ones_like(k)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        log_m = log_mix - xlogy(k, mid) - xlog1py(n - k, -mid)
        inside = log_m < target
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return np.where(n > 0, hi, 1.0)


def clopper_pearson_upper(k: np.ndarray, n: np.ndarray, delta: np.ndarray | float) -> np.ndarray:
    """One-sided ``1 - delta`` Clopper-Pearson upper bound of a Bernoulli mean (1 where ``n = 0`` or ``k = n``).

    :param k: successes.
    :param n: trials.
    :param delta: level per entry.
    """
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    d = np.broadcast_to(np.asarray(delta, dtype=float), k.shape)
    out = np.ones_like(k)
    ok = (n > 0) & (k < n)
    out[ok] = beta_dist.ppf(1.0 - d[ok], k[ok] + 1.0, n[ok] - k[ok])
    return out


def clopper_pearson_lower(k: np.ndarray, n: np.ndarray, delta: np.ndarray | float) -> np.ndarray:
    """One-sided ``1 - delta`` Clopper-Pearson lower bound (0 where ``k = 0``).

    :param k: successes.
    :param n: trials.
    :param delta: level per entry.
    """
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    return 1.0 - clopper_pearson_upper(n - k, n, delta)


class ModelCounts:
    """Counts of transitions, outages, initial states and step costs (mutable learner state).

    :param n_states: ``N``.
    :param n_actions: ``M``.
    :param n_levels: ``L``.
    """

    def __init__(self, n_states: int, n_actions: int, n_levels: int) -> None:
        if min(n_states, n_actions, n_levels) < 1:
            raise ValueError(f"n_states, n_actions, n_levels: must be >= 1, got {(n_states, n_actions, n_levels)}")
        self.trans = np.zeros((n_actions, n_states, n_states))  # n[a, s, s']
        self.outage = np.zeros((n_states, n_levels))  # packets lost at (s, l)
        self.tries = np.zeros((n_states, n_levels))  # packets sent at (s, l)
        self.initial = np.zeros(n_states)  # first states of episodes
        self.cost_sum = np.zeros((n_states, n_actions, n_levels))
        self.cost_n = np.zeros((n_states, n_actions, n_levels))

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(N, M, L)``."""
        m, n, _ = self.trans.shape
        return n, m, int(self.outage.shape[1])

    def update(self, s: Any, a: Any, level: Any, s_next: Any, outage: Any, cost: Any | None = None) -> None:
        """Add a batch of steps (arrays of equal length).

        :param s: forklift states.
        :param a: forklift actions.
        :param level: power levels.
        :param s_next: next forklift states.
        :param outage: 1 where the packet was lost.
        :param cost: optional per-step cost ``c[s][a] + lambda c_p[l]``.
        """
        s, a, lv, sn = (np.asarray(x, dtype=np.int64).ravel() for x in (s, a, level, s_next))
        o = np.asarray(outage, dtype=float).ravel()
        np.add.at(self.trans, (a, s, sn), 1.0)
        np.add.at(self.tries, (s, lv), 1.0)
        np.add.at(self.outage, (s, lv), o)
        if cost is not None:
            np.add.at(self.cost_sum, (s, a, lv), np.asarray(cost, dtype=float).ravel())
            np.add.at(self.cost_n, (s, a, lv), 1.0)

    def update_initial(self, s: Any) -> None:
        """Add first states of episodes.

        :param s: forklift states.
        """
        np.add.at(self.initial, np.asarray(s, dtype=np.int64).ravel(), 1.0)

    def to_dict(self) -> dict[str, list]:
        """Plain lists (JSON-able), for checkpoints."""
        return {k: getattr(self, k).tolist() for k in ("trans", "outage", "tries", "initial", "cost_sum", "cost_n")}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelCounts:
        """Inverse of :meth:`to_dict`.

        :param data: a mapping from :meth:`to_dict`.
        """
        trans = np.asarray(data["trans"], dtype=float)
        out = cls(trans.shape[1], trans.shape[0], np.asarray(data["outage"]).shape[1])
        for k in ("trans", "outage", "tries", "initial", "cost_sum", "cost_n"):
            arr = np.asarray(data[k], dtype=float)
            if arr.shape != getattr(out, k).shape:
                raise ValueError(f"counts.{k}: shape {arr.shape}, expected {getattr(out, k).shape}")
            setattr(out, k, arr.copy())
        return out


@dataclass(frozen=True)
class ConfidenceModel:
    """Point estimates and simultaneous confidence bounds (see module docstring).

    :param P_hat: ``(M, N, N)`` point estimate.
    :param theta_hat: ``(N, L)`` point estimate.
    :param P_lo: ``(M, N, N)`` lower bounds.
    :param P_hi: ``(M, N, N)`` upper bounds.
    :param theta_hi: ``(N, L)`` upper bounds.
    :param initial_hat: ``(N,)`` estimated initial distribution.
    :param cost_hat: ``(N, M, L)`` mean step cost (the largest seen where a cell has no sample).
    :param delta: total level: all bounds hold together with probability ``>= 1 - delta``.
    """

    P_hat: np.ndarray
    theta_hat: np.ndarray
    P_lo: np.ndarray
    P_hi: np.ndarray
    theta_hi: np.ndarray
    initial_hat: np.ndarray
    cost_hat: np.ndarray
    delta: float


def confidence_model(counts: ModelCounts, delta: float = 0.05, prior: float = 0.5, anytime: bool = True) -> ConfidenceModel:
    """Estimates and bounds from ``counts``.

    :param counts: the counts.
    :param delta: total level in ``(0, 1)``.
    :param prior: pseudo-count per cell of the point estimates (not of the bounds), ``> 0``.
    :param anytime: time-uniform bounds (:func:`mixture_bounds`, valid at a data-dependent stopping count);
        else Clopper-Pearson at a fixed count.
    :raises ValueError: ``delta`` or ``prior`` out of range.
    """
    if not 0.0 < float(delta) < 1.0:
        raise ValueError(f"cert_delta: must be in (0, 1), got {delta!r}")
    if not float(prior) > 0.0:
        raise ValueError(f"prior: must be > 0, got {prior!r}")
    n_s, m, lv = counts.shape
    cells = n_s * lv + 2 * m * n_s * n_s
    row_n = counts.trans.sum(axis=2, keepdims=True)
    P_hat = (counts.trans + prior) / (row_n + n_s * prior)
    theta_hat = (counts.outage + prior) / (counts.tries + 2.0 * prior)
    n_row = np.broadcast_to(row_n, counts.trans.shape)
    d_cell = float(delta) / cells
    if anytime:
        P_lo = mixture_bounds(counts.trans, n_row, d_cell, upper=False)
        P_hi = mixture_bounds(counts.trans, n_row, d_cell, upper=True)
        theta_hi = mixture_bounds(counts.outage, counts.tries, d_cell, upper=True)
    else:
        P_lo = clopper_pearson_lower(counts.trans, n_row, d_cell)
        P_hi = clopper_pearson_upper(counts.trans, n_row, d_cell)
        theta_hi = clopper_pearson_upper(counts.outage, counts.tries, d_cell)
    init = (counts.initial + prior) / (counts.initial.sum() + n_s * prior)
    seen = counts.cost_n > 0
    worst = float(np.max(counts.cost_sum[seen] / counts.cost_n[seen])) if seen.any() else 0.0
    cost_hat = np.where(seen, counts.cost_sum / np.maximum(counts.cost_n, 1.0), worst)
    return ConfidenceModel(P_hat, theta_hat, P_lo, P_hi, theta_hi, init, cost_hat, float(delta))


def box_worst_case(lo: np.ndarray, hi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``max q . v`` over ``{lo <= q <= hi, sum q = 1}`` per row (greedy: fill the highest ``v`` first).

    :param lo: ``(R, N)`` lower bounds with ``sum lo <= 1``.
    :param hi: ``(R, N)`` upper bounds with ``sum hi >= 1``.
    :param v: ``(N,)`` values.
    :return: ``(R,)``.
    """
    order = np.argsort(-v, kind="stable")
    lo_s, hi_s = lo[:, order], hi[:, order]
    cap = np.maximum(hi_s - lo_s, 0.0)
    slack = np.clip(1.0 - lo_s.sum(axis=1, keepdims=True), 0.0, None)
    before = np.cumsum(cap, axis=1) - cap
    add = np.clip(slack - before, 0.0, cap)
    return (lo_s + add) @ v[order]


def box_worst_case_torch(lo: torch.Tensor, hi: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """:func:`box_worst_case` in torch, differentiable in ``v`` (the greedy mass is a constant of ``v``'s order).

    :param lo: ``(R, N)``.
    :param hi: ``(R, N)``.
    :param v: ``(N,)``.
    """
    order = torch.argsort(-v.detach(), stable=True)
    lo_s, hi_s = lo[:, order], hi[:, order]
    cap = torch.clamp(hi_s - lo_s, min=0.0)
    slack = torch.clamp(1.0 - lo_s.sum(dim=1, keepdim=True), min=0.0)
    before = torch.cumsum(cap, dim=1) - cap
    add = torch.minimum(torch.clamp(slack - before, min=0.0), cap)
    return (lo_s + add) @ v[order]


def pessimistic_rows(conf: ConfidenceModel, forklift_policy: np.ndarray, power_policy: np.ndarray) -> np.ndarray:
    """Upper bounds of the ``next_state`` certificate rows (valid on the confidence event).

    :param conf: the confidence model.
    :param forklift_policy: ``pi``, ``(N, M)``.
    :param power_policy: ``u``, ``(N, L)``.
    """
    m, n, _ = conf.P_lo.shape
    v = np.einsum("sl,sl->s", power_policy, conf.theta_hi)
    w = box_worst_case(conf.P_lo.reshape(m * n, n), conf.P_hi.reshape(m * n, n), v).reshape(m, n)
    return np.einsum("sa,as->s", forklift_policy, w)


def pessimistic_kappa(conf: ConfidenceModel, forklift_policy: np.ndarray, power_policy: np.ndarray) -> float:
    """Maximum of :func:`pessimistic_rows`.

    :param conf: the confidence model.
    :param forklift_policy: ``pi``.
    :param power_policy: ``u``.
    """
    return float(np.max(pessimistic_rows(conf, forklift_policy, power_policy)))


def pessimistic_kappa_torch(
    P_lo: torch.Tensor, P_hi: torch.Tensor, theta_hi: torch.Tensor, forklift_policy: torch.Tensor, power_policy: torch.Tensor
) -> torch.Tensor:
    """:func:`pessimistic_kappa` in torch (differentiable in ``pi`` and ``u``).

    :param P_lo: ``(M, N, N)``.
    :param P_hi: ``(M, N, N)``.
    :param theta_hi: ``(N, L)``.
    :param forklift_policy: ``(N, M)``.
    :param power_policy: ``(N, L)``.
    """
    m, n, _ = P_lo.shape
    v = (power_policy * theta_hi).sum(dim=1)
    w = box_worst_case_torch(P_lo.reshape(m * n, n), P_hi.reshape(m * n, n), v).reshape(m, n)
    return torch.einsum("sa,as->s", forklift_policy, w).max()
