"""Entry point of the co-design oracle: :func:`solve` and :class:`CodesignResult`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..certificate.core import CERT_TOL
from ..model import CodesignInstance
from .exact import (
    Candidate,
    candidate_from_pi,
    candidate_towards_least_outage,
    improve_by_outage,
    least_kappa,
    mdp_optimum,
    polish,
    row_kind,
)

#: The concrete backends (each with a certified lower bound); see :data:`BACKENDS`.
METHODS = ("mccormick", "ggp", "scip")
#: What ``solve(method=...)`` and the CLI accept: ``"auto"`` (the default) picks one of :data:`METHODS`.
SOLVE_METHODS = ("auto", *METHODS)
#: SLSQP polishing (dense, cubic in the variables) only below this many policy entries ``N (M + L)``.
POLISH_MAX_VARS = 200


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
    :param xi: ``xi_F(T)``, the small-gain threshold of the norm.
    :param nodes: B&B nodes solved (relaxations solved).
    :param seconds: wall-clock time.
    :param eps: variable floor used by the method (0 for mccormick).
    :param method: the backend actually used: ``"mccormick"``, ``"ggp"`` or ``"scip"`` (``"auto"`` resolved).
    :param history: ``{"lower_bound": [...], "upper_bound": [...]}`` per iteration.
    :param least_kappa: the least achievable kappa over all policy pairs.
    :param largest_feasible_T: the MATI of ``least_kappa`` (largest T for which the problem is feasible).
    :param info: method-specific diagnostics.
    :param threshold: the constraint's right-hand side ``kappa <= threshold`` (``xi_F(T)`` tightened by the bound level).
    :param bound: the ultimate bound ``B`` of the returned ``kappa`` (``None`` for a printed norm or when infeasible).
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
    threshold: float = float("nan")
    bound: float | None = None

    def to_json_dict(self) -> dict[str, Any]:
        """The docs/model.md, section 7 ``solve`` object (plus a few extra keys)."""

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
            "threshold": self.threshold,
            "bound": self.bound,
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


def _check_solve_args(method: str, abs_gap: float, rel_gap: float, max_nodes: int, time_limit: float) -> None:
    """Validate the arguments of :func:`solve` (one ``ValueError`` naming the first bad one).

    :param method: one of :data:`SOLVE_METHODS`.
    :param abs_gap: absolute gap tolerance, finite ``>= 0``.
    :param rel_gap: relative gap tolerance, finite ``>= 0`` (not both 0).
    :param max_nodes: node limit, an integer ``>= 0``.
    :param time_limit: seconds, finite ``>= 0``.
    """
    if method not in SOLVE_METHODS:
        raise ValueError(f"method: must be one of {SOLVE_METHODS}, got {method!r}")
    for name, v in (("abs_gap", abs_gap), ("rel_gap", rel_gap)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    if abs_gap == 0 and rel_gap == 0:
        raise ValueError("abs_gap, rel_gap: at least one must be > 0")
    for name, v in (("time_limit", time_limit),):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            raise ValueError(f"{name}: must be a finite number >= 0 (seconds), got {v!r}")
    if isinstance(max_nodes, bool) or not isinstance(max_nodes, (int, np.integer)) or max_nodes < 0:
        raise ValueError(f"max_nodes: must be an integer >= 0, got {max_nodes!r}")


def _infeasible(inst: CodesignInstance, k_min: float, T_max: float, seconds: float, eps: float, method: str) -> CodesignResult:
    """The result of an instance whose least kappa exceeds its threshold.

    :param inst: the instance.
    :param k_min: its least kappa.
    :param T_max: the largest feasible horizon (``inst.mati_of(k_min)``).
    :param seconds: time spent.
    :param eps: the method's floor.
    :param method: the method name.
    """
    return CodesignResult(
        status="infeasible",
        forklift_policy=None,
        power_policy=None,
        cost=None,
        lower_bound=None,
        gap=None,
        kappa=k_min,
        xi=inst.xi,
        nodes=0,
        seconds=seconds,
        eps=eps,
        method=method,
        history={"lower_bound": [], "upper_bound": []},
        least_kappa=k_min,
        largest_feasible_T=T_max,
        threshold=inst.threshold,
        bound=None,
    )


@dataclass(frozen=True)
class Backend:
    """One method of :func:`solve`, run after the shared preprocessing (infeasibility, slack, start pair).

    :param name: the method name.
    :param run: ``run(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, polish, options)``
        returning ``(output, info, eps)``; ``output`` has ``best``, ``lower_bound``, ``nodes``,
        ``history_lb``, ``history_ub``, ``closed``.
    :param options: the ``method_options`` it accepts (``None``: any, checked by the method itself).
    """

    name: str
    run: Callable[..., tuple[Any, dict[str, Any], float]]
    options: tuple[str, ...] | None = ()


def _run_mccormick(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, pol, options):
    """McCormick-LP spatial B&B (:func:`sddc_gym.codesign.mccormick.branch_and_bound`); arguments as :attr:`Backend.run`."""
    from .mccormick import BnBOutput, branch_and_bound, relaxation_too_large

    if relaxation_too_large(inst):
        out = BnBOutput(start, root_lb, 0, [root_lb], [start.cost], False)
        return (
            out,
            {"slack": False, "stopped": "McCormick relaxation too large for the dense LP path; bound is V_mdp + lambda min c_p"},
            0.0,
        )
    opts = dict(options or {})
    if not (opts.get("flow_rows") is None or isinstance(opts["flow_rows"], bool)):
        raise ValueError(f"method_options: flow_rows must be True, False or None (the default), got {opts['flow_rows']!r}")
    if not isinstance(opts.get("obbt", True), bool):
        raise ValueError(f"method_options: obbt must be True or False, got {opts['obbt']!r}")
    out = branch_and_bound(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, pol, **opts)
    return out, {"slack": False}, 0.0


def _run_ggp(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, pol, options):
    """The paper's GGP B&B (:func:`sddc_gym.codesign.ggp.ggp_branch_and_bound`); ``options`` are its keywords."""
    from .ggp import ggp_branch_and_bound

    out = ggp_branch_and_bound(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, pol, **options)
    return out, dict(out.info), out.eps


