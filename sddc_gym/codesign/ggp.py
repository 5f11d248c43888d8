"""The paper's method (Section V): generalized geometric programming + branch-and-bound.

GGP in ``X = (delta[s][a], u[s][l], d[s]) > 0`` (``d[s] = sum_a delta[s][a]`` is an
explicit variable so that every certificate row is a *posynomial*):

* objective ``G0 = sum c delta + lambda sum c_p[l] u[s][l] d[s]``  (posynomial),
* certificate rows (aggregated) ``sum_{s,a,l} P[a][s][s'] theta[s][l] delta[s][a] u[s][l] / d[s] <= xi``,
  (paper) ``sum_{s,a} P[a][s][s'] Theta[s] u[s'][l'] delta[s][a] / d[s] <= xi``  (posynomial <= const),
* linear equalities split into two posynomial inequalities (MODEL.md section 5):
  ``d = sum_a delta`` -> (D1) ``sum_a delta / d <= 1`` and (D2) ``d - sum_a delta <= 0``;
  flow -> (F1) ``((1-alpha) D0 + alpha sum P delta) / d <= 1`` and (F2) ``d - (1-alpha) D0 - alpha sum P delta <= 0``;
  ``sum_l u = 1`` -> (U1) ``sum_l u <= 1`` and (U2) ``1 - sum_l u <= 0``.

With ``X = exp(Z)`` everything is convex except the negative posynomial parts of
(D2), (F2), (U2), whose terms are single exponentials ``exp(z_j)``. On a box
``[zl, zh]`` they are replaced by the secant (``exp(z) <= A z + B``: the feasible
set grows -> **relaxed** problem, a lower bound) or by the parallel tangent
(``exp(z) >= A z + A (1 - log A)``: it shrinks -> **restricted** problem, feasible
points). Both are the *same* cvxpy problem with different parameter values
(DPP), solved by Clarabel; B&B nodes only update parameters.

Floors. ``Z`` needs a finite box, so ``delta, u >= eps``. The relaxed problem is
then a relaxation of the *eps-restricted* problem, not of the true one. We make
the bound valid for the true problem: for any truly feasible ``X``, the clamped
point ``max(X, eps)`` satisfies the convex constraints loosened by explicit
amounts ``rho`` (computed below from ``eps`` and ``d_min``), the split
constraints (D2, F2, U2) unchanged, and costs at most ``C eps`` more. So the B&B
runs on the loosened relaxations and reports ``LB - C eps``. This needs
``d_min[s] >= eps`` for every state (true whenever ``D0 > 0``); otherwise the
final bound is certified by the exact McCormick method and ``info`` says so.
The bound is exact up to Clarabel's optimality tolerance (~1e-8); the McCormick
method's bound is rigorous (dual-based).

With split equalities the restricted set is generically empty (it would need
every tangent to touch its exponential at the same point), so feasible points
come from projecting relaxed solutions (``pi = delta / d``, then the exact power
best response), plus SLSQP polishing of new incumbents.
"""

from __future__ import annotations

import heapq
import itertools
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from .exact import Candidate, candidate_from_pi
from .mccormick import BnBOutput, _d_bounds
from .problem import CodesignInstance

DEFAULT_EPS = 1e-7


@dataclass
class GGPOutput(BnBOutput):
    """:class:`BnBOutput` plus the floor and diagnostics."""

    eps: float = DEFAULT_EPS
    info: dict[str, Any] = field(default_factory=dict)


