"""Entry point of the co-design oracle: :func:`solve` and :class:`CodesignResult`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .exact import Candidate, least_kappa, mdp_optimum, polish
from .problem import CodesignInstance

METHODS = ("mccormick", "ggp")


@dataclass(frozen=True)
class CodesignResult:
    """Answer of the oracle.

    :param status: ``"optimal"`` (gap closed), ``"infeasible"`` (least kappa > xi), or
        ``"limit"`` (node/time limit hit; the policy is feasible, the gap is open).
    :param forklift_policy: ``pi`` (N x M) or ``None`` when infeasible.
    :param power_policy: ``u`` (N x L) or ``None`` when infeasible.
    :param cost: exact ``J(pi, u)`` of the returned pair (``None`` when infeasible).
    :param lower_bound: certified lower bound on the optimum (``None`` when infeasible).
    :param gap: ``cost - lower_bound`` (``None`` when infeasible).
    :param kappa: ``kappa`` of the returned pair; when infeasible, the least achievable kappa.
    :param xi: ``xi(T)``.
    :param nodes: B&B nodes solved (relaxations solved).
    :param seconds: wall-clock time.
    :param eps: variable floor used by the method (0 for mccormick).
    :param method: ``"mccormick"`` or ``"ggp"``.
    :param history: ``{"lower_bound": [...], "upper_bound": [...]}`` per iteration.
    :param least_kappa: the least achievable kappa over all policy pairs.
    :param largest_feasible_T: the MATI of ``least_kappa`` (largest T for which the problem is feasible).
    :param info: method-specific diagnostics.
    """

    status: str
    forklift_policy: np.ndarray | None
    power_policy: np.ndarray | None
    cost: float | None
    lower_bound: float | None
    gap: float | None
    kappa: float
    xi: float
    nodes: int
    seconds: float
    eps: float
    method: str
    history: dict[str, list[float]] = field(default_factory=dict)
    least_kappa: float = float("nan")
    largest_feasible_T: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)

    def to_json_dict(self) -> dict[str, Any]:
        """The MODEL.md section 7 ``solve`` object (plus a few extra keys)."""

        def arr(a):
            return None if a is None else np.asarray(a).tolist()

        return {
            "status": self.status,
            "cost": self.cost,
            "lower_bound": self.lower_bound,
            "gap": self.gap,
            "forklift_policy": arr(self.forklift_policy),
            "power_policy": arr(self.power_policy),
            "kappa": self.kappa,
            "xi": self.xi,
            "nodes": self.nodes,
            "seconds": self.seconds,
            "method": self.method,
            "eps": self.eps,
            "least_kappa": self.least_kappa,
            "largest_feasible_T": self.largest_feasible_T,
        }


def unconstrained_bound(inst: CodesignInstance) -> tuple[float, np.ndarray, np.ndarray]:
    """Valid lower bound ``V_mdp + lambda min_l c_p[l]`` (``sum_s d[s] = 1``) and the pair attaining it.

    If that pair is certified the constraint is slack and the pair is optimal.

    :param inst: the instance.
    """
    pi, v = mdp_optimum(inst)
    lv = inst.n_levels
    u = np.zeros((inst.n_states, lv))
    u[:, int(np.argmin(inst.channel.power_cost))] = 1.0
    return v + inst.weight * float(inst.channel.power_cost.min()), pi, u


def solve(
    instance: CodesignInstance,
    method: str = "mccormick",
    abs_gap: float = 1e-6,
    rel_gap: float = 1e-4,
    max_nodes: int = 200_000,
    time_limit: float = 600.0,
    progress: bool = False,
    **method_options: Any,
) -> CodesignResult:
    """Globally solve Problem 2: minimise ``J(pi, u)`` s.t. ``kappa(pi, u) <= xi(T)``.

    Stops when ``UB - LB <= max(abs_gap, rel_gap * |UB|)``.

    :param instance: the co-design instance.
    :param method: ``"mccormick"`` (default, McCormick-LP spatial B&B) or ``"ggp"`` (the paper's GGP B&B).
    :param abs_gap: absolute gap tolerance.
    :param rel_gap: relative gap tolerance.
    :param max_nodes: node limit.
    :param time_limit: wall-clock limit in seconds.
    :param progress: show a tqdm progress bar.
    :param method_options: passed to the method (ggp: ``eps``, ``branching``, ``formulation``, ``restricted_every``, ...;
        see :func:`sddc_gym.codesign.ggp.ggp_branch_and_bound`).
    :return: the :class:`CodesignResult`.
    """
    if method not in METHODS:
        raise ValueError(f"method: must be one of {METHODS}, got {method!r}")
    for name, v in (("abs_gap", abs_gap), ("rel_gap", rel_gap)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    if abs_gap == 0 and rel_gap == 0:
        raise ValueError("abs_gap, rel_gap: at least one must be > 0")
    t0 = time.perf_counter()
    inst = instance
    xi_T = inst.xi
    k_min, pi_k, u_k = least_kappa(inst)
    T_max = inst.mati_of(k_min)
    eps = float(method_options.get("eps", 0.0)) if method == "ggp" else 0.0
    if k_min > xi_T:
        return CodesignResult(
            status="infeasible", forklift_policy=None, power_policy=None, cost=None, lower_bound=None, gap=None,
            kappa=k_min, xi=xi_T, nodes=0, seconds=time.perf_counter() - t0, eps=eps, method=method,
            history={"lower_bound": [], "upper_bound": []}, least_kappa=k_min, largest_feasible_T=T_max,
        )
    root_lb, pi0, u0 = unconstrained_bound(inst)
    if inst.kappa(pi0, u0) <= xi_T:  # constraint slack: the unconstrained optimum is certified
        cost = inst.cost(pi0, u0)
        return _finish(inst, Candidate(cost, pi0, u0, inst.kappa(pi0, u0)), min(root_lb, cost), 0, t0, eps, method,
                       [root_lb], [cost], k_min, T_max, True, {"slack": True})
    # any pair certified at least-kappa is feasible: start from it (best response of its pi), then polish
    from .exact import candidate_from_pi

    start = candidate_from_pi(inst, pi_k)
    pol = (lambda c: polish(inst, c))
    if start is not None:
        start = pol(start)
    if method == "mccormick":
        from .mccormick import branch_and_bound

        out = branch_and_bound(inst, start, root_lb, abs_gap, rel_gap, max_nodes, time_limit, progress, pol)
        info: dict[str, Any] = {"slack": False}
    else:
        from .ggp import ggp_branch_and_bound

        out = ggp_branch_and_bound(inst, start, root_lb, abs_gap, rel_gap, max_nodes, time_limit, progress, pol, **method_options)
        info = dict(out.info)
        eps = out.eps
    if out.best is None:  # pragma: no cover - least-kappa pair is always a fallback
        raise RuntimeError("no feasible point found although least kappa <= xi")
    return _finish(inst, out.best, out.lower_bound, out.nodes, t0, eps, method, out.history_lb, out.history_ub, k_min, T_max, out.closed, info)


def _finish(inst, cand: Candidate, lb: float, nodes: int, t0: float, eps: float, method: str, hl, hu, k_min, T_max, closed, info) -> CodesignResult:
    cost = inst.cost(cand.pi, cand.u)  # re-evaluate exactly
    lb = float(min(lb, cost))
    return CodesignResult(
        status="optimal" if closed else "limit",
        forklift_policy=np.array(cand.pi), power_policy=np.array(cand.u), cost=cost, lower_bound=lb, gap=cost - lb,
        kappa=inst.kappa(cand.pi, cand.u), xi=inst.xi, nodes=nodes, seconds=time.perf_counter() - t0, eps=eps,
        method=method, history={"lower_bound": list(map(float, hl)), "upper_bound": list(map(float, hu))},
        least_kappa=k_min, largest_feasible_T=T_max, info=info,
    )
