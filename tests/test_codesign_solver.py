"""Global optimality of the oracle against independent global methods.

* paper instance (2 states): dense enumeration over the 4 free parameters
  (Pr(stay|s1), Pr(stay|s2), Pr(pH|s1), Pr(pH|s2)) plus SLSQP polishing,
* random instances (3-5 states): SCIP (pyscipopt) on an independent nonconvex
  quadratic model,
* the methods of the package (mccormick, ggp, and scip through the default auto) against each other.
Every returned policy is re-evaluated here with an independent formula.
"""

import numpy as np
import pytest
from _scip_reference import occupation_qcqp, optimum
from scipy.optimize import minimize

from sddc_gym.channel import paper_channel
from sddc_gym.codesign import CodesignInstance, paper_instance, random_instance, solve
from sddc_gym.forklift import FiniteMDP

REL = 1e-4


def indep_eval(inst, pi, u):
    """J and kappa from scratch (no package helpers)."""
    P, th = np.asarray(inst.P), np.asarray(inst.theta)
    n = th.shape[0]
    P_pi = sum(pi[:, a : a + 1] * P[a] for a in range(P.shape[0]))
    d = (1 - inst.alpha) * np.linalg.inv(np.eye(n) - inst.alpha * P_pi.T) @ inst.mdp.initial
    J = float(d @ ((pi * inst.mdp.cost).sum(1) + inst.weight * u @ inst.channel.power_cost))
    if inst.norm == "aggregated":
        k = max(sum(P_pi[s, sp] * (u[s] @ th[s]) for s in range(n)) for sp in range(n))
    else:
        k = max(u[sp, lp] * sum(P_pi[s, sp] * th[s].sum() for s in range(n)) for sp in range(n) for lp in range(th.shape[1]))
    return J, float(k)


def check_result(inst, res):
    assert res.status == "optimal"
    J, k = indep_eval(inst, res.forklift_policy, res.power_policy)
    assert k <= res.xi + 1e-9
    assert pytest.approx(res.cost, abs=1e-9) == J
    assert res.kappa == pytest.approx(k, abs=1e-12)
    assert res.lower_bound <= res.cost + 1e-12
    assert res.cost - res.lower_bound <= max(1e-6, REL * abs(res.cost)) + 1e-12