def _run_scip(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, pol, options):
    """SCIP's nonconvex QCQP (:func:`sddc_gym.codesign.scip.scip_branch_and_bound`); arguments as :attr:`Backend.run`."""
    from .scip import scip_branch_and_bound

    out = scip_branch_and_bound(inst, start, root_lb, abs_gap, rel_gap, max_nodes, seconds, progress, pol)
    return out, dict(out.info), 0.0


#: The method registry (cvxpy-style): name -> backend.
BACKENDS: dict[str, Backend] = {
    "mccormick": Backend("mccormick", _run_mccormick, ("products", "flow_rows", "obbt")),
    "ggp": Backend("ggp", _run_ggp, None),
    "scip": Backend("scip", _run_scip),
}

#: The rule of ``method="auto"``, the one place to re-tune it: per norm (``"*"``: any other), rungs
#: ``(largest N, method)`` tried in order. Decided from ``benchmarks/oracle_scaling.py`` (docs/oracle.md, "auto").
AUTO_RULE: dict[str, tuple[tuple[float, str], ...]] = {
    # benchmarks/oracle_scaling.py (docs/oracle.md, "auto"): McCormick beats SCIP on random N = 2..10 and, with the
    # flow rows, on every factory rung (rung 64: gap 6.7e-4 after 300 s against SCIP's 8.0e-3 after 600 s); beyond
    # MAX_DENSE_ENTRIES its LP is not built and SCIP takes over (choose_method)
    "*": ((float("inf"), "mccormick"),),
    # the printed norm: SCIP was 2.2x faster at N = 6; at N = 2..4 the two were within 0.1 s (one seed each)
    "paper": ((4, "mccormick"), (float("inf"), "scip")),
}


