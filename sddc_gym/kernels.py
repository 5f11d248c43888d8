"""Compiled (numba) closed-form kernels for batched simulation of the networked arm.

The plant is the paper's two-link arm (docs/model.md, section 3) with the closed forms of
:mod:`sddc_gym.arm` (``M(q)``, ``V(q, qd)``, ``G(q)``, the explicit 2x2 inverse). The
kernels reproduce :meth:`sddc_gym.arm.NetworkedArm.step` exactly in structure (same
RK4 stages, same stage times ``t_k + i h``, ``+ h/2``, ``+ h``), so they differ from the
Pinocchio reference only by floating-point rounding; ``tests/test_kernels.py`` holds
them to Pinocchio at random states to 1e-10.

All kernels are ``@njit(cache=True)``: the first call in a fresh checkout compiles
(a few seconds) and writes the machine code next to this file's ``__pycache__``;
later processes load it. :func:`arm_interval` has a serial and a ``parallel=True``
(``prange`` over the batch) build; :func:`arm_interval` picks the parallel one for
batches of at least :data:`PARALLEL_MIN_BATCH` arms.

Parameter vector layout (:func:`pack_params`), float64, length 16:
``[m1, m2, a1, a2, g, kp00, kp01, kp10, kp11, kd00, kd01, kd10, kd11, amp0, amp1, frequency]``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .arm import ArmParameters, LoopConfig
from .sampling import inverse_cdf as inverse_cdf  # re-exported: the vector env, simulation and baselines use it
from .sampling import sample_categorical as sample_categorical

#: Batches at least this large use the ``parallel=True`` build of the interval kernel.
PARALLEL_MIN_BATCH = 256

#: LLVM fast-math flags without ``nnan``/``ninf``: diverging arms must still produce inf/nan,
#: which the environments detect.
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

#: Length of the packed parameter vector.
N_PARAMS = 16


def pack_params(params: ArmParameters) -> np.ndarray:
    """Flatten :class:`~sddc_gym.arm.ArmParameters` into the float64 vector the kernels take.

    :param params: arm parameters.
    :return: array of shape ``(16,)`` (layout in the module docstring).
    """
    return np.concatenate(
        [
            [params.m1, params.m2, params.a1, params.a2, params.g],
            params.kp.reshape(-1),
            params.kd.reshape(-1),
            params.amplitude,
            [params.frequency],
        ]
    ).astype(np.float64)


@nb.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _accel(p: np.ndarray, q0: float, q1: float, v0: float, v1: float, tau0: float, tau1: float) -> tuple[float, float]:
    """Closed-form ``qdd = M(q)^{-1} (tau - V(q, qd) - G(q))`` for one arm."""
    m1, m2, a1, a2, g = p[0], p[1], p[2], p[3], p[4]
    # sin/cos pairs of the same argument (LLVM fuses them) and cos(q0 + q1) by the addition
    # formula: two sincos calls per stage instead of four transcendentals (~1.3x throughput).
    c2 = math.cos(q1)
    s2 = math.sin(q1)
    c1 = math.cos(q0)
    s1 = math.sin(q0)
    M00 = (m1 + m2) * a1 * a1 + m2 * a2 * (a2 + 2.0 * a1 * c2)
    M01 = m2 * a2 * (a2 + a1 * c2)
    M11 = m2 * a2 * a2
    k = m2 * a1 * a2 * s2
    c12 = c1 * c2 - s1 * s2
    r0 = tau0 - (-k * (2.0 * v0 * v1 + v1 * v1)) - ((m1 + m2) * g * a1 * c1 + m2 * g * a2 * c12)
    r1 = tau1 - (k * v0 * v0) - (m2 * g * a2 * c12)
    det = M00 * M11 - M01 * M01
    return (M11 * r0 - M01 * r1) / det, (M00 * r1 - M01 * r0) / det


@nb.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def forward_dynamics(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Batched closed-form forward dynamics (for testing against ``pinocchio.aba``).

    :param q: joint angles, shape ``(B, 2)``.
    :param qd: joint velocities, shape ``(B, 2)``.
    :param tau: joint torques, shape ``(B, 2)``.
    :param p: packed parameters (:func:`pack_params`).
    :return: ``qdd``, shape ``(B, 2)``.
    """
    out = np.empty_like(q)
    for b in range(q.shape[0]):
        a0, a1 = _accel(p, q[b, 0], q[b, 1], qd[b, 0], qd[b, 1], tau[b, 0], tau[b, 1])
        out[b, 0] = a0
        out[b, 1] = a1
    return out


