"""Two-link planar elbow arm controlled over the SDDC (system G, docs/model.md, section 3).

Point masses ``m1, m2`` at the link tips, link lengths ``a1, a2``, angles from the
horizontal (``q2`` relative to link 1), gravity along ``-y``. The plant is a
Pinocchio model (two revolute-z joints) built in code; its ``M(q)``, ``V(q, qd)``,
``G(q)`` equal the paper's closed forms (Section VI), which are also provided
here, vectorised, for batched simulation.

Network loop: at ``t_k = k T`` the sensor sends ``(q, qd)``; if delivered the
controller's held measurement ``(qh, vh)`` is reset to it, else it is kept. Over
``[t_k, t_k + T)`` the feedback-linearising controller

``tau = M(qh) (qdd_d - K [qh - q_d; vh - v_d]) + V(qh, vh) + G(qh) + w``

acts on the held measurement and the current reference; the plant is integrated
with RK4, ``n_sub`` substeps per interval.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ._validation import as_float_array, check_nonnegative_scalar, check_positive, check_positive_int


@dataclass(frozen=True)
class ArmParameters:
    """Physical and control parameters (paper values by default).

    :param m1: mass at the tip of link 1 (kg), ``> 0``.
    :param m2: mass at the tip of link 2 (kg), ``> 0``.
    :param a1: length of link 1 (m), ``> 0``.
    :param a2: length of link 2 (m), ``> 0``.
    :param g: gravity (m/s^2), ``>= 0``.
    :param gain: controller gain ``K`` of shape ``(2, 4)`` acting on ``[q - q_d; qd - qd_d]``.
    :param amplitude: reference amplitude ``g_i`` of ``q_d = amplitude sin(2 pi f t)`` per joint.
    :param frequency: reference frequency ``f_d`` (Hz), ``>= 0``.
    """

    m1: float = 1.0
    m2: float = 0.1
    a1: float = 2.0
    a2: float = 10.0
    g: float = 9.81
    gain: np.ndarray = field(default_factory=lambda: np.array([[5.0, 0.0, 5.0, 0.0], [0.0, 5.0, 0.0, 5.0]]))
    amplitude: np.ndarray = field(default_factory=lambda: np.array([0.1, 0.1]))
    frequency: float = 0.5

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "a1", "a2"):
            object.__setattr__(self, name, check_positive(getattr(self, name), name))
        object.__setattr__(self, "g", check_nonnegative_scalar(self.g, "g"))
        object.__setattr__(self, "frequency", check_nonnegative_scalar(self.frequency, "frequency"))
        object.__setattr__(self, "gain", as_float_array(self.gain, "gain", shape=(2, 4)))
        object.__setattr__(self, "amplitude", as_float_array(self.amplitude, "amplitude", shape=(2,)))

    @property
    def kp(self) -> np.ndarray:
        """Position block of ``K``."""
        return self.gain[:, :2]

    @property
    def kd(self) -> np.ndarray:
        """Velocity block of ``K``."""
        return self.gain[:, 2:]


# --- reference ---------------------------------------------------------------------------------


def reference(t: float | np.ndarray, params: ArmParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference ``q_d(t)``, ``qd_d(t)``, ``qdd_d(t)``, each of shape ``t.shape + (2,)``."""
    t = np.asarray(t, dtype=float)[..., None]
    w = 2.0 * np.pi * params.frequency
    s, c = np.sin(w * t), np.cos(w * t)
    A = params.amplitude
    return A * s, A * w * c, -A * w * w * s


# --- closed forms (paper Section VI), vectorised over leading dimensions ------------------------


def mass_matrix(q: np.ndarray, params: ArmParameters) -> np.ndarray:
    """``M(q)``, shape ``q.shape[:-1] + (2, 2)``."""
    m1, m2, a1, a2 = params.m1, params.m2, params.a1, params.a2
    c2 = np.cos(q[..., 1])
    M = np.empty(q.shape[:-1] + (2, 2))
    M[..., 0, 0] = (m1 + m2) * a1**2 + m2 * a2 * (a2 + 2.0 * a1 * c2)
    M[..., 0, 1] = M[..., 1, 0] = m2 * a2 * (a2 + a1 * c2)
    M[..., 1, 1] = m2 * a2**2
    return M


def coriolis(q: np.ndarray, qd: np.ndarray, params: ArmParameters) -> np.ndarray:
    """``V(q, qd)``, shape ``q.shape``."""
    k = params.m2 * params.a1 * params.a2 * np.sin(q[..., 1])
    return np.stack([-k * (2.0 * qd[..., 0] * qd[..., 1] + qd[..., 1] ** 2), k * qd[..., 0] ** 2], axis=-1)


