"""Feasible policy pairs (:class:`Candidate`) and the heuristics that build and improve them.

Every heuristic returns a pair re-certified exactly (``inst.kappa <= threshold``) through the power best
response of :mod:`.exact`; the ones that solve several LPs or iterate check the solve's :class:`.budget.Budget`
between steps, so a spent budget returns the best pair found so far:

* :func:`candidate_from_pi`: any forklift policy repaired by the exact power best response,
* :func:`polish`: SLSQP on ``(pi, u)``, then the best response,
* ``next_state``: :func:`candidate_from_outage` (the exact LP for fixed outages), the line search
  :func:`candidate_towards_least_outage` and the alternation :func:`improve_by_outage`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from ..model import CodesignInstance
from ._highs import solve_dense
from .budget import Budget
from .exact import (
    FEAS_MARGIN,
    best_response_power,
    exact_highs,
    flow_matrix,
    normalise_rows,
    policy_from_occupation,
    row_kind,
    state_row_matrix,
)

__all__ = [
    "Candidate",
    "candidate_from_outage",
    "candidate_from_pi",
    "candidate_towards_least_outage",
    "cheapest_power",
    "improve_by_outage",
    "polish",
]


def pair_json(result: Any) -> dict[str, Any]:
    """The docs/model.md, section 7 keys every oracle result shares: the policy pair and its certificate.

    :param result: a :class:`~.solver.SolveResult` or a :class:`~.separation.DesignResult`.
    :return: ``forklift_policy`` and ``power_policy`` (nested lists, ``None`` when infeasible), ``kappa``, ``xi``,
        ``threshold`` and ``bound``, in that order.
    """

    def arr(a: Any) -> Any:
        return None if a is None else np.asarray(a).tolist()

    return {
        "forklift_policy": arr(result.forklift_policy),
        "power_policy": arr(result.power_policy),
        "kappa": result.kappa,
        "xi": result.xi,
        "threshold": result.threshold,
        "bound": result.bound,
    }


@dataclass(frozen=True)
class Candidate:
    """A feasible policy pair with its exact cost and certificate.

    :param cost: exact ``J(pi, u)``.
    :param pi: forklift policy.
    :param u: power policy.
    :param kappa: exact ``kappa(pi, u)`` (``<= threshold``).
    """

    cost: float
    pi: np.ndarray
    u: np.ndarray
    kappa: float


def candidate_from_pi(inst: CodesignInstance, pi: np.ndarray, budget: Budget | None = None) -> Candidate | None:
    """Repair a (possibly slightly infeasible) forklift policy into a feasible pair via the power best response.

    :param inst: the instance.
    :param pi: any non-negative ``(N, M)`` array (rows are renormalised).
    :param budget: the LP gets its remaining time (``None``: unlimited); one LP, so no phase checks it.
    :return: the candidate, or ``None`` if no power policy certifies ``pi`` (or the LP was cut short).
    """
    pi = normalise_rows(pi)
    u = best_response_power(inst, pi, time_limit=np.inf if budget is None else budget.remaining())
    if u is None:
        return None
    return Candidate(cost=inst.cost(pi, u), pi=pi, u=u, kappa=inst.kappa(pi, u))


class _Deadline(Exception):
    """Raised from the SLSQP callback when the time is up."""


def polish(inst: CodesignInstance, cand: Candidate, budget: Budget, maxiter: int = 200) -> Candidate:
    """Local improvement of a feasible pair: SLSQP on ``(pi, u)`` followed by the exact power best response.

    The SLSQP point is only a starting guess; the returned pair is re-certified exactly, and
    the input is returned when nothing better is found.

    :param inst: the instance.
    :param cand: a feasible candidate.
    :param budget: the solve's budget (phase ``"polish"``, checked before SLSQP and after each iteration;
        once spent the input is returned).
    :param maxiter: SLSQP iteration cap.
    """
    if budget.expired("polish"):
        return cand
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    P, theta, c, cp, D0, al, lam = inst.P, inst.theta, inst.mdp.cost, inst.channel.power_cost, inst.mdp.initial, inst.alpha, inst.weight
    k = n * m

    def split(x):
        return x[:k].reshape(n, m), x[k:].reshape(n, lv)

    def J(x):
        pi, u = split(x)
        P_pi = np.einsum("sa,ast->st", pi, P)
        d = (1 - al) * np.linalg.solve(np.eye(n) - al * P_pi.T, D0)
        return float(d @ ((pi * c).sum(1) + lam * u @ cp))

    def rows(x):
        pi, u = split(x)
        P_pi = np.einsum("sa,ast->st", pi, P)
        if row_kind(inst) != "pair":  # its own arithmetic (not the norms' einsum): SLSQP's path stays as it was
            return state_row_matrix(inst, P_pi) @ (u * theta).sum(1)
        return (u * (P_pi.T @ theta.sum(1))[:, None]).reshape(-1)

    A_eq = np.zeros((2 * n, k + n * lv))
    for s in range(n):
        A_eq[s, s * m : (s + 1) * m] = 1.0
        A_eq[n + s, k + s * lv : k + (s + 1) * lv] = 1.0
    cons = [
        {"type": "eq", "fun": lambda x: A_eq @ x - 1.0, "jac": lambda x: A_eq},
        {"type": "ineq", "fun": lambda x: inst.threshold - rows(x)},
    ]
    x0 = np.concatenate([cand.pi.reshape(-1), cand.u.reshape(-1)])

    def stop(_x: np.ndarray) -> None:
        if budget.expired("polish"):
            raise _Deadline

    try:
        # SLSQP's path follows the last bits of its finite differences, and OpenBLAS rounds differently with more
        # threads: one thread, so the polished pair does not depend on the machine's core count
        with threadpool_limits(limits=1, user_api="blas"):
            res = minimize(
                J,
                x0,
                method="SLSQP",
                bounds=[(0.0, 1.0)] * x0.size,
                constraints=cons,
                callback=stop,
                options={"maxiter": maxiter, "ftol": 1e-12},
            )
        x = res.x
    except (ValueError, np.linalg.LinAlgError, _Deadline):  # time up, or defensive
        return cand
    new = candidate_from_pi(inst, split(x)[0], budget)
    return new if new is not None and new.cost < cand.cost else cand


def cheapest_power(inst: CodesignInstance, outage: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per state, the cheapest power mix whose effective outage is at most ``outage[s]``, and its cost.

    The LP ``min c_p . u[s]`` over the simplex with ``theta[s] . u[s] <= outage[s]`` has a vertex optimum:
    one level, or two levels mixed so that the outage row is tight; all are enumerated, vectorised.

    :param inst: the instance.
    :param outage: shape ``(N,)``, clipped to ``[min_l theta[s][l], max_l theta[s][l]]``.
    :return: ``(u, cost)`` of shapes ``(N, L)`` and ``(N,)``.
    """
    theta, cp = inst.theta, inst.channel.power_cost
    n, lv = theta.shape
    t = np.clip(outage, theta.min(axis=1), theta.max(axis=1))[:, None, None]
    hi, lo = theta[:, :, None], theta[:, None, :]  # pair (i, j): theta_i > t >= theta_j
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(hi > lo, (t - lo) / (hi - lo), 0.0)
    ok = (hi >= t) & (lo <= t) & (w >= 0.0) & (w <= 1.0)  # i == j: a single level with theta_i == t, or below it
    ok |= np.eye(lv, dtype=bool)[None] & (lo <= t)
    w = np.where(np.eye(lv, dtype=bool)[None], 1.0, w)
    cost = np.where(ok, w * cp[None, :, None] + (1.0 - w) * cp[None, None, :], np.inf).reshape(n, -1)
    best = np.argmin(cost, axis=1)
    i, j = np.divmod(best, lv)
    u = np.zeros((n, lv))
    wb = w.reshape(n, -1)[np.arange(n), best]
    np.add.at(u, (np.arange(n), i), wb)
    np.add.at(u, (np.arange(n), j), 1.0 - wb)
    return u, cost[np.arange(n), best]


