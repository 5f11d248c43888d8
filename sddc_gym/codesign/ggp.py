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

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .exact import Candidate, candidate_from_pi
from .ggp_model import GGPModel, GGPPolicyModel, _propagate_box, _propagate_policy_box, _secant, certificate_row_constraints
from .mccormick import BnBOutput, _d_bounds
from .problem import CodesignInstance

__all__ = [
    "BRANCHING",
    "DEFAULT_EPS",
    "GGPModel",
    "GGPOutput",
    "GGPPolicyModel",
    "certificate_row_constraints",
    "ggp_branch_and_bound",
]

DEFAULT_EPS = 1e-7
BRANCHING = ("x", "z", "violation")

Box = tuple[np.ndarray, ...]
SolveBox = Callable[..., tuple[float, np.ndarray | None, np.ndarray | None]]


@dataclass
class GGPOutput(BnBOutput):
    """:class:`BnBOutput` plus the floor and diagnostics."""

    eps: float = DEFAULT_EPS
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Formulation:
    """One GGP formulation ready for branching.

    :param model: the compiled node problem.
    :param solve_box: ``solve_box(box, restricted=False) -> (value, x, u)``.
    :param propagate: bound tightening of a box (``None`` if empty).
    :param box0: the (tightened) root box, pairs ``(lo, hi)`` in ``Z``.
    :param n_branch: how many leading ``(lo, hi)`` pairs of the box are branched on.
    :param certifiable: ``d_min >= eps`` (the eps-shift argument holds).
    """

    model: GGPModel | GGPPolicyModel
    solve_box: SolveBox
    propagate: Callable[[Box], Box | None]
    box0: Box
    n_branch: int
    certifiable: bool


