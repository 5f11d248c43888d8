import numpy as np
import pytest

from sddc_gym.arm import (
    ArmParameters,
    LoopConfig,
    NetworkedArm,
    PinocchioArm,
    batched_step,
    energy,
    reference,
    rk4,
    tracking_error,
)


def paper_closed_forms(q, qd, m1=1.0, m2=0.1, a1=2.0, a2=10.0, g=9.81):
    """Section VI of the paper, typed in term by term (independent of sddc_gym.arm)."""
    t1, t2 = q
    d1, d2 = qd
    M = np.array(
        [
            [(m1 + m2) * a1**2 + a2 * m2 * (a2 + 2 * a1 * np.cos(t2)), m2 * a2 * (a2 + a1 * np.cos(t2))],
            [m2 * (a2**2 + a1 * a2 * np.cos(t2)), m2 * a2**2],
        ]
    )
    V = np.array([-m2 * a1 * a2 * (2 * d1 * d2 + d2**2) * np.sin(t2), m2 * a1 * a2 * d1**2 * np.sin(t2)])
    G = np.array([(m1 + m2) * g * a1 * np.cos(t1) + m2 * g * a2 * np.cos(t1 + t2), m2 * g * a2 * np.cos(t1 + t2)])
    return M, V, G


@pytest.mark.parametrize("seed", range(20))
def test_pinocchio_matches_the_paper_closed_forms(seed):
    rng = np.random.default_rng(seed)
    q, qd = rng.uniform(-np.pi, np.pi, 2), rng.normal(0, 2, 2)
    arm = PinocchioArm()
    M, V, G = paper_closed_forms(q, qd)
    scale = 1.0 + np.abs(M).max()
    np.testing.assert_allclose(arm.mass_matrix(q), M, atol=1e-10 * scale, rtol=0)
    np.testing.assert_allclose(arm.gravity(q), G, atol=1e-10 * (1 + np.abs(G).max()), rtol=0)
    np.testing.assert_allclose(arm.nonlinear_effects(q, qd) - arm.gravity(q), V, atol=1e-10 * (1 + np.abs(V).max()), rtol=0)
    tau = rng.normal(0, 10, 2)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), np.linalg.solve(M, tau - V - G), atol=1e-10)


def test_pinocchio_honours_non_default_parameters():
    p = ArmParameters(m1=2.5, m2=0.7, a1=1.3, a2=0.4, g=3.0)
    rng = np.random.default_rng(1)
    q, qd = rng.normal(size=2), rng.normal(size=2)
    M, V, G = paper_closed_forms(q, qd, m1=2.5, m2=0.7, a1=1.3, a2=0.4, g=3.0)
    arm = PinocchioArm(p)
    np.testing.assert_allclose(arm.mass_matrix(q), M, atol=1e-10)
    np.testing.assert_allclose(arm.nonlinear_effects(q, qd), V + G, atol=1e-10)


@pytest.mark.parametrize("with_gravity", [False, True])
def test_rk4_conserves_energy_without_torque(with_gravity):
    p = ArmParameters(g=9.81 if with_gravity else 0.0)
    arm = PinocchioArm(p)
    q, qd = np.array([0.3, -0.8]), np.array([0.5, -0.2])
    e0 = energy(q, qd, p)
    zero = np.zeros(2)
    q1, qd1 = rk4(lambda t, qq, vv: arm.forward_dynamics(qq, vv, zero), 0.0, q, qd, 1e-3, 2000)
    assert np.abs(qd1).max() > 0.05  # it moved
    assert abs(energy(q1, qd1, p) - e0) < 1e-7 * max(1.0, abs(e0))


def test_rk4_is_fourth_order():
    """Halving the step divides the error by ~16 on the undamped pendulum-like arm."""
    p = ArmParameters(g=0.0)
    arm = PinocchioArm(p)

    def f(t, qq, vv):
        return arm.forward_dynamics(qq, vv, np.zeros(2))

    q0, v0 = np.array([0.3, -0.8]), np.array([0.5, -0.2])
    ref_q, _ = rk4(f, 0.0, q0, v0, 1e-3, 1000)
    errs = [np.abs(rk4(f, 0.0, q0, v0, h, int(round(1.0 / h)))[0] - ref_q).max() for h in (0.04, 0.02)]
    assert 10 < errs[0] / errs[1] < 24