def candidate_from_outage(inst: CodesignInstance, outage: np.ndarray, budget: Budget | None = None) -> Candidate | None:
    """The best forklift policy for fixed per-state outages, re-certified exactly (``next_state`` heuristic).

    With ``theta_eff = outage`` fixed, the co-design problem is an LP in the occupation ``delta``: the cost
    is ``sum delta (c + lambda g(outage))`` with ``g`` from :func:`cheapest_power`, and row ``s`` times
    ``d[s]`` is ``sum_a delta[s][a] (P[a][s] . outage - threshold) <= 0``. Its ``pi = delta / d`` then gets
    the exact power best response (:func:`candidate_from_pi`), which is never worse than ``g``.

    :param inst: the instance (``next_state`` norm).
    :param outage: per-state effective outage, shape ``(N,)``.
    :param budget: each of the two LPs gets its remaining time (``None``: unlimited; cut short it gives ``None``).
    :return: a certified candidate, or ``None`` if the LP or the re-certification is infeasible.
    """
    n, m = inst.n_states, inst.n_actions
    theta = inst.theta
    t = np.clip(np.asarray(outage, dtype=float), theta.min(axis=1), theta.max(axis=1))
    _, g = cheapest_power(inst, t)
    q = np.einsum("ast,t->sa", inst.P, t)  # q[s][a] = P[a][s] . t
    A_flow, b_flow = flow_matrix(inst)
    A_row = np.zeros((n, n * m))
    A_row[np.repeat(np.arange(n), m), np.arange(n * m)] = (q - (inst.threshold - FEAS_MARGIN)).reshape(-1)
    c = (inst.mdp.cost + inst.weight * g[:, None]).reshape(-1)
    top = float(np.max(np.abs(c)))
    res = solve_dense(
        exact_highs(),
        c / top if top > 0 else c,
        np.vstack([A_flow, A_row]),
        np.concatenate([b_flow, np.full(n, -np.inf)]),
        np.concatenate([b_flow, np.zeros(n)]),
        np.zeros(n * m),
        np.ones(n * m),
        np.inf if budget is None else budget.remaining(),
    )
    if res.status != "optimal" or res.x is None:
        return None
    fallback = np.eye(m)[np.argmin(q, axis=1)]  # states the LP leaves without mass: the least-outage action
    return candidate_from_pi(inst, policy_from_occupation(res.x.reshape(n, m), fallback), budget)


