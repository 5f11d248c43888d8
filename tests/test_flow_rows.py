"""The flow rows of the next_state McCormick LP and the fixed-outage heuristic (issue 11).

The flow rows (``sddc_gym.codesign.mccormick_lp._flow_rows``) must hold with equality at every policy pair, so
that the relaxation contains the feasible set; the root bound they give must stay below the optimum (SCIP's,
an independent solver) and be tighter than without them where docs/oracle.md says so. The heuristic's LP
(``candidate_from_outage``) must return certified pairs and, at the optimum's own outage, the optimum.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from test_mccormick_sparse import _sparse_random

from sddc_gym.codesign import _highs, random_instance, solve
from sddc_gym.codesign import mccormick as mc
from sddc_gym.codesign.budget import Budget
from sddc_gym.codesign.candidates import candidate_from_outage, cheapest_power, improve_by_outage
from sddc_gym.codesign.mccormick import McCormickModel
from sddc_gym.codesign.mccormick_lp import build_relaxation, use_flow_rows
from sddc_gym.factory import rung_instance

CASES = [
    ("rung8", lambda: rung_instance(8)),
    ("rung16", lambda: rung_instance(16)),
    ("random_sparse0", lambda: _sparse_random(0)),
    ("random_dense4", lambda: random_instance(4, 3, 3, 1, tightness=0.5, norm="next_state")),
]


def _point(inst, rel, pi, u):
    """The LP vector of the exact pair ``(pi, u)``: every variable at its defining value."""
    n, m = inst.n_states, inst.n_actions
    d = inst.occupation(pi)
    t = (u * inst.theta).sum(axis=1)
    x = np.full(rel.c.size, np.nan)
    x[rel.pi_index], x[rel.t_index], x[rel.d_index] = pi.reshape(-1), t, d
    x[rel.delta_index] = (d[:, None] * pi).reshape(-1)
    x[rel.delta_index[-1] + 1 : rel.delta_index[-1] + 1 + n * inst.n_levels] = (d[:, None] * u).reshape(-1)  # y
    if rel.q_index is not None and rel.q_map is not None:
        x[rel.q_index] = rel.q_map @ t
    assert rel.f_index is not None and rel.f_pairs is not None
    src, dst = rel.f_pairs
    x[rel.f_index] = np.einsum("a,as->s", np.ones(m), (inst.P[:, src, dst] * (d[src, None] * pi[src]).T))
    x[rel.d_index[-1] + 1 + n * m + n * inst.n_levels : rel.d_index[-1] + 1 + n * m + n * inst.n_levels + n] = d * t  # z
    # products in order: each kp is kx * ky (z, delta, w, X), filled until nothing is left undefined
    for _ in range(3):
        x[rel.kp] = x[rel.kx] * x[rel.ky]
    assert not np.any(np.isnan(x))
    return x, d, t


@pytest.mark.parametrize("name,make", CASES)
def test_flow_rows_hold_at_every_policy_pair_and_the_root_box_contains_it(name, make):
    inst = make()
    rel = build_relaxation(inst, flow_rows=True)
    assert rel.flow
    rng = np.random.default_rng(7)
    model = McCormickModel(inst, rel)
    root = model.root()
    assert root is not None
    for _ in range(5):
        pi = rng.dirichlet(np.ones(inst.n_actions), size=inst.n_states)
        u = rng.dirichlet(np.ones(inst.n_levels), size=inst.n_states)
        x, d, t = _point(inst, rel, pi, u)
        np.testing.assert_allclose(rel.A_eq @ x, rel.b_eq, rtol=0, atol=1e-12)
        rows = np.einsum("sa,ast,t->s", pi, inst.P, t)  # the certificate rows, computed independently
        flow_rows = rel.A_ub[:, rel.d_index].getnnz(axis=1) > 0  # the occupation-form rows carry -threshold d[s]
        assert flow_rows.sum() == inst.n_states
        np.testing.assert_allclose(rel.A_ub[flow_rows] @ x, d * rows - inst.threshold * d + rel.b_ub[flow_rows], rtol=0, atol=1e-12)
        assert np.all(root.lo <= x + 1e-9) and np.all(x <= root.hi + 1e-9), "the root box cuts off a policy pair"


def _root(inst, flow_rows):
    rel = build_relaxation(inst, flow_rows=flow_rows)
    model = McCormickModel(inst, rel)
    out = model.bound(model.root(), Budget(60))
    assert out is not None
    return out[0]


# rung 8 (8 s under load) in `make test-all`; the sparse and dense random instances check the same in `make test`
@pytest.mark.parametrize(
    "name,make", [pytest.param(*c, marks=pytest.mark.slow) if c[0] == "rung8" else c for c in CASES if c[0] != "rung16"]
)
def test_flow_root_bound_is_below_scip_optimum_and_no_weaker(name, make):
    inst = make()
    # 1e-5, not 1e-6: SCIP's pair meets its rows within its feasibility tolerance, and the repaired pair can sit
    # 2e-6 above SCIP's own dual bound (random_dense4: 1.0312503 against 1.0312485), a certified gap above 1e-6
    scip = solve(inst, method="scip", rel_gap=1e-5, time_limit=60)
    assert scip.status == "optimal"
    tol = 1e-7 * max(1.0, abs(scip.cost))
    with_flow, without = _root(inst, True), _root(inst, False)
    assert without - tol <= with_flow <= scip.cost + tol


def _flow_and_policy_form_agree(inst, time_limit: float) -> None:
    """Both forms solve to the same optimum, above the flow root bound; the flow rows need fewer nodes."""
    with_flow = _root(inst, True)
    a = solve(inst, method="mccormick", rel_gap=1e-5, flow_rows=True, time_limit=time_limit)
    b = solve(inst, method="mccormick", rel_gap=1e-5, flow_rows=False, time_limit=time_limit)
    assert a.status == b.status == "optimal"
    assert abs(a.cost - b.cost) <= 1e-5 * a.cost
    assert with_flow <= a.cost + 1e-9 and a.nodes < b.nodes


def test_flow_rows_tighten_the_rung16_root():
    # docs/oracle.md: root bound 1.00557 (policy form) -> 1.02592 with the flow rows
    inst = rung_instance(16)
    assert _root(inst, True) - _root(inst, False) > 0.015


@pytest.mark.slow  # 3.6 CPU-s; fast counterpart: rung 4 below
def test_flow_rows_agree_with_the_policy_form_optimum_on_rung8():
    # measured: 3 nodes with the flow rows, 415 without
    _flow_and_policy_form_agree(rung_instance(8), time_limit=100)


def test_flow_rows_agree_with_the_policy_form_optimum_on_rung4():
    # the fast counterpart of the rung-8 and rung-16 tests (measured: 1 node with the flow rows, 59 without; 0.6 CPU-s)
    _flow_and_policy_form_agree(rung_instance(4), time_limit=100)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_flow_rows_agree_with_the_policy_form_optimum_on_rung16():
    # docs/oracle.md: optimum 1.029208; the policy form needs minutes here
    _flow_and_policy_form_agree(rung_instance(16), time_limit=400)


def test_default_flow_rule():
    assert all(use_flow_rows(rung_instance(n)) for n in (4, 8, 16, 32, 64))  # supports of density 1/2 .. 1/8
    assert not use_flow_rows(rung_instance(2))  # two states: every pair is in the support
    assert not use_flow_rows(random_instance(6, 3, 3, 0, tightness=0.5, norm="next_state"))  # dense, full products
    assert use_flow_rows(random_instance(15, 3, 3, 0, tightness=0.5, norm="next_state"))  # dense, compact regime
    assert not use_flow_rows(random_instance(4, 3, 3, 0, tightness=0.5, norm="aggregated"))
    assert not build_relaxation(random_instance(4, 3, 3, 0, tightness=0.5, norm="aggregated"), flow_rows=True).flow


def test_cheapest_power_matches_a_linear_program_per_state():
    inst = random_instance(6, 3, 4, 3, tightness=0.5, norm="next_state")
    theta, cp = inst.theta, inst.channel.power_cost
    rng = np.random.default_rng(0)
    for _ in range(5):
        t = rng.uniform(theta.min(axis=1), theta.max(axis=1))
        u, cost = cheapest_power(inst, t)
        np.testing.assert_allclose(u.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(u >= -1e-15) and np.all((u * theta).sum(axis=1) <= t + 1e-12)
        for s in range(inst.n_states):
            lp = linprog(
                cp, A_ub=theta[s][None], b_ub=[t[s]], A_eq=np.ones((1, theta.shape[1])), b_eq=[1.0], bounds=[(0, 1)] * theta.shape[1]
            )
            assert lp.status == 0 and abs(lp.fun - cost[s]) <= 1e-9
    u, cost = cheapest_power(inst, theta.min(axis=1) - 1.0)  # below the least outage: clipped to maximum power
    np.testing.assert_allclose(cost, cp[np.argmin(theta, axis=1)])


# rung 16 to rel_gap 1e-6 takes minutes (it ran into the old 600 s default under load): slow, with its own
# limits; rung 8 and the sparse random case check the same property in `make test`
SLOW_RUNG16 = [pytest.mark.slow, pytest.mark.timeout(600)]


@pytest.mark.parametrize("name,make", [pytest.param(*c, marks=SLOW_RUNG16) if c[0] == "rung16" else c for c in CASES[:3]])
def test_the_outage_lp_is_certified_and_recovers_the_optimum_at_its_outage(name, make):
    inst = make()
    # bounded: every assertion below holds at a limit too (a valid lower bound, the LP at the incumbent's outage)
    best = solve(inst, rel_gap=1e-6, time_limit=300)
    cand = candidate_from_outage(inst, (best.power_policy * inst.theta).sum(axis=1))
    assert cand is not None and inst.kappa(cand.pi, cand.u) <= inst.threshold
    assert best.lower_bound - 1e-9 <= cand.cost <= best.cost + 1e-7 * best.cost
    worst = candidate_from_outage(inst, inst.theta.min(axis=1))  # maximum power: feasible whenever the instance is
    assert worst is not None and inst.kappa(worst.pi, worst.u) <= inst.threshold
    better = improve_by_outage(inst, worst, Budget.unlimited())
    assert better.cost <= worst.cost and inst.kappa(better.pi, better.u) <= inst.threshold


def test_outage_lp_reports_infeasible_outages():
    inst = rung_instance(16)
    assert candidate_from_outage(inst, inst.theta.max(axis=1)) is None  # the cheapest power certifies no policy


def test_cold_interior_point_root_matches_the_simplex(monkeypatch):
    inst = rung_instance(8)
    simplex = _root(inst, True)
    monkeypatch.setattr(_highs, "COLD_IPM_MIN_SIZE", 0)
    rel = build_relaxation(inst, flow_rows=True)
    model = McCormickModel(inst, rel)
    root = model.root()
    out = model.bound(root, Budget(60))
    assert out is not None and abs(out[0] - simplex) <= 1e-9
    kids = model.branch(root, out[1], np.inf)
    assert kids and all(k.basis is not None for k in kids)  # crossover left a basis for the warm starts


@pytest.mark.parametrize("options", [{"flow_rows": "yes"}, {"obbt": None}, {"products": "sparse"}])
def test_bad_mccormick_options_are_refused_with_the_field(options):
    key = next(iter(options))
    with pytest.raises(ValueError, match=key):
        solve(rung_instance(4), method="mccormick", **options)


def _child_bound(model, lo, hi, v, bp, basis):
    out = []
    for side in (0, 1):
        clo, chi = lo.copy(), hi.copy()
        (chi if side == 0 else clo)[v] = bp
        if not mc._propagate(model.rel, clo, chi):
            out.append(np.inf)
            continue
        res = model.bound(mc._Box(clo, chi, basis), Budget(60))
        out.append(np.inf if res is None else res[0])
    return min(out)


def test_strong_branching_beats_or_matches_the_score_rule_on_its_own_measure():
    inst = rung_instance(8)
    model = McCormickModel(inst, build_relaxation(inst, flow_rows=True))
    root = model.root()
    lb, sol = model.bound(root, Budget(60))
    default = mc._choose_branch(model.rel, sol.x, root.lo, root.hi, sol.mc_dual)
    assert default is not None
    v, bp = model._strong_branch(root.lo.copy(), root.hi.copy(), sol, default)
    assert v in np.concatenate([model.rel.t_index, model.rel.d_index]) or (v, bp) == default
    strong = _child_bound(model, root.lo, root.hi, v, bp, sol.basis)
    assert strong >= _child_bound(model, root.lo, root.hi, *default, sol.basis) - 1e-12
    assert strong >= lb - 1e-12


def test_zero_duals_fall_back_to_the_violations_not_the_widest_variable():
    inst = rung_instance(8)
    model = McCormickModel(inst, build_relaxation(inst, flow_rows=True))
    root = model.root()
    _, sol = model.bound(root, Budget(60))
    rel = model.rel
    x = sol.x.copy()
    viol = np.abs(x[rel.kp] - x[rel.kx] * x[rel.ky])
    assert viol.max() > 1e-6  # the root LP point violates some envelope
    v, _ = mc._choose_branch(rel, x, root.lo, root.hi, np.zeros_like(sol.mc_dual))
    assert v == mc._choose_branch(rel, x, root.lo, root.hi, None)[0]


def test_warm_started_occupation_bounds_match_the_cold_ones_and_contain_every_policy(monkeypatch):
    """The warm-started occupation LPs (used above ``WARM_MIN_STATES``) give the cold LPs' ranges to 1e-8, and the
    occupation of random policies, computed by the exact evaluation, lies inside them."""
    import sddc_gym.codesign.flow_bounds as fb

    inst = rung_instance(16)
    cold = fb.occupation_bounds(inst)
    monkeypatch.setattr(fb, "WARM_MIN_STATES", 0)
    warm = fb.occupation_bounds(inst)
    np.testing.assert_allclose(warm[0], cold[0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(warm[1], cold[1], rtol=0, atol=1e-8)
    rng = np.random.default_rng(5)
    for _ in range(20):
        d = inst.occupation(rng.dirichlet(np.full(inst.n_actions, 0.3), size=inst.n_states))
        assert np.all(warm[0] <= d) and np.all(d <= warm[1])
