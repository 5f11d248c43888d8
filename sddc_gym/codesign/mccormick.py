"""Fast exact method: spatial branch-and-bound on McCormick LP relaxations.

Formulation (occupation-measure space; see docs/oracle.md for the derivation).
All flow and cost terms are linear in ``delta[s][a] = d[s] pi[s][a]`` and
``y[s][l] = d[s] u[s][l]``; the policy variables ``pi`` and the per-state outage
(``t`` or ``u``) are kept next to them, and only these products are bilinear:

``aggregated`` (branch on ``pi`` and ``t[s] = theta_eff[s]``)::

    delta[s][a] = d[s] pi[s][a]       (links occupation to policy)
    z[s]        = d[s] t[s]           (z[s] = sum_l theta[s][l] y[s][l]: the power mix that realises t)
    w[s][a]     = pi[s][a] t[s]       (certificate row s': sum_{s,a} P[a][s][s'] w[s][a] <= xi, linear in w)

``next_state`` (branch on ``pi`` and ``t``; row ``s`` couples ``pi[s]`` with the successors' ``t[s']``)::

    delta[s][a] = d[s] pi[s][a],   z[s] = d[s] t[s]     (as above)
    q[s][a]     = sum_s' P[a][s][s'] t[s']              (linear in t; its box follows the t box)
    w[s][a]     = pi[s][a] q[s][a]  (certificate row s: sum_a w[s][a] <= threshold)

``aggregated_factor`` is ``aggregated`` with another right-hand side. Every row uses the
instance's ``threshold`` (``xi_F(T)`` tightened by the bound level) as its right-hand side.

``paper`` (branch on ``pi`` and ``u``; ``r[s'] = sum_{s,a} P[a][s][s'] pi[s][a] sum_l theta[s][l]`` is linear in ``pi``)::

    delta[s][a] = d[s] pi[s][a],   y[s][l] = d[s] u[s][l],   m[s'][l'] = u[s'][l'] r[s'] <= xi

Every bilinear term has a branching variable as one factor, so the McCormick
envelopes become exact as the branching boxes shrink. Valid RLT equalities
(``sum_a w[s][a] = t[s]``, ``sum_l m[s'][l] = r[s']``) tighten the relaxation.

Node lower bounds are *safe*: they are recomputed from the LP duals by weak
duality over the (finite) variable box, so they are valid whatever the LP
solver's tolerances (Neumaier-Shcherbina style).
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._highs import new_highs, solve_dense
from .exact import Candidate, candidate_from_pi
from .mccormick_lp import (
    FULL_PRODUCTS_MAX,
    MAX_DENSE_ENTRIES,
    _d_bounds,
    _Relaxation,
    build_relaxation,
    relaxation_size,
    relaxation_too_large,
)
from .problem import CodesignInstance

__all__ = [
    "FULL_PRODUCTS_MAX",
    "MAX_DENSE_ENTRIES",
    "BnBOutput",
    "branch_and_bound",
    "build_relaxation",
    "relaxation_size",
    "relaxation_too_large",
]


def _simplex_range(coef: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """min and max of ``coef . p`` over ``{lo <= p <= hi, sum p = 1}`` (greedy fractional knapsack), vectorised.

    :param coef: shape ``(..., K)``.
    :param lo: shape broadcastable to ``coef``.
    :param hi: shape broadcastable to ``coef``.
    :return: ``(min, max)`` of shape ``coef.shape[:-1]``.
    """
    lo = np.broadcast_to(lo, coef.shape)
    hi = np.broadcast_to(hi, coef.shape)
    rest = np.maximum(1.0 - lo.sum(axis=-1, keepdims=True), 0.0)
    out = []
    for order in (np.argsort(coef, axis=-1), np.argsort(-coef, axis=-1)):
        cap = np.take_along_axis(hi - lo, order, axis=-1)
        before = np.cumsum(cap, axis=-1) - cap
        alloc = np.clip(rest - before, 0.0, cap)
        out.append((coef * lo).sum(axis=-1) + (np.take_along_axis(coef, order, axis=-1) * alloc).sum(axis=-1))
    return out[0], out[1]


def _propagate(rel: _Relaxation, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Tighten derived bounds in place; returns False if the box is empty."""
    for g in rel.simplex_groups:
        sl, sh = lo[g].sum(), hi[g].sum()
        if sl > 1.0 + 1e-12 or sh < 1.0 - 1e-12:
            return False
        hi[g] = np.minimum(hi[g], 1.0 - (sl - lo[g]))
        lo[g] = np.maximum(lo[g], 1.0 - (sh - hi[g]))
    n, m = rel.n_states, rel.n_actions
    plo, phi = lo[rel.pi_index].reshape(n, m), hi[rel.pi_index].reshape(n, m)
    # FBBT on the flow fixed point d = (1-alpha) D0 + alpha P_pi^T d: P_pi entries range over the pi box
    # P_pi[s][s'] = sum_a pi[s][a] P[a][s][s'] ranges over the box of pi[s]
    pmin, pmax = _simplex_range(np.transpose(rel.P, (1, 2, 0)), plo[:, None, :], phi[:, None, :])
    dl, dh = lo[rel.d_index], hi[rel.d_index]
    for _ in range(30):
        nl = np.maximum(dl, rel.base_flow + rel.alpha * pmin.T @ dl)
        nh = np.minimum(dh, rel.base_flow + rel.alpha * pmax.T @ dh)
        nh = np.minimum(nh, 1.0 - (nl.sum() - nl))
        nl = np.maximum(nl, 1.0 - (nh.sum() - nh))
        done = np.max(np.abs(nl - dl)) + np.max(np.abs(nh - dh)) < 1e-10
        dl, dh = nl, nh
        if done:
            break
    if np.any(dl > dh + 1e-12):
        return False
    # keep a hair of slack so rounding never cuts off a feasible point
    lo[rel.d_index], hi[rel.d_index] = np.maximum(dl - 1e-10, 0.0), np.minimum(dh + 1e-10, 1.0)
    if rel.r_index is not None:
        assert rel.r_coef is not None  # built together with r_index (mode paper)
        plo, phi = lo[rel.pi_index].reshape(n, m), hi[rel.pi_index].reshape(n, m)
        rmin, rmax = _simplex_range(rel.r_coef, plo[None, :, :], phi[None, :, :])  # [s'][s]
        ri = rel.r_index
        lo[ri], hi[ri] = np.maximum(lo[ri], rmin.sum(axis=1) - 1e-12), np.minimum(hi[ri], rmax.sum(axis=1) + 1e-12)
        # m = u r <= xi  =>  u <= xi / r_lo and r <= xi / u_lo (FBBT on the certificate rows)
        r_lo = np.repeat(lo[rel.r_index], rel.n_levels)
        with np.errstate(divide="ignore"):
            hi[rel.u_index] = np.minimum(hi[rel.u_index], np.where(r_lo > 0, rel.xi / np.maximum(r_lo, 1e-300), np.inf))
            u_lo = lo[rel.u_index].reshape(n, rel.n_levels).max(axis=1)
            hi[rel.r_index] = np.minimum(hi[rel.r_index], np.where(u_lo > 0, rel.xi / np.maximum(u_lo, 1e-300), np.inf))
        if np.any(lo[rel.u_index] > hi[rel.u_index] + 1e-12) or np.any(lo[rel.r_index] > hi[rel.r_index] + 1e-12):
            return False
        for g in rel.simplex_groups[n:]:
            sl, sh = lo[g].sum(), hi[g].sum()
            if sl > 1.0 + 1e-12 or sh < 1.0 - 1e-12:
                return False
    if rel.q_index is not None:
        qi, ti = rel.q_index, rel.t_index
        lo[qi] = np.maximum(lo[qi], rel.q_map @ lo[ti] - 1e-12)
        hi[qi] = np.minimum(hi[qi], rel.q_map @ hi[ti] + 1e-12)
        if np.any(lo[qi] > hi[qi] + 1e-12):
            return False
    # product bounds from the factor bounds (interval arithmetic)
    xl, xh, yl, yh = lo[rel.kx], hi[rel.kx], lo[rel.ky], hi[rel.ky]
    corners = np.stack([xl * yl, xl * yh, xh * yl, xh * yh])
    lo[rel.kp] = np.maximum(lo[rel.kp], corners.min(axis=0))
    hi[rel.kp] = np.minimum(hi[rel.kp], corners.max(axis=0))
    return bool(np.all(lo <= hi + 1e-12))