def enumerate_paper(inst, n_grid=31):
    """Global optimum of the 2-state instance by dense grid + SLSQP polish of the best grid points."""
    g = np.linspace(0.0, 1.0, n_grid)
    p1, p2, h1, h2 = (x.ravel() for x in np.meshgrid(g, g, g, g, indexing="ij"))
    al, D0, c, cp = inst.alpha, inst.mdp.initial, inst.mdp.cost, inst.channel.power_cost
    th, lam = inst.theta, inst.weight

    def fk(p1, p2, h1, h2):
        # P_pi = [[p1, 1-p1], [1-p2, p2]] (stay keeps, go switches); d solves (I - al P^T) d = (1-al) D0
        a11, a12, a21, a22 = 1 - al * p1, -al * (1 - p2), -al * (1 - p1), 1 - al * p2
        det = a11 * a22 - a12 * a21
        b1, b2 = (1 - al) * D0[0], (1 - al) * D0[1]
        d1, d2 = (b1 * a22 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det
        r1 = p1 * c[0, 0] + (1 - p1) * c[0, 1] + lam * ((1 - h1) * cp[0] + h1 * cp[1])
        r2 = p2 * c[1, 0] + (1 - p2) * c[1, 1] + lam * ((1 - h2) * cp[0] + h2 * cp[1])
        J = d1 * r1 + d2 * r2
        if inst.norm == "aggregated":
            t1, t2 = (1 - h1) * th[0, 0] + h1 * th[0, 1], (1 - h2) * th[1, 0] + h2 * th[1, 1]
            k = np.maximum(p1 * t1 + (1 - p2) * t2, (1 - p1) * t1 + p2 * t2)
        else:
            S1, S2 = th[0].sum(), th[1].sum()
            q1, q2 = p1 * S1 + (1 - p2) * S2, (1 - p1) * S1 + p2 * S2
            k = np.maximum.reduce([(1 - h1) * q1, h1 * q1, (1 - h2) * q2, h2 * q2])
        return J, k

    J, k = fk(p1, p2, h1, h2)
    xi = inst.xi
    feas = k <= xi
    if not feas.any():
        return None
    idx = np.flatnonzero(feas)[np.argsort(J[feas])[:25]]
    best = float(J[idx[0]])
    cons = [{"type": "ineq", "fun": lambda x: xi - fk(*x)[1]}]
    for i in idx:
        x0 = np.array([p1[i], p2[i], h1[i], h2[i]])
        r = minimize(
            lambda x: fk(*x)[0], x0, method="SLSQP", bounds=[(0, 1)] * 4, constraints=cons, options={"ftol": 1e-13, "maxiter": 300}
        )
        x = np.clip(r.x, 0, 1)
        Jx, kx = fk(*x)
        if kx <= xi + 1e-10:
            best = min(best, float(Jx))
    return best


@pytest.mark.parametrize(
    "norm,T,kind",
    [
        ("aggregated", 0.01, "slack"),
        ("aggregated", 0.03, "binding"),
        # the four slowest (minutes under load); aggregated 0.03 and paper 0.005 check the same in `make test`
        pytest.param("aggregated", 0.05, "binding", marks=pytest.mark.slow),
        pytest.param("aggregated", 0.08, "binding", marks=pytest.mark.slow),
        ("paper", 0.005, "binding"),
        pytest.param("paper", 0.02, "binding", marks=pytest.mark.slow),
        pytest.param("paper", 0.05, "binding", marks=pytest.mark.slow),
    ],
)
def test_paper_instance_against_enumeration(norm, T, kind):
    inst = paper_instance(T=T, norm=norm, profile="paper")
    res = solve(inst)
    check_result(inst, res)
    ref = enumerate_paper(inst)
    assert res.lower_bound <= ref * (1 + 1e-9)
    assert res.cost == pytest.approx(ref, rel=REL)
    if kind == "slack":
        # unconstrained MDP optimum (go everywhere, 0.75) with the cheapest power (0.5) comes back
        assert res.cost == pytest.approx(0.75 + 0.5, abs=1e-12)
        np.testing.assert_allclose(res.power_policy, [[1, 0], [1, 0]])
        assert res.kappa < res.xi
    else:
        assert res.kappa == pytest.approx(res.xi, abs=1e-7)


@pytest.mark.parametrize("norm,T", [("aggregated", 0.1), ("aggregated", 0.2), ("paper", 0.08)])
def test_infeasible(norm, T):
    inst = paper_instance(T=T, norm=norm, profile="paper")
    res = solve(inst)
    assert res.status == "infeasible" and res.forklift_policy is None and res.cost is None
    # independent: least kappa by grid over the forklift (max power / uniform power), see test_codesign_problem
    g = np.linspace(0, 1, 401)
    a, b = np.meshgrid(g, g, indexing="ij")
    w, div = (np.array([0.1, 0.4]), 1.0) if norm == "aggregated" else (np.array([0.5, 1.3]), 2.0)
    kmin = np.min(np.maximum(a * w[0] + (1 - b) * w[1], (1 - a) * w[0] + b * w[1])) / div
    assert res.least_kappa == pytest.approx(kmin, abs=1e-9)
    assert res.least_kappa > res.xi
    Tmax = np.log((5 + 5) / (5 + 5 * kmin)) / 5
    assert res.largest_feasible_T == pytest.approx(Tmax, abs=1e-9)
    assert enumerate_paper(inst, n_grid=11) is None
    # just below the largest feasible T the problem is feasible again
    assert solve(inst.with_T(0.999 * Tmax)).status == "optimal"


def scip_reference(inst):
    """Independent nonconvex QCQP solved by SCIP to 1e-6 relative gap.

    Occupation measures ``delta``, ``y`` on the flow polytope (linear cost), policies ``pi``, ``u``
    linked by the quadratic equalities ``delta = d pi``, ``y = d u``; certificate rows quadratic in (pi, u).
    """
    from pyscipopt import quicksum

    P, th = inst.P, inst.theta
    M, N, _ = P.shape
    L = th.shape[1]
    m, pi, u, _ = occupation_qcqp(inst, 1e-6, 120)
    for sp in range(N):
        if inst.norm == "aggregated":
            m.addCons(
                quicksum(P[a, s, sp] * th[s, l] * pi[s, a] * u[s, l] for s in range(N) for a in range(M) for l in range(L)) <= inst.xi
            )
        else:
            for lp in range(L):
                m.addCons(u[sp, lp] * quicksum(P[a, s, sp] * th[s].sum() * pi[s, a] for s in range(N) for a in range(M)) <= inst.xi)
    return optimum(m)


@pytest.mark.parametrize(
    "n,m,L,seed,norm",
    [
        (3, 2, 2, 1, "aggregated"),
        (3, 3, 3, 3, "aggregated"),
        (4, 2, 3, 4, "aggregated"),
        pytest.param(5, 3, 2, 5, "aggregated", marks=pytest.mark.slow),  # 7 s for both methods: `make test-all`
        (3, 2, 3, 7, "paper"),
        (4, 3, 2, 8, "paper"),
        (5, 2, 2, 9, "paper"),
    ],
)
@pytest.mark.parametrize("method", ["auto", "scip"])  # the SCIP backend against the independent SCIP model too
def test_random_against_scip(n, m, L, seed, norm, method):
    inst = random_instance(n, m, L, seed, norm=norm)
    res = solve(inst, method=method)
    check_result(inst, res)
    primal, dual = scip_reference(inst)
    assert res.lower_bound <= primal * (1 + 1e-6)
    assert res.cost >= dual * (1 - 1e-6)
    assert res.cost == pytest.approx(primal, rel=REL)


def test_slack_random_instance():
    from dataclasses import replace

    from sddc_gym.channel import SDDCChannel

    inst = random_instance(4, 3, 3, 11)
    # small outage (column sums of P are <= 4, so kappa <= 0.8 < xi ~ 1): the constraint is slack
    ch = SDDCChannel(outage=0.2 * inst.theta, power_cost=inst.channel.power_cost)
    loose = replace(inst, channel=ch, T=1e-6)
    res = solve(loose)
    check_result(loose, res)
    from sddc_gym.codesign import mdp_optimum

    assert res.cost == pytest.approx(mdp_optimum(loose)[1] + loose.channel.power_cost.min(), abs=1e-9)


def one_action_instance(norm="aggregated"):
    mdp = FiniteMDP(transitions=[[[0.7, 0.3], [0.4, 0.6]]], cost=[[1.0], [0.5]], initial=[0.5, 0.5])
    return CodesignInstance(mdp=mdp, channel=paper_channel(), T=0.05 if norm == "aggregated" else 0.02, norm=norm)


def test_ggp_closes_gap_paper_norm():
    inst = one_action_instance("paper")
    g = solve(inst, method="ggp", time_limit=60)
    f = solve(inst, method="mccormick")
    check_result(inst, g)
    check_result(inst, f)
    assert g.cost == pytest.approx(f.cost, rel=REL)
    assert g.lower_bound <= f.cost and f.lower_bound <= g.cost


def test_ggp_closes_gap_and_agrees():
    inst = one_action_instance()
    g = solve(inst, method="ggp", time_limit=60)
    f = solve(inst, method="mccormick")
    check_result(inst, g)
    check_result(inst, f)
    assert g.eps > 0 and g.info["certificate"] == "ggp"
    assert g.cost == pytest.approx(f.cost, rel=REL)
    assert g.lower_bound <= f.cost and f.lower_bound <= g.cost
    # bound history is monotone
    assert np.all(np.diff(g.history["lower_bound"]) >= -1e-12)
    # independent: with one action only u matters; grid over Pr(pH|s1), Pr(pH|s2)
    gr = np.linspace(0, 1, 2001)
    h1, h2 = np.meshgrid(gr, gr, indexing="ij")
    d = np.linalg.solve(np.eye(2) - 0.8 * np.array([[0.7, 0.3], [0.4, 0.6]]).T, 0.2 * np.array([0.5, 0.5]))
    J = d[0] * (1.0 + 0.5 + 1.5 * h1) + d[1] * (0.5 + 0.5 + 1.5 * h2)
    t1, t2 = 0.4 - 0.3 * h1, 0.9 - 0.5 * h2
    k = np.maximum(0.7 * t1 + 0.4 * t2, 0.3 * t1 + 0.6 * t2)
    assert f.cost <= J[k <= inst.xi].min() + 1e-9
    assert f.cost == pytest.approx(J[k <= inst.xi].min(), rel=1e-3)


@pytest.mark.slow  # 76-91 s under load; the one-action GGP tests above check the closing in `make test`
@pytest.mark.timeout(600)
@pytest.mark.parametrize("norm,T", [("aggregated", 0.05), ("paper", 0.03)])
def test_ggp_closes_gap_on_paper_instance(norm, T):
    # the paper's method (policy-space GGP, secant/tangent, best-first B&B) closes rel. gap 1e-4 on the
    # 2-action paper instance (about 2-8 s idle) and agrees with the exact McCormick method. The limit is a
    # backstop below the test's timeout: 90 s was reached at load 9
    inst = paper_instance(T=T, norm=norm, profile="paper")
    g = solve(inst, method="ggp", time_limit=300)
    f = solve(inst)
    check_result(inst, g)
    assert g.info["certificate"] == "ggp" and g.info["formulation"] == "policy"
    assert g.cost == pytest.approx(f.cost, rel=REL)
    # the GGP bound is a bound on the true (un-floored) problem: below the exact method's optimum
    assert g.lower_bound <= f.cost + 1e-9
    assert f.lower_bound <= g.cost + 1e-12
    assert g.lower_bound > 1.25 + 1e-3  # it moved well above the trivial bound V_mdp + min c_p
    assert np.all(np.diff(g.history["lower_bound"]) >= -1e-12)
    # the restricted (tangent) problem yields feasible points
    assert g.info["restricted_feasible"] > 0


@pytest.mark.parametrize("opts", [{"formulation": "delta"}, {"branching": "z"}, {"branching": "x"}, {"eps": 1e-3}])
def test_ggp_options_are_valid(opts):
    # the other variants (the paper's decision vector delta; the paper's literal Z-space bisection;
    # X-space longest side) are slower, but within a short budget their bound stays below, and their
    # incumbent matches, the exact optimum. A coarse floor eps = 1e-3 stresses the clamp argument
    # (without the loosening the eps-restricted bound could exceed J*, whose policy has zeros)
    # the short budget is 5 nodes, not 1.5 s: the same search at any load (1.5 s gave 1-3 nodes at load 9)
    inst = paper_instance(T=0.05, profile="paper")
    g = solve(inst, method="ggp", max_nodes=5, **opts)
    f = solve(inst)
    J, k = indep_eval(inst, g.forklift_policy, g.power_policy)
    assert k <= g.xi + 1e-9 and pytest.approx(g.cost, abs=1e-9) == J
    assert g.lower_bound <= f.cost + 1e-12
    assert g.cost == pytest.approx(f.cost, rel=REL)
    assert g.status in ("optimal", "limit")
