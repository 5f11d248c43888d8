"""The generic branch-and-bound driver (sddc_gym.codesign.bnb) on a toy problem with a known optimum, and
McCormick vs GGP vs a brute-force grid on a tiny co-design instance."""

import time

import numpy as np
import pytest

from sddc_gym.codesign import random_instance, solve
from sddc_gym.codesign.bnb import best_first, gap_tolerance
from sddc_gym.codesign.budget import Budget
from sddc_gym.codesign.candidates import Candidate

CURVATURE = 44.0  # f'' = 12 x^2 - 4 <= 44 on [-2, 2]


def f(x):
    """A 1-D nonconvex function with two basins on [-2, 2]; the deeper one is near x = -1."""
    return (x**2 - 1.0) ** 2 + 0.3 * x


F_MIN = float(np.min(f(np.linspace(-2.0, 2.0, 2_000_001))))  # brute force (grid step 2e-6, error ~1e-10)


class FakeClock:
    """A clock that moves only when a node model spends time on it (load-independent)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Interval:
    """Node model: an interval, the bound ``min f(ends) - M w^2 / 8`` (``f >= chord - M (x - lo)(hi - x) / 2``), bisection."""

    def __init__(self, delay: float = 0.0, min_width: float = 0.0):
        self.delay, self.min_width = delay, min_width
        self.budgets: list[Budget] = []
        self.late: list[bool] = []  # per bound call: did it start after the deadline?
        self.clock: FakeClock | None = None  # when set, a bound spends `delay` on it instead of sleeping

    def bound(self, node, budget):
        self.budgets.append(budget)
        self.late.append(budget.clock() > budget.deadline)
        if self.delay and self.clock is not None:
            self.clock.now += self.delay
        elif self.delay:
            time.sleep(self.delay)
        lo, hi = node
        return min(f(lo), f(hi)) - CURVATURE * (hi - lo) ** 2 / 8.0, 0.5 * (lo + hi)

    def branch(self, node, x, ub):
        lo, hi = node
        if hi - lo <= self.min_width:
            return None
        return [(lo, x), (x, hi)]

    def candidate(self, x, ub):
        return Candidate(cost=float(f(x)), pi=np.array([[x]]), u=np.array([[1.0]]), kappa=0.0)


def run(model=None, **kw):
    args = dict(root_lb=-np.inf, abs_gap=1e-8, rel_gap=0.0, max_nodes=100_000, budget=Budget(30.0))
    args.update(kw)
    return best_first(model or Interval(), (-2.0, 2.0), None, **args)


def test_driver_finds_the_known_optimum_and_certifies_it():
    out = run()
    assert out.closed
    assert out.best is not None and out.best.cost == pytest.approx(F_MIN, abs=1e-7)
    assert out.best.pi[0, 0] == pytest.approx(-1.0, abs=0.05)  # the deeper basin, not the one near +1
    assert out.lower_bound <= F_MIN + 1e-12
    assert out.best.cost - out.lower_bound <= 1e-8
    assert np.all(np.diff(out.history_lb) >= -1e-12)  # best-first: the global bound never falls
    assert np.all(np.diff(out.history_ub) <= 0)


@pytest.mark.parametrize("abs_gap,rel_gap", [(0.05, 0.0), (0.0, 0.01), (1e-3, 1e-2)])
def test_gap_rule(abs_gap, rel_gap):
    out = run(abs_gap=abs_gap, rel_gap=rel_gap)
    tight = run()
    assert out.closed and out.nodes < tight.nodes  # a looser gap stops earlier
    assert out.best.cost - out.lower_bound <= max(abs_gap, rel_gap * abs(out.best.cost)) + 1e-15
    assert out.lower_bound <= F_MIN + 1e-12 <= out.best.cost + 1e-12
    assert gap_tolerance(out.best.cost, abs_gap, rel_gap) == max(abs_gap, rel_gap * abs(out.best.cost))
    assert gap_tolerance(np.inf, abs_gap, rel_gap) == 0.0


def test_node_limit_returns_incumbent_and_valid_bound():
    out = run(max_nodes=7)
    assert not out.closed
    assert out.nodes <= 7 + 1  # the limit is checked between expansions (two children each)
    assert out.best is not None and out.lower_bound <= F_MIN + 1e-12 <= out.best.cost + 1e-12


def test_time_limit_is_honoured_and_passed_down():
    # counts, not a stopwatch: however loaded the machine, the deadline is checked before each expansion,
    # so at most one expansion (two children) is bounded after it
    model = Interval(delay=0.02)
    model.clock = clock = FakeClock()
    budget = Budget(0.3, clock=clock)
    out = run(model, budget=budget)
    # 0.02 per node on the fake clock: the loop checks the budget between expansions, so at most one expansion
    # (two nodes) starts after the deadline, and the search stops short of the optimum's node count
    assert not out.closed and out.nodes == len(model.late) < run().nodes
    assert sum(model.late) <= 2 and budget.stopped_in == "bnb"
    assert all(b is budget for b in model.budgets)
    assert out.best is not None and out.lower_bound <= F_MIN + 1e-12 <= out.best.cost + 1e-12
    # a deadline already passed: no node is solved, the caller's bound comes back
    late = run(Interval(), root_lb=-7.0, budget=Budget(0.0, clock=iter(range(10)).__next__))
    assert late.nodes == 0 and late.lower_bound == -7.0 and late.best is None and not late.closed


def test_unsplittable_nodes_keep_their_bound():
    # nodes of width 0.5 (4 halved three times) cannot be split: their bounds are final and limit the certificate
    out = run(Interval(min_width=0.5))
    assert not out.closed
    assert out.lower_bound <= F_MIN + 1e-12
    assert out.lower_bound == pytest.approx(min(min(f(a), f(a + 0.5)) - CURVATURE * 0.5**2 / 8.0 for a in np.arange(-2.0, 2.0, 0.5)))


def test_root_lb_and_incumbent_are_used():
    start = Candidate(cost=float(f(-1.0)), pi=np.array([[-1.0]]), u=np.array([[1.0]]), kappa=0.0)
    out = best_first(Interval(), (-2.0, 2.0), start, F_MIN - 1e-3, 1e-2, 0.0, 100_000, Budget(30))
    assert out.closed and out.lower_bound >= F_MIN - 1e-3
    assert out.best.cost <= start.cost


def _grid_optimum(inst, k: int = 41) -> float:
    """Least cost over a (pi, u) grid of a 2-state, 2-action, 2-level next_state instance, from scratch."""
    P, th, c, cp = np.asarray(inst.P), np.asarray(inst.theta), inst.mdp.cost, inst.channel.power_cost
    g = np.linspace(0.0, 1.0, k)
    p0, p1, u0, u1 = np.meshgrid(g, g, g, g, indexing="ij", sparse=True)
    pi = [(p0, 1 - p0), (p1, 1 - p1)]  # pi[s][a]
    u = [(u0, 1 - u0), (u1, 1 - u1)]  # u[s][l]
    teff = [u[s][0] * th[s, 0] + u[s][1] * th[s, 1] for s in range(2)]
    Ppi = [[pi[s][0] * P[0, s, t] + pi[s][1] * P[1, s, t] for t in range(2)] for s in range(2)]
    kappa = np.maximum(*(Ppi[s][0] * teff[0] + Ppi[s][1] * teff[1] for s in range(2)))
    # d = (1 - alpha) (I - alpha P_pi^T)^{-1} D0, 2x2 inverse in closed form
    al, D0 = inst.alpha, inst.mdp.initial
    a11, a12, a21, a22 = 1 - al * Ppi[0][0], -al * Ppi[1][0], -al * Ppi[0][1], 1 - al * Ppi[1][1]
    det = a11 * a22 - a12 * a21
    d0 = (1 - al) * (a22 * D0[0] - a12 * D0[1]) / det
    d1 = (1 - al) * (-a21 * D0[0] + a11 * D0[1]) / det
    per = [pi[s][0] * c[s, 0] + pi[s][1] * c[s, 1] + inst.weight * (u[s][0] * cp[0] + u[s][1] * cp[1]) for s in range(2)]
    J = d0 * per[0] + d1 * per[1]
    return float(np.min(np.where(kappa <= inst.threshold, J, np.inf)))


@pytest.mark.parametrize("seed", [0, 3])
def test_mccormick_ggp_and_a_grid_agree_on_a_tiny_instance(seed):
    inst = random_instance(2, 2, 2, seed, tightness=0.5, norm="next_state")
    grid = _grid_optimum(inst)
    mc = solve(inst, rel_gap=1e-6, abs_gap=1e-9, time_limit=20)
    # its bound is slow on these; its incumbent is not (optimal by node 20 on both seeds). A node limit, not a
    # time limit: the same search whatever the load
    gg = solve(inst, method="ggp", max_nodes=40)
    assert not mc.info["slack"]  # the constraint binds: the B&B did the work
    assert mc.status == "optimal"
    # every grid point is feasible, so the optimum and every valid lower bound lie below the grid's best
    assert mc.lower_bound <= grid + 1e-9 and gg.lower_bound <= grid + 1e-9
    assert mc.cost <= grid + 1e-9
    assert grid - mc.cost < 0.02 * abs(mc.cost)  # and the grid (step 1/40) comes close
    assert gg.cost == pytest.approx(mc.cost, rel=1e-4)
    assert gg.lower_bound <= mc.cost + 1e-9 and mc.lower_bound <= gg.cost + 1e-9


def test_speed_benchmark_smoke(capsys):
    # the before/after benchmark runs with this checkout's own package as the baseline
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("mccormick_speed", root / "benchmarks" / "mccormick_speed.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    # a node limit, not a binding time limit: the two runs reach the same node whatever the load
    bench.main(
        ["--baseline", str(root / "sddc_gym" / "codesign"), "--sizes", "2", "--seeds", "0", "--max-nodes", "40", "--time-limit", "600"]
    )
    rows = capsys.readouterr().out.strip().splitlines()
    assert rows[0].startswith("| N | seed |") and len(rows) == 3
    before, after = rows[2].split("|")[3:5]
    assert before.split(",")[1:] == after.split(",")[1:]  # same code: same nodes and gap
