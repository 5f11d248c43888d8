"""The soundness benchmark's reference set: ``shadow-parked-low-power`` (benchmarks/certificate_soundness.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _helpers import load_benchmark

from sddc_gym.codesign import paper_instance
from sddc_gym.factory import rung_instance
from sddc_gym.forklift import policy_transition_matrix
from sddc_gym.policies import shadow_parked_policy

ROOT = Path(__file__).resolve().parents[1]


def load_soundness():
    return load_benchmark("certificate_soundness", "soundness_bench")


def test_shadow_parked_on_the_paper_instance_by_hand():
    """Paper instance: state 1 loses 0.9 at low power (the shadow); go from the good state, stay in the shadow, low power."""
    inst = paper_instance()
    pol = shadow_parked_policy(inst)
    np.testing.assert_array_equal(pol.forklift_policy, [[0.0, 1.0], [1.0, 0.0]])  # actions (stay, go)
    np.testing.assert_array_equal(pol.power_policy, [[1.0, 0.0], [1.0, 0.0]])  # levels (low, high)
    # the worst next-state outage there is: every row is theta[shadow][low]
    assert inst.kappa(pol.forklift_policy, pol.power_policy) == pytest.approx(0.9, abs=1e-12)


def test_shadow_parked_reaches_the_shadow_on_a_factory_floor():
    """On a larger floor the parked chain's stationary mass sits in the shadow state (reached from afar)."""
    inst = rung_instance(8)
    pol = shadow_parked_policy(inst)
    low = int(np.argmin(inst.channel.power_cost))
    target = int(np.argmax(inst.channel.outage[:, low]))
    P_pi = policy_transition_matrix(inst.P, pol.forklift_policy)
    mass = np.linalg.matrix_power(P_pi, 500)[:, target]  # from every start state
    best = np.linalg.matrix_power(policy_transition_matrix(inst.P, np.full_like(pol.forklift_policy, 1.0 / inst.n_actions)), 500)[:, target]
    assert np.all(mass >= best - 1e-9) and mass.min() > 0.5
    assert np.all(pol.power_policy[:, low] == 1.0)


def test_soundness_benchmark_scores_the_parked_reference():
    """Smoke: the paper profile at T = 0.05, tiny counts; the parked reference is a row, uncertified, kappa by hand."""
    bench = load_soundness()
    inst = paper_instance(T=0.05, profile="paper")
    refs = bench.reference_policies(inst)
    assert "shadow-parked-low-power" in refs and {"oracle", "unconstrained", "uniform"} <= set(refs)
    rows = bench.measure("paper", 0.05, n_random=2, paths=4, ref_paths=8, seed=0)
    row = next(r for r in rows if r["policy"] == "shadow-parked-low-power")
    # the aggregated rows by hand: everything flows into the shadow, from the good state (0.4) and from itself (0.9)
    assert row["kappa"] == pytest.approx(0.4 + 0.9, abs=1e-12) and not row["certified"]
    assert 0.0 <= row["violation_rate"] <= 1.0 and row["episodes"] == 8
