"""The GGP method refuses, up front, instances whose cvxpy compilation would exhaust memory.

Factory rung 32 was OOM-killed at 24 GB before the guard; the predictor is checked against a measured
compilation, in a fresh process so that the maximum resident set size is this compilation's.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sddc_gym.codesign import ggp, random_instance, solve
from sddc_gym.codesign.ggp import MAX_COMPILE_GB, compile_memory_gb
from sddc_gym.factory import rung_instance

MEASURE = """
from sddc_gym.codesign import random_instance
from sddc_gym.codesign.flow_bounds import occupation_bounds
from sddc_gym.codesign.ggp import _formulation

def status_kb(key):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key))

inst = random_instance({n}, 3, 3, 0, norm="next_state")
import cvxpy  # imported (and any first-run JIT compilation done) before the peak is reset
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # resets VmHWM: the peak below is the compilation's, not the imports'
base = status_kb("VmRSS:")
form = _formulation(inst, "policy", 1e-7, *occupation_bounds(inst))
form.solve_box(form.box0)
print((status_kb("VmHWM:") - base) / 1e6)
"""


@pytest.mark.skipif(not os.access("/proc/self/clear_refs", os.W_OK), reason="needs Linux /proc/self/clear_refs to reset the peak RSS")
# 8 states in `make test-all` (38 s under load); 5 states (0.2 GB measured, about 5 s of CPU) checks the same in `make test`
@pytest.mark.parametrize("n", [pytest.param(8, marks=pytest.mark.slow), 5])
def test_predicted_compile_memory_matches_a_measurement_within_2x(n: int) -> None:
    out = subprocess.run([sys.executable, "-c", MEASURE.format(n=n)], capture_output=True, text=True, timeout=300, check=True)
    measured_gb = float(out.stdout.strip().splitlines()[-1])
    predicted = compile_memory_gb(random_instance(n, 3, 3, 0, norm="next_state"))
    assert 0.5 * measured_gb <= predicted <= 2.0 * measured_gb, (predicted, measured_gb)


def test_too_large_instance_is_refused_with_the_start_pair(monkeypatch):
    inst = rung_instance(32)
    assert compile_memory_gb(inst) > MAX_COMPILE_GB

    def no_compilation(*args, **kwargs):
        raise AssertionError("the GGP formulation was built for a refused instance")

    monkeypatch.setattr(ggp, "_formulation", no_compilation)  # no compilation is attempted (not a stopwatch)
    res = solve(inst, method="ggp", time_limit=60)
    assert res.status == "limit" and "MAX_COMPILE_GB" in res.info["stopped"]
    assert res.kappa <= res.threshold and res.lower_bound <= res.cost


@pytest.mark.parametrize("n", [2, 4, 8])
def test_small_rungs_are_not_refused(n):
    assert compile_memory_gb(rung_instance(n)) < MAX_COMPILE_GB
