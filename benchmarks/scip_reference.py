"""SCIP (pyscipopt) reference model of the co-design problem, for benchmarks.

Nonconvex quadratic formulation, independent of ``sddc_gym.codesign``:
occupation measures ``delta``, ``y`` on the flow polytope (cost linear), policies
``pi``, ``u`` with ``delta = d pi``, ``y = d u`` and the certificate rows written
directly as quadratic constraints in ``(pi, u)``.
"""

from __future__ import annotations

import time

import numpy as np


def scip_solve(P, c, cp, theta, D0, alpha, lam, xi, norm="aggregated", rel_gap=1e-4, time_limit=600.0):
    """Solve with SCIP; returns ``(objective, dual_bound, pi, u, nodes, seconds, status)``."""
    from pyscipopt import Model, quicksum

    P, c, cp, theta, D0 = map(np.asarray, (P, c, cp, theta, D0))
    M, N, _ = P.shape
    L = theta.shape[1]
    mdl = Model("codesign")
    mdl.hideOutput()
    mdl.setParam("limits/gap", rel_gap)
    mdl.setParam("limits/time", time_limit)
    pi = {(s, a): mdl.addVar(lb=0, ub=1, name=f"pi_{s}_{a}") for s in range(N) for a in range(M)}
    u = {(s, l): mdl.addVar(lb=0, ub=1, name=f"u_{s}_{l}") for s in range(N) for l in range(L)}
    d = {s: mdl.addVar(lb=0, ub=1, name=f"d_{s}") for s in range(N)}
    de = {(s, a): mdl.addVar(lb=0, ub=1, name=f"delta_{s}_{a}") for s in range(N) for a in range(M)}
    y = {(s, l): mdl.addVar(lb=0, ub=1, name=f"y_{s}_{l}") for s in range(N) for l in range(L)}
    for s in range(N):
        mdl.addCons(quicksum(pi[s, a] for a in range(M)) == 1)
        mdl.addCons(quicksum(u[s, l] for l in range(L)) == 1)
        mdl.addCons(quicksum(de[s, a] for a in range(M)) == d[s])
        mdl.addCons(quicksum(y[s, l] for l in range(L)) == d[s])
        for a in range(M):
            mdl.addCons(de[s, a] == d[s] * pi[s, a])
        for l in range(L):
            mdl.addCons(y[s, l] == d[s] * u[s, l])
    for sp in range(N):
        mdl.addCons(d[sp] - alpha * quicksum(P[a, s, sp] * de[s, a] for s in range(N) for a in range(M)) == (1 - alpha) * D0[sp])
        if norm == "aggregated":
            mdl.addCons(quicksum(P[a, s, sp] * theta[s, l] * pi[s, a] * u[s, l] for s in range(N) for a in range(M) for l in range(L)) <= xi)
        else:
            tot = theta.sum(axis=1)
            for lp in range(L):
                mdl.addCons(u[sp, lp] * quicksum(P[a, s, sp] * tot[s] * pi[s, a] for s in range(N) for a in range(M)) <= xi)
    mdl.setObjective(quicksum(c[s, a] * de[s, a] for s in range(N) for a in range(M)) + lam * quicksum(cp[l] * y[s, l] for s in range(N) for l in range(L)), "minimize")
    t0 = time.perf_counter()
    mdl.optimize()
    secs = time.perf_counter() - t0
    status = mdl.getStatus()
    if mdl.getNSols() == 0:
        return None, mdl.getDualbound(), None, None, mdl.getNNodes(), secs, status
    sol = mdl.getBestSol()
    pi_v = np.array([[mdl.getSolVal(sol, pi[s, a]) for a in range(M)] for s in range(N)])
    u_v = np.array([[mdl.getSolVal(sol, u[s, l]) for l in range(L)] for s in range(N)])
    return mdl.getObjVal(), mdl.getDualbound(), pi_v, u_v, mdl.getNNodes(), secs, status


def scip_instance(inst, rel_gap=1e-4, time_limit=600.0):
    """:func:`scip_solve` on a :class:`sddc_gym.codesign.CodesignInstance`."""
    return scip_solve(inst.P, inst.mdp.cost, inst.channel.power_cost, inst.theta, inst.mdp.initial, inst.alpha, inst.weight, inst.xi, inst.norm, rel_gap, time_limit)
