"""The oracle's time budget (sddc_gym.codesign.budget): every phase of a solve stops at its first check.

A fake clock advances by a fixed step per reading, so a solve reads it at the same points every run, whatever
the machine's load. A first run with a deadline that never binds records the reading at each phase's first
check; a second run with the deadline just below that reading is interrupted exactly there. No wall-clock time
is asserted; every solve here is bounded by its node limit as well.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sddc_gym.certificate import get_norm
from sddc_gym.codesign import paper_instance, random_instance, solve
from sddc_gym.codesign.budget import PHASES, Budget
from sddc_gym.factory import rung_instance

#: Fake seconds per clock reading. Before the interrupted phase every LP still gets at least STEP / 2 of its
#: own (HiGHS, SCIP) limit, far above what these small LPs need, so the run up to there repeats the first one.
STEP = 100.0
#: A deadline that never binds but keeps the clock read (an infinite budget skips the clock).
NEVER = 1e12


class StepClock:
    """A clock that advances by ``step`` seconds at every reading."""

    def __init__(self, step: float = STEP) -> None:
        self.now, self.step, self.readings = 0.0, step, 0

    def __call__(self) -> float:
        self.now += self.step
        self.readings += 1
        return self.now


def record(inst, **kw):
    """A solve that the budget never stops, and the fake clock's reading at each phase's first check in it."""
    budget = Budget(NEVER, clock=StepClock())
    res = solve(inst, budget=budget, **kw)
    assert res.stopped_in is None and budget.stopped_in is None
    return res, budget.first_checks


def interrupted(inst, phase: str, reading: float, **kw):
    """Solve ``inst`` with the budget running out at the check where the fake clock reads ``reading``."""
    # the budget's creation reads the clock once (STEP); the deadline sits half a step below the phase's reading
    budget = Budget(reading - STEP / 2 - STEP, clock=StepClock())
    return solve(inst, budget=budget, **kw), budget


def value_iteration_bound(inst) -> float:
    """``V_mdp + lambda min c_p`` by value iteration (a valid bound on every pair's cost, computed from scratch)."""
    V = np.zeros(inst.n_states)
    for _ in range(2000):
        V = np.min(inst.mdp.cost + inst.alpha * np.einsum("ast,t->sa", inst.P, V), axis=1)
    return float((1 - inst.alpha) * inst.mdp.initial @ V + inst.weight * inst.channel.power_cost.min())


def next_state_kappa(inst, pi, u) -> float:
    """``max_s sum_s' P_pi[s][s'] theta_eff[s']`` by hand (the ``next_state`` certificate)."""
    P_pi = np.einsum("sa,ast->st", pi, inst.P)
    return float(np.max(P_pi @ (u * inst.theta).sum(axis=1)))


def assert_valid_answer(inst, res, reference) -> None:
    """A certified pair, a valid lower bound and the gap between them; consistent with a full solve's bounds."""
    assert res.cost is not None and res.lower_bound is not None
    pi, u = res.forklift_policy, res.power_policy
    assert np.allclose(pi.sum(axis=1), 1.0) and np.allclose(u.sum(axis=1), 1.0) and pi.min() >= 0 and u.min() >= 0
    kappa = next_state_kappa(inst, pi, u) if get_norm(inst.norm).row_kind == "next" else res.kappa
    assert kappa == pytest.approx(res.kappa, abs=1e-12) and kappa <= res.threshold + 1e-12
    assert res.lower_bound <= res.cost and res.gap == pytest.approx(res.cost - res.lower_bound, abs=1e-12)
    # a valid bound lies below every feasible pair's cost, and a feasible pair costs at least any valid bound
    assert res.lower_bound <= reference.cost + 1e-9 and res.cost >= reference.lower_bound - 1e-9


def small_next_state():
    # its flow-row search strong-branches before 40 nodes and is still open at 40 (seed 2 closed in 13 nodes once warm
    # starts priced by Devex, strong-branching only at the last node, so cutting it there left nothing open)
    return random_instance(3, 3, 3, seed=1, norm="next_state")


#: ``(phase, instance, solve keywords)``: every phase of :data:`PHASES`, each on a small instance that reaches it.
CASES = [
    ("presolve", paper_instance, {}),
    ("start", paper_instance, {}),
    ("line_search", paper_instance, {}),
    ("improve_by_outage", paper_instance, {}),
    ("local_search", lambda: rung_instance(64), {"max_nodes": 0}),  # beyond POLISH_MAX_VARS; the start pair only
    ("polish", paper_instance, {}),
    ("occupation_bounds", paper_instance, {}),
    ("relaxation", paper_instance, {}),
    ("obbt", paper_instance, {}),
    ("bnb", paper_instance, {}),
    ("strong_branching", small_next_state, {"method": "mccormick", "flow_rows": True, "max_nodes": 40}),
    ("ggp", paper_instance, {"method": "ggp", "max_nodes": 20}),
    ("scip_build", paper_instance, {"method": "scip"}),
    ("scip_solve", paper_instance, {"method": "scip"}),
    ("scip_repair", paper_instance, {"method": "scip"}),
]


def test_every_phase_has_a_case():
    assert sorted(p for p, _, _ in CASES) == sorted(PHASES)


@pytest.mark.parametrize("phase,make,kw", CASES, ids=[c[0] for c in CASES])
def test_each_phase_stops_at_its_first_check(phase, make, kw):
    inst = make()
    kw = {"max_nodes": 300, **kw}
    reference, checks = record(inst, **kw)
    assert phase in checks, f"{phase} not reached: {checks}"
    res, budget = interrupted(inst, phase, checks[phase], **kw)
    assert res.stopped_in == budget.stopped_in == phase
    tol = max(1e-6, 1e-4 * abs(res.cost))
    # before or during the search the gap stays open; SCIP may have closed it before its repair was cut short
    assert res.status == ("optimal" if phase == "scip_repair" and res.gap <= tol else "limit")
    assert_valid_answer(inst, res, reference)


@pytest.mark.parametrize("norm", ["aggregated", "aggregated_factor", "paper"])
def test_other_norms_stop_in_presolve_and_polish(norm):
    inst = paper_instance(norm=norm, profile="proven-emulation")  # at T = 0.005 every norm has a feasible threshold
    reference, checks = record(inst, max_nodes=300)
    for phase in ("presolve", "polish"):
        res, _ = interrupted(inst, phase, checks[phase], max_nodes=300)
        assert res.stopped_in == phase and res.status == "limit"
        assert_valid_answer(inst, res, reference)


def test_factory_rung_stops_in_the_node_loop():
    inst = rung_instance(8)
    reference, checks = record(inst, max_nodes=300)
    assert {"line_search", "occupation_bounds", "obbt", "bnb"} <= set(checks)
    for phase in ("line_search", "obbt"):
        res, _ = interrupted(inst, phase, checks[phase], max_nodes=300)
        assert res.stopped_in == phase and res.status == "limit"
        assert_valid_answer(inst, res, reference)


def test_a_spent_budget_answers_from_the_least_kappa_pair():
    inst = paper_instance()
    res = solve(inst, budget=Budget(0.0, clock=StepClock()))
    assert res.stopped_in == "presolve" and res.status == "limit" and res.nodes == 0
    # independent: the least-kappa pair of next_state picks, per state, the action of least P[a] theta_min
    theta_min = inst.theta.min(axis=1)
    best_action = np.argmin(inst.P @ theta_min, axis=0)
    np.testing.assert_array_equal(res.forklift_policy, np.eye(inst.n_actions)[best_action])
    assert res.lower_bound == pytest.approx(value_iteration_bound(inst), abs=1e-9)


def test_budget_records_the_first_phase_only():
    clock = StepClock(1.0)
    budget = Budget(2.5, clock=clock)  # reads 1; deadline 3.5
    assert not budget.expired("presolve") and not budget.expired("start")  # readings 2, 3
    assert budget.remaining() == 0.0  # reading 4: past the deadline, never negative
    assert budget.expired("bnb") and budget.expired("polish")
    assert budget.stopped_in == "bnb"
    assert budget.first_checks == {"presolve": 2.0, "start": 3.0, "bnb": 5.0, "polish": 6.0}


def test_budget_remaining_and_unlimited():
    budget = Budget(10.0, clock=StepClock(1.0))  # reads 1: deadline 11
    assert budget.remaining() == 9.0  # reading 2
    assert budget.elapsed() == 2.0  # reading 3, started at 1
    assert Budget.unlimited().remaining() == math.inf and not Budget.unlimited().expired("bnb")
    spent = Budget(0.0, clock=StepClock(1.0))
    assert spent.remaining() == 0.0 and spent.expired("presolve")


@pytest.mark.parametrize("seconds", [-1.0, float("nan"), True, "5"])
def test_budget_rejects_bad_seconds(seconds):
    with pytest.raises(ValueError, match="seconds"):
        Budget(seconds)


def test_budget_rejects_unknown_phase_and_solve_a_non_budget():
    with pytest.raises(ValueError, match="phase"):
        Budget(1.0).expired("lunch")
    with pytest.raises(ValueError, match="budget"):
        solve(paper_instance(), budget=5.0)
