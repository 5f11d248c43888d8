"""The linearised local search (:mod:`sddc_gym.codesign.local_search`) against independent computations.

* its power-cost lines against the cheapest power mix solved as an LP by SciPy, from its definition;
* its pairs re-certified from scratch (next_state rows and cost by a dense solve of the occupation measure);
* its cost against the certified lower bound of the oracle (nothing may beat it) on factory rung 8;
* its restarts on a random instance where the steps stop 1.3 % above the optimum and the restarts reach it.
"""

import numpy as np
import pytest
from scipy.optimize import linprog

from sddc_gym.codesign import random_instance, solve
from sddc_gym.codesign.budget import Budget
from sddc_gym.codesign.candidates import candidate_towards_least_outage, improve_by_outage
from sddc_gym.codesign.local_search import improve_by_linearisation, power_cost_lines, restart, restart_from_perturbations
from sddc_gym.codesign.solver import OUTAGE_START_WEIGHTS
from sddc_gym.factory import rung_instance


def _rows_and_cost(inst, pi, u):
    """next_state rows ``sum_s' P_pi[s][s'] theta_eff[s']`` and the discounted cost, from the definitions."""
    P_pi = np.einsum("sa,ast->st", pi, inst.P)
    teff = (u * inst.theta).sum(axis=1)
    d = (1 - inst.alpha) * np.linalg.solve(np.eye(inst.n_states) - inst.alpha * P_pi.T, inst.mdp.initial)
    return P_pi @ teff, float(d @ ((pi * inst.mdp.cost).sum(axis=1) + inst.weight * u @ inst.channel.power_cost))


def _fixed_point(inst):
    """Where the start heuristic's alternation of the two exact LPs stops (the search's input in ``solve``)."""
    start = candidate_towards_least_outage(inst, inst.theta.max(axis=1), OUTAGE_START_WEIGHTS, Budget.unlimited())
    assert start is not None
    return improve_by_outage(inst, start, Budget.unlimited(), rounds=50)


@pytest.mark.parametrize("seed", [0, 1])
def test_power_cost_lines_are_the_cheapest_power_lp(seed):
    inst = random_instance(6, 3, 4, seed, norm="next_state")
    states, intercept, slope = power_cost_lines(inst)
    rng = np.random.default_rng(seed)
    cp = inst.channel.power_cost
    for s in range(inst.n_states):
        th = inst.theta[s]
        for t in rng.uniform(th.min(), th.max(), size=5):
            lp = linprog(cp, A_ub=th[None], b_ub=[t], A_eq=np.ones((1, th.size)), b_eq=[1.0], bounds=(0, 1), method="highs")
            assert lp.status == 0
            lines = intercept[states == s] + slope[states == s] * t
            assert lines.max() == pytest.approx(lp.fun, abs=1e-9)


def test_it_leaves_the_alternations_fixed_point_and_stays_certified():
    inst = rung_instance(8)
    start = _fixed_point(inst)
    best = improve_by_linearisation(inst, start, Budget.unlimited())
    rows, cost = _rows_and_cost(inst, best.pi, best.u)
    assert rows.max() <= inst.threshold + 1e-9
    assert cost == pytest.approx(best.cost, rel=1e-10)
    assert cost < start.cost * (1 - 1e-3)  # measured: 0.67216 -> 0.66182
    # the oracle's certified bound holds every feasible pair; the search reaches it here (rung 8's optimum)
    oracle = solve(inst, rel_gap=1e-6)
    assert oracle.status == "optimal"
    assert cost >= oracle.lower_bound - 1e-9
    assert cost == pytest.approx(oracle.lower_bound, rel=1e-5)


def test_a_spent_budget_returns_the_input():
    inst = rung_instance(8)
    start = _fixed_point(inst)
    budget = Budget(0.0)
    assert improve_by_linearisation(inst, start, budget) is start
    assert budget.stopped_in == "local_search"


