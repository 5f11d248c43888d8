"""The compiled closed-form kernel against Pinocchio (independent implementation)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sddc_gym import kernels
from sddc_gym.arm import ArmParameters, LoopConfig, NetworkedArm, PinocchioArm
from sddc_gym.envs._pinocchio import PinocchioIntegrator


@pytest.fixture(scope="module")
def params() -> ArmParameters:
    return ArmParameters()


def test_forward_dynamics_matches_pinocchio_aba(params: ArmParameters) -> None:
    rng = np.random.default_rng(0)
    arm = PinocchioArm(params)
    B = 500
    q = rng.uniform(-np.pi, np.pi, (B, 2))
    qd = rng.uniform(-3.0, 3.0, (B, 2))
    tau = rng.uniform(-50.0, 50.0, (B, 2))
    got = kernels.forward_dynamics(q, qd, tau, kernels.pack_params(params))
    want = np.array([pin.aba(arm.model, arm.data, q[b], qd[b], tau[b]) for b in range(B)])
    assert np.max(np.abs(got - want)) <= 1e-10 * max(1.0, np.max(np.abs(want)))


@pytest.mark.parametrize("parallel", [False, True])
def test_interval_matches_pinocchio_networked_arm(params: ArmParameters, parallel: bool) -> None:
    rng = np.random.default_rng(1)
    loop = LoopConfig(T=0.05, n_sub=10)
    ref = NetworkedArm(params, loop)
    B = 40
    q = rng.uniform(-1.0, 1.0, (B, 2))
    qd = rng.uniform(-1.0, 1.0, (B, 2))
    qh = q + rng.normal(0.0, 0.2, (B, 2))
    vh = qd + rng.normal(0.0, 0.2, (B, 2))
    dl = rng.random(B) < 0.5
    t = rng.uniform(0.0, 8.0, B)
    w = rng.uniform(-1.0, 1.0, (B, 2))
    Q, QD, QH, VH = (np.ascontiguousarray(a.copy()) for a in (q, qd, qh, vh))
    kernels.arm_interval(kernels.pack_params(params), t, Q, QD, QH, VH, w, dl, loop.T, loop.n_sub, parallel=parallel)
    for b in range(B):
        rq, rqd, rqh, rvh = ref.step(t[b], q[b], qd[b], qh[b], vh[b], bool(dl[b]), w[b])
        np.testing.assert_allclose(Q[b], rq, rtol=0, atol=1e-10)
        np.testing.assert_allclose(QD[b], rqd, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(QH[b], rqh)
        np.testing.assert_array_equal(VH[b], rvh)


def test_numpy_wrapper_matches_batched_step(params: ArmParameters) -> None:
    from sddc_gym.arm import batched_step

    rng = np.random.default_rng(2)
    loop = LoopConfig(T=0.2, n_sub=7)
    B = 16
    args = [rng.uniform(-1, 1, (B, 2)) for _ in range(4)]
    dl = rng.random(B) < 0.5
    t = rng.uniform(0, 8, B)
    got = kernels.arm_interval_numpy(params, loop, t, *args, dl)
    want = batched_step(t, *args, dl, params, loop)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-10)


def test_scalar_integrator_matches_networked_arm(params: ArmParameters) -> None:
    rng = np.random.default_rng(3)
    loop = LoopConfig(T=0.05, n_sub=10)
    ref = NetworkedArm(params, loop)
    integ = PinocchioIntegrator(params, loop.T, loop.n_sub)
    for _ in range(20):
        q, qd, qh, vh = (rng.uniform(-1, 1, 2) for _ in range(4))
        t = float(rng.uniform(0, 8))
        dl = bool(rng.random() < 0.5)
        integ.set_state(q, qd, qh, vh)
        integ.step(t, dl)
        rq, rqd, _, _ = ref.step(t, q, qd, qh, vh, dl)
        np.testing.assert_allclose(integ.q, rq, rtol=0, atol=1e-12)
        np.testing.assert_allclose(integ.qd, rqd, rtol=0, atol=1e-12)


def test_read_only_inputs_reuse_the_warmed_build(params: ArmParameters) -> None:
    """numba types a read-only array apart from a writable one; the kernel must not compile again for one.

    The warm-up compiles one build per kernel; ``arm_interval_numpy`` hands a scalar ``t`` on as a (read-only)
    broadcast view, and a caller may pass read-only ``w`` or ``delivered``. A second build cost seconds in each
    fresh process of the suite before the dispatcher copied such inputs.
    """
    kernels.warmup()
    before = len(kernels._interval_serial.signatures)  # the numba dispatcher records its builds
    z = np.zeros((3, 2))
    locked = [np.zeros(3), np.zeros((3, 2)), np.ones(3, dtype=np.bool_)]
    for a in locked:
        a.flags.writeable = False
    t, w, delivered = locked
    kernels.arm_interval(kernels.pack_params(params), t, z.copy(), z.copy(), z.copy(), z.copy(), w, delivered, 0.05, 2, parallel=False)
    kernels.arm_interval_numpy(params, LoopConfig(T=0.05, n_sub=2), 0.0, z, z, z, z, np.ones(3, dtype=np.bool_))
    assert len(kernels._interval_serial.signatures) == before
