"""The paper's method (Section V): generalized geometric programming + branch-and-bound.

Two GGP formulations (``formulation=``), same machinery:

``"policy"`` (default): ``X = (pi[s][a], u[s][l], d[s]) > 0``

* objective ``G0 = sum c pi d + lambda sum c_p[l] u[s][l] d[s]``  (posynomial),
* certificate rows (aggregated) ``sum_{s,a,l} P[a][s][s'] theta[s][l] pi[s][a] u[s][l] <= xi``,
  (next_state, row ``s``) ``sum_{a,s',l} P[a][s][s'] theta[s'][l] pi[s][a] u[s'][l] <= xi``,
  (paper) ``sum_{s,a} P[a][s][s'] Theta[s] pi[s][a] u[s'][l'] <= xi``  (posynomial <= const, no ``d``;
  ``xi`` here is the instance's ``threshold``),
* equalities split into two posynomial inequalities (docs/model.md, section 5): flow
  ``d = (1-alpha) D0 + alpha P_pi^T d`` -> (F1) ``((1-alpha) D0 + alpha sum P pi d) / d <= 1`` and
  (F2) ``d - (1-alpha) D0 - alpha sum P pi d <= 0`` (negative part: monomials ``pi[s][a] d[s]``);
  simplices ``sum_a pi = 1``, ``sum_l u = 1`` -> (S1) ``sum <= 1`` and (S2) ``1 - sum <= 0``.

``"delta"``: the paper's decision vector ``X = (delta[s][a], u[s][l], d[s])`` (``d = sum_a delta``);
rows ``sum P theta delta u / d``; equalities ``d = sum_a delta`` (D1/D2), flow (F1/F2), ``sum_l u = 1``
(U1/U2). Kept for comparison: its relaxation hardly moves (see docs/oracle.md).

With ``X = exp(Z)`` everything is convex except the negative parts of S2/F2 (D2, F2, U2), whose terms
are monomials ``exp(y)``, ``y`` affine in ``Z``. On a box they are replaced by the secant over
``[Y^L, Y^H]`` (``exp(y) <= A y + B``: the feasible set grows -> **relaxed** problem, a lower bound) or
by the parallel tangent (``exp(y) >= A y + A (1 - log A)`` -> **restricted** problem). Both are the *same*
cvxpy problem with different parameter values (DPP, compiled once; a node only re-applies parameter
values and calls Clarabel on the compiled cone program).

Why the policy formulation is much tighter: given ``(pi, u) = exp(Z)``, F1 alone forces
``d >= d(pi)`` componentwise (``(I - alpha P_pi^T)^{-1} >= 0``) and the cost only rises with ``d``, so
the cost, the rows and F1 are *exact*; the relaxation's only slack is the mass deficit that the S2
secants allow (``sum_a pi`` may fall below 1 by at most the secants' gap). In the delta formulation
the slack sits in D2 and F2 and lets every ``delta`` be counted orders of magnitude too large.

Restricted problem (policy formulation). With both S1 and the tangent version of S2 the restricted
set is generically empty (the tangents would all have to touch at one point). But every posynomial
here is non-decreasing in ``pi`` and ``u``: so the restricted problem keeps S2 by its tangent
(``sum exp >= sum tangent >= 1``), F1, the rows and the cost, and drops S1 and F2 (parameter ``off``).
Its solution has ``sum_a pi >= 1``, ``sum_l u >= 1``; renormalising both only lowers the rows, the
flow solution (``d`` satisfies ``(I - alpha P^T) d >= b`` for the larger ``pi``, hence for the smaller)
and the cost, so the renormalised pair is truly feasible with cost <= the restricted value. It is then
repaired by the exact power best response and re-certified (``candidate_from_pi``).

Floors. ``Z`` needs a finite box, so ``pi`` (``delta``), ``u >= eps``. The relaxed problem is then a
relaxation of the *eps-restricted* problem, not of the true one. We make the bound valid for the true
problem: for any truly feasible ``X``, the clamped point ``X' = max(X, eps)`` (``d`` is not clamped)
satisfies the convex constraints loosened by explicit amounts ``rho`` (computed from ``eps`` and the
``d`` range), the split constraints S2/F2 unchanged (their negative parts only grow), lies in the node's
box (boxes start at ``eps``; FBBT treats a floor as 0 and never cuts below ``eps``), and costs at most
``eps max_s (sum_a c[s][a] + lambda sum_l c_p[l])`` (policy; ``sum_s d = 1``) more. So the B&B runs on the
loosened relaxations and reports ``LB - that shift``. This needs ``d_min[s] >= eps`` for every state (true
whenever ``D0 > 0``); otherwise the final bound is certified by the exact McCormick method and
``info`` says so. The node bound is the smaller of Clarabel's primal and dual objectives (they agree to
~1e-8 at "Solved"); inaccurate solves keep the parent's bound, and only a definite infeasibility verdict
prunes. The McCormick method's bound is rigorous (dual-recomputed); this one is exact up to Clarabel's
tolerances.

Bound tightening (all valid for the true problem): per child box, X-space FBBT on the simplices, the flow
fixed point over the ``pi`` box (interval iteration) and ``sum_s d = 1``, and the certificate rows (``pi``
capped by ``xi`` minus the other terms' least values; paper mode also ``u[s'][l'] <= xi / r_lo[s']`` and
``max_l' u >= 1/L``). Upper bounds: every relaxed (and restricted) solution is renormalised and repaired
(exact power best response), the first improvements are polished by SLSQP.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..model import CodesignInstance
from .backend import BackendInput, BackendResult
from .bnb import best_first, bisect, gap_tolerance
from .budget import Budget
from .candidates import Candidate, candidate_from_pi
from .flow_bounds import occupation_bounds
from .ggp_model import GGPModel, GGPPolicyModel, certificate_row_constraints, propagate_box, propagate_policy_box, secant_coefficients

__all__ = [
    "BRANCHING",
    "DEFAULT_EPS",
    "GGPModel",
    "GGPNodeModel",
    "GGPPolicyModel",
    "certificate_row_constraints",
    "ggp_branch_and_bound",
]

DEFAULT_EPS = 1e-7
BRANCHING = ("x", "z", "violation")
#: ``"violation"``: split at the relaxed value if it lies at least this fraction of the side from both ends.
SPLIT_MARGIN = 0.1

#: Refuse the GGP method when cvxpy's compilation of its node problem is predicted above this many GB
#: (see :func:`compile_memory_gb`); cvxpy's DPP compilation grows fast (random N = 12: 11 GB; factory N = 32
#: was OOM-killed at 24 GB), and an OOM kill would lose the whole call.
MAX_COMPILE_GB = 4.0


def compile_memory_gb(inst: CodesignInstance) -> float:
    """Predicted peak memory (GB) of cvxpy's first compilation of the GGP node problem.

    The fit ``11 GB x terms^2 x params / 1e9`` (``terms``: exponential terms of the certificate and flow rows,
    ``params``: scalar parameters of the box and secants) was measured on the first ``solve_box`` of the
    policy formulation (maximum resident set size): random dense ``N = 8, 10, 12`` (``M = L = 3``) 1.8, 4.8,
    11.3 GB, factory rung 16 8.3 GB; the fit gives 1.7, 5.1, 12.7, 7.2 GB.

    :param inst: the instance.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    nnz = int((inst.P > 0).sum())  # every norm's rows hold one term per (a, s, s') with P > 0 and level
    terms = nnz * lv + nnz + int((inst.mdp.initial > 0).sum())
    params = (6 * m + 4 * lv + 2) * n
    return 11.0 * terms**2 * params / 1e9


