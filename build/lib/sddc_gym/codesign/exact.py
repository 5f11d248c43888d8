"""Exact sub-problems shared by the solvers: LPs that are exact, not relaxations.

* the unconstrained MDP optimum (LP on occupation measures),
* the least achievable ``kappa`` (docs/model.md, section 5: exact infeasibility test),
* the power best response to a fixed forklift policy (for fixed ``pi`` the
  co-design problem is an LP in ``u``: ``d`` is fixed, cost and certificate rows
  are linear in ``u``), used to turn any candidate ``pi`` into a feasible point
  (:func:`.candidates.candidate_from_pi`; the heuristics that build pairs live in :mod:`.candidates`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from ..certificate.norms import RowKind, get_norm
from ..forklift import policy_transition_matrix
from ..model import CodesignInstance
from ._highs import new_highs, solve_dense

_BR_HIGHS = None  # reused HiGHS object for the power best-response LP

#: HiGHS options for the exact LPs: tight feasibility so that returned policies satisfy kappa <= threshold to ~1e-12.
LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
#: The best-response LP targets ``threshold - FEAS_MARGIN`` so that rounding never pushes kappa above it.
FEAS_MARGIN = 1e-11


def exact_highs():
    """The reused HiGHS object of the exact LPs (best response, fixed outage), with :data:`LP_OPTIONS`'s tolerances."""
    global _BR_HIGHS
    if _BR_HIGHS is None:
        _BR_HIGHS = new_highs()
        for key, value in LP_OPTIONS.items():
            _BR_HIGHS.setOptionValue(key, value)
    return _BR_HIGHS


def solve_lp(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, bounds=None):
    """``scipy.optimize.linprog(method="highs")`` with :data:`LP_OPTIONS`; returns the OptimizeResult.

    :param c: objective.
    :param A_ub: inequality matrix (``A_ub x <= b_ub``).
    :param b_ub: inequality right-hand side.
    :param A_eq: equality matrix.
    :param b_eq: equality right-hand side.
    :param bounds: variable bounds.
    """
    return linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs", options=LP_OPTIONS)


def flow_matrix(inst: CodesignInstance) -> tuple[np.ndarray, np.ndarray]:
    """Flow constraints on ``delta`` flattened as ``s * M + a``: ``sum_a delta[s'][a] - alpha sum P[a][s][s'] delta[s][a] = (1-alpha) D0[s']``.

    :param inst: the instance.
    :return: ``(A, b)`` with ``A`` of shape ``(N, N*M)``.
    """
    n, m = inst.n_states, inst.n_actions
    # P[a][s][s'] -> column (s, a), row s'
    A = -inst.alpha * np.transpose(inst.P, (2, 1, 0)).reshape(n, n * m)
    A[np.repeat(np.arange(n), m), np.arange(n * m)] += 1.0
    return A, (1.0 - inst.alpha) * inst.mdp.initial