def candidate_towards_least_outage(
    inst: CodesignInstance, outage: np.ndarray, steps: tuple[float, ...], budget: Budget, phase: str = "line_search"
) -> Candidate | None:
    """The first certified :func:`candidate_from_outage` along ``(1 - w) outage + w theta_min``, ``w`` in ``steps``.

    :param inst: the instance (``next_state`` norm).
    :param outage: the starting per-state outage, shape ``(N,)``.
    :param steps: the weights ``w`` tried in order (``w = 1``: maximum power everywhere).
    :param budget: the solve's budget, checked before each LP (each LP gets the remaining time).
    :param phase: the phase named when the budget is found spent (``"bnb"`` from a node's heuristic).
    :return: the candidate, or ``None`` if no step gave one (or the budget ran out first).
    """
    least = inst.theta.min(axis=1)
    for w in steps:
        if budget.expired(phase):
            return None
        cand = candidate_from_outage(inst, (1.0 - w) * np.asarray(outage, dtype=float) + w * least, budget)
        if cand is not None:
            return cand
    return None


def improve_by_outage(inst: CodesignInstance, cand: Candidate, budget: Budget, rounds: int = 10) -> Candidate:
    """Alternate the two exact LPs (power for fixed ``pi``, ``pi`` for fixed outage) while the cost falls.

    :param inst: the instance (``next_state`` norm).
    :param cand: a certified candidate.
    :param budget: the solve's budget (phase ``"improve_by_outage"``), checked before each alternation.
    :param rounds: at most this many alternations.
    :return: the best pair found (``cand`` if none was cheaper).
    """
    for _ in range(rounds):
        if budget.expired("improve_by_outage"):
            break
        new = candidate_from_outage(inst, (cand.u * inst.theta).sum(axis=1), budget)
        if new is None or new.cost >= cand.cost * (1.0 - 1e-12):
            break
        cand = new
    return cand
