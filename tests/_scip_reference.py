"""The occupation-measure QCQP that the independent SCIP references of the oracle tests share.

``tests/test_codesign_solver.py`` (aggregated and paper rows) and ``tests/test_codesign_next_state.py``
(next_state rows) add their own certificate rows to this model; the variables, the flow polytope and
the cost are written once here, independently of the solver under test.
"""

from __future__ import annotations

from typing import Any


def occupation_qcqp(inst: Any, rel_gap: float, time_limit: float) -> tuple[Any, dict, dict, dict]:
    """SCIP model over ``pi``, ``u``, ``d``, ``delta = d pi``, ``y = d u`` with the flow equalities and the linear cost.

    :param inst: a ``CodesignInstance``.
    :param rel_gap: SCIP's relative gap.
    :param time_limit: SCIP's time limit (s).
    :return: ``(model, pi, u, de)``; the caller adds the certificate rows and calls :func:`optimum`.
    """
    from pyscipopt import Model, quicksum

    P, c, cp, th, D0 = inst.P, inst.mdp.cost, inst.channel.power_cost, inst.theta, inst.mdp.initial
    M, N, _ = P.shape
    L = th.shape[1]
    m = Model()
    m.hideOutput()
    m.setParam("limits/gap", rel_gap)
    m.setParam("limits/time", time_limit)
    pi = {(s, a): m.addVar(lb=0, ub=1) for s in range(N) for a in range(M)}
    u = {(s, l): m.addVar(lb=0, ub=1) for s in range(N) for l in range(L)}
    d = {s: m.addVar(lb=0, ub=1) for s in range(N)}
    de = {(s, a): m.addVar(lb=0, ub=1) for s in range(N) for a in range(M)}
    y = {(s, l): m.addVar(lb=0, ub=1) for s in range(N) for l in range(L)}
    for s in range(N):
        m.addCons(quicksum(pi[s, a] for a in range(M)) == 1)
        m.addCons(quicksum(u[s, l] for l in range(L)) == 1)
        m.addCons(quicksum(de[s, a] for a in range(M)) == d[s])
        m.addCons(quicksum(y[s, l] for l in range(L)) == d[s])
        for a in range(M):
            m.addCons(de[s, a] == d[s] * pi[s, a])
        for l in range(L):
            m.addCons(y[s, l] == d[s] * u[s, l])
    for sp in range(N):
        m.addCons(d[sp] == (1 - inst.alpha) * D0[sp] + inst.alpha * quicksum(P[a, s, sp] * de[s, a] for s in range(N) for a in range(M)))
    m.setObjective(
        quicksum(c[s, a] * de[s, a] for s in range(N) for a in range(M))
        + inst.weight * quicksum(cp[l] * y[s, l] for s in range(N) for l in range(L)),
        "minimize",
    )
    return m, pi, u, de


def optimum(m: Any) -> tuple[float, float]:
    """Solve ``m``; its primal and dual bound (asserts SCIP reached the gap).

    :param m: a model from :func:`occupation_qcqp` with its certificate rows added.
    """
    m.optimize()
    assert m.getStatus() in ("optimal", "gaplimit"), m.getStatus()
    return m.getObjVal(), m.getDualbound()