def policy_from_occupation(delta: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """``pi[s][a] = delta[s][a] / sum_a delta[s][a]``; rows with no mass take ``fallback`` (default uniform).

    :param delta: shape ``(N, M)``, non-negative.
    :param fallback: policy rows used where ``d[s]`` is ~0.
    """
    delta = np.clip(np.asarray(delta, dtype=float), 0.0, None)
    d = delta.sum(axis=1, keepdims=True)
    n, m = delta.shape
    fb = np.full((n, m), 1.0 / m) if fallback is None else np.asarray(fallback, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        pi = np.where(d > 1e-14, delta / np.where(d > 0, d, 1.0), fb)
    return normalise_rows(pi)


def normalise_rows(x: np.ndarray) -> np.ndarray:
    """Clip to ``>= 0`` and rescale every row to sum to 1 (uniform if a row is all zero).

    :param x: 2-D array.
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, None)
    s = x.sum(axis=1, keepdims=True)
    return np.where(s > 0, x / np.where(s > 0, s, 1.0), 1.0 / x.shape[1])


def mdp_optimum(inst: CodesignInstance, max_iter: int = 1000) -> tuple[np.ndarray, float]:
    """Forklift alone: the deterministic ``pi`` minimising ``sum delta c`` (no power, no safety), by policy iteration.

    Policy iteration is exact for a finite discounted MDP (it stops at a policy that is greedy for its own
    value, which is optimal) and, with dense transitions, much faster than the occupation LP
    (``O(N^3)`` per step, a handful of steps). Ties go to the lowest action index; states with zero
    occupation also take the greedy action.

    :param inst: the instance.
    :param max_iter: cap on improvement steps (never reached in practice; the LP is the fallback).
    :return: ``(pi, value)`` with ``value = (1 - alpha) D0 . V`` the normalised optimal cost.
    """
    n, m = inst.n_states, inst.n_actions
    P, c, al = inst.P, inst.mdp.cost, inst.alpha
    act = np.argmin(c, axis=1)
    eye = np.eye(n)
    for _ in range(max_iter):
        P_pi = P[act, np.arange(n), :]
        V = np.linalg.solve(eye - al * P_pi, c[np.arange(n), act])
        Q = c + al * np.einsum("ast,t->sa", P, V)
        q_cur = Q[np.arange(n), act]
        best = np.argmin(Q, axis=1)
        # switch only on a strict improvement (beyond rounding): guarantees termination
        better = Q[np.arange(n), best] < q_cur - 1e-12 * np.maximum(1.0, np.abs(q_cur))
        if not better.any():
            pi = np.eye(m)[act]
            return pi, float((1.0 - al) * inst.mdp.initial @ V)
        act = np.where(better, best, act)
    A, b = flow_matrix(inst)  # pragma: no cover - fallback
    res = solve_lp(c.reshape(-1), A_eq=A, b_eq=b, bounds=[(0.0, None)] * (n * m))
    if res.status != 0:
        raise RuntimeError(f"MDP LP failed: {res.message}")
    greedy = np.eye(m)[np.argmin(c, axis=1)]
    return policy_from_occupation(res.x.reshape(n, m), fallback=greedy), float(res.fun)


def row_kind(inst: CodesignInstance) -> RowKind:
    """How the instance's certificate rows couple ``pi`` and ``u`` (the norm's :attr:`~sddc_gym.certificate.CertificateNorm.row_kind`).

    ``"source"`` (``aggregated``, ``aggregated_factor``): row ``s'`` is ``sum_s P_pi[s][s'] theta_eff[s]``
    (``pi[s]`` meets ``u[s]``, the same state); ``"next"`` (``next_state``): row ``s`` is
    ``sum_s' P_pi[s][s'] theta_eff[s']`` (``pi[s]`` meets ``u[s']``, the successor); ``"pair"`` (``paper``):
    rows per ``(s', l')``.

    :param inst: the instance.
    """
    return get_norm(inst.norm).row_kind


def state_row_matrix(inst: CodesignInstance, P_pi: np.ndarray) -> np.ndarray:
    """``R`` with ``rows = R @ theta_eff`` for the state-row norms: ``P_pi`` (next_state) or ``P_pi^T``.

    :param inst: the instance (norm not ``paper``).
    :param P_pi: forklift chain ``P_pi[s][s']``.
    """
    return P_pi if row_kind(inst) == "next" else P_pi.T


def certificate_weights(inst: CodesignInstance) -> np.ndarray:
    """Per-state outage weight that multiplies ``P_pi`` in the least-kappa LP.

    State-row norms: ``min_l theta[s][l]`` (maximum power gives the least outage; rows are
    monotone in ``theta_eff``); ``paper``: ``sum_l theta[s][l]``.

    :param inst: the instance.
    """
    return inst.theta.sum(axis=1) if row_kind(inst) == "pair" else inst.theta.min(axis=1)


def least_kappa(inst: CodesignInstance) -> tuple[float, np.ndarray, np.ndarray]:
    """The least achievable ``kappa`` over all stationary policy pairs (exact).

    ``aggregated`` / ``aggregated_factor``: the least outage ``theta_min[s] = min_l theta[s][l]``
    everywhere, then the LP ``min_pi max_s' sum_s P_pi[s][s'] theta_min[s]``.
    ``next_state``: the least outage everywhere is optimal too (rows are non-decreasing in
    ``theta_eff >= theta_min``); row ``s`` then depends on ``pi[s]`` only, so each state picks
    ``argmin_a (P[a] theta_min)[s]`` (closed form, deterministic ``pi``).
    ``paper``: uniform ``u`` (``max_l' u[s'][l'] >= 1/L``), then the LP with ``sum_l theta[s][l]``, divided by ``L``.

    :param inst: the instance.
    :return: ``(kappa_min, pi, u)`` attaining it.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    w = certificate_weights(inst)
    u = np.zeros((n, lv))
    u[np.arange(n), np.argmin(inst.theta, axis=1)] = 1.0
    if row_kind(inst) == "pair":
        u = np.full((n, lv), 1.0 / lv)
    if row_kind(inst) == "next":
        q = inst.P @ w  # q[a][s] = sum_s' P[a][s][s'] theta_min[s']
        pi = np.eye(m)[np.argmin(q, axis=0)]
        return inst.kappa(pi, u), pi, u
    # variables: pi (N*M), k ; rows s': sum_{s,a} P[a][s][s'] w[s] pi[s][a] - k <= 0
    coef = np.transpose(inst.P, (2, 1, 0)) * w[None, :, None]  # [s'][s][a]
    A_ub = np.hstack([coef.reshape(n, n * m), -np.ones((n, 1))])
    A_eq = np.hstack([np.kron(np.eye(n), np.ones((1, m))), np.zeros((n, 1))])
    c = np.zeros(n * m + 1)
    c[-1] = 1.0
    res = solve_lp(c, A_ub, np.zeros(n), A_eq, np.ones(n), [(0.0, 1.0)] * (n * m) + [(0.0, None)])
    if res.status != 0:  # pragma: no cover
        raise RuntimeError(f"least-kappa LP failed: {res.message}")
    pi = normalise_rows(res.x[:-1].reshape(n, m))
    # report the exact kappa of the returned pair (equals the LP value up to rounding)
    return inst.kappa(pi, u), pi, u


def power_rows(inst: CodesignInstance, P_pi: np.ndarray) -> tuple[np.ndarray, int]:
    """Certificate rows as a linear map of ``u`` (flattened ``s * L + l``) for a fixed forklift chain.

    :param inst: the instance.
    :param P_pi: forklift chain ``P_pi[s][s']``.
    :return: ``(A, rows)``: ``rows(u) = A @ u.ravel()``.
    """
    n, lv = inst.n_states, inst.n_levels
    if row_kind(inst) == "pair":
        r = P_pi.T @ inst.theta.sum(axis=1)  # row (s', l'): u[s'][l'] r[s']
        return np.diag(np.repeat(r, lv)), n * lv
    R = state_row_matrix(inst, P_pi)
    return (R[:, :, None] * inst.theta[None, :, :]).reshape(n, n * lv), n


def best_response_power(
    inst: CodesignInstance, pi: np.ndarray, margin: float = FEAS_MARGIN, time_limit: float = np.inf
) -> np.ndarray | None:
    """Cheapest power policy for a fixed forklift policy subject to ``kappa(pi, u) <= threshold - margin`` (exact LP).

    :param inst: the instance.
    :param pi: forklift policy ``(N, M)``.
    :param margin: safety margin subtracted from the threshold.
    :param time_limit: seconds for the LP (HiGHS's own limit; cut short it gives ``None``).
    :return: ``u`` of shape ``(N, L)``, or ``None`` if no power policy certifies ``pi`` (or the LP was cut short).
    """
    n, lv = inst.n_states, inst.n_levels
    P_pi = policy_transition_matrix(inst.P, pi)
    d = inst.occupation(pi)
    c = inst.weight * (np.clip(d, 0.0, None)[:, None] * inst.channel.power_cost[None, :]).reshape(-1)
    top = float(np.max(np.abs(c)))
    c = c / top if top > 0 else c  # same minimisers; HiGHS reads costs >= 1e20 as infinite
    rhs = inst.threshold - margin
    A_ub, n_rows = power_rows(inst, P_pi)
    b_ub = np.full(n_rows, rhs)
    A_eq = np.kron(np.eye(n), np.ones((1, lv)))
    res = solve_dense(
        exact_highs(),
        c,
        np.vstack([A_ub, A_eq]),
        np.concatenate([np.full(b_ub.size, -np.inf), np.ones(n)]),
        np.concatenate([b_ub, np.ones(n)]),
        np.zeros(n * lv),
        np.ones(n * lv),
        time_limit,
    )
    if res.status != "optimal" or res.x is None:
        return None
    u = normalise_rows(res.x.reshape(n, lv))
    return u if inst.kappa(pi, u) <= inst.threshold else None