def _solve_node(rel: _Relaxation, lo: np.ndarray, hi: np.ndarray, h=None):
    """Solve one McCormick LP; returns ``(safe_lower_bound, x)`` or ``None`` if infeasible."""
    xl, xh, yl, yh = lo[rel.kx], hi[rel.kx], lo[rel.ky], hi[rel.ky]
    k = rel.kp.size
    nv = rel.c.size
    A = np.zeros((4 * k, nv))
    b = np.empty(4 * k)
    r = np.arange(k)
    # p >= xl y + yl x - xl yl ; p >= xh y + yh x - xh yh ; p <= xh y + yl x - xh yl ; p <= xl y + yh x - xl yh
    for j, (sp, ax, ay, rhs) in enumerate(
        ((-1.0, yl, xl, xl * yl), (-1.0, yh, xh, xh * yh), (1.0, -yl, -xh, -xh * yl), (1.0, -yh, -xl, -xl * yh))
    ):
        rows = j * k + r
        A[rows, rel.kp] += sp
        A[rows, rel.kx] += ax
        A[rows, rel.ky] += ay
        b[rows] = rhs
    lo_c, hi_c = np.minimum(lo, hi), np.maximum(lo, hi)
    full = np.vstack([rel.A_eq, rel.A_ub, A])
    row_lo = np.concatenate([rel.b_eq, np.full(rel.b_ub.size + 4 * k, -np.inf)])
    row_hi = np.concatenate([rel.b_eq, rel.b_ub, b])
    res = solve_dense(h if h is not None else new_highs(), rel.c, full, row_lo, row_hi, lo_c, hi_c)
    if res.status == "infeasible":
        return None
    return res.safe_bound * rel.c_scale, res.x


