"""Bounds shared by the oracle's branch-and-bound methods, taken from the flow polytope."""

from __future__ import annotations

import numpy as np

from ..model import CodesignInstance
from ._highs import colwise, new_highs, solve_dense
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
    h = new_highs()
    h.setOptionValue("primal_feasibility_tolerance", 1e-10)
    h.setOptionValue("dual_feasibility_tolerance", 1e-10)
    col_lo, col_hi = np.zeros(n * m), np.ones(n * m)
    pattern = colwise(A)  # the 2N LPs share A: converted once (rung 256: 512 conversions of a 256 x 2048 matrix saved)
    for s in range(n):
        for sign in (1.0, -1.0):
            if budget.expired("occupation_bounds"):
                return np.clip(lo - 1e-9, 0.0, 1.0), np.clip(hi + 1e-9, 0.0, 1.0)
            c = np.zeros(n * m)
            c[s * m : (s + 1) * m] = sign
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
