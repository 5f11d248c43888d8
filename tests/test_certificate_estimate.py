"""Estimated certificate constants (sddc_gym.certificate.estimate): the bound holds, the gain is right, inputs are checked."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from sddc_gym.arm import ArmParameters, PinocchioArm, mass_matrix, reference
from sddc_gym.certificate import SafetyConstants, mati, xi
from sddc_gym.certificate.estimate import (
    ConstantsEstimate,
    closed_loop_field,
    comparison_table,
    disturbance_gain,
    error_box,
    estimate_constants,
    impulse_l1_norm,
    iss_gain,
    linearisation,
    monte_carlo_kappa,
    reference_offset,
    sample_region,
)

P = ArmParameters()


#: the whole module on one xdist worker (`--dist loadgroup`): the module's estimate is made once, not once per worker
pytestmark = pytest.mark.xdist_group("certificate_estimate")


@pytest.fixture(scope="module")
def est() -> ConstantsEstimate:
    return estimate_constants(n_samples=3000, seed=0)


def test_field_matches_pinocchio_controller_and_plant():
    """qdd of the (t, x, e) field equals Pinocchio's ABA under the docs/model.md controller on the held state."""
    rng = np.random.default_rng(3)
    arm = PinocchioArm(P)
    for _ in range(5):
        t = rng.uniform(0, 2)
        x, e = rng.uniform(-0.5, 0.5, 4), rng.uniform(-1, 1, 4)
        w = rng.uniform(-1, 1, 2)
        q_ref, v_ref, a_ref = reference(t, P)
        q, qd = q_ref + x[:2], v_ref + x[2:]
        qh, vh = q - e[:2], qd - e[2:]
        tau = arm.mass_matrix(qh) @ (a_ref - P.kp @ (qh - q_ref) - P.kd @ (vh - v_ref)) + arm.nonlinear_effects(qh, vh) + w
        qdd = arm.forward_dynamics(q, qd, tau)
        x_dot, e_dot = closed_loop_field(t, x, e, P, w)
        np.testing.assert_allclose(e_dot, np.concatenate([qd, qdd]), atol=1e-10)
        np.testing.assert_allclose(x_dot, np.concatenate([x[2:], qdd - a_ref]), atol=1e-10)


def test_offset_is_reference_velocity_and_acceleration():
    t = np.linspace(0, 2, 101)
    _, g0 = closed_loop_field(t, np.zeros((101, 4)), np.zeros((101, 4)), P)
    _, v_ref, a_ref = reference(t, P)
    np.testing.assert_allclose(g0, np.concatenate([v_ref, a_ref], axis=-1), atol=1e-12)
    om = 2 * np.pi * 0.5
    assert reference_offset(P) == pytest.approx(0.1 * max(om, om * om), rel=1e-12)


def test_linearisation_is_feedback_linearised():
    """df/dx = [[0, I], [-Kp, -Kd]] at every reference time; e enters the velocity rows only."""
    A, B = linearisation(np.linspace(0, 2, 7), P)
    A_exact = np.block([[np.zeros((2, 2)), np.eye(2)], [-P.kp, -P.kd]])
    np.testing.assert_allclose(A, np.broadcast_to(A_exact, A.shape), atol=1e-6)
    np.testing.assert_allclose(B[:, :2, :], 0.0, atol=1e-8)


def test_estimated_bound_holds_on_fresh_independent_samples(est):
    """|g(t,x,e,w)|_inf <= L1|e| + L2|x| + L3|w| + offset on 200k points drawn with another seed."""
    rng = np.random.default_rng(2024)
    t, x, e = sample_region(P, 0.5, 200_000, rng)
    w = rng.uniform(-2.0, 2.0, (t.size, 2))
    for ww in (None, w):
        _, g = closed_loop_field(t, x, e, P, ww)
        lhs = np.max(np.abs(g), axis=-1)
        assert np.all(lhs <= est.bound(x, e, ww)), float(np.max(lhs / est.bound(x, e, ww)))
    # the increment form (no offset): |g(t,x,e,0) - g(t,0,0,0)| <= L1|e| + L2|x|
    _, g = closed_loop_field(t, x, e, P)
    _, g0 = closed_loop_field(t, np.zeros_like(x), np.zeros_like(e), P)
    inc = np.max(np.abs(g - g0), axis=-1)
    c = est.constants
    assert np.all(inc <= c.L1 * np.max(np.abs(e), -1) + c.L2 * np.max(np.abs(x), -1))


def test_estimate_structure_and_margin(est):
    c = est.constants
    assert c.w_bar == 1.0 and est.norm == "inf"
    for name in ("L1", "L2", "gamma1"):
        assert getattr(c, name) == pytest.approx(1.1 * est.raw[name], rel=1e-12)
    assert pytest.approx(1.1 * est.raw["L3"], rel=1e-12) == est.L3
    assert est.sup_ratio["raw"] == pytest.approx(1.0, abs=1e-9)
    assert est.sup_ratio["margined"] <= 1.0 / 1.1 + 1e-12
    assert est.sup_ratio_total <= 1.0
    np.testing.assert_allclose(est.error_box, error_box(P, 0.5))
    # every sample lies in the region: |x| <= r, |e| within the error box
    assert np.all(np.abs(est.samples.x) <= 0.5 + 1e-12)
    assert np.all(np.abs(est.samples.e) <= est.error_box + 1e-12)
    # L2 cannot be below the x-coupling of the velocity rows, |Kp| + |Kd| = 10, by much
    assert est.raw["L2"] >= 9.5


