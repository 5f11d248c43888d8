"""Thin, quiet wrapper around ``highspy`` for the many tiny LPs of the B&B.

``scipy.optimize.linprog`` spends most of its time validating options for LPs
this small; talking to HiGHS directly is several times faster. The lower bound
taken from a solve is *safe*: it is recomputed from the duals by weak duality
over the finite column box, so it does not rely on the solver's tolerances.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import highspy
import numpy as np

_BANNER_DONE = False
#: A cold solve (no basis) of an LP with at least this many rows plus columns runs HiGHS's interior point
#: method with crossover instead of the dual simplex: on factory rung 64's occupation-form root LP (5504
#: columns, 19072 rows) 1.3 s against 5.0 s, and crossover leaves the basis that warm-starts the children.
COLD_IPM_MIN_SIZE = 10_000
#: A node LP's warm start is abandoned after this many dual simplex iterations and the LP solved cold
#: (:class:`PatternLP` ``warm_cap``): on rung 64 the warm starts took a median 37 iterations (99th percentile
#: 1690), but one infeasible child took 11 458 (8.5-9.7 s of CPU), where a cold solve (presolve) proved it
#: infeasible in 0.4 s. A count, not a time, so the search does not depend on the load.
WARM_ITERATION_CAP = 2000
#: HiGHS's ``simplex_dual_edge_weight_strategy`` for a warm start: Devex (1). Its default (dual steepest edge)
#: computes the edge weights of a basis it is handed afresh, one BTRAN per row; on rung 64's node LP (7936 rows)
#: that was most of each warm solve: 12 iterations in 0.36 s with it, 14 iterations in 0.03 s with Devex (six node
#: LPs: 0.35-0.48 s against 0.03-0.12 s, the same bounds to 1e-12). Cold solves keep HiGHS's choice.
WARM_EDGE_WEIGHTS = 1
#: HiGHS's own default for ``simplex_iteration_limit`` (the largest ``int``).
_NO_LIMIT = 2**31 - 1
#: ``HighsBasisStatus`` by its integer value: a table lookup builds a basis from saved integers 40x faster than the
#: enum's constructor (11 k statuses: 0.5 ms against 21 ms), which a node sent to a worker or a checkpoint pays
BASIS_STATUS = tuple(sorted(highspy.HighsBasisStatus.__members__.values(), key=lambda v: v.value))


def new_highs() -> highspy.Highs:
    """A silent ``Highs`` object (the one-time C++ banner on stdout is swallowed)."""
    global _BANNER_DONE
    if not _BANNER_DONE:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        _BANNER_DONE = True
    else:
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("presolve", "off")  # these LPs are tiny: presolve costs more than it saves
    h.setOptionValue("primal_feasibility_tolerance", 1e-9)
    h.setOptionValue("dual_feasibility_tolerance", 1e-9)
    return h


def set_time_limit(h: highspy.Highs, seconds: float) -> None:
    """Limit ``h``'s next run to ``seconds`` (``inf``: none).

    :param h: a reused Highs object.
    :param seconds: the run's limit (at least 1 ms, so a spent budget still gets one quick try).
    """
    # HiGHS checks time_limit against the object's run time summed over all its runs, not this run's
    h.setOptionValue("time_limit", h.getRunTime() + float(max(seconds, 1e-3)) if np.isfinite(seconds) else np.inf)


@dataclass
class LPResult:
    """Outcome of :func:`solve_dense`.

    :param status: ``"optimal"``, ``"infeasible"`` or ``"error"``.
    :param x: primal solution (``None`` unless optimal).
    :param objective: solver objective value.
    :param safe_bound: a valid lower bound (weak duality over the box); ``-inf`` if unavailable.
    """

    status: str
    x: np.ndarray | None
    objective: float
    safe_bound: float


def colwise(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nonzeros of a dense ``A`` in HiGHS's column-wise format ``(start, index, value)``.

    :param A: dense matrix ``(m, n)``.
    """
    At = np.ascontiguousarray(A.T)  # column-wise order; indexing the transposed view directly is ~10x slower
    mask = At != 0.0
    cols, rows = np.nonzero(mask)
    return np.concatenate([[0], np.cumsum(mask.sum(axis=1))]).astype(np.int32), rows.astype(np.int32), At[mask]