def _secant(zl: np.ndarray, zh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope and intercept of the chord of ``exp`` over ``[zl, zh]`` (tangent at ``zl`` if degenerate)."""
    w = zh - zl
    el = np.exp(zl)
    small = w < 1e-12
    A = np.where(small, el, el * np.expm1(np.where(small, 1.0, w)) / np.where(small, 1.0, w))
    B = el - A * zl
    return A, B


class GGPModel:
    """The parametrised relaxed/restricted convex problem (built once, DPP)."""

    def __init__(self, inst: CodesignInstance, eps: float, d_lo: np.ndarray, d_hi: np.ndarray) -> None:
        """:param inst: instance. :param eps: floor. :param d_lo: lower bounds of ``d``. :param d_hi: upper bounds of ``d``."""
        n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
        P, th, al, D0 = inst.P, inst.theta, inst.alpha, inst.mdp.initial
        self.n, self.m, self.lv = n, m, lv
        zd = cp.Variable((n, m), name="z_delta")
        zu = cp.Variable((n, lv), name="z_u")
        zdd = cp.Variable(n, name="z_d")
        self.zd, self.zu, self.zdd = zd, zu, zdd
        self.lo_d = cp.Parameter((n, m))
        self.hi_d = cp.Parameter((n, m))
        self.lo_u = cp.Parameter((n, lv))
        self.hi_u = cp.Parameter((n, lv))
        self.A_d = cp.Parameter((n, m))
        self.B_d = cp.Parameter((n, m))
        self.A_u = cp.Parameter((n, lv))
        self.B_u = cp.Parameter((n, lv))
        self.rho_on = cp.Parameter(nonneg=True)  # 1: loosened (relaxed problem), 0: exact (restricted problem)
        dl = np.maximum(d_lo, eps)
        self.d_lo = dl
        # loosening amounts (see module docstring); all scale with eps
        inv = 1.0 / dl
        term = eps * (inv + 1.0) + eps**2 * inv  # bound on (delta' u' - delta u) / d, per source s
        cons = [zd >= self.lo_d, zd <= self.hi_d, zu >= self.lo_u, zu <= self.hi_u, zdd >= np.log(dl), zdd <= np.log(np.maximum(d_hi, dl))]
        # certificate rows
        if inst.norm == "aggregated":
            for sp in range(n):
                terms, rho = [], 0.0
                for s in range(n):
                    for a in range(m):
                        for l in range(lv):
                            k = P[a, s, sp] * th[s, l]
                            if k > 0:
                                terms.append(k * cp.exp(zd[s, a] + zu[s, l] - zdd[s]))
                                rho += k * term[s]
                if terms:
                    cons.append(cp.sum(cp.hstack(terms)) <= inst.xi + self.rho_on * rho)
        else:
            tot = th.sum(axis=1)
            for sp in range(n):
                for lp in range(lv):
                    terms, rho = [], 0.0
                    for s in range(n):
                        for a in range(m):
                            k = P[a, s, sp] * tot[s]
                            if k > 0:
                                terms.append(k * cp.exp(zu[sp, lp] + zd[s, a] - zdd[s]))
                                rho += k * term[s]
                    if terms:
                        cons.append(cp.sum(cp.hstack(terms)) <= inst.xi + self.rho_on * rho)
        sec_d = cp.multiply(self.A_d, zd) + self.B_d  # >= exp(zd) (secant) or <= (tangent)
        sec_u = cp.multiply(self.A_u, zu) + self.B_u
        for s in range(n):
            cons.append(cp.sum(cp.exp(zd[s, :] - zdd[s])) <= 1.0 + self.rho_on * (m * eps * inv[s]))  # D1
            cons.append(cp.exp(zdd[s]) <= cp.sum(sec_d[s, :]))  # D2 (negative part linearised)
            cons.append(cp.sum(cp.exp(zu[s, :])) <= 1.0 + self.rho_on * (lv * eps))  # U1
            cons.append(1.0 <= cp.sum(sec_u[s, :]))  # U2
        for sp in range(n):
            ks = [(s, a, al * P[a, s, sp]) for s in range(n) for a in range(m) if P[a, s, sp] > 0]
            f1 = [k * cp.exp(zd[s, a] - zdd[sp]) for s, a, k in ks]
            if D0[sp] > 0:
                f1.append((1 - al) * D0[sp] * cp.exp(-zdd[sp]))
            rho_f = al * eps * sum(P[a, s, sp] for s in range(n) for a in range(m)) * inv[sp]
            if f1:
                cons.append(cp.sum(cp.hstack(f1)) <= 1.0 + self.rho_on * rho_f)  # F1
            rhs = (1 - al) * D0[sp] + (cp.sum(cp.hstack([k * sec_d[s, a] for s, a, k in ks])) if ks else 0.0)
            cons.append(cp.exp(zdd[sp]) <= rhs)  # F2
        obj_terms = [inst.mdp.cost[s, a] * cp.exp(zd[s, a]) for s in range(n) for a in range(m) if inst.mdp.cost[s, a] > 0]
        obj_terms += [
            inst.weight * inst.channel.power_cost[l] * cp.exp(zu[s, l] + zdd[s])
            for s in range(n) for l in range(lv) if inst.weight * inst.channel.power_cost[l] > 0
        ]
        obj = cp.sum(cp.hstack(obj_terms)) if obj_terms else cp.Constant(0.0)
        self.problem = cp.Problem(cp.Minimize(obj), cons)
        assert self.problem.is_dcp(dpp=True)
        self.rho_cost = eps * (float(inst.mdp.cost.sum()) + inst.weight * float(inst.channel.power_cost.sum()))

    def solve(self, lo_d, hi_d, lo_u, hi_u, restricted: bool = False) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """Solve the relaxed (secant, loosened) or restricted (tangent, exact) problem on a box.

        :return: ``(value, delta, u)``; value ``inf`` if infeasible.
        """
        A_d, B_d = _secant(lo_d, hi_d)
        A_u, B_u = _secant(lo_u, hi_u)
        if restricted:  # parallel tangent: same slope, intercept A (1 - log A)
            B_d, B_u = A_d * (1.0 - np.log(A_d)), A_u * (1.0 - np.log(A_u))
        for p, v in ((self.lo_d, lo_d), (self.hi_d, hi_d), (self.lo_u, lo_u), (self.hi_u, hi_u), (self.A_d, A_d), (self.B_d, B_d), (self.A_u, A_u), (self.B_u, B_u)):
            p.value = v
        self.rho_on.value = 0.0 if restricted else 1.0
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "inaccurate" statuses are handled below
                self.problem.solve(solver=cp.CLARABEL, warm_start=True)
        except cp.error.SolverError:
            return (np.inf, None, None) if restricted else (-np.inf, None, None)
        st = self.problem.status
        if st in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return np.inf, None, None
        if st not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.zd.value is None:
            # unknown outcome: a relaxed node keeps its parent's bound (valid), a restricted one is ignored
            return (np.inf, None, None) if restricted else (-np.inf, None, None)
        return float(self.problem.value), np.exp(self.zd.value), np.exp(self.zu.value)


def _propagate_box(inst: CodesignInstance, d_lo: np.ndarray, d_hi: np.ndarray, eps: float, box):
    """Valid X-space bound tightening of a node box (FBBT on the linear equalities); ``None`` if empty.

    Bounds never go below ``eps`` (the floor stands for 0), so a feasible point's clamp
    ``max(X, eps)`` stays inside the tightened box.
    """
    lo_d, hi_d, lo_u, hi_u = (np.exp(b) for b in box)
    lo_d = np.where(box[0] <= np.log(eps) + 1e-12, 0.0, lo_d)
    lo_u = np.where(box[2] <= np.log(eps) + 1e-12, 0.0, lo_u)
    P, al, D0 = inst.P, inst.alpha, inst.mdp.initial
    dl, dh = d_lo.copy(), d_hi.copy()
    for _ in range(5):
        # u rows sum to one
        su_l, su_h = lo_u.sum(1, keepdims=True), hi_u.sum(1, keepdims=True)
        hi_u = np.minimum(hi_u, 1.0 - (su_l - lo_u))
        lo_u = np.maximum(lo_u, 1.0 - (su_h - hi_u))
        # d = sum_a delta and the flow d[s'] = (1-alpha) D0 + alpha sum P delta
        dl = np.maximum(dl, lo_d.sum(1))
        dh = np.minimum(dh, hi_d.sum(1))
        dl = np.maximum(dl, (1 - al) * D0 + al * np.einsum("ast,sa->t", P, lo_d))
        dh = np.minimum(dh, (1 - al) * D0 + al * np.einsum("ast,sa->t", P, hi_d))
        sd_l, sd_h = lo_d.sum(1, keepdims=True), hi_d.sum(1, keepdims=True)
        hi_d = np.minimum(hi_d, dh[:, None] - (sd_l - lo_d))
        lo_d = np.maximum(lo_d, dl[:, None] - (sd_h - hi_d))
        if np.any(lo_u > hi_u + 1e-12) or np.any(lo_d > hi_d + 1e-12) or np.any(dl > dh + 1e-12):
            return None
    f = lambda x: np.log(np.maximum(x, eps))
    return (f(lo_d), np.maximum(f(hi_d), f(lo_d)), f(lo_u), np.maximum(f(hi_u), f(lo_u)))


def ggp_branch_and_bound(
    inst: CodesignInstance,
    incumbent: Candidate | None,
    root_lb: float,
    abs_gap: float,
    rel_gap: float,
    max_nodes: int,
    time_limit: float,
    progress: bool = False,
    polish_fn=None,
    eps: float = DEFAULT_EPS,
    restricted_every: int = 25,
    max_polish: int = 8,
    branching: str = "longest",
) -> GGPOutput:
    """Best-first B&B on the GGP box (bisect the longest side, measured in ``X``).

    :param inst: the instance (known feasible).
    :param incumbent: feasible starting point.
    :param root_lb: a valid lower bound known before branching (on the true problem).
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap.
    :param max_nodes: cap on relaxed problems solved.
    :param time_limit: seconds.
    :param progress: tqdm bar.
    :param polish_fn: local improvement of new incumbents.
    :param eps: variable floor (``delta, u >= eps``).
    :param restricted_every: solve the restricted (tangent) problem every this many nodes (0: never).
    :param max_polish: cap on polishing calls.
    :param branching: ``"longest"`` (the paper: bisect the longest side, measured in X) or
        ``"violation"`` (split the coordinate whose secant the relaxed point exploits most, at that point).
    """
    t0 = time.perf_counter()
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    d_lo, d_hi = _d_bounds(inst)
    certifiable = bool(np.all(d_lo >= eps))
    model = GGPModel(inst, eps, d_lo, d_hi)
    shift = model.rho_cost  # LB on the loosened eps-problem minus this is a LB on the true problem
    best = incumbent
    ub = best.cost if best is not None else np.inf
    hist_lb, hist_ub = [], []
    info: dict[str, Any] = {"restricted_solved": 0, "restricted_feasible": 0, "eps_cost_shift": shift, "certificate": "ggp"}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_nodes, desc=f"ggp {inst.norm}", unit="node", leave=False)
    n_polish = 0

    def tol(u: float) -> float:
        return max(abs_gap, rel_gap * abs(u)) if np.isfinite(u) else 0.0

    def consider(delta: np.ndarray | None) -> None:
        nonlocal best, ub, n_polish
        if delta is None:
            return
        cand = candidate_from_pi(inst, delta / delta.sum(axis=1, keepdims=True))
        if cand is not None and cand.cost < ub - 1e-15:
            if polish_fn is not None and n_polish < max_polish:
                cand = polish_fn(cand)
                n_polish += 1
            best, ub = cand, cand.cost

    le = np.log(eps)
    box0 = (np.full((n, m), le), np.log(np.maximum(d_hi, eps))[:, None] * np.ones((1, m)), np.full((n, lv), le), np.zeros((n, lv)))
    tie = itertools.count()
    heap: list = []
    nodes = 0
    fathomed = np.inf

    def evaluate(box, parent_lb):
        nonlocal nodes
        val, delta, uu = model.solve(*box)
        nodes += 1
        if bar is not None:
            bar.update(1)
        if val == np.inf:
            return None
        lb = max(val - shift, parent_lb)
        consider(delta)
        if restricted_every and nodes % restricted_every == 1:
            info["restricted_solved"] += 1
            rv, rdelta, _ = model.solve(*box, restricted=True)
            if np.isfinite(rv):
                info["restricted_feasible"] += 1
                consider(rdelta)
        return lb, (delta, uu)

    out0 = evaluate(box0, root_lb)
    if out0 is not None:
        heapq.heappush(heap, (out0[0], next(tie), box0, out0[1]))
    while heap:
        glb = min(heap[0][0], fathomed)
        hist_lb.append(float(glb))
        hist_ub.append(float(ub))
        if bar is not None:
            bar.set_postfix(LB=f"{glb:.6g}", UB=f"{ub:.6g}", refresh=False)
        if ub - glb <= tol(ub) or nodes >= max_nodes or time.perf_counter() - t0 > time_limit:
            break
        lb, _, box, sol = heapq.heappop(heap)
        if lb >= ub - tol(ub):
            fathomed = min(fathomed, lb)
            continue
        lo_d, hi_d, lo_u, hi_u = box
        # longest side in X = exp(Z), split at its X-midpoint
        wd, wu = np.exp(hi_d) - np.exp(lo_d), np.exp(hi_u) - np.exp(lo_u)
        if max(wd.max(), wu.max()) < 1e-10:
            fathomed = min(fathomed, lb)
            continue
        if branching == "longest" or sol[0] is None:
            score_d, score_u = wd, wu
        else:
            # secant excess at the relaxed point: how much the relaxation exploits each coordinate
            ad, bd = _secant(lo_d, hi_d)
            au, bu = _secant(lo_u, hi_u)
            score_d = ad * np.log(sol[0]) + bd - sol[0]
            score_u = au * np.log(sol[1]) + bu - sol[1]
        pick_d = score_d.max() >= score_u.max()
        idx = np.unravel_index(np.argmax(score_d if pick_d else score_u), (n, m) if pick_d else (n, lv))
        lo, hi = (lo_d, hi_d) if pick_d else (lo_u, hi_u)
        xl, xh = np.exp(lo[idx]), np.exp(hi[idx])
        xm = 0.5 * (xl + xh)
        if branching != "longest" and sol[0] is not None:
            xv = (sol[0] if pick_d else sol[1])[idx]
            xm = xv if xl + 0.1 * (xh - xl) <= xv <= xh - 0.1 * (xh - xl) else xm
        zmid = np.log(xm)
        for side in (0, 1):
            nlo, nhi = lo.copy(), hi.copy()
            if side == 0:
                nhi[idx] = zmid
            else:
                nlo[idx] = zmid
            child = (nlo, nhi, lo_u, hi_u) if pick_d else (lo_d, hi_d, nlo, nhi)
            child = _propagate_box(inst, d_lo, d_hi, eps, child)
            if child is None:
                continue
            cout = evaluate(child, lb)
            if cout is None:
                continue
            clb = cout[0]
            if clb < ub - tol(ub):
                heapq.heappush(heap, (clb, next(tie), child, cout[1]))
            else:
                fathomed = min(fathomed, clb)
    if bar is not None:
        bar.close()
    glb = min(heap[0][0] if heap else np.inf, fathomed, ub)
    glb = max(glb, root_lb)
    if not certifiable:
        # the eps argument needs d_min >= eps; certify the final bound with the exact method instead
        from .mccormick import branch_and_bound

        exact = branch_and_bound(inst, best, root_lb, abs_gap, rel_gap, max_nodes, max(time_limit - (time.perf_counter() - t0), 1.0))
        glb = exact.lower_bound
        if exact.best is not None and exact.best.cost < ub:
            best, ub = exact.best, exact.best.cost
        info["certificate"] = "mccormick (d_min < eps)"
    glb = min(glb, ub)
    hist_lb.append(float(glb))
    hist_ub.append(float(ub))
    return GGPOutput(
        best=best, lower_bound=float(glb), nodes=nodes, history_lb=hist_lb, history_ub=hist_ub,
        closed=ub - glb <= tol(ub), eps=eps, info=info,
    )
