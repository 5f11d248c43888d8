"""Separation design, the paper's baseline (MODEL.md section 6).

1. Forklift alone: ``pi_sep`` minimises ``sum delta c`` (LP on occupation measures).
2. Radio, worst case over the forklift: ``u_sep`` minimises ``lambda sum_s d_sep[s] c_p . u[s]``
   subject to, for every row, the certificate with ``max_a P[a][s][s']`` in place of ``P_pi[s][s']`` (LP).
3. Sequential: ``u`` best-responding to ``pi_sep`` under ``kappa(pi_sep, u) <= xi`` (LP).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .exact import best_response_power, mdp_optimum, normalise_rows, solve_lp
from .problem import CodesignInstance


@dataclass(frozen=True)
class DesignResult:
    """One separation design.

    :param status: ``"optimal"`` or ``"infeasible"``.
    :param cost: ``J(pi, u)`` (``None`` if infeasible).
    :param forklift_policy: ``pi`` (``None`` if infeasible).
    :param power_policy: ``u`` (``None`` if infeasible).
    :param kappa: ``kappa(pi, u)`` of the design; when infeasible, the least value its
        constraint can reach (maximum power / uniform power in mode paper).
    :param xi: ``xi(T)``.
    """

    status: str
    cost: float | None
    forklift_policy: np.ndarray | None
    power_policy: np.ndarray | None
    kappa: float
    xi: float

    def to_json_dict(self) -> dict[str, Any]:
        """JSON object with the MODEL.md section 7 keys."""
        arr = lambda a: None if a is None else np.asarray(a).tolist()  # noqa: E731
        return {"status": self.status, "cost": self.cost, "forklift_policy": arr(self.forklift_policy),
                "power_policy": arr(self.power_policy), "kappa": self.kappa, "xi": self.xi}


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
        """MODEL.md section 7 ``separation`` object: worst case at top level, ``sequential`` nested."""
        out = self.worst_case.to_json_dict()
        out["sequential"] = self.sequential.to_json_dict()
        out["mdp_cost"] = self.mdp_cost
        return out


def worst_case_rows(inst: CodesignInstance) -> np.ndarray:
    """``Pmax[s][s'] = max_a P[a][s][s']``, the worst-case transition weights."""
    return inst.P.max(axis=0)


def separation(instance: CodesignInstance) -> SeparationResult:
    """Both separation designs of MODEL.md section 6.

    :param instance: the co-design instance.
    """
    inst = instance
    n, lv = inst.n_states, inst.n_levels
    pi_sep, v_mdp = mdp_optimum(inst)
    d_sep = inst.occupation(pi_sep)
    W = worst_case_rows(inst)  # [s][s']
    xi_T = inst.xi
    c = inst.weight * (d_sep[:, None] * inst.channel.power_cost[None, :]).reshape(-1)
    A_eq = np.kron(np.eye(n), np.ones((1, lv)))
    if inst.norm == "aggregated":
        A_ub = (W.T[:, :, None] * inst.theta[None, :, :]).reshape(n, n * lv)
        b_ub = np.full(n, xi_T)
        u_min = np.zeros((n, lv))
        u_min[:, -1] = 1.0
        least_wc = float(np.max(W.T @ inst.theta.min(axis=1)))
    else:
        r = W.T @ inst.theta.sum(axis=1)
        A_ub = np.diag(np.repeat(r, lv))
        b_ub = np.full(n * lv, xi_T)
        u_min = np.full((n, lv), 1.0 / lv)
        least_wc = float(np.max(r) / lv)
    res = solve_lp(c, A_ub, b_ub, A_eq, np.ones(n), [(0.0, 1.0)] * (n * lv))
    if res.status == 0:
        u_wc = normalise_rows(res.x.reshape(n, lv))
        wc = DesignResult("optimal", inst.cost(pi_sep, u_wc), pi_sep, u_wc, inst.kappa(pi_sep, u_wc), xi_T)
    else:
        wc = DesignResult("infeasible", None, None, None, least_wc, xi_T)
    u_seq = best_response_power(inst, pi_sep)
    if u_seq is not None:
        seq = DesignResult("optimal", inst.cost(pi_sep, u_seq), pi_sep, u_seq, inst.kappa(pi_sep, u_seq), xi_T)
    else:
        seq = DesignResult("infeasible", None, None, None, inst.kappa(pi_sep, u_min), xi_T)
    return SeparationResult(worst_case=wc, sequential=seq, mdp_cost=v_mdp)