def simulate_all_delivered(p, T, seconds):
    loop = LoopConfig(T=T, n_sub=2)
    arm = NetworkedArm(p, loop)
    q_ref, v_ref, _ = reference(0.0, p)
    q, qd = q_ref + np.array([0.05, -0.04]), v_ref + np.array([0.03, 0.02])
    qh, vh = q.copy(), qd.copy()
    n = int(round(seconds / T))
    peak_last_second = 0.0
    for k in range(n):
        q, qd, qh, vh = arm.step(k * T, q, qd, qh, vh, delivered=True)
        if k >= n - int(round(1.0 / T)):
            peak_last_second = max(peak_last_second, np.abs(tracking_error((k + 1) * T, q, qd, p)).max())
    return peak_last_second


def test_tracking_error_decays_with_every_packet_delivered():
    # Constant reference: x'' = -5x - 5x' up to an O(T) hold effect, so x decays like exp(-1.38 t).
    p = ArmParameters(frequency=0.0)
    assert simulate_all_delivered(p, T=0.005, seconds=8.0) < 1e-3 * 0.05


def test_moving_reference_leaves_a_hold_residual_of_order_T():
    # With the sinusoidal reference the held measurement lags by up to T, so the error settles
    # at O(T), not at zero: halving T halves the residual.
    p = ArmParameters()
    r1 = simulate_all_delivered(p, T=0.01, seconds=6.0)
    r2 = simulate_all_delivered(p, T=0.005, seconds=6.0)
    assert r1 < 0.2 * 0.05
    assert 1.7 < r1 / r2 < 2.3


def test_held_measurement_only_resets_on_delivery():
    arm = NetworkedArm()
    q, qd = np.array([0.1, 0.0]), np.array([0.0, 0.1])
    qh, vh = np.array([0.2, 0.2]), np.array([0.0, 0.0])
    _, _, qh1, vh1 = arm.step(0.0, q, qd, qh, vh, delivered=False)
    np.testing.assert_array_equal(qh1, qh)
    _, _, qh2, vh2 = arm.step(0.0, q, qd, qh, vh, delivered=True)
    np.testing.assert_array_equal(qh2, q)
    np.testing.assert_array_equal(vh2, qd)


def test_batched_numpy_step_follows_the_pinocchio_step():
    p, loop = ArmParameters(), LoopConfig(T=0.05, n_sub=10, disturbance=0.0)
    rng = np.random.default_rng(3)
    B = 6
    q = rng.normal(0, 0.1, (B, 2))
    qd = rng.normal(0, 0.1, (B, 2))
    qh, vh = q.copy(), qd.copy()
    w = rng.uniform(-0.5, 0.5, (B, 2))
    arm = NetworkedArm(p, loop)
    Q, V, QH, VH = q.copy(), qd.copy(), qh.copy(), vh.copy()
    for k in range(30):
        flags = rng.random(B) < 0.6
        t = k * loop.T
        Q, V, QH, VH = batched_step(t, Q, V, QH, VH, flags, p, loop, w)
        for b in range(B):
            q[b], qd[b], qh[b], vh[b] = arm.step(t, q[b], qd[b], qh[b], vh[b], bool(flags[b]), w[b])
    np.testing.assert_allclose(Q, q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(V, qd, atol=1e-9, rtol=0)


def test_reference_derivatives_are_consistent():
    p = ArmParameters()
    t = np.linspace(0, 3, 7)
    h = 1e-5
    q0, v0, a0 = reference(t, p)
    qp, vp, _ = reference(t + h, p)
    qm, vm, _ = reference(t - h, p)
    np.testing.assert_allclose((qp - qm) / (2 * h), v0, atol=1e-8)
    np.testing.assert_allclose((vp - vm) / (2 * h), a0, atol=1e-7)
    np.testing.assert_allclose(q0[:, 0], 0.1 * np.sin(np.pi * t))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(m1=0.0), "m1"),
        (dict(m2=-1.0), "m2"),
        (dict(a1=0.0), "a1"),
        (dict(a2=float("nan")), "a2"),
        (dict(g=-9.81), "g"),
        (dict(gain=np.ones((2, 2))), "gain"),
        (dict(amplitude=[0.1]), "amplitude"),
        (dict(frequency=-1.0), "frequency"),
    ],
)
def test_arm_parameters_reject_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ArmParameters(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field", [(dict(T=0.0), "T"), (dict(n_sub=0), "n_sub"), (dict(n_sub=2.5), "n_sub"), (dict(disturbance=-1.0), "disturbance")]
)
def test_loop_config_rejects_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        LoopConfig(**kwargs)
