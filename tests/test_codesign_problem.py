"""Instances, exact sub-problems and separation design, against hand computations."""

import json
from dataclasses import replace

import numpy as np
import pytest

from sddc_gym.certificate import SafetyConstants
from sddc_gym.codesign import CodesignInstance, least_kappa, paper_instance, random_instance, separation
from sddc_gym.forklift import stay_policy


def test_known_numbers():
    inst = paper_instance(profile="paper")
    pi = stay_policy(0.6, 0.4)
    u_high = np.array([[0.0, 1.0], [0.0, 1.0]])
    assert inst.kappa(pi, u_high) == pytest.approx(0.3, abs=1e-12)
    assert inst.with_norm("paper").kappa(pi, u_high) == pytest.approx(1.08, abs=1e-12)
    assert inst.xi == pytest.approx(0.5576, abs=1e-4)
    # J by brute-force discounted simulation of the expectation (matrix power series)
    P_pi = np.array([[0.6, 0.4], [0.6, 0.4]])
    r = np.array([0.6 * 1.5 + 0.4 * 0.5 + 2.0, 0.4 * 1.0 + 0.6 * 1.0 + 2.0])
    dist, total = np.array([0.5, 0.5]), 0.0
    for k in range(400):
        total += 0.2 * 0.8**k * dist @ r
        dist = dist @ P_pi
    assert inst.cost(pi, u_high) == pytest.approx(total, abs=1e-12)


def test_validation_messages():
    inst = paper_instance()
    d = inst.to_dict()
    for key, value, word in [("alpha", 1.2, "alpha"), ("lambda", -1, "lambda"), ("T", 0, "T"), ("norm", "x", "norm")]:
        bad = dict(d, **{key: value})
        with pytest.raises(ValueError, match=word):
            CodesignInstance.from_dict(bad)
    with pytest.raises(ValueError, match="agree on N"):
        CodesignInstance(mdp=inst.mdp, channel=random_instance(3, 2, 2, 0).channel)
    with pytest.raises(ValueError, match="unknown key"):
        CodesignInstance.from_dict(dict(d, foo=1))
    with pytest.raises(ValueError, match="missing"):
        CodesignInstance.from_dict({k: v for k, v in d.items() if k != "theta"})


def test_json_roundtrip(tmp_path):
    inst = paper_instance(T=0.03, norm="paper", profile="paper")
    p = tmp_path / "i.json"
    inst.to_json(p)
    back = CodesignInstance.from_json(p)
    assert back.to_dict() == inst.to_dict()
    shipped = CodesignInstance.from_json(__import__("importlib.resources").resources.files("sddc_gym") / "data" / "paper_instance.json")
    assert shipped.to_dict() == replace(paper_instance(profile="paper"), profile=None).to_dict()
    minimal = {k: v for k, v in inst.to_dict().items() if k not in ("lambda", "safety", "norm")}
    m = CodesignInstance.from_dict(minimal)
    assert m.weight == 1.0 and m.norm == "aggregated" and m.safety == SafetyConstants()


def test_least_kappa_against_grid():
    # independent: brute force over the 2 free forklift parameters (kappa is max-affine in pi for fixed u)
    g = np.linspace(0, 1, 201)
    a, b = np.meshgrid(g, g, indexing="ij")
    for norm, w, div in (("aggregated", np.array([0.1, 0.4]), 1.0), ("paper", np.array([0.5, 1.3]), 2.0)):
        inst = paper_instance(norm=norm, profile="paper")
        k, pi, u = least_kappa(inst)
        row1 = a * w[0] + (1 - b) * w[1]  # into s1: stay from s1, go from s2
        row2 = (1 - a) * w[0] + b * w[1]
        assert k == pytest.approx(np.min(np.maximum(row1, row2)) / div, abs=1e-9)
        assert inst.kappa(pi, u) == pytest.approx(k, abs=1e-12)


def test_separation_paper_instance():
    inst = paper_instance(T=0.01, profile="paper")
    sep = separation(inst)
    # MDP optimum of the table (docs/model.md, section 8.5): go/go costs 0.75
    assert sep.mdp_cost == pytest.approx(0.75, abs=1e-12)
    np.testing.assert_allclose(sep.worst_case.forklift_policy, [[0, 1], [0, 1]], atol=1e-12)
    # worst case rows: max_a P = 1 everywhere -> sum_s theta_eff[s] <= xi; d_sep = (0.5, 0.5)
    # cheapest: keep s1 low (0.4) and raise s2 (more outage drop per unit cost) until 0.4 + theta_eff2 <= xi
    xi = inst.xi
    h2 = (0.9 - (xi - 0.4)) / (0.9 - 0.4)
    want = 0.75 + 0.5 * 0.5 + 0.5 * (0.5 + 1.5 * h2)  # MDP cost + power in s1 (low) + power in s2
    assert sep.worst_case.cost == pytest.approx(want, abs=1e-9)
    # sequential: go/go alternates; the constraint is slack with low power at T=0.01 (rows 0.4, 0.9 <= 0.902)
    assert sep.sequential.cost == pytest.approx(0.75 + 0.5, abs=1e-12)
    inf = separation(paper_instance(T=0.05, norm="paper", profile="paper"))
    assert inf.worst_case.status == "infeasible" and inf.worst_case.cost is None and inf.worst_case.power_policy is None
    assert inf.sequential.status == "infeasible"


def test_random_instance_is_valid_and_feasible():
    for seed in range(3):
        inst = random_instance(4, 3, 2, seed)
        assert least_kappa(inst)[0] <= inst.xi
        assert CodesignInstance.from_dict(json.loads(json.dumps(inst.to_dict()))).to_dict() == inst.to_dict()


def test_paper_instance_with_constants_estimated_for_the_arm():
    """The estimated constants (sddc_gym.certificate.estimate) shrink the certified range: T = 0.05 is no longer feasible."""
    from sddc_gym.certificate import mati
    from sddc_gym.certificate.estimate import estimate_constants
    from sddc_gym.codesign import solve

    constants = estimate_constants(n_samples=3000, climb_rounds=1).constants
    late = solve(paper_instance(T=0.05, safety=constants, profile="paper"))
    assert late.status == "infeasible"
    # Least aggregated kappa by hand: high power, s1 stays, s2 stays w.p. p; rows are
    # s1: 0.1 + 0.4 (1 - p) and s2: 0.4 p, equal at p = 0.625, so kappa_min = 0.25.
    assert late.least_kappa == pytest.approx(0.25, abs=1e-9)
    assert late.largest_feasible_T == pytest.approx(mati(late.least_kappa, constants), rel=1e-9)
    early = solve(paper_instance(T=0.5 * late.largest_feasible_T, safety=constants, profile="paper"))
    assert early.status == "optimal"
    assert early.kappa <= early.xi + 1e-9