def solve_dense(
    h: highspy.Highs,
    c: np.ndarray,
    A: np.ndarray,
    row_lo: np.ndarray,
    row_hi: np.ndarray,
    col_lo: np.ndarray,
    col_hi: np.ndarray,
    time_limit: float = np.inf,
    pattern: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> LPResult:
    """Solve ``min c.x  s.t.  row_lo <= A x <= row_hi,  col_lo <= x <= col_hi`` (finite column bounds).

    :param h: a Highs object from :func:`new_highs` (reused across calls).
    :param c: objective, shape ``(n,)``.
    :param A: dense constraint matrix ``(m, n)``.
    :param row_lo: row lower bounds (``-inf`` allowed).
    :param row_hi: row upper bounds (``+inf`` allowed).
    :param col_lo: finite column lower bounds.
    :param col_hi: finite column upper bounds.
    :param time_limit: seconds for this solve (status ``"error"`` with the trivial bound if it is hit).
    :param pattern: :func:`colwise` of ``A``, when many LPs share ``A`` (the conversion is then done once).
    """
    m, n = A.shape
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n, m
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = c, col_lo, col_hi
    lp.row_lower_, lp.row_upper_ = row_lo, row_hi
    mat = lp.a_matrix_
    mat.format_ = highspy.MatrixFormat.kColwise
    mat.start_, mat.index_, mat.value_ = colwise(A) if pattern is None else pattern
    lp.a_matrix_ = mat
    h.clearSolver()
    h.passModel(lp)
    set_time_limit(h, time_limit)
    h.run()
    st = h.getModelStatus()
    if st == highspy.HighsModelStatus.kInfeasible:
        return LPResult("infeasible", None, np.inf, np.inf)
    if st != highspy.HighsModelStatus.kOptimal:
        return LPResult("error", None, np.nan, float(np.sum(np.minimum(c * col_lo, c * col_hi))))
    sol = h.getSolution()
    x = np.array(sol.col_value)
    y = np.array(sol.row_dual)
    # a dual multiplier may only use the finite side of its row
    y = np.where((y > 0) & ~np.isfinite(row_lo), 0.0, y)
    y = np.where((y < 0) & ~np.isfinite(row_hi), 0.0, y)
    red = c - A.T @ y
    row_part = np.where(y > 0, y * np.where(np.isfinite(row_lo), row_lo, 0.0), y * np.where(np.isfinite(row_hi), row_hi, 0.0))
    safe = float(row_part.sum() + np.sum(np.minimum(red * col_lo, red * col_hi)))
    return LPResult("optimal", x, float(h.getInfo().objective_function_value), min(safe, float(h.getInfo().objective_function_value)))


@dataclass
class WarmResult:
    """Outcome of :meth:`PatternLP.solve`.

    :param status: ``"optimal"``, ``"infeasible"`` or ``"error"``.
    :param x: primal solution (``None`` unless optimal).
    :param safe_bound: a valid lower bound on ``c.x`` over the rows and the box (weak duality).
    :param reduced: reduced costs ``c - A^T y`` behind ``safe_bound`` (``None`` unless optimal).
    :param row_part: the rows' share ``y.b`` of ``safe_bound`` (so ``safe = row_part + sum min(red lo, red hi)``).
    :param basis: the optimal basis, to warm-start a child's solve.
    :param row_dual: the row duals behind ``safe_bound`` (``None`` unless optimal).
    :param iterations: simplex iterations the solve took (also when cut short).
    """

    status: str
    x: np.ndarray | None
    safe_bound: float
    reduced: np.ndarray | None = None
    row_part: float = 0.0
    basis: highspy.HighsBasis | None = None
    row_dual: np.ndarray | None = None
    iterations: int = 0


class PatternLP:
    """LPs ``min c.x, row_lo <= A x <= row_hi, col_lo <= x <= col_hi`` whose ``A`` keeps one sparsity pattern.

    The pattern (COO ``rows``, ``cols``) is fixed once and converted to column-wise order once; a solve
    only permutes the new values into place, passes the model to one reused ``Highs`` object and, given a
    parent's basis, warm-starts the dual simplex from it (branching changes bounds and a few
    coefficients, so the parent's basis is usually a few pivots from optimal).

    :param n_rows: number of rows.
    :param n_cols: number of columns.
    :param rows: COO row indices.
    :param cols: COO column indices.
    :param warm_cap: a warm start that takes more than this many simplex iterations is abandoned and the LP
        solved cold (``None``: never).
    """

    def __init__(self, n_rows: int, n_cols: int, rows: np.ndarray, cols: np.ndarray, warm_cap: int | None = None) -> None:
        self.m, self.n, self.warm_cap = n_rows, n_cols, warm_cap
        self.order = np.lexsort((rows, cols))
        self.index = rows[self.order].astype(np.int32)
        self.cols = cols[self.order]
        self.start = np.concatenate([[0], np.cumsum(np.bincount(self.cols, minlength=n_cols))]).astype(np.int32)
        self.h = new_highs()

    def _at_y(self, values: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``A^T y`` for column-ordered ``values``."""
        return np.bincount(self.cols, weights=values * y[self.index], minlength=self.n)

    def _run(self, basis: highspy.HighsBasis | None, iteration_limit: int | None) -> tuple[highspy.HighsModelStatus, int]:
        """Run the passed model from ``basis`` (``None``: cold); its status and simplex iterations."""
        h = self.h
        h.setOptionValue("simplex_iteration_limit", _NO_LIMIT if iteration_limit is None else max(int(iteration_limit), 0))
        cold = basis is None and self.m + self.n >= COLD_IPM_MIN_SIZE
        h.setOptionValue("simplex_dual_edge_weight_strategy", WARM_EDGE_WEIGHTS if basis is not None else -1)
        if basis is not None:
            h.setBasis(basis)
        elif cold:  # interior point with crossover: a basis for the children's warm starts, 4x faster cold
            h.setOptionValue("solver", "ipm")
            h.setOptionValue("presolve", "on")
            h.setOptionValue("run_crossover", "on")
        h.run()
        if cold:
            h.setOptionValue("solver", "choose")
            h.setOptionValue("presolve", "off")
        return h.getModelStatus(), int(h.getInfo().simplex_iteration_count)

    def solve(
        self,
        c: np.ndarray,
        values: np.ndarray,
        row_lo: np.ndarray,
        row_hi: np.ndarray,
        col_lo: np.ndarray,
        col_hi: np.ndarray,
        basis: highspy.HighsBasis | None = None,
        time_limit: float = np.inf,
        iteration_limit: int | None = None,
    ) -> WarmResult:
        """Solve with coefficient ``values`` (in the COO order of the pattern); the bound is safe.

        :param c: objective.
        :param values: coefficients, one per pattern entry.
        :param row_lo: row lower bounds (``-inf`` allowed).
        :param row_hi: row upper bounds (``+inf`` allowed).
        :param col_lo: finite column lower bounds.
        :param col_hi: finite column upper bounds.
        :param basis: a basis of an LP of the same shape to start from.
        :param time_limit: seconds for this solve (the bound stays valid if it is hit).
        :param iteration_limit: simplex iterations for this solve (``None``: no limit); a deterministic
            work cap, unlike ``time_limit`` (status ``"error"`` with the trivial bound if it is hit).
        """
        vals = values[self.order]
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = self.n, self.m
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = c, col_lo, col_hi
        lp.row_lower_, lp.row_upper_ = row_lo, row_hi
        mat = lp.a_matrix_
        mat.format_ = highspy.MatrixFormat.kColwise
        mat.start_, mat.index_, mat.value_ = self.start, self.index, vals
        lp.a_matrix_ = mat
        h = self.h
        h.clearSolver()
        h.passModel(lp)
        set_time_limit(h, time_limit)
        cap = self.warm_cap if basis is not None else None
        capped = cap is not None and (iteration_limit is None or iteration_limit > cap)
        st, iterations = self._run(basis, cap if capped else iteration_limit)
        if capped and st == highspy.HighsModelStatus.kIterationLimit:
            h.clearSolver()  # the warm start stalled: cold, from the same model
            st, more = self._run(None, None if iteration_limit is None else iteration_limit - iterations)
            iterations += more
        trivial = float(np.sum(np.minimum(c * col_lo, c * col_hi)))
        if st == highspy.HighsModelStatus.kInfeasible:
            return WarmResult("infeasible", None, np.inf, iterations=iterations)
        if st != highspy.HighsModelStatus.kOptimal:
            return WarmResult("error", None, trivial, iterations=iterations)
        sol = h.getSolution()
        x = np.array(sol.col_value)
        y = np.array(sol.row_dual)
        # a dual multiplier may only use the finite side of its row
        y = np.where((y > 0) & ~np.isfinite(row_lo), 0.0, y)
        y = np.where((y < 0) & ~np.isfinite(row_hi), 0.0, y)
        red = c - self._at_y(vals, y)
        row_part = float(
            np.sum(np.where(y > 0, y * np.where(np.isfinite(row_lo), row_lo, 0.0), y * np.where(np.isfinite(row_hi), row_hi, 0.0)))
        )
        safe = row_part + float(np.sum(np.minimum(red * col_lo, red * col_hi)))
        safe = min(safe, float(h.getInfo().objective_function_value))
        return WarmResult("optimal", x, max(safe, trivial), red, row_part, h.getBasis(), y, iterations)
