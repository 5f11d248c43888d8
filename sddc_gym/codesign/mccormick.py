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

``next_state`` with the flow rows (the default on sparse ``P``; ``F`` is the flow from ``s`` to ``s'``)::

    F[s][s'] = sum_a P[a][s][s'] delta[s][a]            (linear in delta)
    X[s][s'] = F[s][s'] t[s']     (row s times d[s]: sum_s' X[s][s'] <= threshold d[s];
                                   flow equality of s' times t[s']: alpha sum_s X[s][s'] = z[s'] - (1 - alpha) D0[s'] t[s'])

``aggregated_factor`` is ``aggregated`` with another right-hand side. Every row uses the
instance's ``threshold`` (``xi_F(T)`` tightened by the bound level) as its right-hand side.

``paper`` (branch on ``pi`` and ``u``; ``r[s'] = sum_{s,a} P[a][s][s'] pi[s][a] sum_l theta[s][l]`` is linear in ``pi``)::

    delta[s][a] = d[s] pi[s][a],   y[s][l] = d[s] u[s][l],   m[s'][l'] = u[s'][l'] r[s'] <= xi

Every bilinear term has a branching variable as one factor, so the McCormick envelopes become exact as the branching
boxes shrink. Valid RLT equalities (``sum_a w[s][a] = t[s]``, ``sum_l m[s'][l] = r[s']``) tighten the relaxation.

Node lower bounds are *safe*: recomputed from the LP duals by weak duality over the (finite) variable box, so
valid whatever the LP solver's tolerances (Neumaier-Shcherbina style).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import highspy
import numpy as np
from scipy import sparse

from ..model import CodesignInstance
from ._highs import BASIS_STATUS, WARM_ITERATION_CAP, PatternLP
from .backend import BackendInput, BackendResult
from .bnb import best_first, bisect
from .budget import Budget
from .candidates import Candidate, candidate_from_pi, candidate_towards_least_outage
from .exact import normalise_rows, policy_from_occupation
from .flow_bounds import occupation_bounds
from .local_search import default_restarts, restart_from_perturbations
from .mccormick_lp import (
    FULL_PRODUCTS_MAX,
    MAX_DENSE_ENTRIES,
    Relaxation,
    build_relaxation,
    relaxation_size,
    relaxation_too_large,
)
from .pools import make_pool
from .propagation import propagate as _propagate

__all__ = [
    "FULL_PRODUCTS_MAX",
    "MAX_DENSE_ENTRIES",
    "OBBT_ITERATIONS_PER_ENTRY",
    "OBBT_MAX_WORK",
    "McCormickModel",
    "branch_and_bound",
    "build_relaxation",
    "obbt_iterations",
    "relaxation_size",
    "relaxation_too_large",
]

#: Strong branching (:meth:`McCormickModel._strong_branch`) tries at most this many ``t`` and ``d``.
STRONG_CANDIDATES = 16
#: Below this best dual-weighted violation score the branching rule scores the plain violations (:func:`_choose_branch`).
DUAL_SCORE_FLOOR = 1e-9
#: Root OBBT's work cap: simplex iterations per row and column of its LP, a deterministic budget (a time cap made the
#: search depend on the load). Full OBBT with the incumbent's cutoff took 10, 16 and 22 iterations per entry on
#: ``random_instance(N, 3, 3, seed, tightness=0.5, norm="next_state")``, (N, seed) = (4, 0), (6, 0), (8, 1).
OBBT_ITERATIONS_PER_ENTRY = 50
#: ... and at most this many iterations times entries (rows + columns) in all: an iteration's cost grows with the LP,
#: so the per-entry cap alone let OBBT's time grow with its square (rung 64: 570 k iterations, more than 380 s of CPU).
#: 5e8 is rung 32's per-entry budget (3137 entries x 157 k): docs/oracle.md, "Root OBBT's work cap".
OBBT_MAX_WORK = 5e8
#: Root OBBT by the primal simplex (docs/oracle.md, "Rungs 128 and 256"): no end-to-end gain measured, so off.
OBBT_PRIMAL = False
#: HiGHS's ``simplex_strategy`` value of the primal simplex.
HIGHS_PRIMAL_SIMPLEX = 4


def _choose_branch(
    rel: Relaxation, x: np.ndarray | None, lo: np.ndarray, hi: np.ndarray, mc_dual: np.ndarray | None = None
) -> tuple[int, float] | None:
    """Branching variable and branch point.

    Each product's violation ``|p - x y|`` is weighted by its cost sensitivity, the summed ``|dual|`` of
    its four McCormick rows (a violated envelope whose rows carry no dual does not hold the bound down);
    a variable scores the weighted violations of its products, times ``1 + width``. The point is pulled
    towards the middle as SCIP does (``branching/midpull = 0.75``): ``0.75 mid + 0.25 x``. On random
    dense next_state instances this halves the nodes of the unweighted rule (docs/oracle.md).

    :param rel: the relaxation.
    :param x: the node's LP solution (``None``: bisect the widest).
    :param lo: the node box's lower corner.
    :param hi: its upper corner.
    :param mc_dual: ``|dual|`` summed over each product's McCormick rows (``None``: unweighted).
    """
    width = hi - lo
    cand = rel.branch[width[rel.branch] > 1e-9]
    if cand.size == 0:
        return None
    if x is None:
        v = int(cand[np.argmax(width[cand])])
        return v, 0.5 * (lo[v] + hi[v])
    viol = np.abs(x[rel.kp] - x[rel.kx] * x[rel.ky])

    def scores(weights: np.ndarray) -> np.ndarray:
        score = np.zeros(rel.c.size)
        np.add.at(score, rel.kx, weights)
        np.add.at(score, rel.ky, weights)
        if rel.q_index is not None and rel.q_map is not None:  # q is a linear image of t: hand its violation to the t it is made of
            score[rel.t_index] += rel.q_map.T @ score[rel.q_index]
        return score[cand]

    s = scores(viol * mc_dual) if mc_dual is not None else scores(viol)
    if mc_dual is not None and s.max() <= DUAL_SCORE_FLOOR:
        # a degenerate LP can leave violated envelopes binding with zero duals: bisecting the widest variable then
        # never tightens them (factory rung 8 stalled at gap 5e-4 for 3000 nodes); score the violations instead
        s = scores(viol)
    if s.max() <= 1e-12:
        v = int(cand[np.argmax(width[cand])])
        return v, 0.5 * (lo[v] + hi[v])
    v = int(cand[np.argmax(s * (1.0 + width[cand]))])
    val, l, h = x[v], lo[v], hi[v]
    return v, float(0.75 * 0.5 * (l + h) + 0.25 * min(max(val, l), h))


@dataclass
class _Box:
    """A McCormick node: the variable box and the basis of its parent's LP (warm start)."""

    lo: np.ndarray
    hi: np.ndarray
    basis: highspy.HighsBasis | None = None
    parent_bound: float = -np.inf  # the parent's LP bound (stagnation test of strong branching)


@dataclass
class _LPSolution:
    """A node LP's primal point and the duals behind its safe bound (for reduced-cost tightening)."""

    x: np.ndarray
    reduced: np.ndarray
    row_part: float
    basis: highspy.HighsBasis | None
    mc_dual: np.ndarray | None = None
    bound: float = -np.inf  # this LP's safe bound


def obbt_iterations(entries: int) -> int:
    """Root OBBT's simplex iteration budget for an LP of ``entries`` rows and columns (the two caps above).

    :param entries: rows plus columns of the OBBT LP, ``>= 1``.
    """
    return int(min(OBBT_ITERATIONS_PER_ENTRY * entries, OBBT_MAX_WORK // entries))


class McCormickModel:
    """The McCormick node model of :func:`.bnb.best_first`: one warm-started HiGHS LP per search.

    The LP's rows are the static rows of ``rel`` and four McCormick rows per product whose coefficients
    follow the node box; the sparsity pattern never changes, so it is laid out once (:class:`._highs.PatternLP`).
    ``branch`` first tightens the box by the parent's reduced costs (a point of the box costing at most
    the incumbent satisfies ``red_j x_j <= UB - safe + min(red_j lo_j, red_j hi_j)``, as SCIP's
    reduced-cost propagator), then by :func:`_propagate`, then splits it by :func:`_choose_branch`.

    :param inst: the instance.
    :param rel: its relaxation.
    :param budget: the solve's budget, which also stops strong branching and the node heuristic (``None``: unlimited).
    """

    def __init__(self, inst: CodesignInstance, rel: Relaxation, budget: Budget | None = None) -> None:
        self.inst, self.rel = inst, rel
        self.budget = Budget.unlimited() if budget is None else budget
        # the static rows stay sparse (row-major, sorted: the entry order np.nonzero gave on the dense form)
        static = sparse.vstack([rel.A_eq, rel.A_ub], format="csr")
        static.sort_indices()
        coo = static.tocoo()
        sr, sc = coo.row.astype(np.int64), coo.col.astype(np.int64)
        self.static_values = coo.data
        k = rel.kp.size
        self.n_static, self.k = static.shape[0], k
        mr = self.n_static + np.arange(4 * k)
        rows = np.concatenate([sr, np.repeat(mr, 3)])
        cols = np.concatenate([sc, np.stack([np.tile(rel.kp, 4), np.tile(rel.kx, 4), np.tile(rel.ky, 4)], axis=1).reshape(-1)])
        self.lp = PatternLP(self.n_static + 4 * k, rel.c.size, rows, cols, WARM_ITERATION_CAP)
        self.row_lo = np.concatenate([rel.b_eq, np.full(rel.b_ub.size + 4 * k, -np.inf)])
        self.row_hi_static = np.concatenate([rel.b_eq, rel.b_ub])
        # the same LP with the objective cutoff c.x <= UB as a last row (optimality-based bound tightening)
        self.c_cols = np.flatnonzero(rel.c)
        cut_rows = np.concatenate([rows, np.full(self.c_cols.size, self.n_static + 4 * k)])
        self.cut_lp = PatternLP(self.n_static + 4 * k + 1, rel.c.size, cut_rows, np.concatenate([cols, self.c_cols]))
        if OBBT_PRIMAL:
            # within a round the OBBT LPs differ only in their objective, so the previous optimal basis stays primal
            # feasible: the primal simplex starts from a feasible vertex, where the dual simplex has to re-optimise from a
            # dual-infeasible one (rung 64, d[1..5] by OBBT: 225-576 primal iterations each against 1537-9228 dual)
            self.cut_lp.h.setOptionValue("simplex_strategy", HIGHS_PRIMAL_SIMPLEX)
        self._key: str | None = None

    def _rows(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (pattern order) and row upper bounds of the LP on the box ``[lo, hi]``."""
        rel = self.rel
        xl, xh, yl, yh = lo[rel.kx], hi[rel.kx], lo[rel.ky], hi[rel.ky]
        one = np.ones(self.k)
        # p >= xl y + yl x - xl yl ; p >= xh y + yh x - xh yh ; p <= xh y + yl x - xh yl ; p <= xl y + yh x - xl yh
        mc = np.stack(
            [np.stack([-one, yl, xl], 1), np.stack([-one, yh, xh], 1), np.stack([one, -yl, -xh], 1), np.stack([one, -yh, -xl], 1)]
        )
        values = np.concatenate([self.static_values, mc.reshape(-1)])
        return values, np.concatenate([self.row_hi_static, xl * yl, xh * yh, -xh * yl, -xl * yh])

    def tighten_root(self, root: _Box, ub: float, budget: Budget, rounds: int = 2, pool: Any = None) -> _Box | None:
        """Optimality-based bound tightening of the branching variables at the root (``None``: box empty).

        For each branching variable, ``min`` and ``max`` of it over the McCormick LP with the cutoff
        ``c.x <= UB``; every point of the box that costs at most ``UB`` keeps its value within the
        (safe, dual-recomputed) range, so no improving point is lost. The work is capped by a number of
        simplex iterations (:func:`obbt_iterations`: :data:`OBBT_ITERATIONS_PER_ENTRY` per row and column, at most
        :data:`OBBT_MAX_WORK` iterations times entries), not by time, so the tightened box, hence the whole search,
        does not depend on the machine's load.

        :param root: the root box.
        :param ub: the incumbent's cost (``inf``: no cutoff).
        :param budget: the solve's budget, a safety stop (phase ``"obbt"``, checked before each LP; the box stays valid).
        :param rounds: passes over the variables (each pass uses the McCormick rows of the tightened box).
        :param pool: a :class:`.parallel.NodePool`: each pass is split over its workers (:meth:`.pools.ProcessPool.tighten`;
            ``None``: this process runs it).
        """
        rel = self.rel
        lo, hi = root.lo.copy(), root.hi.copy()
        cut = ub / rel.c_scale + 1e-9 * (1.0 + abs(ub / rel.c_scale)) if np.isfinite(ub) else np.inf
        work = obbt_iterations(self.cut_lp.m + self.cut_lp.n)
        variables = np.asarray(rel.branch if rel.obbt_index is None else rel.obbt_index, dtype=np.int64)
        for _ in range(rounds):
            out = (
                (lo, hi, self.obbt_pass(lo, hi, variables, cut, work, budget))
                if pool is None
                else pool.tighten(lo, hi, variables, cut, work, budget)
            )
            if out is None or out[2] is None:
                return None
            lo, hi, work = out[0], out[1], out[2]
            if not _propagate(rel, lo, hi):
                return None
        return _Box(lo, hi)

    def obbt_pass(self, lo: np.ndarray, hi: np.ndarray, variables: np.ndarray, cut: float, work: int, budget: Budget) -> int | None:
        """One OBBT pass over ``variables`` on the McCormick rows of ``[lo, hi]``, tightening it in place.

        :param lo: the box's lower corner (tightened in place).
        :param hi: its upper corner (tightened in place).
        :param variables: the columns to bound, in order (each LP warm-starts from the previous one).
        :param cut: the objective cutoff in the LP's scale (``inf``: none).
        :param work: simplex iterations allowed.
        :param budget: checked before each LP (phase ``"obbt"``).
        :return: the iterations left, ``None`` if the box holds no point costing at most the cutoff.
        """
        rel = self.rel
        values, row_hi = self._rows(lo, hi)
        values = np.concatenate([values, rel.c[self.c_cols]])
        row_lo, row_hi = np.append(self.row_lo, -np.inf), np.append(row_hi, cut)
        basis = None
        for v in variables:
            for sign in (1.0, -1.0):
                if work <= 0 or hi[v] - lo[v] < 1e-9 or budget.expired("obbt"):
                    break
                obj = np.zeros(rel.c.size)
                obj[v] = sign
                res = self.cut_lp.solve(obj, values, row_lo, row_hi, lo, hi, basis, budget.remaining(), work)
                work -= max(res.iterations, 1)
                if res.status == "infeasible":
                    return None
                basis = res.basis
                if res.status == "optimal":
                    if sign > 0:
                        lo[v] = max(lo[v], min(res.safe_bound, hi[v]))
                    else:
                        hi[v] = min(hi[v], max(-res.safe_bound, lo[v]))
        return work

    def root(self) -> _Box | None:
        """The root box tightened by :func:`_propagate` (``None`` if empty)."""
        lo, hi = self.rel.lo.copy(), self.rel.hi.copy()
        return _Box(lo, hi) if _propagate(self.rel, lo, hi) else None

    def bound(self, node: _Box, budget: Budget) -> tuple[float, _LPSolution] | None:
        """Solve the node's McCormick LP (warm-started); safe bound and solution, ``None`` if infeasible.

        :param node: the box.
        :param budget: the solve's budget; the LP gets its remaining time (cut short, its bound stays valid).
        """
        rel = self.rel
        lo, hi = node.lo, node.hi
        values, row_hi = self._rows(lo, hi)
        col_lo, col_hi = np.minimum(lo, hi), np.maximum(lo, hi)
        res = self.lp.solve(rel.c, values, self.row_lo, row_hi, col_lo, col_hi, node.basis, budget.remaining())
        if res.status == "infeasible":
            return None
        if res.x is None or res.reduced is None:  # solve cut short: a valid bound, nothing to branch on
            return res.safe_bound * rel.c_scale, _LPSolution(0.5 * (col_lo + col_hi), np.zeros(rel.c.size), -np.inf, None)
        assert res.row_dual is not None
        mc_dual = np.abs(res.row_dual[self.n_static :]).reshape(4, self.k).sum(axis=0)
        bound = res.safe_bound * rel.c_scale
        return bound, _LPSolution(res.x, res.reduced, res.row_part, res.basis, mc_dual, bound)

    def _reduced_cost_tighten(self, lo: np.ndarray, hi: np.ndarray, sol: _LPSolution, ub: float) -> None:
        """Shrink the box to the points whose cost may be at most ``ub`` (in place)."""
        if not np.isfinite(ub) or not np.isfinite(sol.row_part):
            return
        red = sol.reduced
        safe = sol.row_part + float(np.sum(np.minimum(red * lo, red * hi)))
        slack = ub / self.rel.c_scale - safe
        slack += 1e-9 * (1.0 + abs(ub / self.rel.c_scale))  # rounding margin: never cut a point of cost <= ub
        with np.errstate(divide="ignore", invalid="ignore"):
            pos, neg = red > 1e-9, red < -1e-9
            hi[pos] = np.minimum(hi[pos], lo[pos] + max(slack, 0.0) / red[pos])
            lo[neg] = np.maximum(lo[neg], hi[neg] - max(slack, 0.0) / -red[neg])

    def branch(self, node: _Box, sol: _LPSolution, ub: float) -> list[_Box] | None:
        """Tighten the box (reduced costs, then FBBT) and split it in two; ``None`` if it cannot be split.

        :param node: the box.
        :param sol: its LP solution.
        :param ub: the incumbent's cost.
        """
        lo, hi = node.lo.copy(), node.hi.copy()
        self._reduced_cost_tighten(lo, hi, sol, ub)
        if not _propagate(self.rel, lo, hi):
            return []  # no point of the box costs at most ub
        choice = _choose_branch(self.rel, sol.x, lo, hi, sol.mc_dual)
        if choice is None:
            return None
        v, bp = choice
        if self.rel.flow and sol.bound <= node.parent_bound + 1e-9 * (1.0 + abs(sol.bound)):
            v, bp = self._strong_branch(lo, hi, sol, (v, bp))
        children = []
        for clo, chi in bisect(lo, hi, v, bp):
            if _propagate(self.rel, clo, chi):
                children.append(_Box(clo, chi, sol.basis, sol.bound))
        return children

    def _strong_branch(self, lo: np.ndarray, hi: np.ndarray, sol: _LPSolution, default: tuple[int, float]) -> tuple[int, float]:
        """The ``t`` or ``d`` whose bisection raises the lesser child bound most (SCIP's strong branching).

        Used where a node's bound did not rise above its parent's: the violation scores can then point at
        envelopes that do not hold the bound (factory rung 8 stalled at gap 5e-4 for 3000 nodes, while
        bisecting one ``d`` fathomed both children). The candidates are the :data:`STRONG_CANDIDATES` ``t`` and
        ``d`` of largest ``width * (1 + violation score)``; each child LP is warm-started from the node's basis.

        :param lo: the node box's lower corner (tightened).
        :param hi: its upper corner.
        :param sol: the node's LP solution.
        :param default: the choice of :func:`_choose_branch`, kept unless a candidate beats it.
        """
        rel = self.rel
        cand = np.concatenate([rel.t_index, rel.d_index])
        width = hi[cand] - lo[cand]
        cand, width = cand[width > 1e-9], width[width > 1e-9]
        if cand.size == 0:
            return default
        cand = cand[np.argsort(-width, kind="stable")[:STRONG_CANDIDATES]]
        best, best_score = default, -np.inf
        for v in cand:
            if self.budget.expired("strong_branching"):
                break
            mid = 0.5 * (lo[v] + hi[v])
            score = np.inf
            for clo, chi in bisect(lo, hi, v, mid):
                if not _propagate(rel, clo, chi):
                    continue
                out = self.bound(_Box(clo, chi, sol.basis), self.budget)
                if out is not None:
                    score = min(score, out[0])
            if score > best_score:
                best, best_score = (int(v), float(mid)), score
        return best

    def state_key(self) -> str:
        """sha256 of the relaxation (objective, rows, box): a checkpoint's boxes refer to this LP (:class:`.bnb.SavableModel`)."""
        if self._key is None:
            rel, h = self.rel, hashlib.sha256()
            mats = [x for A in (rel.A_eq, rel.A_ub) for x in (np.array(A.shape), A.indptr, A.indices, A.data)]
            for a in (
                rel.c,
                *mats,
                rel.b_eq,
                rel.b_ub,
                rel.lo,
                rel.hi,
                rel.kp,
                rel.kx,
                rel.ky,
                np.asarray(rel.branch),
                np.array([rel.c_scale]),
            ):
                a = np.ascontiguousarray(a)
                h.update(str((a.shape, a.dtype.str)).encode())
                h.update(a.tobytes())
            self._key = h.hexdigest()
        return self._key

    def encode(self, entries: Sequence[tuple[_Box, _LPSolution]]) -> dict[str, np.ndarray]:
        """The open boxes and their LP solutions as stacked numeric arrays (:class:`.bnb.SavableModel`).

        :param entries: ``(box, solution)`` pairs.
        """
        n, m = self.rel.c.size, self.lp.m
        k = len(entries)
        out: dict[str, np.ndarray] = {}
        stacks = {
            "lo": [b.lo for b, _ in entries],
            "hi": [b.hi for b, _ in entries],
            "x": [s.x for _, s in entries],
            "reduced": [s.reduced for _, s in entries],
        }
        for name, rows in stacks.items():
            out[name] = np.array(rows, dtype=float).reshape(k, n)
        out["parent_bound"] = np.array([b.parent_bound for b, _ in entries], dtype=float)
        out["row_part"] = np.array([s.row_part for _, s in entries], dtype=float)
        out["bound"] = np.array([s.bound for _, s in entries], dtype=float)
        out["has_mc_dual"] = np.array([s.mc_dual is not None for _, s in entries], dtype=bool)
        out["mc_dual"] = np.array([s.mc_dual if s.mc_dual is not None else np.zeros(self.k) for _, s in entries], dtype=float).reshape(
            k, self.k
        )
        for tag, bases in (("box", [b.basis for b, _ in entries]), ("sol", [s.basis for _, s in entries])):
            out[f"{tag}_has_basis"] = np.array([b is not None for b in bases], dtype=bool)
            out[f"{tag}_col_status"] = np.array(
                [[v.value for v in b.col_status] if b is not None else [0] * n for b in bases], dtype=np.int8
            ).reshape(k, n)
            out[f"{tag}_row_status"] = np.array(
                [[v.value for v in b.row_status] if b is not None else [0] * m for b in bases], dtype=np.int8
            ).reshape(k, m)
        return out

    def decode(self, arrays: dict[str, np.ndarray], count: int) -> list[tuple[_Box, _LPSolution]]:
        """Inverse of :meth:`encode` (bases rebuilt as valid HiGHS bases of the same statuses).

        :param arrays: the arrays :meth:`encode` returned.
        :param count: how many entries.
        """

        def basis(tag: str, i: int) -> highspy.HighsBasis | None:
            if not arrays[f"{tag}_has_basis"][i]:
                return None
            b = highspy.HighsBasis()
            b.col_status = [BASIS_STATUS[v] for v in arrays[f"{tag}_col_status"][i].tolist()]
            b.row_status = [BASIS_STATUS[v] for v in arrays[f"{tag}_row_status"][i].tolist()]
            b.valid, b.alien = True, False
            return b

        out = []
        for i in range(count):
            box = _Box(arrays["lo"][i].copy(), arrays["hi"][i].copy(), basis("box", i), float(arrays["parent_bound"][i]))
            dual = arrays["mc_dual"][i].copy() if arrays["has_mc_dual"][i] else None
            sol = _LPSolution(
                arrays["x"][i].copy(),
                arrays["reduced"][i].copy(),
                float(arrays["row_part"][i]),
                basis("sol", i),
                dual,
                float(arrays["bound"][i]),
            )
            out.append((box, sol))
        return out

    def candidate(self, sol: _LPSolution, ub: float) -> Candidate | None:
        """Repair the LP solution's policy (exact power best response); ``None`` if infeasible or no cheaper than ``ub``.

        The repair's LP is skipped when even the cheapest power level everywhere would not beat ``ub``.

        :param sol: an LP solution.
        :param ub: the incumbent's cost.
        """
        inst, rel = self.inst, self.rel
        n, m = inst.n_states, inst.n_actions
        if rel.flow:
            return self._flow_candidate(sol, ub)
        pi = normalise_rows(np.clip(sol.x[rel.pi_index].reshape(n, m), 0.0, None))
        return self._repair(pi, ub)

    def _repair(self, pi: np.ndarray, ub: float) -> Candidate | None:
        """:func:`.candidates.candidate_from_pi`, skipped when even the cheapest power would not beat ``ub``."""
        inst = self.inst
        d = inst.occupation(pi)
        least = float(d @ ((pi * inst.mdp.cost).sum(axis=1) + inst.weight * inst.channel.power_cost.min()))
        if least >= ub * (1.0 + 1e-12) + 1e-12:
            return None
        return candidate_from_pi(inst, pi, self.budget)

    def _flow_candidate(self, sol: _LPSolution, ub: float) -> Candidate | None:
        """With the flow rows: the better of ``delta``'s policy repaired and the exact LP at the node's outage ``t``.

        The flow rows read ``delta``, not ``pi``, so the policy is ``delta / d``. For a fixed outage the problem
        is an LP (:func:`.candidates.candidate_from_outage`); where the LP point's ``t`` admits no certified policy,
        it is moved half-way to the least outage.
        """
        inst, rel = self.inst, self.rel
        n, m = inst.n_states, inst.n_actions
        delta = np.clip(sol.x[rel.delta_index].reshape(n, m), 0.0, None)
        options = [self._repair(policy_from_occupation(delta, normalise_rows(np.clip(sol.x[rel.pi_index].reshape(n, m), 0.0, None))), ub)]
        options.append(candidate_towards_least_outage(inst, sol.x[rel.t_index], (0.0, 0.5), self.budget, phase="bnb"))
        best = min((c for c in options if c is not None), key=lambda c: c.cost, default=None)
        return best if best is not None and best.cost < ub else None


def worker_model(inst: CodesignInstance, rel: Relaxation) -> McCormickModel:
    """A worker's copy of the node model (:mod:`.parallel`; its budget is set per round).

    :param inst: the instance.
    :param rel: the driver's relaxation (the root box of every worker is the driver's).
    """
    return McCormickModel(inst, rel)


def branch_and_bound(
    job: BackendInput,
    max_polish: int = 8,
    obbt: bool = True,
    products: str = "auto",
    flow_rows: bool | None = None,
    restarts: int | None = None,
    workers: int = 1,
    address: str | None = None,
) -> BackendResult:
    """Best-first spatial B&B on the McCormick relaxation (the driver is :func:`.bnb.best_first`).

    The budget's phases here: ``"occupation_bounds"``, ``"relaxation"`` (before building the relaxation),
    ``"obbt"``, ``"bnb"`` and ``"strong_branching"``.

    :param job: the instance (known feasible), start pair, bounds, limits, budget and polish callback.
    :param max_polish: at most this many polishing calls.
    :param obbt: optimality-based bound tightening of the root box (:meth:`McCormickModel.tighten_root`).
    :param products: next_state product form (:func:`.mccormick_lp.product_support`).
    :param flow_rows: next_state: the flow rows (:func:`.mccormick_lp.build_relaxation`; ``None``: the default).
    :param restarts: restarts of the start pair before OBBT (:func:`.local_search.restart_from_perturbations`, spread over
        the workers; ``None``: :func:`.local_search.default_restarts`).
    :param workers: B&B workers (``1``: the sequential driver; ``>= 2``: rounds of nodes on this process and spawned processes or Ray actors, :mod:`.parallel`).
    :param address: the Ray cluster of the workers (``None``: processes of this machine).
    """
    inst, incumbent, budget = job.instance, job.start, job.budget
    pool = make_pool(workers, address)  # the workers start now, beside the presolve below
    info: dict[str, Any] = {}
    try:
        d_bounds = occupation_bounds(inst, budget)
        if budget.expired("relaxation"):
            return BackendResult.unstarted(job, {"stopped": "time limit reached before building the relaxation"})
        rel = build_relaxation(inst, d_bounds, products, flow_rows)
        model = McCormickModel(inst, rel, budget)
        root = model.root()
        if pool is not None:
            pool.attach(model, partial(worker_model, inst, rel))
        if incumbent is not None and job.resume is None:  # a resumed search has its incumbent
            k = default_restarts(inst) if restarts is None else restarts
            run = None if pool is None else partial(pool.restarts, incumbent, budget=budget)
            info = {"restarts": k, "cost_before_restarts": incumbent.cost}
            incumbent = restart_from_perturbations(inst, incumbent, budget, k, run=run)
            job = replace(job, start=incumbent)
        if root is not None and obbt and job.resume is None:  # a resumed search has its boxes: the root is not used
            root = model.tighten_root(root, incumbent.cost if incumbent is not None else np.inf, budget, pool=pool)
        desc = f"mccormick {inst.norm}" if job.progress else None
        out = _search(job, model, root, max_polish, desc, pool if root is not None else None)
        return replace(out, info={**out.info, **info})
    finally:
        if pool is not None:
            pool.close()


def _search(job: BackendInput, model: McCormickModel, root: _Box | None, max_polish: int, desc: str | None, pool: Any) -> BackendResult:
    """:func:`.bnb.best_first` with the job's settings."""
    j = job
    settings = (j.start, j.root_lb, j.abs_gap, j.rel_gap, j.max_nodes, j.budget, j.polish, max_polish, desc, j.on_progress)
    return best_first(model, root, *settings, j.checkpoint, j.resume, pool)