Box = tuple[np.ndarray, ...]
SolveBox = Callable[..., tuple[float, np.ndarray | None, np.ndarray | None]]


@dataclass
class _Formulation:
    """One GGP formulation ready for branching.

    :param model: the compiled node problem.
    :param solve_box: ``solve_box(box, restricted=False) -> (value, x, u)``.
    :param propagate: bound tightening of a box (``None`` if empty).
    :param box0: the (tightened) root box, pairs ``(lo, hi)`` in ``Z``; the first two pairs are branched
        on (``pi`` or ``delta``, and ``u``), the policy formulation's ``d`` only tightened by FBBT.
    :param certifiable: ``d_min >= eps`` (the eps-shift argument holds).
    """

    model: GGPModel | GGPPolicyModel
    solve_box: SolveBox
    propagate: Callable[[Box], Box | None]
    box0: Box
    certifiable: bool


def _formulation(inst: CodesignInstance, formulation: str, eps: float, d_lo: np.ndarray, d_hi: np.ndarray) -> _Formulation:
    """Build the node problem, the propagator and the root box of ``formulation``.

    :param inst: the instance.
    :param formulation: ``"policy"`` or ``"delta"``.
    :param eps: variable floor.
    :param d_lo: lower bounds of the state distribution.
    :param d_hi: upper bounds of the state distribution.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    le = np.log(eps)
    # d is never clamped; its box must start at the true d_lo, so d_lo >= eps is needed
    certifiable = bool(np.all(d_lo >= eps))
    model: GGPModel | GGPPolicyModel
    solve_box: SolveBox
    propagate: Callable[[Box], Box | None]
    if formulation == "policy":
        model = GGPPolicyModel(inst, eps, d_lo, d_hi)
        solve_box = model.solve

        def propagate(box: Box) -> Box | None:
            return propagate_policy_box(inst, eps, box)

        ld = np.log(np.maximum(d_lo, eps))
        box0: Box = (
            np.full((n, m), le),
            np.zeros((n, m)),
            np.full((n, lv), le),
            np.zeros((n, lv)),
            ld,
            np.maximum(np.log(np.maximum(d_hi, eps)), ld),
        )
    else:
        delta_model = GGPModel(inst, eps, d_lo, d_hi)
        model = delta_model

        def solve_box(box: Box, restricted: bool = False) -> tuple[float, np.ndarray | None, np.ndarray | None]:
            lo_d, hi_d, lo_u, hi_u = box
            return delta_model.solve(lo_d, hi_d, lo_u, hi_u, restricted=restricted)

        def propagate(box: Box) -> Box | None:
            return propagate_box(inst, d_lo, d_hi, eps, box)

        box0 = (np.full((n, m), le), np.log(np.maximum(d_hi, eps))[:, None] * np.ones((1, m)), np.full((n, lv), le), np.zeros((n, lv)))
    box0 = propagate(box0) or box0
    return _Formulation(model, solve_box, propagate, box0, certifiable)


def _branch_choice(pairs: list[tuple[np.ndarray, np.ndarray]], sol: tuple[Any, Any], branching: str) -> tuple[int, tuple[int, ...], float]:
    """Which coordinate to split, and where (``Z`` value); see :func:`ggp_branch_and_bound`.

    :param pairs: the branched ``(lo, hi)`` pairs of the node box.
    :param sol: the node's relaxed solution ``(x, u)`` (``x`` may be ``None``).
    :param branching: ``"violation"``, ``"x"`` or ``"z"``.
    :return: ``(pair index, entry index, split point in Z)``.
    """
    wx = [np.exp(h) - np.exp(lo) for lo, h in pairs]
    scores: list[np.ndarray]
    if branching == "z":
        scores = [h - lo for lo, h in pairs]
    elif branching == "violation" and sol[0] is not None:
        # secant excess at the relaxed point: how much the relaxation exploits each coordinate
        scores = []
        for k, (lo, h) in enumerate(pairs):
            A, B = secant_coefficients(lo, h)
            xv = np.clip(sol[k], np.exp(lo), np.exp(h))
            scores.append(np.where(h - lo > 1e-9, A * np.log(xv) + B - xv, 0.0))
    else:
        scores = wx
    kb = int(np.argmax([s.max() for s in scores]))
    lo, hi = pairs[kb]
    idx = tuple(int(i) for i in np.unravel_index(np.argmax(scores[kb]), lo.shape))
    xl, xh = np.exp(lo[idx]), np.exp(hi[idx])
    if branching == "z":
        return kb, idx, 0.5 * (lo[idx] + hi[idx])
    xm = 0.5 * (xl + xh)
    if branching == "violation" and sol[0] is not None:
        xv = sol[kb][idx]
        xm = xv if xl + SPLIT_MARGIN * (xh - xl) <= xv <= xh - SPLIT_MARGIN * (xh - xl) else xm
    return kb, idx, np.log(xm)


@dataclass
class _GGPSolution:
    """A node's relaxed point ``(x, u)`` (``x``: ``pi`` or ``delta``), and the restricted point when solved."""

    x: np.ndarray | None
    u: np.ndarray | None
    restricted_x: np.ndarray | None = None