def _choose_branch(rel: _Relaxation, x: np.ndarray | None, lo: np.ndarray, hi: np.ndarray) -> tuple[int, float] | None:
    """Branching variable (largest total McCormick violation of its products) and branch point."""
    width = hi - lo
    cand = rel.branch[width[rel.branch] > 1e-9]
    if cand.size == 0:
        return None
    if x is None:
        v = int(cand[np.argmax(width[cand])])
        return v, 0.5 * (lo[v] + hi[v])
    viol = np.abs(x[rel.kp] - x[rel.kx] * x[rel.ky])
    score = np.zeros(rel.c.size)
    np.add.at(score, rel.kx, viol)
    np.add.at(score, rel.ky, viol)
    if rel.q_index is not None and rel.q_map is not None:  # q is a linear image of t: hand its violation to the t it is made of
        score[rel.t_index] += rel.q_map.T @ score[rel.q_index]
    s = score[cand]
    if s.max() <= 1e-12:
        v = int(cand[np.argmax(width[cand])])
        return v, 0.5 * (lo[v] + hi[v])
    v = int(cand[np.argmax(s * (1.0 + width[cand]))])
    val, l, h = x[v], lo[v], hi[v]
    w = h - l
    bp = val if l + 0.2 * w <= val <= h - 0.2 * w else 0.5 * (l + h)
    return v, float(bp)


