"""The closed loop of the arm in ``(t, x, e)``: tracking error ``x``, network-induced error ``e`` (:mod:`.estimate`)."""

from __future__ import annotations

import numpy as np

from ..arm import ArmParameters, coriolis, forward_dynamics, gravity, mass_matrix, reference


def closed_loop_field(
    t: float | np.ndarray,
    x: np.ndarray,
    e: np.ndarray,
    params: ArmParameters = ArmParameters(),
    w: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Vector fields ``x_dot = f(t, x, e, w)`` and ``e_dot = g(t, x, e, w)`` between transmissions.

    Built from the closed forms of :mod:`sddc_gym.arm` with the controller of docs/model.md, section 3
    acting on the held measurement ``(qh, vh) = (q - e_q, qd - e_v)``.

    :param t: time(s), scalar or shape ``(B,)``.
    :param x: tracking state ``[q - q_d; qd - qd_d]``, shape ``(..., 4)``.
    :param e: network-induced error ``[q - qh; qd - vh]``, shape ``(..., 4)``.
    :param w: disturbance torque, shape ``(..., 2)`` (zero if ``None``).
    :return: ``(x_dot, e_dot)``, each of shape ``x.shape``.
    """
    x = np.asarray(x, dtype=float)
    e = np.asarray(e, dtype=float)
    q_ref, v_ref, a_ref = reference(np.broadcast_to(np.asarray(t, dtype=float), x.shape[:-1]), params)
    q = q_ref + x[..., :2]
    qd = v_ref + x[..., 2:]
    qh = q - e[..., :2]
    vh = qd - e[..., 2:]
    cmd = a_ref - (qh - q_ref) @ params.kp.T - (vh - v_ref) @ params.kd.T
    tau = np.einsum("...ij,...j->...i", mass_matrix(qh, params), cmd) + coriolis(qh, vh, params) + gravity(qh, params)
    if w is not None:
        tau = tau + w
    qdd = forward_dynamics(q, qd, tau, params)
    x_dot = np.concatenate([x[..., 2:], qdd - a_ref], axis=-1)
    e_dot = np.concatenate([qd, qdd], axis=-1)
    return x_dot, e_dot


def inf_norm(v: np.ndarray) -> np.ndarray:
    """Infinity norm over the last axis (the norm of the safe set and of every certificate bound).

    :param v: vectors, shape ``(..., n)``.
    :return: ``max_i |v_i|``, shape ``v.shape[:-1]``.
    """
    return np.max(np.abs(v), axis=-1)


def reference_period(params: ArmParameters) -> float:
    """Period of the reference trajectory, ``1 / frequency`` (``1`` for a constant reference).

    :param params: arm parameters (``frequency`` in Hz).
    """
    return 1.0 / params.frequency if params.frequency > 0.0 else 1.0


def reference_offset(params: ArmParameters = ArmParameters()) -> float:
    """``sup_t |g(t, 0, 0, 0)|_inf = sup_t |[qd_d(t); qdd_d(t)]|_inf = max_i max(A_i w, A_i w^2)``."""
    om = 2.0 * np.pi * params.frequency
    amp = np.abs(params.amplitude)
    return float(np.max(np.concatenate([amp * om, amp * om * om])))
