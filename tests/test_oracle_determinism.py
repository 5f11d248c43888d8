"""The oracle's search is a function of the instance and the options, not of the machine's load or of a
time limit that does not bind; ``method="ggp"`` keeps to a short time limit."""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time

import numpy as np
import pytest

from sddc_gym.codesign import ggp, paper_instance, random_instance, solve
from sddc_gym.codesign import mccormick as mc
from sddc_gym.codesign._highs import PatternLP


def _fingerprint(r) -> tuple:
    digest = hashlib.sha256(r.forklift_policy.tobytes() + r.power_policy.tobytes()).hexdigest()
    return r.status, r.nodes, r.cost, r.lower_bound, digest


# (4, 3, 3) seed 1 (185 nodes, about 2.4 s of CPU per solve, three solves and a busy core) in `make test-all`;
# (3, 3, 3) seed 0 (53 nodes, about 0.5 s per solve) checks the same in `make test`
@pytest.mark.parametrize("shape", [pytest.param((4, 3, 3, 1), marks=pytest.mark.slow), (3, 3, 3, 0)])
def test_mccormick_result_ignores_a_non_binding_time_limit_and_the_load(monkeypatch, shape):
    inst = random_instance(*shape, tightness=0.5, norm="next_state")
    obbt_iterations = []
    tighten = mc.McCormickModel.tighten_root

    def spy(self, *args, **kwargs):
        out = tighten(self, *args, **kwargs)
        obbt_iterations.append(self.cut_lp.h.getInfo().simplex_iteration_count)
        return out

    monkeypatch.setattr(mc.McCormickModel, "tighten_root", spy)
    a = solve(inst, rel_gap=1e-4, time_limit=600)
    b = solve(inst, rel_gap=1e-4, time_limit=300)
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        c = solve(inst, rel_gap=1e-4, time_limit=600)
    finally:
        burner.kill()
        burner.wait(timeout=60)
    assert len(obbt_iterations) == 3  # root OBBT ran in each solve
    assert a.status == "optimal" and a.nodes > 1
    assert _fingerprint(a) == _fingerprint(b) == _fingerprint(c)


def test_obbt_work_cap_is_deterministic_and_keeps_the_bound_valid(monkeypatch):
    """A tiny iteration budget cuts OBBT short the same way every time; the optimum is unchanged."""
    inst = random_instance(4, 3, 3, 0, tightness=0.5, norm="next_state")
    full = solve(inst, rel_gap=1e-4, time_limit=600)
    monkeypatch.setattr(mc, "OBBT_ITERATIONS_PER_ENTRY", 0.3)
    cut = [solve(inst, rel_gap=1e-4, time_limit=t) for t in (600, 300)]
    assert _fingerprint(cut[0]) == _fingerprint(cut[1])
    assert cut[0].status == "optimal" and abs(cut[0].cost - full.cost) <= 1e-4 * abs(full.cost) + 1e-9
    assert cut[0].lower_bound <= full.cost + 1e-9


def test_highs_time_limit_is_per_solve():
    """HiGHS sums run time over a reused object's runs; a per-solve limit must not see the earlier runs."""
    inst = random_instance(4, 3, 3, 0, tightness=0.5, norm="next_state")
    rel = mc.build_relaxation(inst)
    model = mc.McCormickModel(inst, rel)
    values, row_hi = model._rows(rel.lo, rel.hi)
    lp: PatternLP = model.lp
    started, solves = time.perf_counter(), 0
    # at least 40 solves, so that half the summed run time is about 20 solves' worth whatever the load; the 30 s
    # cap only keeps the loop finite (it asserts nothing)
    while (lp.h.getRunTime() < 0.3 or solves < 40) and time.perf_counter() - started < 30:
        assert lp.solve(rel.c, values, model.row_lo, row_hi, rel.lo, rel.hi).status == "optimal"
        solves += 1
    limit = 0.5 * lp.h.getRunTime()  # below the summed run time, far above one solve's
    res = lp.solve(rel.c, values, model.row_lo, row_hi, rel.lo, rel.hi, time_limit=limit)
    assert res.status == "optimal" and np.isfinite(res.safe_bound)


def test_ggp_imports_cvxpy_inside_its_clock():
    """``solve`` imports ``ggp`` after computing the time left; cvxpy's import (seconds when cold) must come later."""
    code = "import sys, sddc_gym.codesign.ggp; assert 'cvxpy' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120).returncode == 0


def test_ggp_keeps_to_a_short_time_limit(monkeypatch):
    """Counts, not a stopwatch: the limit stops the search (the paper instance is still open after 60 s), and
    at most one expansion (two GGP nodes) is solved after the deadline, however loaded the machine."""
    import cvxpy  # noqa: F401  (warm: the cold import is covered by the test above)

    late: list[bool] = []
    bound = ggp.GGPNodeModel.bound

    def spy(self, node, budget, *args, **kwargs):
        late.append(budget.clock() > budget.deadline)
        return bound(self, node, budget, *args, **kwargs)

    monkeypatch.setattr(ggp.GGPNodeModel, "bound", spy)
    r = solve(paper_instance(), method="ggp", time_limit=2.0)
    assert r.status == "limit" and r.nodes == len(late) and sum(late) <= 2
    assert r.gap > 0 and r.lower_bound <= r.cost + 1e-9


#: A fresh interpreter (BLAS reads its thread count at load): SLSQP's polish from where the alternation stops.
_POLISH_CHILD = """
import hashlib, warnings
warnings.filterwarnings("ignore")
from sddc_gym.codesign import random_instance
from sddc_gym.codesign.budget import Budget
from sddc_gym.codesign.candidates import candidate_towards_least_outage, improve_by_outage, polish
from sddc_gym.codesign.solver import OUTAGE_START_WEIGHTS
inst = random_instance(4, 3, 3, 5, tightness=0.5, norm="next_state")
b = Budget.unlimited()
start = improve_by_outage(inst, candidate_towards_least_outage(inst, inst.theta.max(axis=1), OUTAGE_START_WEIGHTS, b), b)
c = polish(inst, start, b)
print(repr(c.cost), hashlib.sha256(c.pi.tobytes() + c.u.tobytes()).hexdigest())
"""


def test_the_slsqp_polish_does_not_depend_on_the_blas_threads():
    """Without the one-thread limit this instance's polish ends at 0.8672 with one OpenBLAS thread and at 0.7538 with
    two (docs/oracle.md, "Small instances polish with the steps too")."""
    import os

    outs = []
    for threads in ("1", "2"):
        env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
        env["OPENBLAS_NUM_THREADS"] = threads
        proc = subprocess.run(
            [sys.executable, "-c", _POLISH_CHILD], capture_output=True, text=True, timeout=50, env=env
        )  # two under the 120 s limit
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs.append(proc.stdout.strip().splitlines()[-1])
    assert outs[0] == outs[1]