@dataclass
class BnBOutput:
    """Raw output of a branch-and-bound run."""

    best: Candidate | None
    lower_bound: float
    nodes: int
    history_lb: list[float]
    history_ub: list[float]
    closed: bool


class _McCormickSearch:
    """State of one best-first McCormick branch and bound: incumbent, open boxes, counters, history.

    :param inst: the instance.
    :param rel: its relaxation.
    :param incumbent: a feasible starting point, if any.
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap.
    :param polish_fn: local improvement of new incumbents.
    :param max_polish: cap on polishing calls.
    :param bar: tqdm bar or ``None``.
    """

    def __init__(
        self,
        inst: CodesignInstance,
        rel: _Relaxation,
        incumbent: Candidate | None,
        abs_gap: float,
        rel_gap: float,
        polish_fn: Callable[[Candidate], Candidate] | None,
        max_polish: int,
        bar: Any,
    ) -> None:
        self.inst, self.rel, self.h = inst, rel, new_highs()
        self.abs_gap, self.rel_gap = abs_gap, rel_gap
        self.polish_fn, self.max_polish, self.bar = polish_fn, max_polish, bar
        self.best = incumbent
        self.ub = incumbent.cost if incumbent is not None else np.inf
        self.tie = itertools.count()
        self.heap: list = []
        self.hist_lb: list[float] = []
        self.hist_ub: list[float] = []
        self.nodes = 0
        self.leaf_lb = np.inf  # least LB of boxes closed without proof of optimality (tolerance-fathomed or too small)
        self.n_polish = 0

    def tol(self, u: float) -> float:
        """Stopping/pruning tolerance at upper bound ``u``.

        :param u: an upper bound.
        """
        return max(self.abs_gap, self.rel_gap * abs(u)) if np.isfinite(u) else 0.0

    def consider(self, x: np.ndarray | None) -> None:
        """Repair the LP solution's policy; keep it if it improves the incumbent.

        :param x: the LP solution, or ``None``.
        """
        if x is None:
            return
        cand = candidate_from_pi(self.inst, x[self.rel.pi_index].reshape(self.inst.n_states, self.inst.n_actions))
        if cand is not None and cand.cost < self.ub - 1e-15:
            # SLSQP is the expensive part of a node: polish only the first few improvements
            if self.polish_fn is not None and self.n_polish < self.max_polish:
                cand = self.polish_fn(cand)
                self.n_polish += 1
            self.best, self.ub = cand, cand.cost

    def push_root(self, root_lb: float) -> None:
        """Tighten, solve and open the root box.

        :param root_lb: a valid lower bound known before branching.
        """
        lo, hi = self.rel.lo.copy(), self.rel.hi.copy()
        if _propagate(self.rel, lo, hi):
            out = _solve_node(self.rel, lo, hi, self.h)
            self.nodes += 1
            if out is not None:
                lb, x = out
                self.consider(x)
                heapq.heappush(self.heap, (max(lb, root_lb), next(self.tie), lo, hi, x))

    def expand(self, lb: float, lo: np.ndarray, hi: np.ndarray, x: np.ndarray | None) -> None:
        """Branch an open box, tighten and solve both children, open the promising ones.

        :param lb: the box's bound.
        :param lo: its lower corner.
        :param hi: its upper corner.
        :param x: its LP solution.
        """
        choice = _choose_branch(self.rel, x, lo, hi)
        if choice is None:
            self.leaf_lb = min(self.leaf_lb, lb)
            return
        v, bp = choice
        for side in (0, 1):
            clo, chi = lo.copy(), hi.copy()
            if side == 0:
                chi[v] = bp
            else:
                clo[v] = bp
            if not _propagate(self.rel, clo, chi):
                continue
            out = _solve_node(self.rel, clo, chi, self.h)
            self.nodes += 1
            if self.bar is not None:
                self.bar.update(1)
            if out is None:
                continue
            clb, cx = out
            clb = max(clb, lb)
            if clb < self.ub - self.tol(self.ub):
                self.consider(cx)
            if clb < self.ub - self.tol(self.ub):
                heapq.heappush(self.heap, (clb, next(self.tie), clo, chi, cx))
            else:
                self.leaf_lb = min(self.leaf_lb, clb)

    def run(self, max_nodes: int, time_limit: float, t0: float) -> None:
        """Best-first loop until the gap closes or a budget runs out.

        :param max_nodes: node cap.
        :param time_limit: seconds since ``t0``.
        :param t0: start time (``time.perf_counter()``).
        """
        while self.heap:
            glb = min(self.heap[0][0], self.leaf_lb)
            self.hist_lb.append(float(glb))
            self.hist_ub.append(float(self.ub))
            if self.bar is not None:
                self.bar.set_postfix(LB=f"{glb:.6g}", UB=f"{self.ub:.6g}", refresh=False)
            if self.ub - glb <= self.tol(self.ub):
                break
            if self.nodes >= max_nodes or time.perf_counter() - t0 > time_limit:
                break
            lb, _, lo, hi, x = heapq.heappop(self.heap)
            if lb >= self.ub - self.tol(self.ub):
                self.leaf_lb = min(self.leaf_lb, lb)  # fathomed within tolerance: its bound still limits the certificate
                continue
            self.expand(lb, lo, hi, x)

    def output(self, root_lb: float) -> BnBOutput:
        """The result: bound over open and closed boxes (at least ``root_lb``, at most the incumbent).

        :param root_lb: a valid lower bound known before branching.
        """
        ub = self.ub
        glb = min(self.heap[0][0] if self.heap else np.inf, self.leaf_lb, ub)
        glb = max(glb, root_lb) if np.isfinite(glb) else root_lb
        self.hist_lb.append(float(min(glb, ub)))
        self.hist_ub.append(float(ub))
        closed = ub - min(glb, ub) <= self.tol(ub)
        return BnBOutput(
            best=self.best,
            lower_bound=float(min(glb, ub)),
            nodes=self.nodes,
            history_lb=self.hist_lb,
            history_ub=self.hist_ub,
            closed=closed,
        )