@nb.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _interval_one(
    p: np.ndarray,
    t: float,
    q: np.ndarray,
    qd: np.ndarray,
    qh: np.ndarray,
    vh: np.ndarray,
    w: np.ndarray,
    delivered: np.ndarray,
    b: int,
    T: float,
    n_sub: int,
    sin_tab: np.ndarray,
    cos_tab: np.ndarray,
) -> None:
    """Advance arm ``b`` of the batch by one interval in place (semantics of ``NetworkedArm.step``).

    The controller torque is affine in the reference phase: with ``s = sin(omega t)``,
    ``c = cos(omega t)``, ``tau(t) = S s + C c + D``, where ``S``, ``C``, ``D`` depend only on
    the held measurement. The phase at the stage times ``t + j h / 2`` comes from the
    angle-addition formula with the shared tables ``sin_tab[j] = sin(omega j h / 2)``,
    ``cos_tab[j] = cos(omega j h / 2)``.
    """
    if delivered[b]:
        qh[b, 0] = q[b, 0]
        qh[b, 1] = q[b, 1]
        vh[b, 0] = qd[b, 0]
        vh[b, 1] = qd[b, 1]
    m1, m2, a1, a2, g = p[0], p[1], p[2], p[3], p[4]
    h0, h1 = qh[b, 0], qh[b, 1]
    u0, u1 = vh[b, 0], vh[b, 1]
    # Held-measurement terms: constant over the interval.
    c2 = math.cos(h1)
    Mh00 = (m1 + m2) * a1 * a1 + m2 * a2 * (a2 + 2.0 * a1 * c2)
    Mh01 = m2 * a2 * (a2 + a1 * c2)
    Mh11 = m2 * a2 * a2
    k = m2 * a1 * a2 * math.sin(h1)
    c12 = math.cos(h0 + h1)
    bias0 = -k * (2.0 * u0 * u1 + u1 * u1) + (m1 + m2) * g * a1 * math.cos(h0) + m2 * g * a2 * c12 + w[b, 0]
    bias1 = k * u0 * u0 + m2 * g * a2 * c12 + w[b, 1]
    om = 2.0 * math.pi * p[15]
    amp0, amp1 = p[13], p[14]
    # cmd = a_ref - Kp (qh - q_ref) - Kd (vh - v_ref) = cs * s + cc * c + c0
    cs0 = -amp0 * om * om + p[5] * amp0 + p[6] * amp1
    cs1 = -amp1 * om * om + p[7] * amp0 + p[8] * amp1
    cc0 = om * (p[9] * amp0 + p[10] * amp1)
    cc1 = om * (p[11] * amp0 + p[12] * amp1)
    k0 = -(p[5] * h0 + p[6] * h1) - (p[9] * u0 + p[10] * u1)
    k1 = -(p[7] * h0 + p[8] * h1) - (p[11] * u0 + p[12] * u1)
    S0, S1 = Mh00 * cs0 + Mh01 * cs1, Mh01 * cs0 + Mh11 * cs1
    C0, C1 = Mh00 * cc0 + Mh01 * cc1, Mh01 * cc0 + Mh11 * cc1
    D0, D1 = Mh00 * k0 + Mh01 * k1 + bias0, Mh01 * k0 + Mh11 * k1 + bias1
    st = math.sin(om * t)
    ct = math.cos(om * t)
    x0, x1 = q[b, 0], q[b, 1]
    y0, y1 = qd[b, 0], qd[b, 1]
    h = T / n_sub
    hh = 0.5 * h
    h6 = h / 6.0
    # torque at the start of substep 0
    ta0, ta1 = S0 * st + C0 * ct + D0, S1 * st + C1 * ct + D1
    for i in range(n_sub):
        j = 2 * i + 1
        s = st * cos_tab[j] + ct * sin_tab[j]
        c = ct * cos_tab[j] - st * sin_tab[j]
        tb0, tb1 = S0 * s + C0 * c + D0, S1 * s + C1 * c + D1
        s = st * cos_tab[j + 1] + ct * sin_tab[j + 1]
        c = ct * cos_tab[j + 1] - st * sin_tab[j + 1]
        tc0, tc1 = S0 * s + C0 * c + D0, S1 * s + C1 * c + D1
        k1v0, k1v1 = _accel(p, x0, x1, y0, y1, ta0, ta1)
        k2q0, k2q1 = y0 + hh * k1v0, y1 + hh * k1v1
        k2v0, k2v1 = _accel(p, x0 + hh * y0, x1 + hh * y1, k2q0, k2q1, tb0, tb1)
        k3q0, k3q1 = y0 + hh * k2v0, y1 + hh * k2v1
        k3v0, k3v1 = _accel(p, x0 + hh * k2q0, x1 + hh * k2q1, k3q0, k3q1, tb0, tb1)
        k4q0, k4q1 = y0 + h * k3v0, y1 + h * k3v1
        k4v0, k4v1 = _accel(p, x0 + h * k3q0, x1 + h * k3q1, k4q0, k4q1, tc0, tc1)
        x0 = x0 + h6 * (y0 + 2.0 * k2q0 + 2.0 * k3q0 + k4q0)
        x1 = x1 + h6 * (y1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1)
        y0 = y0 + h6 * (k1v0 + 2.0 * k2v0 + 2.0 * k3v0 + k4v0)
        y1 = y1 + h6 * (k1v1 + 2.0 * k2v1 + 2.0 * k3v1 + k4v1)
        ta0, ta1 = tc0, tc1
    q[b, 0] = x0
    q[b, 1] = x1
    qd[b, 0] = y0
    qd[b, 1] = y1