class GGPNodeModel:
    """The GGP node model of :func:`.bnb.best_first`: a node is a ``Z`` box, its bound the relaxed problem's value.

    :param inst: the instance.
    :param form: the formulation.
    :param branching: branching rule (see :func:`ggp_branch_and_bound`).
    :param restricted_every: also solve the restricted problem every this many nodes (0: never).
    :param info: diagnostics, updated in place (``restricted_solved``, ``restricted_feasible``,
        ``restricted_improved``: the restricted point's repair beat both the relaxed point's and the incumbent).
    """

    def __init__(self, inst: CodesignInstance, form: _Formulation, branching: str, restricted_every: int, info: dict[str, Any]) -> None:
        self.inst, self.form, self.branching = inst, form, branching
        self.restricted_every, self.info = restricted_every, info
        self.shift = form.model.rho_cost  # a bound on the loosened eps-problem minus this bounds the true problem
        self.seen: set[bytes] = set()
        self.calls = 0

    def bound(self, node: Box, budget: Budget) -> tuple[float, _GGPSolution] | None:
        """Solve the relaxed problem on ``node`` (and now and then the restricted one).

        :param node: the box.
        :param budget: unused (one conic solve is short); the driver checks it between nodes.
        :return: ``(bound, solution)`` (``-inf`` bound if the solve was inconclusive), ``None`` if infeasible.
        """
        val, x, uu = self.form.solve_box(node)
        self.calls += 1
        if val == np.inf:
            return None
        sol = _GGPSolution(x, uu)
        if self.restricted_every and self.calls % self.restricted_every == 1:
            self.info["restricted_solved"] += 1
            rv, rx, _ = self.form.solve_box(node, restricted=True)
            if np.isfinite(rv):
                self.info["restricted_feasible"] += 1
                sol.restricted_x = rx
        return val - self.shift, sol

    def _repair(self, x: np.ndarray | None) -> Candidate | None:
        """Renormalise and repair a solution's first block (each distinct policy once)."""
        if x is None:
            return None
        pi = x / x.sum(axis=1, keepdims=True)
        key = np.round(pi, 6).tobytes()  # neighbouring nodes often return the same policy: repair it once
        if key in self.seen:
            return None
        self.seen.add(key)
        return candidate_from_pi(self.inst, pi)

    def candidate(self, sol: _GGPSolution, ub: float) -> Candidate | None:
        """The cheaper repaired point of the relaxed and the restricted solution.

        :param sol: a node solution.
        :param ub: the incumbent's cost.
        """
        relaxed, restricted = self._repair(sol.x), self._repair(sol.restricted_x)
        if restricted is not None and restricted.cost < min(ub, relaxed.cost if relaxed is not None else np.inf) - 1e-15:
            self.info["restricted_improved"] += 1
            return restricted
        return relaxed

    def branch(self, node: Box, sol: _GGPSolution, ub: float) -> list[Box] | None:
        """Split ``node`` in two by the branching rule and tighten both children (FBBT).

        :param node: the box.
        :param sol: its relaxed solution.
        :param ub: the incumbent's cost.
        """
        pairs = [(node[0], node[1]), (node[2], node[3])]
        if max((np.exp(h) - np.exp(lo)).max() for lo, h in pairs) < 1e-10:
            return None
        kb, idx, zmid = _branch_choice(pairs, (sol.x, sol.u), self.branching)
        lo, hi = pairs[kb]
        children = []
        for nlo, nhi in bisect(lo, hi, idx, zmid):
            parts = list(node)
            parts[2 * kb], parts[2 * kb + 1] = nlo, nhi
            child = self.form.propagate(tuple(parts))
            if child is not None:
                children.append(child)
        return children