def branch_and_bound(
    inst: CodesignInstance,
    incumbent: Candidate | None,
    root_lb: float,
    abs_gap: float,
    rel_gap: float,
    max_nodes: int,
    time_limit: float,
    progress: bool = False,
    polish_fn=None,
    max_polish: int = 8,
) -> BnBOutput:
    """Best-first spatial B&B on the McCormick relaxation.

    :param inst: the instance (known feasible).
    :param incumbent: a feasible starting point, if any.
    :param root_lb: a valid lower bound known before branching.
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap (times ``|UB|``).
    :param max_nodes: node cap (each solved LP counts as a node).
    :param time_limit: wall-clock cap in seconds.
    :param progress: show a tqdm bar.
    :param polish_fn: ``Candidate -> Candidate`` local improvement applied to new incumbents.
    :param max_polish: at most this many polishing calls.
    """
    t0 = time.perf_counter()
    rel = build_relaxation(inst, _d_bounds(inst, deadline=t0 + time_limit))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_nodes, desc=f"mccormick {inst.norm}", unit="node", leave=False)
    search = _McCormickSearch(inst, rel, incumbent, abs_gap, rel_gap, polish_fn, max_polish, bar)
    if time.perf_counter() - t0 > time_limit:
        ub = search.ub
        lb0 = min(root_lb, ub)
        return BnBOutput(
            best=search.best,
            lower_bound=float(lb0),
            nodes=0,
            history_lb=[float(lb0)],
            history_ub=[float(ub)],
            closed=ub - lb0 <= search.tol(ub),
        )
    search.push_root(root_lb)
    search.run(max_nodes, time_limit, t0)
    if bar is not None:
        bar.close()
    return search.output(root_lb)