def choose_method(inst: CodesignInstance) -> tuple[str, str]:
    """The backend ``method="auto"`` uses for this instance, and why (from :data:`AUTO_RULE`).

    :param inst: the instance.
    :return: ``(method, reason)``.
    """
    rungs = AUTO_RULE.get(inst.norm, AUTO_RULE["*"])
    n = inst.n_states
    for largest, name in rungs:
        if n <= largest:
            reason = f"AUTO_RULE[{inst.norm if inst.norm in AUTO_RULE else '*'!r}]: N = {n} <= {largest:g} -> {name}"
            if name == "mccormick":
                from .mccormick import relaxation_too_large

                if relaxation_too_large(inst):
                    return "scip", reason + "; McCormick relaxation too large for the dense LP path -> scip"
            return name, reason
    return "scip", f"N = {n} beyond every rung of AUTO_RULE -> scip"


def solve(
    instance: CodesignInstance,
    method: str = "auto",
    abs_gap: float = 1e-6,
    rel_gap: float = 1e-4,
    max_nodes: int = 200_000,
    time_limit: float = 600.0,
    progress: bool = False,
    **method_options: Any,
) -> CodesignResult:
    """Globally solve Problem 2: minimise ``J(pi, u)`` s.t. ``kappa(pi, u) <= threshold`` (``inst.threshold``).

    Stops when ``UB - LB <= max(abs_gap, rel_gap * |UB|)``. Never raises on a feasible instance
    (least kappa ``<= threshold``): the least-kappa pair is always a feasible fallback, and the time
    limit covers every stage (preprocessing, polishing, branching); a run cut short returns the
    best pair found, a certified lower bound and the gap (status ``"limit"``). Every method shares the
    preprocessing (infeasibility by the least kappa, the slack check, the start pair) and returns a pair
    re-certified in the project's arithmetic.

    :param instance: the co-design instance.
    :param method: ``"auto"`` (default: the fastest method for the instance's size and norm, :func:`choose_method`),
        ``"mccormick"`` (McCormick-LP spatial B&B), ``"ggp"`` (the paper's GGP B&B) or ``"scip"`` (SCIP's nonconvex QCQP).
    :param abs_gap: absolute gap tolerance.
    :param rel_gap: relative gap tolerance.
    :param max_nodes: node limit.
    :param time_limit: wall-clock limit in seconds.
    :param progress: show a tqdm progress bar with the bounds.
    :param method_options: passed to the method (ggp: ``eps``, ``branching``, ``formulation``, ``restricted_every``, ...;
        see :func:`sddc_gym.codesign.ggp.ggp_branch_and_bound`; mccormick: ``products``, ``flow_rows``, ``obbt``, see
        :func:`sddc_gym.codesign.mccormick.branch_and_bound`).
    :return: the :class:`CodesignResult`; ``method`` is the backend used, ``info["auto"]`` says why when ``method="auto"``.
    """
    _check_solve_args(method, abs_gap, rel_gap, max_nodes, time_limit)
    t0 = time.perf_counter()
    deadline = t0 + float(time_limit)
    inst = instance
    auto_info: dict[str, Any] = {}
    if method == "auto":
        method, why = choose_method(inst)
        auto_info = {"auto": why}
    backend = BACKENDS[method]
    if backend.options is not None and set(method_options) - set(backend.options):
        raise ValueError(f"method_options: method {method!r} takes none of {sorted(set(method_options) - set(backend.options))}")
    thr = inst.threshold
    k_min, pi_k, u_k = least_kappa(inst)
    T_max = inst.mati_of(k_min)
    eps = float(method_options.get("eps", 0.0)) if method == "ggp" else 0.0
    if k_min > thr + CERT_TOL:
        res = _infeasible(inst, k_min, T_max, time.perf_counter() - t0, eps, method)
        return replace(res, info={**res.info, **auto_info})
    root_lb, pi0, u0 = unconstrained_bound(inst)
    if inst.kappa(pi0, u0) <= thr:  # constraint slack: the unconstrained optimum is certified
        cost = inst.cost(pi0, u0)
        cand0 = Candidate(cost, pi0, u0, inst.kappa(pi0, u0))
        return _finish(
            inst, cand0, min(root_lb, cost), 0, t0, eps, method, [root_lb], [cost], k_min, T_max, True, {"slack": True, **auto_info}
        )
    # any pair certified at least-kappa is feasible: start from the best response of its pi (cheaper
    # power where the constraint allows), else from the least-kappa pair itself (tolerance-aware)
    start = candidate_from_pi(inst, pi_k)
    if start is None:
        start = Candidate(inst.cost(pi_k, u_k), pi_k, u_k, k_min)
    small = inst.n_states * (inst.n_actions + inst.n_levels) <= POLISH_MAX_VARS
    by_outage = row_kind(inst) == "next"
    if by_outage:
        start = min([start, *_outage_starts(inst, deadline)], key=lambda c: c.cost)

    def pol(c: Candidate) -> Candidate:
        # next_state: alternate the two exact LPs (cheap); SLSQP is dense (cubic in the variables): only for small
        # instances; both only while time is left
        if by_outage and time.perf_counter() < deadline:
            c = improve_by_outage(inst, c)
        return polish(inst, c, deadline=deadline) if small and time.perf_counter() < deadline else c

    start = pol(start)
    remaining = deadline - time.perf_counter()
    if remaining <= 0 or max_nodes == 0:
        info = {"slack": False, "stopped": "time limit reached before branching" if remaining <= 0 else "max_nodes = 0", **auto_info}
        return _finish(inst, start, root_lb, 0, t0, eps, method, [root_lb], [start.cost], k_min, T_max, False, info)
    out, info, eps = backend.run(inst, start, root_lb, abs_gap, rel_gap, max_nodes, remaining, progress, pol, method_options)
    best = out.best if out.best is not None and out.best.cost <= start.cost else start
    info = {**info, **auto_info}
    return _finish(inst, best, out.lower_bound, out.nodes, t0, eps, method, out.history_lb, out.history_ub, k_min, T_max, out.closed, info)