@nb.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _phase_tables(p: np.ndarray, T: float, n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """``sin(omega j h / 2)`` and ``cos(omega j h / 2)`` for ``j = 0..2 n_sub``."""
    om = 2.0 * math.pi * p[15]
    h = T / n_sub
    sin_tab = np.empty(2 * n_sub + 1)
    cos_tab = np.empty(2 * n_sub + 1)
    for j in range(2 * n_sub + 1):
        sin_tab[j] = math.sin(om * (0.5 * h * j))
        cos_tab[j] = math.cos(om * (0.5 * h * j))
    return sin_tab, cos_tab


# Two separately named functions: numba's on-disk cache is keyed by the Python function,
# so one function compiled twice (serial and parallel) would share, and confuse, one cache entry.
@nb.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _interval_serial(p, t, q, qd, qh, vh, w, delivered, T, n_sub):  # untyped: numba types it from the call
    sin_tab, cos_tab = _phase_tables(p, T, n_sub)
    for b in range(q.shape[0]):
        _interval_one(p, t[b], q, qd, qh, vh, w, delivered, b, T, n_sub, sin_tab, cos_tab)


@nb.njit(cache=True, parallel=True, error_model="numpy", fastmath=_FASTMATH)
def _interval_parallel(p, t, q, qd, qh, vh, w, delivered, T, n_sub):  # untyped: numba types it from the call
    sin_tab, cos_tab = _phase_tables(p, T, n_sub)
    for b in nb.prange(q.shape[0]):
        _interval_one(p, t[b], q, qd, qh, vh, w, delivered, b, T, n_sub, sin_tab, cos_tab)


def arm_interval(
    p: np.ndarray,
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qh: np.ndarray,
    vh: np.ndarray,
    w: np.ndarray,
    delivered: np.ndarray,
    T: float,
    n_sub: int,
    parallel: bool | None = None,
) -> None:
    """Advance ``B`` networked arms by one transmission interval, **in place**.

    Semantics of :meth:`sddc_gym.arm.NetworkedArm.step` for every arm ``b``: if
    ``delivered[b]`` the held measurement ``(qh, vh)`` is reset to ``(q, qd)``; then
    ``n_sub`` RK4 substeps over ``[t[b], t[b] + T)`` under the feedback-linearising
    controller acting on the held measurement, plus the torque ``w[b]``.

    :param p: packed parameters (:func:`pack_params`).
    :param t: interval start times ``t_k``, float64 ``(B,)``.
    :param q: joint angles, float64 C-contiguous ``(B, 2)``; overwritten with ``q(t_k + T)``.
    :param qd: joint velocities ``(B, 2)``; overwritten.
    :param qh: held angles ``(B, 2)``; overwritten where delivered.
    :param vh: held velocities ``(B, 2)``; overwritten where delivered.
    :param w: disturbance torques ``(B, 2)`` (zeros for none).
    :param delivered: delivery flags, bool ``(B,)``.
    :param T: interval length ``> 0``.
    :param n_sub: RK4 substeps ``>= 1``.
    :param parallel: force the parallel (``True``) or serial (``False``) build; ``None``
        picks parallel for ``B >= PARALLEL_MIN_BATCH``.
    """
    if parallel is None:
        parallel = q.shape[0] >= PARALLEL_MIN_BATCH
    # numba types a read-only array (broadcast_to's view, say) apart from a writable one: passing one compiled a
    # second build of the kernel, several seconds in each fresh process (seen in a fresh clone's cache)
    t, w, delivered = (a if a.flags.writeable else a.copy() for a in (t, w, delivered))
    fn = _interval_parallel if parallel else _interval_serial
    fn(p, t, q, qd, qh, vh, w, delivered, float(T), int(n_sub))


def arm_interval_numpy(
    params: ArmParameters,
    loop: LoopConfig,
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qh: np.ndarray,
    vh: np.ndarray,
    delivered: np.ndarray,
    w: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Out-of-place convenience wrapper with the signature of :func:`sddc_gym.arm.batched_step`.

    :return: ``(q, qd, qh, vh)`` after the interval (new arrays; inputs untouched).
    """
    q = np.array(q, dtype=np.float64, order="C")
    qd = np.array(qd, dtype=np.float64, order="C")
    qh = np.array(qh, dtype=np.float64, order="C")
    vh = np.array(vh, dtype=np.float64, order="C")
    B = q.shape[0]
    t_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(t, dtype=np.float64), (B,)))
    w_arr = np.zeros((B, 2)) if w is None else np.ascontiguousarray(w, dtype=np.float64)
    arm_interval(pack_params(params), t_arr, q, qd, qh, vh, w_arr, np.ascontiguousarray(delivered, dtype=np.bool_), loop.T, loop.n_sub)
    return q, qd, qh, vh


# --- categorical sampling: the one inverse-CDF sampler of the env, the simulation and the baselines ---


def warmup() -> None:
    """Compile (or load from cache) every kernel on tiny inputs."""
    p = pack_params(ArmParameters())
    z = np.zeros((1, 2))
    forward_dynamics(z, z, z, p)
    for par in (False, True):
        arm_interval(p, np.zeros(1), z.copy(), z.copy(), z.copy(), z.copy(), z, np.zeros(1, dtype=np.bool_), 0.05, 10, parallel=par)
