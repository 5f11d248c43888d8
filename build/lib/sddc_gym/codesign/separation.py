"""Separation design, the paper's baseline (docs/model.md, section 6).

1. Forklift alone: ``pi_sep`` minimises ``sum delta c`` (LP on occupation measures).
2. Radio, worst case over the forklift: ``u_sep`` minimises ``lambda sum_s d_sep[s] c_p . u[s]``
   subject to, for every row, the certificate with ``max_a P[a][s][s']`` in place of ``P_pi[s][s']`` (LP).
   ``next_state``: for every ``s``, ``max_a sum_s' P[a][s][s'] theta_eff[s'] <= threshold`` (exact worst
   case over the forklift, one row per ``(s, a)``).
3. Sequential: ``u`` best-responding to ``pi_sep`` under ``kappa(pi_sep, u) <= threshold`` (LP).

Every constraint uses the instance's ``threshold`` (``xi_F(T)``, tightened by the bound level).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..certificate.core import CERT_TOL
from ..model import CodesignInstance
from .candidates import pair_json
from .exact import best_response_power, mdp_optimum, normalise_rows, row_kind, solve_lp


@dataclass(frozen=True)
class DesignResult:
    """One separation design.

    :param status: ``"optimal"`` or ``"infeasible"``.
    :param cost: ``J(pi, u)`` (``None`` if infeasible).
    :param forklift_policy: ``pi`` (``None`` if infeasible).
    :param power_policy: ``u`` (``None`` if infeasible).
    :param kappa: ``kappa(pi, u)`` of the design; when infeasible, the least value its
        constraint can reach (maximum power / uniform power in mode paper).
    :param xi: ``xi_F(T)``.
    :param threshold: the constraint's right-hand side (``xi_F(T)`` tightened by the bound level).
    :param bound: the ultimate bound ``B`` of the design's ``kappa`` (``None`` for a printed norm or when infeasible).
    """

    status: str
    cost: float | None
    forklift_policy: np.ndarray | None
    power_policy: np.ndarray | None
    kappa: float
    xi: float
    threshold: float = float("nan")
    bound: float | None = None

    def to_json_dict(self) -> dict[str, Any]:
        """JSON object with the docs/model.md, section 7 keys."""
        return {"status": self.status, "cost": self.cost, **pair_json(self)}


@dataclass(frozen=True)
class SeparationResult:
    """Worst-case separation design plus the sequential variant.

    :param worst_case: ``u`` certified against every forklift behaviour.
    :param sequential: ``u`` best-responding to ``pi_sep``.
    :param mdp_cost: ``sum delta c`` of ``pi_sep`` (the forklift's own optimum).
    """

    worst_case: DesignResult
    sequential: DesignResult
    mdp_cost: float

    def to_json_dict(self) -> dict[str, Any]:
        """docs/model.md, section 7 ``separation`` object: worst case at top level, ``sequential`` nested."""
        out = self.worst_case.to_json_dict()
        out["sequential"] = self.sequential.to_json_dict()
        out["mdp_cost"] = self.mdp_cost
        return out


def worst_case_rows(inst: CodesignInstance) -> np.ndarray:
    """``Pmax[s][s'] = max_a P[a][s][s']``, the worst-case transition weights."""
    return inst.P.max(axis=0)


def scaled_objective(c: np.ndarray) -> np.ndarray:
    """``c / max|c|`` (or ``c`` if it is all zero): the same minimisers, whatever the scale of ``lambda``.

    The power LPs minimise ``lambda sum_s d[s] c_p . u[s]``; HiGHS reads a cost of ``1e20`` or more as
    infinite, so with a huge ``lambda`` (``1e20``, ``1e308``) the unscaled LP fails and both designs
    would be reported infeasible although ``lambda`` cannot change feasibility. Scaling by a
    positive number changes neither the feasible set nor the minimisers; costs are then
    re-evaluated exactly with :meth:`CodesignInstance.cost`.

    :param c: objective vector (finite).
    """
    c = np.asarray(c, dtype=float)
    top = float(np.max(np.abs(c))) if c.size else 0.0
    return c / top if top > 0 else c


def separation(instance: CodesignInstance) -> SeparationResult:
    """Both separation designs of docs/model.md, section 6.

    ``lambda`` only scales the power LPs' objectives, so they are solved with the objective
    normalised (:func:`scaled_objective`): any finite ``lambda`` works.

    :param instance: the co-design instance.
    """
    inst = instance
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    pi_sep, v_mdp = mdp_optimum(inst)
    d_sep = inst.occupation(pi_sep)
    W = worst_case_rows(inst)  # [s][s']
    xi_T = inst.xi
    thr = inst.threshold
    c = scaled_objective(inst.weight * (d_sep[:, None] * inst.channel.power_cost[None, :]).reshape(-1))
    A_eq = np.kron(np.eye(n), np.ones((1, lv)))
    u_min = np.zeros((n, lv))
    u_min[np.arange(n), np.argmin(inst.theta, axis=1)] = 1.0
    if row_kind(inst) == "source":
        A_ub = (W.T[:, :, None] * inst.theta[None, :, :]).reshape(n, n * lv)
        least_wc = float(np.max(W.T @ inst.theta.min(axis=1)))
    elif row_kind(inst) == "next":
        # row s is a convex combination over a of (P[a] theta_eff)[s]: its worst case is the max over a
        PA = inst.P.reshape(m * n, n)  # rows (a, s)
        A_ub = (PA[:, :, None] * inst.theta[None, :, :]).reshape(m * n, n * lv)
        least_wc = float(np.max(PA @ inst.theta.min(axis=1)))
    else:
        r = W.T @ inst.theta.sum(axis=1)
        A_ub = np.diag(np.repeat(r, lv))
        u_min = np.full((n, lv), 1.0 / lv)
        least_wc = float(np.max(r) / lv)
    b_ub = np.full(A_ub.shape[0], thr)
    res = solve_lp(c, A_ub, b_ub, A_eq, np.ones(n), [(0.0, 1.0)] * (n * lv))
    u_wc = normalise_rows(res.x.reshape(n, lv)) if res.status == 0 else None
    if u_wc is not None and inst.kappa(pi_sep, u_wc) <= thr + CERT_TOL:
        k = inst.kappa(pi_sep, u_wc)
        wc = DesignResult("optimal", inst.cost(pi_sep, u_wc), pi_sep, u_wc, k, xi_T, thr, inst.bound(k))
    else:
        wc = DesignResult("infeasible", None, None, None, least_wc, xi_T, thr, None)
    u_seq = best_response_power(inst, pi_sep)
    if u_seq is not None:
        k = inst.kappa(pi_sep, u_seq)
        seq = DesignResult("optimal", inst.cost(pi_sep, u_seq), pi_sep, u_seq, k, xi_T, thr, inst.bound(k))
    else:
        seq = DesignResult("infeasible", None, None, None, inst.kappa(pi_sep, u_min), xi_T, thr, None)
    return SeparationResult(worst_case=wc, sequential=seq, mdp_cost=v_mdp)