def _formulation(inst: CodesignInstance, formulation: str, eps: float, d_lo: np.ndarray, d_hi: np.ndarray, branch_d: bool) -> _Formulation:
    """Build the node problem, the propagator and the root box of ``formulation``.

    :param inst: the instance.
    :param formulation: ``"policy"`` or ``"delta"``.
    :param eps: variable floor.
    :param d_lo: lower bounds of the state distribution.
    :param d_hi: upper bounds of the state distribution.
    :param branch_d: policy formulation: also branch on ``d``.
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
            return _propagate_policy_box(inst, eps, box)

        ld = np.log(np.maximum(d_lo, eps))
        box0: Box = (
            np.full((n, m), le),
            np.zeros((n, m)),
            np.full((n, lv), le),
            np.zeros((n, lv)),
            ld,
            np.maximum(np.log(np.maximum(d_hi, eps)), ld),
        )
        n_branch = 3 if branch_d else 2
    else:
        delta_model = GGPModel(inst, eps, d_lo, d_hi)
        model = delta_model

        def solve_box(box: Box, restricted: bool = False) -> tuple[float, np.ndarray | None, np.ndarray | None]:
            lo_d, hi_d, lo_u, hi_u = box
            return delta_model.solve(lo_d, hi_d, lo_u, hi_u, restricted=restricted)

        def propagate(box: Box) -> Box | None:
            return _propagate_box(inst, d_lo, d_hi, eps, box)

        box0 = (np.full((n, m), le), np.log(np.maximum(d_hi, eps))[:, None] * np.ones((1, m)), np.full((n, lv), le), np.zeros((n, lv)))
        n_branch = 2
    box0 = propagate(box0) or box0
    return _Formulation(model, solve_box, propagate, box0, n_branch, certifiable)


def _branch_choice(
    pairs: list[tuple[np.ndarray, np.ndarray]], sol: tuple[Any, Any], branching: str, n_branch: int, split_margin: float
) -> tuple[int, tuple[int, ...], float]:
    """Which coordinate to split, and where (``Z`` value); see :func:`ggp_branch_and_bound`.

    :param pairs: the branched ``(lo, hi)`` pairs of the node box.
    :param sol: the node's relaxed solution ``(x, u)`` (``x`` may be ``None``).
    :param branching: ``"violation"``, ``"x"`` or ``"z"``.
    :param n_branch: number of branched pairs.
    :param split_margin: ``"violation"``: minimal distance of a split from the ends (fraction of the side).
    :return: ``(pair index, entry index, split point in Z)``.
    """
    wx = [np.exp(h) - np.exp(lo) for lo, h in pairs]
    scores: list[np.ndarray]
    if branching == "z":
        scores = [h - lo for lo, h in pairs]
    elif branching == "violation" and sol[0] is not None:
        # secant excess at the relaxed point: how much the relaxation exploits each coordinate
        scores = []
        for k, (lo, h) in enumerate(pairs[:2]):
            A, B = _secant(lo, h)
            xv = np.clip(sol[k], np.exp(lo), np.exp(h))
            scores.append(np.where(h - lo > 1e-9, A * np.log(xv) + B - xv, 0.0))
        if n_branch == 3:
            scores.append(np.zeros_like(pairs[2][0]))
    else:
        scores = wx
    kb = int(np.argmax([s.max() for s in scores]))
    lo, hi = pairs[kb]
    idx = tuple(int(i) for i in np.unravel_index(np.argmax(scores[kb]), lo.shape))
    xl, xh = np.exp(lo[idx]), np.exp(hi[idx])
    if branching == "z":
        return kb, idx, 0.5 * (lo[idx] + hi[idx])
    xm = 0.5 * (xl + xh)
    if branching == "violation" and sol[0] is not None and kb < 2:
        xv = sol[kb][idx]
        xm = xv if xl + split_margin * (xh - xl) <= xv <= xh - split_margin * (xh - xl) else xm
    return kb, idx, np.log(xm)


class _GGPSearch:
    """State of one best-first GGP branch and bound: incumbent, open nodes, counters, history.

    :param inst: the instance.
    :param form: the formulation.
    :param incumbent: feasible starting point (or ``None``).
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap.
    :param polish_fn: local improvement of new incumbents.
    :param max_polish: cap on polishing calls.
    :param restricted_every: solve the restricted problem every this many nodes (0: never).
    :param info: diagnostics dict, updated in place.
    :param bar: tqdm bar or ``None``.
    """

    def __init__(
        self,
        inst: CodesignInstance,
        form: _Formulation,
        incumbent: Candidate | None,
        abs_gap: float,
        rel_gap: float,
        polish_fn: Callable[[Candidate], Candidate] | None,
        max_polish: int,
        restricted_every: int,
        info: dict[str, Any],
        bar: Any,
    ) -> None:
        self.inst, self.form = inst, form
        self.abs_gap, self.rel_gap = abs_gap, rel_gap
        self.polish_fn, self.max_polish, self.restricted_every = polish_fn, max_polish, restricted_every
        self.info, self.bar = info, bar
        self.shift = form.model.rho_cost  # LB on the loosened eps-problem minus this is a LB on the true problem
        self.best = incumbent
        self.ub = incumbent.cost if incumbent is not None else np.inf
        self.hist_lb: list[float] = []
        self.hist_ub: list[float] = []
        self.n_polish = 0
        self.seen: set[bytes] = set()
        self.tie = itertools.count()
        self.heap: list = []
        self.nodes = 0
        self.fathomed = np.inf

    def tol(self, u: float) -> float:
        """Stopping/pruning tolerance at upper bound ``u``.

        :param u: an upper bound.
        """
        return max(self.abs_gap, self.rel_gap * abs(u)) if np.isfinite(u) else 0.0

    def consider(self, x: np.ndarray | None) -> bool:
        """Renormalise and repair a (relaxed or restricted) solution; keep it if it improves the incumbent.

        :param x: the solution's first block (``pi`` or ``delta``), or ``None``.
        :return: whether the incumbent improved.
        """
        if x is None:
            return False
        pi = x / x.sum(axis=1, keepdims=True)
        key = np.round(pi, 6).tobytes()  # neighbouring nodes often return the same policy: repair it once
        if key in self.seen:
            return False
        self.seen.add(key)
        cand = candidate_from_pi(self.inst, pi)
        if cand is not None and cand.cost < self.ub - 1e-15:
            if self.polish_fn is not None and self.n_polish < self.max_polish:
                cand = self.polish_fn(cand)
                self.n_polish += 1
            self.best, self.ub = cand, cand.cost
            return True
        return False

    def evaluate(self, box: Box, parent_lb: float) -> tuple[float, tuple[Any, Any]] | None:
        """Solve the relaxed problem on ``box`` (and now and then the restricted one).

        :param box: the node box.
        :param parent_lb: the parent's bound (kept if the solve is inconclusive).
        :return: ``(bound, (x, u))``, or ``None`` if the node is infeasible.
        """
        val, x, uu = self.form.solve_box(box)
        self.nodes += 1
        if self.bar is not None:
            self.bar.update(1)
        if val == np.inf:
            return None
        lb = max(val - self.shift, parent_lb)
        self.consider(x)
        if self.restricted_every and self.nodes % self.restricted_every == 1:
            self.info["restricted_solved"] += 1
            rv, rx, _ = self.form.solve_box(box, restricted=True)
            if np.isfinite(rv):
                self.info["restricted_feasible"] += 1
                self.info["restricted_improved"] += int(self.consider(rx))
        return lb, (x, uu)

    def push_root(self, root_lb: float) -> None:
        """Evaluate the root box and open it.

        :param root_lb: a valid lower bound known before branching.
        """
        out0 = self.evaluate(self.form.box0, root_lb)
        if out0 is not None:
            heapq.heappush(self.heap, (out0[0], next(self.tie), self.form.box0, out0[1]))

    def expand(self, lb: float, box: Box, sol: tuple[Any, Any], branching: str, split_margin: float) -> None:
        """Split an open node in two, tighten and bound both children, open the promising ones.

        :param lb: the node's bound.
        :param box: the node box.
        :param sol: its relaxed solution.
        :param branching: branching rule.
        :param split_margin: see :func:`_branch_choice`.
        """
        n_branch = self.form.n_branch
        pairs = [(box[2 * k], box[2 * k + 1]) for k in range(n_branch)]
        if max((np.exp(h) - np.exp(lo)).max() for lo, h in pairs) < 1e-10:
            self.fathomed = min(self.fathomed, lb)
            return
        kb, idx, zmid = _branch_choice(pairs, sol, branching, n_branch, split_margin)
        lo, hi = pairs[kb]
        for side in (0, 1):
            nlo, nhi = lo.copy(), hi.copy()
            if side == 0:
                nhi[idx] = zmid
            else:
                nlo[idx] = zmid
            parts = list(box)
            parts[2 * kb], parts[2 * kb + 1] = nlo, nhi
            child = self.form.propagate(tuple(parts))
            if child is None:
                continue
            cout = self.evaluate(child, lb)
            if cout is None:
                continue
            clb = cout[0]
            if clb < self.ub - self.tol(self.ub):
                heapq.heappush(self.heap, (clb, next(self.tie), child, cout[1]))
            else:
                self.fathomed = min(self.fathomed, clb)

    def run(self, max_nodes: int, time_limit: float, t0: float, branching: str, split_margin: float) -> None:
        """Best-first loop until the gap closes or a budget runs out.

        :param max_nodes: cap on relaxed problems solved.
        :param time_limit: seconds since ``t0``.
        :param t0: start time (``time.perf_counter()``).
        :param branching: branching rule.
        :param split_margin: see :func:`_branch_choice`.
        """
        while self.heap:
            glb = min(self.heap[0][0], self.fathomed)
            self.hist_lb.append(float(glb))
            self.hist_ub.append(float(self.ub))
            if self.bar is not None:
                self.bar.set_postfix(LB=f"{glb:.6g}", UB=f"{self.ub:.6g}", refresh=False)
            if self.ub - glb <= self.tol(self.ub) or self.nodes >= max_nodes or time.perf_counter() - t0 > time_limit:
                break
            lb, _, box, sol = heapq.heappop(self.heap)
            if lb >= self.ub - self.tol(self.ub):
                self.fathomed = min(self.fathomed, lb)
                continue
            self.expand(lb, box, sol, branching, split_margin)

    def global_lb(self, root_lb: float) -> float:
        """The bound over all open and fathomed nodes (at least ``root_lb``).

        :param root_lb: a valid lower bound known before branching.
        """
        glb = min(self.heap[0][0] if self.heap else np.inf, self.fathomed, self.ub)
        return max(glb, root_lb)


def _check_ggp_options(branching: str, formulation: str) -> str:
    """Validate ``branching`` (``"longest"`` is the old name of ``"x"``) and ``formulation``.

    :param branching: branching rule.
    :param formulation: ``"policy"`` or ``"delta"``.
    :return: the canonical branching rule.
    """
    if branching == "longest":  # backwards-compatible name
        branching = "x"
    if branching not in BRANCHING:
        raise ValueError(f"branching: must be one of {BRANCHING}, got {branching!r}")
    if formulation not in ("policy", "delta"):
        raise ValueError(f"formulation: must be 'policy' or 'delta', got {formulation!r}")
    return branching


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
    restricted_every: int = 10,
    max_polish: int = 8,
    branching: str = "violation",
    formulation: str = "policy",
    branch_d: bool = False,
    split_margin: float = 0.1,
) -> GGPOutput:
    """Best-first B&B on the GGP box (bisect one side, prune by bound and by infeasibility).

    :param inst: the instance (known feasible).
    :param incumbent: feasible starting point.
    :param root_lb: a valid lower bound known before branching (on the true problem).
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap.
    :param max_nodes: cap on relaxed problems solved.
    :param time_limit: seconds.
    :param progress: tqdm bar.
    :param polish_fn: local improvement of new incumbents.
    :param eps: variable floor (``pi``/``delta``, ``u >= eps``).
    :param restricted_every: solve the restricted (tangent) problem every this many nodes (0: never).
    :param max_polish: cap on polishing calls.
    :param branching: ``"violation"`` (default: the coordinate whose secant the relaxed point exploits
        most, i.e. the largest ``A z + B - exp(z)``, split at the relaxed value in ``X``), ``"x"`` (longest
        side measured in ``X = exp(Z)``, split at its ``X``-midpoint), or ``"z"`` (the paper's letter:
        longest side of the ``Z`` box, bisected in ``Z``).
    :param formulation: ``"policy"`` (default: ``X = (pi, u, d)``) or ``"delta"`` (``X = (delta, u, d)``,
        the paper's decision vector).
    :param branch_d: policy formulation: also branch on ``d`` (else ``d`` is only tightened by FBBT).
    :param split_margin: ``"violation"``: split at the relaxed value if it lies at least this fraction of
        the side from both ends, else at the ``X``-midpoint (0.5: always the midpoint).
    """
    branching = _check_ggp_options(branching, formulation)
    t0 = time.perf_counter()
    d_lo, d_hi = _d_bounds(inst, deadline=t0 + time_limit)
    form = _formulation(inst, formulation, eps, d_lo, d_hi, branch_d)
    info: dict[str, Any] = {
        "restricted_solved": 0,
        "restricted_feasible": 0,
        "restricted_improved": 0,
        "eps_cost_shift": form.model.rho_cost,
        "certificate": "ggp",
        "formulation": formulation,
        "branching": branching,
    }
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_nodes, desc=f"ggp {inst.norm}", unit="node", leave=False)
    search = _GGPSearch(inst, form, incumbent, abs_gap, rel_gap, polish_fn, max_polish, restricted_every, info, bar)
    search.push_root(root_lb)
    search.run(max_nodes, time_limit, t0, branching, split_margin)
    if bar is not None:
        bar.close()
    glb = search.global_lb(root_lb)
    if not form.certifiable:
        # the eps argument needs d_min >= eps; certify the final bound with the exact method instead
        from .mccormick import branch_and_bound

        exact = branch_and_bound(inst, search.best, root_lb, abs_gap, rel_gap, max_nodes, max(time_limit - (time.perf_counter() - t0), 1.0))
        glb = exact.lower_bound
        if exact.best is not None and exact.best.cost < search.ub:
            search.best, search.ub = exact.best, exact.best.cost
        info["certificate"] = "mccormick (d_min < eps)"
    ub = search.ub
    glb = min(glb, ub)
    search.hist_lb.append(float(glb))
    search.hist_ub.append(float(ub))
    return GGPOutput(
        best=search.best,
        lower_bound=float(glb),
        nodes=search.nodes,
        history_lb=search.hist_lb,
        history_ub=search.hist_ub,
        closed=ub - glb <= search.tol(ub),
        eps=eps,
        info=info,
    )