def test_no_steps_returns_the_input():
    inst = rung_instance(4)
    start = _fixed_point(inst)
    assert improve_by_linearisation(inst, start, Budget.unlimited(), max_steps=0) is start


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"radius": 0.0}, "radius"),
        ({"radius": float("nan")}, "radius"),
        ({"max_steps": -1}, "max_steps"),
        ({"max_steps": 1.5}, "max_steps"),
    ],
)
def test_bad_options_name_the_field(kw, field):
    inst = rung_instance(4)
    with pytest.raises(ValueError, match=f"^{field}: "):
        improve_by_linearisation(inst, _fixed_point(inst), Budget.unlimited(), **kw)


def _stuck():
    """A random instance where the steps stop above the optimum (measured: 1.49237 against 1.47327), and that point."""
    inst = random_instance(5, 3, 3, 1, tightness=0.5, norm="next_state")
    return inst, improve_by_linearisation(inst, _fixed_point(inst), Budget.unlimited())


def test_restarts_leave_the_steps_local_optimum_for_the_certified_optimum():
    inst, stuck = _stuck()
    oracle = solve(inst, rel_gap=1e-6)
    assert oracle.status == "optimal"
    assert stuck.cost > oracle.lower_bound * (1 + 1e-2)  # the steps alone stop 1 % or more above the optimum
    best = restart_from_perturbations(inst, stuck, Budget.unlimited())
    rows, cost = _rows_and_cost(inst, best.pi, best.u)
    assert rows.max() <= inst.threshold + 1e-9
    assert cost == pytest.approx(best.cost, rel=1e-10)
    assert cost >= oracle.lower_bound - 1e-9
    assert cost == pytest.approx(oracle.lower_bound, rel=1e-5)

    # the same seed, the same search, however the restarts are shared out (here run in reverse order); no restarts: the input
    def backwards(ix):
        return [restart(inst, stuck, i, Budget.unlimited()) for i in ix[::-1]][::-1]

    again = restart_from_perturbations(inst, stuck, Budget.unlimited(), run=backwards)
    assert np.array_equal(again.pi, best.pi) and np.array_equal(again.u, best.u)
    assert restart_from_perturbations(inst, stuck, Budget.unlimited(), restarts=0) is stuck


def test_restarts_on_a_spent_budget_return_the_input():
    inst, stuck = _stuck()
    budget = Budget(0.0)
    assert restart_from_perturbations(inst, stuck, budget) is stuck
    assert budget.stopped_in == "local_search"


@pytest.mark.parametrize(
    "kw,field",
    [({"restarts": -1}, "restarts"), ({"restarts": 2.0}, "restarts"), ({"seed": -1}, "seed"), ({"seed": True}, "seed")],
)
def test_bad_restart_options_name_the_field(kw, field):
    inst = rung_instance(4)
    with pytest.raises(ValueError, match=f"^{field}: "):
        restart_from_perturbations(inst, _fixed_point(inst), Budget.unlimited(), **kw)


def test_small_instances_polish_with_the_steps_too():
    """``solve``'s polish runs the linearised steps on instances SLSQP also polishes (``N (M + L) <= 200``).

    Here the alternation of the two exact LPs stops 15 % above SCIP's certified optimum and the steps reach it, so the
    polished start pair (no branching) is the optimum. SLSQP alone (one BLAS thread) stays at the alternation's 0.8672.
    Before, random dense N = 24 ended its 600 s search 2.5e-4 above SCIP's pair, which the steps reach from the
    search's incumbent (docs/oracle.md).
    """
    inst = random_instance(4, 3, 3, 5, tightness=0.5, norm="next_state")
    scip = solve(inst, method="scip", rel_gap=1e-5, time_limit=60)
    assert scip.status == "optimal"
    stuck = _fixed_point(inst)
    assert stuck.cost > 1.1 * scip.cost
    assert improve_by_linearisation(inst, stuck, Budget.unlimited()).cost <= scip.cost * (1 + 1e-6)
    started = solve(inst, method="mccormick", max_nodes=0)  # the start pair and its polish only
    assert started.nodes == 0 and started.cost <= scip.cost * (1 + 1e-6)
    rows, cost = _rows_and_cost(inst, started.forklift_policy, started.power_policy)
    assert rows.max() <= inst.threshold + 1e-9 and abs(cost - started.cost) <= 1e-9