def gravity(q: np.ndarray, params: ArmParameters) -> np.ndarray:
    """``G(q)``, shape ``q.shape``."""
    m1, m2, a1, a2, g = params.m1, params.m2, params.a1, params.a2, params.g
    c12 = np.cos(q[..., 0] + q[..., 1])
    return np.stack([(m1 + m2) * g * a1 * np.cos(q[..., 0]) + m2 * g * a2 * c12, m2 * g * a2 * c12], axis=-1)


def forward_dynamics(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, params: ArmParameters) -> np.ndarray:
    """``qdd = M(q)^{-1} (tau - V - G)`` by the explicit 2x2 inverse, vectorised."""
    M = mass_matrix(q, params)
    rhs = tau - coriolis(q, qd, params) - gravity(q, params)
    det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]
    q1 = (M[..., 1, 1] * rhs[..., 0] - M[..., 0, 1] * rhs[..., 1]) / det
    q2 = (M[..., 0, 0] * rhs[..., 1] - M[..., 1, 0] * rhs[..., 0]) / det
    return np.stack([q1, q2], axis=-1)


def energy(q: np.ndarray, qd: np.ndarray, params: ArmParameters) -> np.ndarray:
    """Total mechanical energy ``0.5 qd^T M qd + potential`` (potential from gravity along -y)."""
    M = mass_matrix(q, params)
    kinetic = 0.5 * np.einsum("...i,...ij,...j->...", qd, M, qd)
    y1 = params.a1 * np.sin(q[..., 0])
    y2 = y1 + params.a2 * np.sin(q[..., 0] + q[..., 1])
    return kinetic + params.g * (params.m1 * y1 + params.m2 * y2)


# --- Pinocchio model --------------------------------------------------------------------------


def build_pinocchio_model(params: ArmParameters) -> pin.Model:
    """The arm as a Pinocchio model: two revolute-z joints, point masses at the link tips."""
    model = pin.Model()
    model.name = "two_link_elbow_arm"
    shoulder = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder")
    model.appendBodyToJoint(shoulder, pin.Inertia(params.m1, np.array([params.a1, 0.0, 0.0]), np.zeros((3, 3))), pin.SE3.Identity())
    elbow_placement = pin.SE3(np.eye(3), np.array([params.a1, 0.0, 0.0]))
    elbow = model.addJoint(shoulder, pin.JointModelRZ(), elbow_placement, "elbow")
    model.appendBodyToJoint(elbow, pin.Inertia(params.m2, np.array([params.a2, 0.0, 0.0]), np.zeros((3, 3))), pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -params.g, 0.0])
    return model