def test_disturbance_gain_bounds_the_w_channel():
    """w enters e_dot as M(q)^{-1} w: its inf-gain over the safe set is at most L3."""
    L3 = disturbance_gain(P, 0.5)
    rng = np.random.default_rng(5)
    q = rng.uniform(-0.6, 0.6, (20000, 2))
    gains = np.abs(np.linalg.inv(mass_matrix(q, P))).sum(axis=-1).max(axis=-1)
    assert np.all(gains <= L3 + 1e-12)
    assert gains.max() >= 0.99 * L3


def _lti_response_to_sign_input(A, B, row, horizon, h):
    """Exact (Van Loan) discretisation, input piecewise constant = sign of the impulse response at mid-step."""
    n, m = B.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = A * h, B * h
    Ed = scipy.linalg.expm(big)
    Phi, Gam = Ed[:n, :n], Ed[:n, n:]
    n_steps = int(round(horizon / h))
    # input at time tau uses sign of (e^{A (S - tau)} B)[row]
    mid = scipy.linalg.expm(A * h / 2)
    Phi_back = np.eye(n)
    signs = np.empty((n_steps, m))
    for k in range(n_steps):  # k-th step from the end
        signs[n_steps - 1 - k] = np.sign((Phi_back @ mid @ B)[row])
        Phi_back = Phi_back @ Phi
    x = np.zeros(n)
    for k in range(n_steps):
        x = Phi @ x + Gam @ signs[k]
    return x[row]


def test_frozen_time_gain_agrees_with_worst_case_sign_input_simulation():
    lin = iss_gain(P)
    A = lin["A"]
    _, B = linearisation(lin["frozen_time_argmax"], P)
    B = B[0]
    rows = impulse_l1_norm(A, B, lin["horizon"], lin["step"])
    row = int(np.argmax(rows))
    assert rows[row] == pytest.approx(lin["frozen_time"], rel=1e-12)
    peak = _lti_response_to_sign_input(A, B, row, horizon=15.0, h=1e-3)
    assert peak <= lin["frozen_time"] * (1 + 1e-4)
    assert peak == pytest.approx(lin["frozen_time"], rel=2e-3)
    # quadrature converged: halving the step changes the norm by < 1e-5 relative
    rows_fine = impulse_l1_norm(A, B, lin["horizon"], lin["step"] / 2)
    np.testing.assert_allclose(rows_fine, rows, rtol=1e-5)


def test_ltv_gain_reduces_to_frozen_gain_for_a_constant_reference():
    """With f_d = 0 the reference is constant, B is constant, and the LTV gain equals the frozen-time gain."""
    p0 = ArmParameters(frequency=0.0, amplitude=[0.3, -0.2])
    lin = iss_gain(p0, n_time=5, per_period=500)
    assert lin["ltv"] == pytest.approx(lin["frozen_time"], rel=1e-9)
    lin = iss_gain(P)
    assert lin["ltv"] <= lin["product_bound"] * (1 + 1e-9)
    assert lin["frozen_time"] <= lin["product_bound"] * (1 + 1e-9)


def test_comparison_table_uses_certificate_formulas(est):
    assert monte_carlo_kappa() == pytest.approx(0.3, abs=1e-12)
    rows = {r["quantity"]: r for r in comparison_table(est)}
    d, c = SafetyConstants(), est.constants
    for T in (0.01, 0.02, 0.05):
        r = rows[f"xi(T={T:g})"]
        assert r["default"] == pytest.approx(xi(T, d)) and r["estimated"] == pytest.approx(xi(T, c))
        # certified at T iff T <= MATI(kappa)
        assert (r["estimated"] >= 0.3) == (mati(0.3, c) >= T)
    r = rows["MATI(kappa=0.3)"]
    assert r["default"] == pytest.approx(np.log(10 / 6.5) / 5, rel=1e-12)
    assert r["estimated"] == pytest.approx(mati(0.3, c))
    with pytest.raises(ValueError, match="estimated"):
        comparison_table("nope")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"r_safe": 0.0}, "r_safe"),
        ({"r_safe": float("nan")}, "r_safe"),
        ({"r_safe": "big"}, "r_safe"),
        ({"n_samples": 10}, "n_samples"),
        ({"n_samples": 1000.0}, "n_samples"),
        ({"n_samples": True}, "n_samples"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"margin": -0.1}, "margin"),
        ({"margin": float("inf")}, "margin"),
        ({"kappa_ref": 1.0}, "kappa_ref"),
        ({"gamma1_method": "bode"}, "gamma1_method"),
        ({"params": {"m1": 1}}, "params"),
        ({"climb_rounds": -1}, "climb_rounds"),
        ({"n_climb": 0}, "n_climb"),
        ({"n_samples": 300, "n_climb": 301}, "n_climb"),
    ],
)
def test_validation_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        estimate_constants(**kwargs)
