"""The sound norms (next_state, aggregated_factor) in the oracle, against independent computations.

* SCIP (pyscipopt) on a nonconvex QCQP written from the definitions (occupation measures, tests/_scip_reference.py),
* brute force by a fine grid on the 2-state paper instance (proven profile),
* GGP against the default method, separation against a grid.
"""

import numpy as np
import pytest
from _scip_reference import occupation_qcqp, optimum

from sddc_gym.certificate import get_norm
from sddc_gym.codesign import least_kappa, paper_instance, random_instance, separation, solve

REL = 1e-4


def next_state_kappa(inst, pi, u):
    """max_s sum_s' P_pi[s][s'] theta_eff[s'], from scratch."""
    P, th = np.asarray(inst.P), np.asarray(inst.theta)
    n = th.shape[0]
    P_pi = sum(pi[:, a : a + 1] * P[a] for a in range(P.shape[0]))
    teff = np.array([u[s] @ th[s] for s in range(n)])
    return max(sum(P_pi[s, sp] * teff[sp] for sp in range(n)) for s in range(n))


def indep_cost(inst, pi, u):
    P = np.asarray(inst.P)
    n = P.shape[1]
    P_pi = sum(pi[:, a : a + 1] * P[a] for a in range(P.shape[0]))
    d = (1 - inst.alpha) * np.linalg.inv(np.eye(n) - inst.alpha * P_pi.T) @ inst.mdp.initial
    return float(d @ ((pi * inst.mdp.cost).sum(1) + inst.weight * u @ inst.channel.power_cost))


def scip_next_state(inst, rel_gap=1e-6):
    """Independent QCQP for the next_state norm (rows s: sum_{a,s',l} P[a][s][s'] theta[s'][l] pi[s][a] u[s'][l])."""
    from pyscipopt import quicksum

    P, th = inst.P, inst.theta
    M, N, _ = P.shape
    L = th.shape[1]
    m, pi, u, _ = occupation_qcqp(inst, rel_gap, 60)
    for s in range(N):
        m.addCons(
            quicksum(P[a, s, sp] * th[sp, l] * pi[s, a] * u[sp, l] for a in range(M) for sp in range(N) for l in range(L)) <= inst.threshold
        )
    return optimum(m)


def check(inst, res):
    assert res.status == "optimal"
    assert next_state_kappa(inst, res.forklift_policy, res.power_policy) <= inst.threshold + 1e-9
    assert indep_cost(inst, res.forklift_policy, res.power_policy) == pytest.approx(res.cost, abs=1e-9)
    assert res.lower_bound <= res.cost + 1e-12
    assert res.cost - res.lower_bound <= max(1e-6, REL * abs(res.cost)) + 1e-12
    assert res.threshold == pytest.approx(inst.threshold, abs=0) and res.xi == pytest.approx(inst.xi, abs=0)


