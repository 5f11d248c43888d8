"""Entry point of the co-design oracle: :func:`solve` and :class:`CodesignResult`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..certificate.core import CERT_TOL
from ..model import CodesignInstance
from .backend import NOT_STARTED, Backend, BackendInput, BackendResult
from .budget import Budget
from .candidates import Candidate, candidate_from_pi, candidate_towards_least_outage, improve_by_outage, pair_json, polish
from .checkpoint import Checkpoint, ProgressCallback, SavedSearch, search_settings
from .exact import least_kappa, mdp_optimum, row_kind
from .local_search import POLISH_MAX_VARS, improve_by_linearisation

#: The concrete backends (each with a certified lower bound); see :data:`BACKENDS`.
METHODS = ("mccormick", "ggp", "scip")
#: What ``solve(method=...)`` and the CLI accept: ``"auto"`` (the default) picks one of :data:`METHODS`.
SOLVE_METHODS = ("auto", *METHODS)


@dataclass(frozen=True)
class CodesignResult:
    """Answer of the oracle.

    :param status: ``"optimal"`` (gap closed), ``"infeasible"`` (least kappa > xi), or
        ``"limit"`` (node/time limit hit; the policy is feasible, the gap is open; ``stopped_in`` names the phase
        where the time ran out, if it did).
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
    :param stopped_in: the first phase (:data:`sddc_gym.codesign.budget.PHASES`) that found the time budget spent
        (``None``: the time limit never bound).
    :param stop_reason: why the solve ended before closing the gap (``None``: optimal): ``"infeasible: ..."``,
        ``"memory: ..."`` (a formulation refused as too large), ``"time: ..."`` or ``"nodes: ..."``.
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
    stopped_in: str | None = None
    stop_reason: str | None = None

    def to_json_dict(self) -> dict[str, Any]:
        """The docs/model.md, section 7 ``solve`` object (plus a few extra keys)."""
        return {
            "status": self.status,
            "cost": self.cost,
            "lower_bound": self.lower_bound,
            "gap": self.gap,
            **pair_json(self),
            "nodes": self.nodes,
            "seconds": self.seconds,
            "method": self.method,
            "eps": self.eps,
            "least_kappa": self.least_kappa,
            "largest_feasible_T": self.largest_feasible_T,
            "stopped_in": self.stopped_in,
            "stop_reason": self.stop_reason,
            # a resumed B&B: the nodes its checkpoint had bounded (counted in ``nodes``, not bounded again)
            **({"resumed_nodes": self.info["resumed_nodes"]} if "resumed_nodes" in self.info else {}),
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


@dataclass(frozen=True)
class _Presolved:
    """What every result of one solve shares: the instance, its least kappa, the clock and the method.

    :param inst: the instance.
    :param k_min: its least kappa.
    :param T_max: the largest feasible horizon (``inst.mati_of(k_min)``).
    :param t0: ``time.perf_counter()`` at the start of the solve (for ``seconds``, always wall-clock).
    :param method: the backend name.
    :param budget: the solve's budget (its ``stopped_in`` goes into the result).
    :param info: diagnostics every result carries (``auto``).
    """

    inst: CodesignInstance
    k_min: float
    T_max: float
    t0: float
    method: str
    budget: Budget
    info: dict[str, Any]

    def infeasible(self, eps: float) -> CodesignResult:
        """The result of an instance whose least kappa exceeds its threshold.

        :param eps: the method's floor.
        """
        inst = self.inst
        return CodesignResult(
            status="infeasible",
            forklift_policy=None,
            power_policy=None,
            cost=None,
            lower_bound=None,
            gap=None,
            kappa=self.k_min,
            xi=inst.xi,
            nodes=0,
            seconds=time.perf_counter() - self.t0,
            eps=eps,
            method=self.method,
            history={"lower_bound": [], "upper_bound": []},
            least_kappa=self.k_min,
            largest_feasible_T=self.T_max,
            info=dict(self.info),
            threshold=inst.threshold,
            bound=None,
            stopped_in=self.budget.stopped_in,
            stop_reason=f"infeasible: least kappa {self.k_min:.6g} > threshold {inst.threshold:.6g}",
        )

    def finish(self, cand: Candidate, out: BackendResult) -> CodesignResult:
        """The result for the pair ``cand`` (re-certified here) and a backend's bound, counters and diagnostics.

        :param cand: the pair returned (the better of the start pair and ``out.best``).
        :param out: the backend's result (or the shared preprocessing's, before any backend ran).
        """
        inst = self.inst
        cost = inst.cost(cand.pi, cand.u)  # re-evaluate exactly
        lb = float(min(out.lower_bound, cost))
        k = inst.kappa(cand.pi, cand.u)
        return CodesignResult(
            status="optimal" if out.closed else "limit",
            forklift_policy=np.array(cand.pi),
            power_policy=np.array(cand.u),
            cost=cost,
            lower_bound=lb,
            gap=cost - lb,
            kappa=k,
            xi=inst.xi,
            nodes=out.nodes,
            seconds=time.perf_counter() - self.t0,
            eps=out.eps,
            method=self.method,
            history={"lower_bound": list(map(float, out.history_lb)), "upper_bound": list(map(float, out.history_ub))},
            least_kappa=self.k_min,
            largest_feasible_T=self.T_max,
            info={**out.info, **self.info},
            threshold=inst.threshold,
            bound=_finite_or_none(inst.bound(k)),
            stopped_in=self.budget.stopped_in,
            stop_reason=None if out.closed else self.stop_reason(out.info, out.nodes),
        )

    def stop_reason(self, info: dict[str, Any], nodes: int) -> str:
        """Why a solve stopped with the gap open: a backend's refusal (memory), the time budget, else the node limit.

        :param info: the backend's diagnostics (``"stopped"``: its own reason).
        :param nodes: nodes solved.
        """
        stopped = info.get("stopped")
        if isinstance(stopped, str) and ("GB" in stopped or "too large" in stopped):
            return f"memory: {stopped}"
        if self.budget.stopped_in is not None or (isinstance(stopped, str) and "time" in stopped):
            return f"time: the time limit ran out in {self.budget.stopped_in or 'the backend'}"
        if isinstance(stopped, str) and "node" not in stopped:
            return f"stopped: {stopped}"
        return f"nodes: the node limit stopped the search after {nodes} nodes" + (f" ({stopped})" if isinstance(stopped, str) else "")


class McCormickBackend:
    """McCormick-LP spatial B&B (:func:`sddc_gym.codesign.mccormick.branch_and_bound`)."""

    name = "mccormick"
    options: tuple[str, ...] | None = ("products", "flow_rows", "obbt", "restarts", "workers", "address")

    def run(self, job: BackendInput) -> BackendResult:
        """See :meth:`.backend.Backend.run`; ``job.options``: ``products``, ``flow_rows``, ``obbt``, ``restarts``,
        ``workers``, ``address``.

        :param job: the input.
        """
        from .mccormick import branch_and_bound, relaxation_too_large
        from .parallel import check_workers

        opts = dict(job.options)
        if not (opts.get("flow_rows") is None or isinstance(opts["flow_rows"], bool)):
            raise ValueError(f"method_options: flow_rows must be True, False or None (the default), got {opts['flow_rows']!r}")
        if not isinstance(opts.get("obbt", True), bool):
            raise ValueError(f"method_options: obbt must be True or False, got {opts['obbt']!r}")
        r = opts.get("restarts")
        if not (r is None or (isinstance(r, (int, np.integer)) and not isinstance(r, bool) and r >= 0)):
            raise ValueError(f"method_options: restarts must be an integer >= 0 or None (the default), got {r!r}")
        if r and row_kind(job.instance) != "next":
            raise ValueError(f"method_options: restarts perturb per-state outages: next-state rows only, not norm {job.instance.norm!r}")
        check_workers(opts.get("workers", 1), opts.get("address"))
        if relaxation_too_large(job.instance):
            stopped = "McCormick relaxation too large for the dense LP path; bound is V_mdp + lambda min c_p"
            ub = job.start.cost if job.start is not None else np.inf
            return BackendResult(job.start, job.root_lb, 0, [job.root_lb], [ub], False, {"slack": False, "stopped": stopped})
        out = branch_and_bound(job, **opts)
        return replace(out, info={**out.info, "slack": False})


class GGPBackend:
    """The paper's GGP B&B (:func:`sddc_gym.codesign.ggp.ggp_branch_and_bound`); its options are that function's keywords."""

    name = "ggp"
    options: tuple[str, ...] | None = None

    def run(self, job: BackendInput) -> BackendResult:
        """See :meth:`.backend.Backend.run`.

        :param job: the input.
        """
        from .ggp import ggp_branch_and_bound

        return ggp_branch_and_bound(job, **job.options)


class ScipBackend:
    """SCIP's nonconvex QCQP (:func:`sddc_gym.codesign.scip.scip_branch_and_bound`); option ``flow_rows`` (next_state)."""

    name = "scip"
    options: tuple[str, ...] | None = ("flow_rows",)

    def run(self, job: BackendInput) -> BackendResult:
        """See :meth:`.backend.Backend.run`.

        :param job: the input.
        """
        if not isinstance(job.options.get("flow_rows", False), bool):
            raise ValueError(f"method_options: flow_rows must be True or False, got {job.options['flow_rows']!r}")
        if job.budget.expired("scip_build"):  # before importing pyscipopt (a few tenths of a second)
            return BackendResult.unstarted(job, {"slack": False, "scip_status": NOT_STARTED})
        from .scip import scip_branch_and_bound

        return scip_branch_and_bound(job)


#: The method registry (cvxpy-style): name -> backend (:class:`.backend.Backend`).
BACKENDS: dict[str, Backend] = {b.name: b for b in (McCormickBackend(), GGPBackend(), ScipBackend())}

#: The rule of ``method="auto"``, the one place to re-tune it: per norm (``"*"``: any other), rungs
#: ``(largest N, method)`` tried in order. Decided from ``benchmarks/oracle_scaling.py`` (docs/oracle.md, "auto").
AUTO_RULE: dict[str, tuple[tuple[float, str], ...]] = {
    # benchmarks/oracle_scaling.py (docs/oracle.md, "auto"): McCormick beats SCIP on random N = 2..10 and, with the
    # flow rows, on every factory rung (rung 64: gap 6.7e-4 after 300 s against SCIP's 8.0e-3 after 600 s; rung 128:
    # 1.3e-3 after 600 s against 1.1e-2 after 150 s; rung 256 closes at the root); where its LP is too large to be
    # built (relaxation_too_large) SCIP takes over (choose_method)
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
                from .mccormick_lp import relaxation_too_large

                if relaxation_too_large(inst):  # the McCormick backend refuses it
                    return "scip", reason + "; McCormick relaxation too large (relaxation_too_large) -> scip"
            return name, reason
    return "scip", f"N = {n} beyond every rung of AUTO_RULE -> scip"


def _resolve_method(inst: CodesignInstance, method: str, method_options: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The backend's name (``"auto"`` chosen by :func:`choose_method`) and the ``info`` saying why; checks the options."""
    auto_info: dict[str, Any] = {}
    if method == "auto":
        method, why = choose_method(inst)
        auto_info = {"auto": why}
    backend = BACKENDS[method]
    if backend.options is not None and set(method_options) - set(backend.options):
        raise ValueError(f"method_options: method {method!r} takes none of {sorted(set(method_options) - set(backend.options))}")
    return method, auto_info


def _bind_checkpoints(
    inst: CodesignInstance,
    method: str,
    abs_gap: float,
    rel_gap: float,
    method_options: dict[str, Any],
    checkpoint: Checkpoint | None,
    resume: SavedSearch | None,
) -> None:
    """Check a resume file against this search's settings and stamp them on the checkpoint (McCormick only)."""
    if checkpoint is None and resume is None:
        return
    if method != "mccormick":
        raise ValueError(f"checkpoint/resume: only method 'mccormick' saves its node queue, got method {method!r}")
    settings = search_settings(inst, method, abs_gap, rel_gap, method_options)
    if resume is not None:
        resume.check(settings)
    if checkpoint is not None:
        checkpoint.settings = settings


def solve(
    instance: CodesignInstance,
    method: str = "auto",
    abs_gap: float = 1e-6,
    rel_gap: float = 1e-4,
    max_nodes: int = 200_000,
    time_limit: float = 600.0,
    progress: bool = False,
    budget: Budget | None = None,
    on_progress: ProgressCallback | None = None,
    checkpoint: Checkpoint | None = None,
    resume: SavedSearch | None = None,
    **method_options: Any,
) -> CodesignResult:
    """Globally solve Problem 2: minimise ``J(pi, u)`` s.t. ``kappa(pi, u) <= threshold`` (``inst.threshold``).

    Stops when ``UB - LB <= max(abs_gap, rel_gap * |UB|)``. Never raises on a feasible instance
    (least kappa ``<= threshold``): the least-kappa pair is always a feasible fallback, and the time
    limit covers every stage (preprocessing, polishing, branching; one :class:`.budget.Budget` checked by
    each phase); a run cut short returns the best pair found, a certified lower bound and the gap (status
    ``"limit"``, ``stopped_in`` naming the phase). Every method shares the preprocessing (infeasibility by
    the least kappa, the slack check, the start pair) and returns a pair re-certified in the project's arithmetic.

    :param instance: the co-design instance.
    :param method: ``"auto"`` (default: the fastest method for the instance's size and norm, :func:`choose_method`),
        ``"mccormick"`` (McCormick-LP spatial B&B), ``"ggp"`` (the paper's GGP B&B) or ``"scip"`` (SCIP's nonconvex QCQP).
    :param abs_gap: absolute gap tolerance.
    :param rel_gap: relative gap tolerance.
    :param max_nodes: node limit.
    :param time_limit: wall-clock limit in seconds (ignored when ``budget`` is given).
    :param progress: show a tqdm progress bar with the bounds.
    :param budget: the time budget to use instead of ``time_limit`` (e.g. one with an injected clock); a fresh
        one per solve, since it records the phase it stopped in.
    :param on_progress: called between B&B nodes with a :class:`.checkpoint.Progress` (nodes, open nodes, incumbent,
        bound, gap, elapsed; McCormick and GGP); ``None``: no reports.
    :param checkpoint: save the B&B state (open nodes, incumbent, counters) to its file periodically and at the end
        (McCormick only; :class:`.checkpoint.Checkpoint`).
    :param resume: continue the B&B from a checkpoint (:func:`.checkpoint.load_checkpoint`) saved for the same
        instance, method, gaps and options (else ``ValueError`` naming the field); its nodes are not bounded again,
        ``nodes`` counts them and ``info["resumed_nodes"]`` says how many there were.
    :param method_options: passed to the method (ggp: ``eps``, ``branching``, ``formulation``, ``restricted_every``, ...;
        see :func:`sddc_gym.codesign.ggp.ggp_branch_and_bound`; mccormick: ``products``, ``flow_rows``, ``obbt``, ``restarts``,
        ``workers``, ``address``, see :func:`sddc_gym.codesign.mccormick.branch_and_bound`).
    :return: the :class:`CodesignResult`; ``method`` is the backend used, ``info["auto"]`` says why when ``method="auto"``.
    """
    _check_solve_args(method, abs_gap, rel_gap, max_nodes, time_limit)
    if budget is not None and not isinstance(budget, Budget):
        raise ValueError(f"budget: must be a sddc_gym.codesign.budget.Budget or None, got {type(budget).__name__}")
    t0 = time.perf_counter()
    budget = Budget(float(time_limit)) if budget is None else budget
    inst = instance
    method, auto_info = _resolve_method(inst, method, method_options)
    backend = BACKENDS[method]
    _bind_checkpoints(inst, method, abs_gap, rel_gap, method_options, checkpoint, resume)
    thr = inst.threshold
    # presolve, always run whatever the budget: the least kappa decides feasibility and gives the fallback pair,
    # the unconstrained optimum the root bound (and the answer when the constraint is slack)
    k_min, pi_k, u_k = least_kappa(inst)
    ctx = _Presolved(inst, k_min, inst.mati_of(k_min), t0, method, budget, auto_info)
    eps = float(method_options.get("eps", 0.0)) if method == "ggp" else 0.0
    if k_min > thr + CERT_TOL:
        return ctx.infeasible(eps)
    root_lb, pi0, u0 = unconstrained_bound(inst)
    if inst.kappa(pi0, u0) <= thr:  # constraint slack: the unconstrained optimum is certified
        cost = inst.cost(pi0, u0)
        cand0 = Candidate(cost, pi0, u0, inst.kappa(pi0, u0))
        return ctx.finish(cand0, BackendResult(cand0, min(root_lb, cost), 0, [root_lb], [cost], True, {"slack": True}, eps))
    start = Candidate(inst.cost(pi_k, u_k), pi_k, u_k, k_min)  # the least-kappa pair: feasible (tolerance-aware)
    if budget.expired("presolve"):
        return ctx.finish(start, _before_branching(start, root_lb, eps, "time limit reached in presolve"))
    start = _start_pair(inst, start, budget)
    small = inst.n_states * (inst.n_actions + inst.n_levels) <= POLISH_MAX_VARS
    by_outage = row_kind(inst) == "next"

    def pol(c: Candidate) -> Candidate:
        # next_state: alternate the two exact LPs, then the linearised steps of :mod:`.local_search`; then SLSQP on
        # small instances (dense, cubic in the variables); all check the budget
        if by_outage:
            c = improve_by_linearisation(inst, improve_by_outage(inst, c, budget), budget)
        return polish(inst, c, budget) if small else c

    start = pol(start)
    if max_nodes == 0:
        return ctx.finish(start, _before_branching(start, root_lb, eps, "max_nodes = 0"))
    job = BackendInput(
        inst, start, root_lb, abs_gap, rel_gap, max_nodes, budget, progress, pol, method_options, on_progress, checkpoint, resume
    )
    out = backend.run(job)
    best = out.best if out.best is not None and out.best.cost <= start.cost else start
    return ctx.finish(best, out)


def _before_branching(start: Candidate, root_lb: float, eps: float, why: str) -> BackendResult:
    """The shared preprocessing's own result when no backend runs: the start pair and the root bound.

    :param start: the start pair.
    :param root_lb: the root bound.
    :param eps: the method's floor.
    :param why: ``info["stopped"]``.
    """
    return BackendResult(start, root_lb, 0, [root_lb], [start.cost], False, {"slack": False, "stopped": why}, eps)


#: Outage points of the next_state start heuristic: ``(1 - w) theta_max + w theta_min`` for these ``w``.
OUTAGE_START_WEIGHTS = (0.25, 0.5, 0.75, 1.0)


def _start_pair(inst: CodesignInstance, fallback: Candidate, budget: Budget) -> Candidate:
    """The start pair: the cheapest of the least-kappa pair, its power best response and (next_state) the outage starts.

    Any pair certified at least kappa is feasible: the best response of its ``pi`` (phase ``"start"``) buys cheaper
    power where the constraint allows. ``next_state`` adds the exact LP at outages between the cheapest and the largest
    power: the first ``w`` of :data:`OUTAGE_START_WEIGHTS` whose LP is feasible
    (:func:`.candidates.candidate_towards_least_outage` from the cheapest power's outage, phase ``"line_search"``),
    improved by alternating the two exact LPs (:func:`.candidates.improve_by_outage`); on factory rung 64 this gives
    J = 1.41849 in 0.15 s, where the least-kappa pair costs 1.69.

    :param inst: the instance.
    :param fallback: the least-kappa pair.
    :param budget: the solve's budget; each step is skipped once it is spent.
    """
    start = fallback
    if not budget.expired("start"):
        start = candidate_from_pi(inst, fallback.pi, budget) or fallback
    if row_kind(inst) != "next":
        return start
    cand = candidate_towards_least_outage(inst, inst.theta.max(axis=1), OUTAGE_START_WEIGHTS, budget)
    if cand is None:
        return start
    return min([start, improve_by_outage(inst, cand, budget)], key=lambda c: c.cost)


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
