"""The next_state McCormick LP with products only on the support of ``P`` (issue 11): exact rows, valid and
tight root bounds, the same optimum as SCIP."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sddc_gym.codesign import random_instance, solve
from sddc_gym.codesign.budget import Budget
from sddc_gym.codesign.exact import least_kappa, mdp_optimum
from sddc_gym.codesign.mccormick import McCormickModel
from sddc_gym.codesign.mccormick_lp import build_relaxation, product_support
from sddc_gym.factory import rung_instance


def _sparse_random(seed: int, n: int = 4):
    """A random next_state instance whose actions have different supports (some (s, s') lack some a)."""
    inst = random_instance(n, 3, 3, seed, tightness=0.5, norm="next_state")
    rng = np.random.default_rng(seed + 100)
    P = inst.P * (rng.uniform(size=inst.P.shape) < 0.45)
    P[:, np.arange(n), np.arange(n)] += 0.05  # keep every row stochastic
    P /= P.sum(axis=2, keepdims=True)
    inst = dataclasses.replace(inst, mdp=dataclasses.replace(inst.mdp, transitions=P))
    k_min = least_kappa(inst)[0]
    u_cheap = np.zeros((n, 3))
    u_cheap[:, int(np.argmin(inst.channel.power_cost))] = 1.0
    k_free = inst.kappa(mdp_optimum(inst)[0], u_cheap)
    return inst.with_T(inst.mati_of(k_min + 0.5 * (k_free - k_min)))


CASES = [("rung8", lambda: rung_instance(8)), ("random_sparse0", lambda: _sparse_random(0)), ("random_sparse2", lambda: _sparse_random(2))]


@pytest.mark.parametrize("name,make", CASES)
def test_sparse_rows_and_rlt_are_exact_at_product_points(name, make):
    inst = make()
    n, m = inst.n_states, inst.n_actions
    rel = build_relaxation(inst, products="full", flow_rows=False)
    support = product_support(inst, "full")
    assert support is not None and rel.kp.size - n * m - n == m * int(support.sum()) < n * m * n
    if name.startswith("random"):  # some supported pair lacks some action: the completion over a is exercised
        assert np.any((inst.P > 0).sum(axis=0)[support] < m)
    rng = np.random.default_rng(3)
    x = np.zeros(rel.c.size)
    pi = rng.dirichlet(np.ones(m), size=n)
    t = rng.uniform(rel.lo[rel.t_index], rel.hi[rel.t_index])
    x[rel.pi_index], x[rel.t_index] = pi.reshape(-1), t
    prod = rel.kp[-m * int(support.sum()) :]
    x[prod] = x[rel.kx[-prod.size :]] * x[rel.ky[-prod.size :]]
    # certificate rows: sum_a pi[s][a] sum_s' P[a][s][s'] t[s'], computed independently
    kappa_rows = np.einsum("sa,ast,t->s", pi, inst.P, t)
    np.testing.assert_allclose(rel.A_ub @ x, kappa_rows, rtol=0, atol=1e-12)
    # RLT rows (those touching a product): sum_a w[s][a][s'] - t[s'] = 0 at an exact product point
    rlt = rel.A_eq[:, prod].getnnz(axis=1) > 0
    assert rlt.sum() == support.sum()
    np.testing.assert_allclose(rel.A_eq[rlt] @ x, rel.b_eq[rlt], rtol=0, atol=1e-12)


def _root_bound(inst, products: str, flow_rows: bool = False) -> float:
    rel = build_relaxation(inst, products=products, flow_rows=flow_rows)
    model = McCormickModel(inst, rel)
    root = model.root()
    assert root is not None
    out = model.bound(root, Budget(60))
    assert out is not None
    return out[0]


# rung 8 (two solves to optimality, 10 s under load) in `make test-all`; the two sparse random instances check the same in `make test`
@pytest.mark.parametrize("name,make", [pytest.param(*c, marks=pytest.mark.slow) if c[0] == "rung8" else c for c in CASES])
def test_sparse_root_bound_is_valid_tight_and_the_optimum_matches_scip(name, make):
    inst = make()
    scip = solve(inst, method="scip", rel_gap=1e-5, time_limit=60)
    mc = solve(inst, method="mccormick", rel_gap=1e-4, time_limit=60)
    assert scip.status == "optimal" and mc.status == "optimal"
    sparse, dense, compact = (_root_bound(inst, p) for p in ("full", "dense", "compact"))
    tol = 1e-7 * max(1.0, abs(scip.cost))
    assert sparse <= scip.cost + tol and sparse <= mc.cost + tol
    assert sparse >= compact - tol  # the P-weighted sum of the w envelopes is the envelope of pi q
    assert abs(sparse - dense) <= tol  # absent products enter no row
    flow = _root_bound(inst, "auto", flow_rows=True)  # the flow rows only add valid rows (tests/test_flow_rows.py)
    assert compact - tol <= flow <= scip.cost + tol
    assert abs(mc.cost - scip.cost) <= 1e-4 * abs(scip.cost) + 1e-6