def _grid_min(inst, p1, p2):
    """Least cost over the power policy for every (p1, p2) (arrays): vertex enumeration of the 2-D LP in (h1, h2).

    P_pi = [[p1, 1-p1], [1-p2, p2]]; rows s1: p1 t1 + (1-p1) t2, s2: (1-p2) t1 + p2 t2 (next_state), with
    t_s = theta[s][0] - h_s D_s, D_s = theta[s][0] - theta[s][1]. For fixed (p1, p2) the cost is linear in
    (h1, h2), so its least value over the polygon {box, two rows} sits at a vertex.
    """
    th, cp, c, al, D0, thr = inst.theta, inst.channel.power_cost, inst.mdp.cost, inst.alpha, inst.mdp.initial, inst.threshold
    D1, D2 = th[0, 0] - th[0, 1], th[1, 0] - th[1, 1]
    a11, a12, a21, a22 = 1 - al * p1, -al * (1 - p2), -al * (1 - p1), 1 - al * p2
    det = a11 * a22 - a12 * a21
    b1, b2 = (1 - al) * D0[0], (1 - al) * D0[1]
    d1, d2 = (b1 * a22 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det
    one, zero = np.ones_like(p1), np.zeros_like(p1)
    lines = [
        (-one, zero, zero),
        (one, zero, one),
        (zero, -one, zero),
        (zero, one, one),
        (-p1 * D1, -(1 - p1) * D2, thr - p1 * th[0, 0] - (1 - p1) * th[1, 0]),
        (-(1 - p2) * D1, -p2 * D2, thr - (1 - p2) * th[0, 0] - p2 * th[1, 0]),
    ]
    best = np.full(p1.shape, np.inf)
    for i in range(len(lines)):
        for j in range(i + 1, len(lines)):
            (a, b, e), (f, g, k) = lines[i], lines[j]
            den = a * g - b * f
            with np.errstate(divide="ignore", invalid="ignore"):
                h1 = (e * g - b * k) / den
                h2 = (a * k - e * f) / den
            ok = np.abs(den) > 1e-14
            h1, h2 = np.where(ok, h1, 0.0), np.where(ok, h2, 0.0)
            for x, y, r in lines:
                ok &= x * h1 + y * h2 <= r + 1e-12
            r1 = p1 * c[0, 0] + (1 - p1) * c[0, 1] + inst.weight * ((1 - h1) * cp[0] + h1 * cp[1])
            r2 = p2 * c[1, 0] + (1 - p2) * c[1, 1] + inst.weight * ((1 - h2) * cp[0] + h2 * cp[1])
            best = np.where(ok, np.minimum(best, d1 * r1 + d2 * r2), best)
    return best


def grid_paper(inst, n_grid=401, zooms=5):
    """Brute force on the 2-state instance: a grid over (p1, p2), zoomed around the best point (each zoom spans 8
    cells of the last grid: spacing 2.5e-3 first, about 1e-11 after five zooms; 401 points and five zooms cost a
    fifth of 1001 and three, and reach the same optimum to 1e-11)."""
    lo1, hi1, lo2, hi2 = 0.0, 1.0, 0.0, 1.0
    best = np.inf
    for _ in range(zooms + 1):
        g1, g2 = np.linspace(lo1, hi1, n_grid), np.linspace(lo2, hi2, n_grid)
        p1, p2 = np.meshgrid(g1, g2, indexing="ij")
        J = _grid_min(inst, p1, p2)
        i = np.unravel_index(np.argmin(J), J.shape)
        best = min(best, float(J[i]))
        w1, w2 = 4 * (hi1 - lo1) / (n_grid - 1), 4 * (hi2 - lo2) / (n_grid - 1)
        lo1, hi1 = max(p1[i] - w1, 0.0), min(p1[i] + w1, 1.0)
        lo2, hi2 = max(p2[i] - w2, 0.0), min(p2[i] + w2, 1.0)
    return best


def test_least_kappa_next_state_by_grid():
    inst = paper_instance()  # proven profile: the lifted norm, whose rows are the next_state rows
    assert get_norm(inst.norm).row_kind == get_norm("next_state").row_kind == "next"
    k, pi, u = least_kappa(inst)
    g = np.linspace(0, 1, 201)
    p1, p2 = np.meshgrid(g, g, indexing="ij")
    w = inst.theta.min(axis=1)
    want = np.min(np.maximum(p1 * w[0] + (1 - p1) * w[1], (1 - p2) * w[0] + p2 * w[1]))
    assert k == pytest.approx(want, abs=1e-12)
    assert next_state_kappa(inst, pi, u) == pytest.approx(k, abs=1e-12)


def test_paper_instance_proven_against_scip_and_grid():
    inst = paper_instance()
    res = solve(inst)
    check(inst, res)
    primal, dual = scip_next_state(inst)
    assert res.cost == pytest.approx(primal, rel=REL)
    assert res.lower_bound <= primal * (1 + 1e-6)
    ref = grid_paper(inst)
    assert res.cost <= ref + 1e-9  # every grid point is feasible: the optimum is at most its cost
    assert res.cost == pytest.approx(ref, rel=REL)  # and the fine grid gets within 1e-4 of it


# The five-state case is the slowest of the seven (`make test-all` runs it); the other six cover three and four states.
@pytest.mark.parametrize(
    "n,m,L,seed",
    [(3, 3, 2, 1), (4, 3, 2, 1), pytest.param(5, 3, 2, 1, marks=pytest.mark.slow), (3, 3, 2, 2), (4, 3, 2, 2), (4, 3, 2, 3), (3, 2, 3, 4)],
)
def test_random_next_state_against_scip(n, m, L, seed):
    inst = random_instance(n, m, L, seed, norm="next_state")
    res = solve(inst, time_limit=30)
    check(inst, res)
    primal, dual = scip_next_state(inst)
    assert res.cost == pytest.approx(primal, rel=REL)
    assert res.lower_bound <= primal * (1 + 1e-6)
    assert res.cost >= dual * (1 - 1e-6)


def test_ggp_agrees_on_next_state():
    inst = paper_instance()
    # 40 nodes, not 60 s: GGP does not close this instance within 60 s, so the time limit always bound (the test
    # took 60 s and searched as far as the load allowed); its incumbent is the optimum from node 5 on
    g = solve(inst, method="ggp", max_nodes=40)
    f = solve(inst)
    assert g.status in ("optimal", "limit")
    assert next_state_kappa(inst, g.forklift_policy, g.power_policy) <= inst.threshold + 1e-9
    assert g.cost == pytest.approx(f.cost, rel=REL)
    assert g.lower_bound <= f.cost + 1e-9 and f.lower_bound <= g.cost + 1e-12


def test_aggregated_factor_is_aggregated_with_another_rhs():
    from dataclasses import replace

    agg = paper_instance(T=0.01, norm="aggregated", profile="paper")
    fac = replace(agg, norm="aggregated_factor")
    # the threshold carries F = N = 2: xi_F(T) = 1 + (5 * 2 + 5) expm1(-5 T) / 5 (paper constants)
    assert fac.threshold == pytest.approx(1 + 15 * np.expm1(-0.05) / 5, rel=1e-12)
    res = solve(fac)
    # same rows as aggregated: the aggregated oracle at the T where its xi equals fac's threshold
    T_same = -np.log((fac.threshold * 5 + 5) / 10) / 5
    ref = solve(replace(agg, T=T_same))
    assert ref.xi == pytest.approx(fac.threshold, rel=1e-9)
    assert res.cost == pytest.approx(ref.cost, rel=REL)


def test_separation_next_state_by_grid():
    # go/go is the forklift optimum; d_sep = (0.5, 0.5). Worst case over the forklift: from either state the
    # next state may be either one, so theta_eff[s'] <= threshold for both s'.
    emulation = paper_instance(profile="proven-emulation")  # next_state held to Theorem 1's threshold at T = 0.005
    proven = separation(emulation)
    # theta_eff[s2] >= 0.4 > threshold (0.3823): no power policy certifies every forklift behaviour
    assert emulation.threshold < 0.4
    assert proven.worst_case.status == "infeasible" and proven.worst_case.kappa == pytest.approx(0.4, abs=1e-12)
    assert proven.sequential.status == "infeasible"  # go/go: rows s1 = theta_eff[s2], s2 = theta_eff[s1]
    inst = paper_instance(bound_level=None, profile="proven-emulation")  # threshold xi_F(T) ~ 0.616: feasible
    sep = separation(inst)
    g = np.linspace(0, 1, 2001)
    h1, h2 = np.meshgrid(g, g, indexing="ij")
    th, cp = inst.theta, inst.channel.power_cost
    t1, t2 = (1 - h1) * th[0, 0] + h1 * th[0, 1], (1 - h2) * th[1, 0] + h2 * th[1, 1]
    power = 0.5 * ((1 - h1) * cp[0] + h1 * cp[1]) + 0.5 * ((1 - h2) * cp[0] + h2 * cp[1])
    thr = inst.threshold
    want = 0.75 + np.min(np.where(np.maximum(t1, t2) <= thr, power, np.inf))
    assert sep.worst_case.status == "optimal"
    assert sep.worst_case.cost <= want + 1e-9 and sep.worst_case.cost == pytest.approx(want, abs=2e-3)
    assert sep.sequential.cost == pytest.approx(sep.worst_case.cost, abs=1e-9)  # the same constraint here
    assert sep.worst_case.threshold == pytest.approx(thr, abs=0)


@pytest.mark.parametrize("lam", [1e20, 1e100])  # 1e308 overflows J: refused (test_codesign_robust)
def test_separation_huge_lambda_keeps_feasibility(lam):
    from dataclasses import replace

    inst = paper_instance(T=0.01, profile="paper")
    base = separation(inst)
    big = separation(replace(inst, weight=lam))
    assert big.worst_case.status == base.worst_case.status == "optimal"
    assert big.sequential.status == base.sequential.status == "optimal"
    # lambda only scales the power cost: with a huge lambda the cheapest feasible power is used
    np.testing.assert_allclose(big.worst_case.power_policy, base.worst_case.power_policy, atol=1e-9)