#: Outage points of the next_state start heuristic: ``(1 - w) theta_max + w theta_min`` for these ``w``.
OUTAGE_START_WEIGHTS = (0.25, 0.5, 0.75, 1.0)


def _outage_starts(inst: CodesignInstance, deadline: float) -> list[Candidate]:
    """next_state start pairs: the exact LP at outages between the cheapest and the largest power, improved.

    The first ``w`` of :data:`OUTAGE_START_WEIGHTS` whose LP is feasible (:func:`.exact.candidate_towards_least_outage`
    from the cheapest power's outage) is improved by alternating the two exact LPs (:func:`.exact.improve_by_outage`);
    on factory rung 64 this gives J = 1.41849 in 0.15 s, where the least-kappa pair costs 1.69.

    :param inst: the instance (``next_state`` norm).
    :param deadline: a ``time.perf_counter()`` value; nothing starts after it.
    """
    if time.perf_counter() > deadline:
        return []
    cand = candidate_towards_least_outage(inst, inst.theta.max(axis=1), OUTAGE_START_WEIGHTS)
    if cand is None:
        return []
    return [improve_by_outage(inst, cand) if time.perf_counter() < deadline else cand]


def _finish(
    inst, cand: Candidate, lb: float, nodes: int, t0: float, eps: float, method: str, hl, hu, k_min, T_max, closed, info
) -> CodesignResult:
    cost = inst.cost(cand.pi, cand.u)  # re-evaluate exactly
    lb = float(min(lb, cost))
    k = inst.kappa(cand.pi, cand.u)
    return CodesignResult(
        status="optimal" if closed else "limit",
        forklift_policy=np.array(cand.pi),
        power_policy=np.array(cand.u),
        cost=cost,
        lower_bound=lb,
        gap=cost - lb,
        kappa=k,
        xi=inst.xi,
        nodes=nodes,
        seconds=time.perf_counter() - t0,
        eps=eps,
        method=method,
        history={"lower_bound": list(map(float, hl)), "upper_bound": list(map(float, hu))},
        least_kappa=k_min,
        largest_feasible_T=T_max,
        info=info,
        threshold=inst.threshold,
        bound=_finite_or_none(inst.bound(k)),
    )


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
