"""``PatternLP``'s warm-start cap: a stalled warm start is abandoned for a cold solve with the same answer.

The reference is SciPy's ``linprog`` on the same LP, built from the dense matrix (independent of the pattern code).
"""

import numpy as np
import pytest
from scipy.optimize import linprog

from sddc_gym.codesign._highs import WARM_EDGE_WEIGHTS, PatternLP


def _lp(seed):
    rng = np.random.default_rng(seed)
    m, n = 12, 20
    A = np.where(rng.random((m, n)) < 0.4, rng.normal(size=(m, n)), 0.0)
    rows, cols = np.nonzero(A)
    x0 = rng.random(n)  # a feasible point, so the rows below hold somewhere in the box
    row_lo, row_hi = A @ x0 - rng.random(m), A @ x0 + rng.random(m)
    return A, rows, cols, rng.normal(size=n), row_lo, row_hi


def _reference(A, c, row_lo, row_hi, lo, hi):
    res = linprog(c, A_ub=np.vstack([A, -A]), b_ub=np.concatenate([row_hi, -row_lo]), bounds=list(zip(lo, hi)), method="highs")
    return res


def _counting(lp):
    calls = []
    run = lp._run

    def counted(basis, limit):
        calls.append(basis is None)
        return run(basis, limit)

    lp._run = counted
    return calls


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_capped_warm_start_falls_back_to_a_cold_solve_with_the_same_optimum(seed):
    A, rows, cols, c, row_lo, row_hi = _lp(seed)
    n = A.shape[1]
    capped, plain = PatternLP(*A.shape, rows, cols, warm_cap=0), PatternLP(*A.shape, rows, cols)
    values = A[rows, cols]
    lo, hi = np.zeros(n), np.ones(n)
    root = plain.solve(c, values, row_lo, row_hi, lo, hi)
    assert root.status == "optimal" and root.basis is not None
    # a child: the root's most fractional column split, as a branching does
    j = int(np.argmin(np.abs(root.x - 0.5)))
    hi[j] = lo[j] + 0.5 * (root.x[j] - lo[j])
    calls = _counting(capped)
    got = capped.solve(c, values, row_lo, row_hi, lo, hi, root.basis)
    ref = _reference(A, c, row_lo, row_hi, lo, hi)
    assert ref.status == 0 and got.status == "optimal"
    assert calls == [False, True], "the warm start was not abandoned for a cold solve"
    assert float(c @ got.x) == pytest.approx(ref.fun, abs=1e-8)
    assert got.safe_bound <= ref.fun + 1e-8
    warm = plain.solve(c, values, row_lo, row_hi, lo, hi, root.basis)  # no cap: the same optimum
    assert float(c @ warm.x) == pytest.approx(ref.fun, abs=1e-8)


def _root(seed, warm_cap):
    """The LP of ``seed`` on the box [0, 1]^n, its pattern LP with ``warm_cap`` and the root's optimal solve."""
    A, rows, cols, c, row_lo, row_hi = _lp(seed)
    lp = PatternLP(*A.shape, rows, cols, warm_cap=warm_cap)
    box = np.zeros(A.shape[1]), np.ones(A.shape[1])
    root = lp.solve(c, A[rows, cols], row_lo, row_hi, *box)
    assert root.status == "optimal"
    return A, A[rows, cols], c, row_lo, row_hi, box, lp, root


def test_an_infeasible_child_is_still_reported_infeasible():
    A, values, c, row_lo, row_hi, box, capped, root = _root(3, warm_cap=0)
    # row 0 asked for more than it reaches on the box [0, 1]^n (the sum of its positive entries)
    lo0 = float(np.clip(A[0], 0.0, None).sum()) + 1.0
    row_lo2, row_hi2 = row_lo.copy(), row_hi.copy()
    row_lo2[0], row_hi2[0] = lo0, lo0 + 1.0
    assert _reference(A, c, row_lo2, row_hi2, *box).status == 2
    assert capped.solve(c, values, row_lo2, row_hi2, *box, root.basis).status == "infeasible"


def test_an_explicit_iteration_limit_below_the_cap_is_kept():
    _, values, c, row_lo, row_hi, box, lp, root = _root(4, warm_cap=1000)
    calls = _counting(lp)
    lp.solve(-c, values, row_lo, row_hi, *box, root.basis, iteration_limit=0)
    assert calls == [False]  # the caller's own work cap is not a stalled warm start: no cold re-solve


@pytest.mark.parametrize("seed", [0, 1, 2, 4])
def test_warm_starts_price_by_devex_and_keep_the_optimum(seed):
    """A warm start prices by Devex (``WARM_EDGE_WEIGHTS``), a cold solve by HiGHS's own choice; every child of the
    root, warm-started from it, has SciPy's optimum of the child LP."""
    A, values, c, row_lo, row_hi, (lo, hi), lp, root = _root(seed, warm_cap=None)
    assert lp.h.getOptionValue("simplex_dual_edge_weight_strategy")[1] == -1
    for j in range(A.shape[1]):
        for side in ("down", "up"):
            child_lo, child_hi = lo.copy(), hi.copy()
            mid = 0.5 * (lo[j] + hi[j])
            if side == "down":
                child_hi[j] = mid
            else:
                child_lo[j] = mid
            ref = _reference(A, c, row_lo, row_hi, child_lo, child_hi)
            got = lp.solve(c, values, row_lo, row_hi, child_lo, child_hi, root.basis)
            assert lp.h.getOptionValue("simplex_dual_edge_weight_strategy")[1] == WARM_EDGE_WEIGHTS == 1
            if ref.status == 2:
                assert got.status == "infeasible"
                continue
            assert ref.status == 0 and got.status == "optimal"
            assert float(c @ got.x) == pytest.approx(ref.fun, abs=1e-8)
            assert got.safe_bound <= ref.fun + 1e-8
