"""Bounds shared by the oracle's branch-and-bound methods, taken from the flow polytope."""

from __future__ import annotations

import highspy
import numpy as np

from ..model import CodesignInstance
from ._highs import LPResult, colwise, new_highs, set_time_limit, solve_dense
from .budget import Budget
from .exact import flow_matrix

__all__ = ["occupation_bounds"]


def occupation_bounds(inst: CodesignInstance, budget: Budget | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Range of each occupation ``d[s]`` over the flow polytope (2N small LPs), valid even when cut short.

    Every ``d[s]`` lies in ``[(1-alpha) D0[s], 1]`` (the flow equation with ``P >= 0``, and ``sum d = 1``);
    the LPs only tighten that box, so when the budget is spent (phase ``"occupation_bounds"``, checked
    before each LP, each LP getting the remaining time) the remaining states keep the trivial bounds.

    :param inst: the instance.
    :param budget: the solve's budget (``None``: unlimited).
    """
    budget = Budget.unlimited() if budget is None else budget
    n, m = inst.n_states, inst.n_actions
    A, b = flow_matrix(inst)
    lo, hi = b.copy(), np.ones(n)
    col_lo, col_hi = np.zeros(n * m), np.ones(n * m)
    if n > WARM_MIN_STATES:
        lp = _WarmFlowLP(A, b, col_lo, col_hi)
    else:
        h = new_highs()
        h.setOptionValue("primal_feasibility_tolerance", 1e-10)
        h.setOptionValue("dual_feasibility_tolerance", 1e-10)
        pattern = colwise(A)  # the 2N LPs share A: converted once
    for s in range(n):
        for sign in (1.0, -1.0):
            if budget.expired("occupation_bounds"):
                return np.clip(lo - 1e-9, 0.0, 1.0), np.clip(hi + 1e-9, 0.0, 1.0)
            c = np.zeros(n * m)
            c[s * m : (s + 1) * m] = sign
            if n > WARM_MIN_STATES:
                res = lp.solve(c, budget.remaining())
            else:
                res = solve_dense(h, c, A, b, b, col_lo, col_hi, budget.remaining(), pattern)
            if res.status != "optimal":  # cut short by the budget (or failed): keep the trivial bound
                continue
            # the safe (dual-recomputed) bound never cuts off a feasible point
            if sign > 0:
                lo[s] = max(lo[s], res.safe_bound)
            else:
                hi[s] = min(hi[s], -res.safe_bound)
    # widen by a hair so rounding in the LP never cuts off a feasible point
    return np.clip(lo - 1e-9, 0.0, 1.0), np.clip(hi + 1e-9, 0.0, 1.0)


#: Above this many states the 2N occupation LPs share one HiGHS model and warm-start each other by the primal
#: simplex (only the objective changes, so the last optimal basis stays primal feasible); up to it each LP is
#: solved cold as before, so the rungs up to 64 and the random instances keep their bounds bit for bit.
WARM_MIN_STATES = 64


class _WarmFlowLP:
    """The flow polytope ``A delta = b``, ``col_lo <= delta <= col_hi`` loaded once; each solve changes the objective only.

    :param A: the flow matrix ``(N, N M)``.
    :param b: its right-hand side.
    :param col_lo: column lower bounds.
    :param col_hi: column upper bounds.
    """

    def __init__(self, A: np.ndarray, b: np.ndarray, col_lo: np.ndarray, col_hi: np.ndarray) -> None:
        self.A, self.b, self.col_lo, self.col_hi = A, b, col_lo, col_hi
        self.h = h = new_highs()
        h.setOptionValue("primal_feasibility_tolerance", 1e-10)
        h.setOptionValue("dual_feasibility_tolerance", 1e-10)
        h.setOptionValue("simplex_strategy", 4)  # primal: the previous basis stays feasible when only c changes
        lp = highspy.HighsLp()
        m_rows, n_cols = A.shape
        lp.num_col_, lp.num_row_ = n_cols, m_rows
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = np.zeros(n_cols), col_lo, col_hi
        lp.row_lower_, lp.row_upper_ = b, b
        mat = lp.a_matrix_
        mat.format_ = highspy.MatrixFormat.kColwise
        mat.start_, mat.index_, mat.value_ = colwise(A)
        lp.a_matrix_ = mat
        h.passModel(lp)
        self.cols = np.arange(n_cols, dtype=np.int32)

    def solve(self, c: np.ndarray, time_limit: float) -> LPResult:
        """``min c.delta`` over the polytope, warm-started from the previous solve; the bound is safe (weak duality).

        :param c: the objective.
        :param time_limit: seconds for this solve.
        """
        h = self.h
        h.changeColsCost(self.cols.size, self.cols, c)
        set_time_limit(h, time_limit)
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return LPResult("error", None, np.nan, -np.inf)
        sol = h.getSolution()
        y = np.array(sol.row_dual)
        red = c - self.A.T @ y  # equality rows: every dual is admissible
        safe = float(y @ self.b + np.sum(np.minimum(red * self.col_lo, red * self.col_hi)))
        obj = float(h.getInfo().objective_function_value)
        return LPResult("optimal", np.array(sol.col_value), obj, min(safe, obj))