def _check_ggp_options(branching: str, formulation: str) -> str:
    """Validate ``branching`` and ``formulation``.

    :param branching: branching rule.
    :param formulation: ``"policy"`` or ``"delta"``.
    :return: the branching rule.
    """
    if branching not in BRANCHING:
        raise ValueError(f"branching: must be one of {BRANCHING}, got {branching!r}")
    if formulation not in ("policy", "delta"):
        raise ValueError(f"formulation: must be 'policy' or 'delta', got {formulation!r}")
    return branching


def ggp_branch_and_bound(
    job: BackendInput,
    eps: float = DEFAULT_EPS,
    restricted_every: int = 10,
    max_polish: int = 8,
    branching: str = "violation",
    formulation: str = "policy",
) -> BackendResult:
    """Best-first B&B on the GGP box (bisect one side, prune by bound and by infeasibility).

    The budget's phases here: ``"ggp"`` (before building the formulation: cvxpy's import and the model's
    build), ``"occupation_bounds"`` and ``"bnb"`` (checked between nodes, so the run may exceed the budget by
    one node's conic solve; the first one includes cvxpy's compilation of the problem).

    :param job: the instance (known feasible), start pair, bounds (``root_lb`` on the true problem), limits
        (``max_nodes``: relaxed problems solved), budget and polish callback.
    :param eps: variable floor (``pi``/``delta``, ``u >= eps``).
    :param restricted_every: solve the restricted (tangent) problem every this many nodes (0: never).
    :param max_polish: cap on polishing calls.
    :param branching: ``"violation"`` (default: the coordinate whose secant the relaxed point exploits
        most, i.e. the largest ``A z + B - exp(z)``, split at the relaxed value in ``X`` unless that lies within
        :data:`SPLIT_MARGIN` of an end), ``"x"`` (longest
        side measured in ``X = exp(Z)``, split at its ``X``-midpoint), or ``"z"`` (the paper's letter:
        longest side of the ``Z`` box, bisected in ``Z``).
    :param formulation: ``"policy"`` (default: ``X = (pi, u, d)``) or ``"delta"`` (``X = (delta, u, d)``,
        the paper's decision vector).
    """
    branching = _check_ggp_options(branching, formulation)
    inst, incumbent, root_lb, budget = job.instance, job.start, job.root_lb, job.budget
    predicted = compile_memory_gb(inst)
    refused = predicted > MAX_COMPILE_GB  # refused up front: an OOM kill would lose the start pair too
    if refused or budget.expired("ggp"):
        stopped = (
            f"GGP refused: cvxpy's compilation predicted at {predicted:.1f} GB > MAX_COMPILE_GB = {MAX_COMPILE_GB:g}"
            if refused
            else "time limit reached before building the GGP formulation"
        )
        return BackendResult.unstarted(job, {"stopped": stopped}, eps)
    form = _formulation(inst, formulation, eps, *occupation_bounds(inst, budget))
    info: dict[str, Any] = {
        "restricted_solved": 0,
        "restricted_feasible": 0,
        "restricted_improved": 0,
        "eps_cost_shift": form.model.rho_cost,
        "certificate": "ggp",
        "formulation": formulation,
        "branching": branching,
    }
    model = GGPNodeModel(inst, form, branching, restricted_every, info)
    desc = f"ggp {inst.norm}" if job.progress else None
    out = best_first(
        model, form.box0, incumbent, root_lb, job.abs_gap, job.rel_gap, job.max_nodes, budget, job.polish, max_polish, desc, job.on_progress
    )
    best, glb = out.best, out.lower_bound
    if not form.certifiable:
        # the eps argument needs d_min >= eps; certify the final bound with the exact method instead
        from .mccormick import branch_and_bound

        exact = branch_and_bound(replace(job, start=best, progress=False, polish=None, options={}))
        glb = exact.lower_bound
        if exact.best is not None and (best is None or exact.best.cost < best.cost):
            best = exact.best
        info["certificate"] = "mccormick (d_min < eps)"
    ub = best.cost if best is not None else np.inf
    glb = min(glb, ub)
    return BackendResult(
        best=best,
        lower_bound=float(glb),
        nodes=out.nodes,
        history_lb=out.history_lb[:-1] + [float(glb)],
        history_ub=out.history_ub[:-1] + [float(ub)],
        closed=ub - glb <= gap_tolerance(ub, job.abs_gap, job.rel_gap),
        eps=eps,
        info=info,
    )