class PinocchioArm:
    """Pinocchio dynamics of the arm: ABA for the plant, CRBA/RNEA for the controller.

    :param params: arm parameters.
    """

    def __init__(self, params: ArmParameters = ArmParameters()) -> None:
        self.params = params
        self.model = build_pinocchio_model(params)
        self.data = self.model.createData()
        self._zero = np.zeros(2)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` by CRBA (symmetrised: Pinocchio fills the upper triangle)."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def nonlinear_effects(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``V(q, qd) + G(q)`` by RNEA at zero acceleration."""
        return pin.rnea(self.model, self.data, q, qd, self._zero).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``qdd`` by the Articulated-Body Algorithm."""
        return pin.aba(self.model, self.data, q, qd, tau).copy()


# --- the networked loop -----------------------------------------------------------------------


@dataclass(frozen=True)
class LoopConfig:
    """Timing and disturbance of the network loop.

    :param T: transmission interval (s), ``> 0``.
    :param n_sub: RK4 substeps per interval, ``>= 1``.
    :param disturbance: ``M_w >= 0``; ``w`` is uniform on ``[-M_w, M_w]^2``, constant per interval.
    """

    T: float = 0.05
    n_sub: int = 10
    disturbance: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "T", check_positive(self.T, "T"))
        object.__setattr__(self, "n_sub", check_positive_int(self.n_sub, "n_sub"))
        object.__setattr__(self, "disturbance", check_nonnegative_scalar(self.disturbance, "disturbance"))


def rk4(
    accel: Callable[..., np.ndarray],
    t: float | np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    h: float,
    n_steps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Classical RK4 for the second-order system ``qdd = accel(t, q, qd)``, ``n_steps`` steps of size ``h``.

    Works on single states and on batches (any leading shape) alike.
    """
    for i in range(n_steps):
        t0 = t + i * h
        k1q, k1v = qd, accel(t0, q, qd)
        k2q, k2v = qd + 0.5 * h * k1v, accel(t0 + 0.5 * h, q + 0.5 * h * k1q, qd + 0.5 * h * k1v)
        k3q, k3v = qd + 0.5 * h * k2v, accel(t0 + 0.5 * h, q + 0.5 * h * k2q, qd + 0.5 * h * k2v)
        k4q, k4v = qd + h * k3v, accel(t0 + h, q + h * k3q, qd + h * k3v)
        q = q + (h / 6.0) * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        qd = qd + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q, qd


def tracking_error(t: float | np.ndarray, q: np.ndarray, qd: np.ndarray, params: ArmParameters) -> np.ndarray:
    """Safety state ``x = [q - q_d; qd - qd_d]``, shape ``q.shape[:-1] + (4,)``."""
    q_ref, qd_ref, _ = reference(t, params)
    return np.concatenate([q - q_ref, qd - qd_ref], axis=-1)


class NetworkedArm:
    """Scalar networked arm integrated through Pinocchio (the reference implementation).

    State: plant ``(q, qd)`` and held measurement ``(qh, vh)``. :meth:`transmit` applies
    the delivery flag at ``t_k``; :meth:`advance` integrates over one interval.

    :param params: arm parameters.
    :param loop: timing and disturbance.
    """

    def __init__(self, params: ArmParameters = ArmParameters(), loop: LoopConfig = LoopConfig()) -> None:
        self.params = params
        self.loop = loop
        self.dynamics = PinocchioArm(params)

    def step(
        self, t: float, q: np.ndarray, qd: np.ndarray, qh: np.ndarray, vh: np.ndarray, delivered: bool, w: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One transmission interval from ``t = t_k``.

        :param delivered: packet of ``t_k`` delivered (the held measurement resets to the plant state).
        :param w: disturbance torque for the interval (zeros if ``None``).
        :return: ``(q, qd, qh, vh)`` at ``t_k + T`` (held values after this interval's transmission).
        """
        if delivered:
            qh, vh = q.copy(), qd.copy()
        p = self.params
        dyn = self.dynamics
        # The held measurement is constant over the interval, so M(qh) and V+G(qh, vh) are too.
        Mh = dyn.mass_matrix(qh)
        nle_h = dyn.nonlinear_effects(qh, vh)
        bias = nle_h + (0.0 if w is None else w)
        kp, kd = p.kp, p.kd
        h = self.loop.T / self.loop.n_sub

        def accel(tt: float, qq: np.ndarray, vv: np.ndarray) -> np.ndarray:
            q_ref, v_ref, a_ref = reference(tt, p)
            tau = Mh @ (a_ref - kp @ (qh - q_ref) - kd @ (vh - v_ref)) + bias
            return dyn.forward_dynamics(qq, vv, tau)

        q, qd = rk4(accel, t, q, qd, h, self.loop.n_sub)
        return q, qd, qh, vh


def batched_step(
    t: float | np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qh: np.ndarray,
    vh: np.ndarray,
    delivered: np.ndarray,
    params: ArmParameters,
    loop: LoopConfig,
    w: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Advance ``B`` arms by one interval at once with the closed-form dynamics (numpy).

    Same semantics as :meth:`NetworkedArm.step`; arrays have a leading batch axis
    (``q``: ``(B, 2)``, ``delivered``: ``(B,)``, ``t`` scalar or ``(B,)``). Inputs are not modified.
    """
    dmask = np.asarray(delivered, dtype=bool)[:, None]
    qh = np.where(dmask, q, qh)
    vh = np.where(dmask, qd, vh)
    t = np.broadcast_to(np.asarray(t, dtype=float), q.shape[:1])
    Mh = mass_matrix(qh, params)
    bias = coriolis(qh, vh, params) + gravity(qh, params)
    if w is not None:
        bias = bias + w
    kp, kd = params.kp, params.kd
    # Feedback terms that do not depend on time, hoisted out of the substeps.
    fb_q = qh @ kp.T
    fb_v = vh @ kd.T
    h = loop.T / loop.n_sub

    def accel(tt: np.ndarray, qq: np.ndarray, vv: np.ndarray) -> np.ndarray:
        q_ref, v_ref, a_ref = reference(tt, params)
        cmd = a_ref - fb_q + q_ref @ kp.T - fb_v + v_ref @ kd.T
        tau = np.einsum("bij,bj->bi", Mh, cmd) + bias
        return forward_dynamics(qq, vv, tau, params)

    q, qd = rk4(accel, t, q, qd, h, loop.n_sub)
    return q, qd, qh, vh
