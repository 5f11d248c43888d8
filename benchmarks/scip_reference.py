"""SCIP (pyscipopt) reference model of the co-design problem, for benchmarks and cross-checks.

Nonconvex quadratic formulation, independent of ``sddc_gym.codesign``'s solvers:
occupation measures ``delta``, ``y`` on the flow polytope (cost linear), policies
``pi``, ``u`` with ``delta = d pi``, ``y = d u`` and the certificate rows written
directly as quadratic constraints in ``(pi, u)``:

* ``aggregated`` / ``aggregated_factor``, row ``s'``: ``sum_{s,a,l} P[a][s][s'] theta[s][l] pi[s][a] u[s][l] <= rhs``,
* ``next_state``, row ``s``: ``sum_{a,s',l} P[a][s][s'] theta[s'][l] pi[s][a] u[s'][l] <= rhs``,
* ``paper``, row ``(s', l')``: ``u[s'][l'] sum_{s,a} P[a][s][s'] (sum_l theta[s][l]) pi[s][a] <= rhs``.

``rhs`` is the instance's ``threshold`` (``xi_F(T)`` tightened by the bound level).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

NORMS = ("next_state", "aggregated_factor", "aggregated", "paper")


def scip_solve(
    P: Any,
    c: Any,
    cp: Any,
    theta: Any,
    D0: Any,
    alpha: float,
    lam: float,
    xi: float,
    norm: str = "aggregated",
    rel_gap: float = 1e-4,
    time_limit: float = 600.0,
) -> tuple[float | None, float, np.ndarray | None, np.ndarray | None, int, float, str]:
    """Solve the co-design QCQP with SCIP.

    :param P: transitions ``P[a][s][s']``.
    :param c: forklift cost ``c[s][a]``.
    :param cp: power cost per level.
    :param theta: outage ``theta[s][l]``.
    :param D0: initial distribution.
    :param alpha: discount factor.
    :param lam: power weight ``lambda``.
    :param xi: right-hand side of every certificate row (the threshold).
    :param norm: one of :data:`NORMS`.
    :param rel_gap: SCIP's relative gap limit.
    :param time_limit: SCIP's time limit (s).
    :return: ``(objective, dual_bound, pi, u, nodes, seconds, status)``; objective/pi/u ``None`` without a solution.
    """
    from pyscipopt import Model, quicksum

    if norm not in NORMS:
        raise ValueError(f"norm: must be one of {NORMS}, got {norm!r}")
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
    if norm in ("aggregated", "aggregated_factor"):
        for sp in range(N):
            mdl.addCons(
                quicksum(P[a, s, sp] * theta[s, l] * pi[s, a] * u[s, l] for s in range(N) for a in range(M) for l in range(L)) <= xi
            )
    elif norm == "next_state":
        for s in range(N):
            mdl.addCons(
                quicksum(P[a, s, sp] * theta[sp, l] * pi[s, a] * u[sp, l] for a in range(M) for sp in range(N) for l in range(L)) <= xi
            )
    else:
        tot = theta.sum(axis=1)
        for sp in range(N):
            for lp in range(L):
                mdl.addCons(u[sp, lp] * quicksum(P[a, s, sp] * tot[s] * pi[s, a] for s in range(N) for a in range(M)) <= xi)
    mdl.setObjective(
        quicksum(c[s, a] * de[s, a] for s in range(N) for a in range(M))
        + lam * quicksum(cp[l] * y[s, l] for s in range(N) for l in range(L)),
        "minimize",
    )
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


def scip_instance(inst: Any, rel_gap: float = 1e-4, time_limit: float = 600.0):
    """:func:`scip_solve` on a :class:`sddc_gym.codesign.CodesignInstance` (right-hand side ``inst.threshold``).

    :param inst: the instance.
    :param rel_gap: SCIP's relative gap limit.
    :param time_limit: seconds.
    """
    return scip_solve(
        inst.P,
        inst.mdp.cost,
        inst.channel.power_cost,
        inst.theta,
        inst.mdp.initial,
        inst.alpha,
        inst.weight,
        inst.threshold,
        inst.norm,
        rel_gap,
        time_limit,
    )
