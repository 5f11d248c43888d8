"""``method="scip"``: the co-design problem as a nonconvex QCQP solved globally by SCIP (pyscipopt).

Formulation (docs/oracle.md, "The SCIP backend"): policies ``pi[s][a]``, ``u[s][l]`` (rows on the simplex),
the discounted occupation ``d[s]`` on the flow polytope and the occupation measures ``delta = d pi``,
``y = d u`` (bilinear equalities), so the cost ``sum c delta + lambda sum c_p y`` is linear. The
certificate rows are bilinear through linear auxiliaries with few products:

* ``aggregated`` / ``aggregated_factor``: ``t[s] = theta[s] . u[s]``; row ``s'``: ``sum_{s,a} P[a][s][s'] pi[s][a] t[s]``,
* ``next_state``: ``q[s][a] = sum_s' P[a][s][s'] theta[s'] . u[s']``; row ``s``: ``sum_a pi[s][a] q[s][a]``,
* ``paper``: ``r[s'] = sum_{s,a} P[a][s][s'] (sum_l theta[s][l]) pi[s][a]``; row ``(s', l')``: ``u[s'][l'] r[s']``,

each ``<= inst.threshold``. SCIP's dual bound is a lower bound on this problem up to its tolerances;
its solutions satisfy the rows only up to its feasibility tolerance, so every returned pair is
re-certified here in the project's arithmetic (``inst.kappa``) and repaired by the exact power best
response of its ``pi`` (:func:`sddc_gym.codesign.candidates.candidate_from_pi`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pyscipopt import SCIP_EVENTTYPE, Eventhdlr, Model, quicksum

from ..model import CodesignInstance
from .backend import NOT_STARTED, BackendInput, BackendResult, gap_tolerance
from .budget import Budget
from .candidates import Candidate, candidate_from_pi
from .exact import least_kappa, normalise_rows, row_kind

#: SCIP's primal solutions tried for repair (best first).
MAX_REPAIR_SOLS = 5
#: SCIP stops at this fraction of the requested gaps, so that the small cost increase of the exact repair
#: (of the order of SCIP's feasibility tolerance) does not reopen the gap.
GAP_SAFETY = 0.5
#: Steps ``t`` of the repair's line search ``pi_t = (1 - t) pi_scip + t pi_kmin`` (``t = 1`` is always certifiable).
REPAIR_STEPS = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)


class _BoundTracker(Eventhdlr):
    """Records SCIP's (dual, primal) bounds when they move; drives the optional progress bar.

    :param bar: a tqdm bar or ``None``.
    """

    def __init__(self, root_lb: float, start_ub: float, bar: Any = None) -> None:
        self.root_lb, self.start_ub, self.bar = root_lb, start_ub, bar
        self.lb: list[float] = []
        self.ub: list[float] = []
        self._last_draw = 0.0

    def eventinit(self) -> None:
        for ev in (SCIP_EVENTTYPE.BESTSOLFOUND, SCIP_EVENTTYPE.NODESOLVED):
            self.model.catchEvent(ev, self)

    def eventexit(self) -> None:
        for ev in (SCIP_EVENTTYPE.BESTSOLFOUND, SCIP_EVENTTYPE.NODESOLVED):
            self.model.dropEvent(ev, self)

    def eventexec(self, event: Any) -> dict:
        # both stay valid bounds: the prior root bound and the prior (exactly certified) incumbent
        lb = max(self.root_lb, float(self.model.getDualbound()))
        ub = min(self.start_ub, float(self.model.getPrimalbound()))
        if not self.lb or lb != self.lb[-1] or ub != self.ub[-1]:
            self.lb.append(lb)
            self.ub.append(ub)
        now = time.perf_counter()
        if self.bar is not None and now - self._last_draw >= 0.5:  # redraw at most twice a second
            self._last_draw = now
            self.bar.n = int(self.model.getNNodes())
            self.bar.set_postfix(LB=f"{lb:.6g}", UB=f"{ub:.6g}", refresh=False)
            self.bar.refresh()
        return {}


def _add_rows(inst: CodesignInstance, mdl: Model, add: Callable[[Any], None], pi: dict, u: dict) -> dict:
    """Add the certificate rows ``<= inst.threshold`` and their linear auxiliaries to the model.

    :param inst: the instance.
    :param mdl: the model.
    :param add: adds one constraint (and checks the budget).
    :param pi: ``pi[s, a]`` variables.
    :param u: ``u[s, l]`` variables.
    :return: the auxiliaries, ``{name: (vars dict, value function of (pi, u))}``.
    """
    thr = float(inst.threshold)
    P, th = inst.P, inst.theta
    M, N, _ = P.shape
    L = th.shape[1]
    S, A, Lr = range(N), range(M), range(L)
    if row_kind(inst) == "pair":
        tot = th.sum(axis=1)
        r_ub = np.einsum("sz,s->z", P.max(axis=0), tot)  # r[s'] <= sum_s max_a P[a][s][s'] tot[s]
        r = {z: mdl.addVar(lb=0.0, ub=float(r_ub[z]), name=f"r_{z}") for z in S}
        for z in S:
            add(r[z] == quicksum(float(P[a, s, z] * tot[s]) * pi[s, a] for s in S for a in A if P[a, s, z] != 0.0))
            for lp in Lr:
                add(u[z, lp] * r[z] <= thr)
        return {"r": (r, lambda p, v: np.einsum("asz,s,sa->z", P, tot, p))}
    t = {s: mdl.addVar(lb=float(th[s].min()), ub=float(th[s].max()), name=f"t_{s}") for s in S}
    for s in S:
        add(t[s] == quicksum(float(th[s, l]) * u[s, l] for l in Lr))

    def t_val(p, v):
        return np.einsum("sl,sl->s", th, v)

    if row_kind(inst) == "next":
        q = {
            (s, a): mdl.addVar(lb=float(P[a, s] @ th.min(axis=1)), ub=float(P[a, s] @ th.max(axis=1)), name=f"q_{s}_{a}")
            for s in S
            for a in A
        }
        for s in S:
            for a in A:
                add(q[s, a] == quicksum(float(P[a, s, z]) * t[z] for z in S if P[a, s, z] != 0.0))
            add(quicksum(pi[s, a] * q[s, a] for a in A) <= thr)
        return {"t": (t, t_val), "q": (q, lambda p, v: np.einsum("asz,z->sa", P, t_val(p, v)))}
    for z in S:
        add(quicksum(float(P[a, s, z]) * pi[s, a] * t[s] for s in S for a in A if P[a, s, z] != 0.0) <= thr)
    return {"t": (t, t_val)}


class _BuildTimeout(Exception):
    """The budget ran out while the model was being built."""


def _add_flow_rows(inst: CodesignInstance, mdl: Model, add: Callable[[Any], None], var: dict[str, Any]) -> dict:
    """next_state: the McCormick method's flow rows (docs/oracle.md, "The flow rows"), so SCIP gets the same formulation.

    ``F[s][s'] = sum_a P[a][s][s'] delta[s][a]`` (linear), ``X[s][s'] = F[s][s'] t[s']`` (bilinear) on the support of
    ``P``; row ``s`` in occupation form ``sum_s' X[s][s'] <= threshold d[s]`` and the flow equality of ``s'`` times
    ``t[s']``: ``alpha sum_s X[s][s'] = sum_l theta[s'][l] y[s'][l] - (1 - alpha) D0[s'] t[s']``. Both are exact.

    :param inst: the instance (``next_state``).
    :param mdl: the model.
    :param add: adds one constraint (and checks the budget).
    :param var: the model's variables (``delta``, ``d``, ``y`` and the auxiliary ``t``).
    :return: the auxiliaries ``F`` and ``X`` as ``{name: (vars dict, value function of (pi, u))}``.
    """
    P, th, thr, al = inst.P, inst.theta, float(inst.threshold), inst.alpha
    M, N, _ = P.shape
    d0 = (1.0 - al) * inst.mdp.initial
    de, d, y, t = var["delta"], var["d"], var["y"], var["aux"]["t"][0]
    src, dst = np.nonzero(np.any(P > 0, axis=0))
    pairs = [(int(s), int(z)) for s, z in zip(src, dst)]
    F: dict[tuple[int, int], Any] = {(s, z): mdl.addVar(lb=0.0, ub=1.0, name=f"F_{s}_{z}") for s, z in pairs}
    X: dict[tuple[int, int], Any] = {(s, z): mdl.addVar(lb=0.0, ub=1.0, name=f"X_{s}_{z}") for s, z in pairs}
    for s, z in pairs:
        add(F[s, z] == quicksum(float(P[a, s, z]) * de[s, a] for a in range(M) if P[a, s, z] != 0.0))
        add(X[s, z] == F[s, z] * t[z])
    for i in range(N):
        add(quicksum(X[i, int(z)] for z in dst[src == i]) <= thr * d[i])
    for j in range(N):
        z_val = quicksum(float(th[j, l]) * y[j, l] for l in range(th.shape[1]))
        add(al * quicksum(X[int(s), j] for s in src[dst == j]) == z_val - float(d0[j]) * t[j])

    def f_val(p: np.ndarray, v: np.ndarray) -> np.ndarray:
        out = np.zeros((N, N))
        out[src, dst] = np.einsum("ap,pa->p", P[:, src, dst], inst.occupation(p)[src, None] * p[src])
        return out

    def x_val(p: np.ndarray, v: np.ndarray) -> np.ndarray:
        return f_val(p, v) * np.einsum("sl,sl->s", th, v)[None, :]

    return {"F": (F, f_val), "X": (X, x_val)}


def build_scip_model(inst: CodesignInstance, budget: Budget | None = None, flow_rows: bool = False) -> tuple[Model, dict[str, Any]]:
    """The SCIP model of the instance (rows ``<= inst.threshold``), output hidden.

    :param inst: the instance.
    :param budget: the solve's budget (phase ``"scip_build"``, checked before each constraint; once spent,
        building stops with ``_BuildTimeout``; ``None``: unlimited).
    :param flow_rows: next_state: add the McCormick method's flow rows (:func:`_add_flow_rows`), so that a
        comparison with ``method="mccormick"`` is one of search, not of modelling.
    :return: ``(model, variables)`` with keys ``pi``, ``u``, ``d``, ``delta``, ``y`` and the auxiliaries.
    """
    P, c, cp = inst.P, inst.mdp.cost, inst.channel.power_cost
    M, N, _ = P.shape
    L = inst.n_levels
    S, A, Lr = range(N), range(M), range(L)
    mdl = Model("codesign")
    mdl.hideOutput()
    budget = Budget.unlimited() if budget is None else budget

    def add(cons: Any) -> None:  # large instances take seconds to build: honour the time limit here too
        if budget.expired("scip_build"):
            raise _BuildTimeout
        mdl.addCons(cons)

    pi = {(s, a): mdl.addVar(lb=0.0, ub=1.0, name=f"pi_{s}_{a}") for s in S for a in A}
    u = {(s, l): mdl.addVar(lb=0.0, ub=1.0, name=f"u_{s}_{l}") for s in S for l in Lr}
    d0 = (1.0 - inst.alpha) * inst.mdp.initial  # d >= (1 - alpha) D0: valid and tightens the products
    d = {s: mdl.addVar(lb=float(d0[s]), ub=1.0, name=f"d_{s}") for s in S}
    de = {(s, a): mdl.addVar(lb=0.0, ub=1.0, name=f"delta_{s}_{a}") for s in S for a in A}
    y = {(s, l): mdl.addVar(lb=0.0, ub=1.0, name=f"y_{s}_{l}") for s in S for l in Lr}
    for s in S:
        add(quicksum(pi[s, a] for a in A) == 1)
        add(quicksum(u[s, l] for l in Lr) == 1)
        add(quicksum(de[s, a] for a in A) == d[s])
        add(quicksum(y[s, l] for l in Lr) == d[s])
        for a in A:
            add(de[s, a] == d[s] * pi[s, a])
        for l in Lr:
            add(y[s, l] == d[s] * u[s, l])
    for z in S:
        inflow = quicksum(float(P[a, s, z]) * de[s, a] for s in S for a in A if P[a, s, z] != 0.0)
        add(d[z] - inst.alpha * inflow == float(d0[z]))
    add(quicksum(d[s] for s in S) == 1)  # implied by the flow rows; helps SCIP's propagation
    aux = _add_rows(inst, mdl, add, pi, u)
    if flow_rows and row_kind(inst) == "next":
        aux.update(_add_flow_rows(inst, mdl, add, {"delta": de, "d": d, "y": y, "aux": aux}))
    mdl.setObjective(
        quicksum(float(c[s, a]) * de[s, a] for s in S for a in A)
        + float(inst.weight) * quicksum(float(cp[l]) * y[s, l] for s in S for l in Lr),
        "minimize",
    )
    return mdl, {"pi": pi, "u": u, "d": d, "delta": de, "y": y, "aux": aux}


def _add_start(inst: CodesignInstance, mdl: Model, var: dict[str, Any], cand: Candidate) -> None:
    """Hand a feasible pair to SCIP as its first incumbent (all variables set consistently).

    :param inst: the instance.
    :param mdl: the model.
    :param var: its variables.
    :param cand: the pair.
    """
    pi, u = cand.pi, cand.u
    d = inst.occupation(pi)
    vals = {"pi": pi, "u": u, "d": d, "delta": d[:, None] * pi, "y": d[:, None] * u}
    sol = mdl.createSol()
    for key in ("pi", "u", "d", "delta", "y"):
        for idx, v in var[key].items():
            mdl.setSolVal(sol, v, float(vals[key][idx]))
    for vs, fn in var["aux"].values():
        x = fn(pi, u)
        for idx, v in vs.items():
            mdl.setSolVal(sol, v, float(x[idx]))
    mdl.addSol(sol, free=True)


def _repair_pi(inst: CodesignInstance, pi: np.ndarray, pi_k: np.ndarray) -> Candidate | None:
    """The power best response of ``pi``; if none certifies it, of the first ``(1 - t) pi + t pi_k`` that works.

    SCIP's ``pi`` may sit just past the edge where no power policy certifies it (e.g. ``paper``: ``r[s'] / L``
    just above the threshold); moving it towards the least-kappa forklift policy ``pi_k`` by ``t`` (of the
    order of the violation) brings it back at a cost of the same order.

    :param inst: the instance.
    :param pi: SCIP's forklift policy.
    :param pi_k: the least-kappa forklift policy.
    """
    cand = candidate_from_pi(inst, pi)
    for t in REPAIR_STEPS if cand is None else ():
        cand = candidate_from_pi(inst, (1.0 - t) * pi + t * pi_k)
        if cand is not None:
            break
    return cand


def _repair(inst: CodesignInstance, mdl: Model, var: dict[str, Any], start_ub: float, budget: Budget) -> tuple[Candidate | None, int]:
    """The cheapest exactly certified pair among SCIP's best solutions (as given, or repaired).

    Each repair is a power LP (seconds on hundreds of states), so the time limit covers it too: once the
    budget is spent (phase ``"scip_repair"``) only SCIP's best solution is repaired, and only if SCIP claims
    it beats the start pair.

    :param inst: the instance.
    :param mdl: the solved model.
    :param var: its variables.
    :param start_ub: cost of the start pair the caller keeps as its fallback.
    :param budget: the solve's budget.
    :return: ``(candidate or None, how many of SCIP's pairs violated kappa <= threshold as given)``.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    pi_k = least_kappa(inst)[1]
    best: Candidate | None = None
    violated = 0
    for i, sol in enumerate(mdl.getSols()[:MAX_REPAIR_SOLS]):
        late = budget.expired("scip_repair")
        if late and (i > 0 or mdl.getSolObjVal(sol) >= start_ub):
            break
        pi = normalise_rows(np.array([[mdl.getSolVal(sol, var["pi"][s, a]) for a in range(m)] for s in range(n)]))
        u = normalise_rows(np.array([[mdl.getSolVal(sol, var["u"][s, l]) for l in range(lv)] for s in range(n)]))
        k = inst.kappa(pi, u)
        options = [_repair_pi(inst, pi, pi_k)]
        if k <= inst.threshold:
            options.append(Candidate(inst.cost(pi, u), pi, u, k))
        else:
            violated += 1
        for cand in options:
            if cand is not None and (best is None or cand.cost < best.cost):
                best = cand
    return best, violated


def scip_branch_and_bound(job: BackendInput) -> BackendResult:
    """Solve the instance with SCIP; the returned pair is exactly certified (``inst.kappa <= threshold``).

    The budget's phases here: ``"scip_build"`` (model building included in the limit), ``"scip_solve"``
    (SCIP gets the remaining time as ``limits/time``) and ``"scip_repair"``.

    :param job: the instance (known feasible), the start pair handed to SCIP, bounds, limits (``max_nodes``:
        SCIP's node limit), budget, progress bar (SCIP's dual and primal bounds) and the polish of the repaired pair;
        ``job.options["flow_rows"]`` (default ``False``): the flow rows of :func:`_add_flow_rows` (next_state).
    """
    inst, incumbent, root_lb, budget = job.instance, job.start, job.root_lb, job.budget
    abs_gap, rel_gap = job.abs_gap, job.rel_gap
    start_ub = incumbent.cost if incumbent is not None else np.inf
    try:
        mdl, var = build_scip_model(inst, budget, bool(job.options.get("flow_rows", False)))
    except _BuildTimeout:
        return BackendResult.unstarted(job, {"slack": False, "scip_status": NOT_STARTED})
    if incumbent is not None:
        _add_start(inst, mdl, var, incumbent)
    bar = None
    if job.progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc=f"scip {inst.norm}", unit="node", leave=False)
    tracker = _BoundTracker(root_lb, start_ub, bar)
    mdl.includeEventhdlr(tracker, "codesign_bounds", "records SCIP's bounds for the oracle's history")
    mdl.setParam("limits/gap", GAP_SAFETY * rel_gap)
    mdl.setParam("limits/absgap", GAP_SAFETY * abs_gap)
    mdl.setParam("limits/nodes", int(job.max_nodes))
    solved = not budget.expired("scip_solve")  # SCIP's getters crash on a model that never reached solving
    info: dict[str, Any] = {"slack": False, "scip_version": str(mdl.version())}
    if solved:
        remaining = budget.remaining()
        if np.isfinite(remaining):
            mdl.setParam("limits/time", remaining)
        mdl.optimize()
        status = str(mdl.getStatus())
    else:
        status = NOT_STARTED
    if bar is not None:
        bar.close()
    dual = float(mdl.getDualbound()) if solved else -np.inf
    # SCIP "infeasible" on a feasible instance can only be a tolerance artefact: keep the prior bound only
    lb = root_lb if status == "infeasible" or not np.isfinite(dual) else max(root_lb, dual)
    best, violated = _repair(inst, mdl, var, start_ub, budget) if solved else (None, 0)
    if best is not None and job.polish is not None:
        best = job.polish(best)
    if incumbent is not None and (best is None or incumbent.cost < best.cost):
        best = incumbent
    ub = best.cost if best is not None else np.inf
    lb = min(lb, ub)
    primal = float(mdl.getPrimalbound()) if solved else np.inf
    info.update(scip_status=status, scip_dual_bound=dual, scip_primal_bound=primal, scip_violated=violated)
    hl, hu = [root_lb, *tracker.lb, lb], [start_ub, *tracker.ub, ub]
    nodes = int(mdl.getNNodes()) if solved else 0
    return BackendResult(best, float(lb), nodes, hl, hu, bool(ub - lb <= gap_tolerance(ub, abs_gap, rel_gap)), info)
