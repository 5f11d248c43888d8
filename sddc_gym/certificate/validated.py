r"""Validated-numerics proof of the certificate constants ``L1, L2, L3, gamma1, c0`` (python-flint ``arb``).

Everything uses the infinity norm. Tracking error ``x = [q - q_d; qd - qd_d]``, network-induced
error ``e = [q - qh; qd - vh]`` (plant now minus held measurement, :mod:`.estimate`). Between
transmissions ``e_dot = g(t, x, e) = [qd; qdd]`` and ``x_dot = A x + [0; Delta(t, x, e)]`` with
``A = [[0, I], [-Kp, -Kd]]`` and ``Delta = qdd(t, x, e) - (qdd_d - Kp x_q - Kd x_v)``, which
vanishes at ``e = 0`` (feedback linearisation is exact). The constants:

* ``L1 = sup |Delta(t, x, e)|_inf / |e|_inf`` over the region (sector constant; it bounds the
  perturbation of ``x_dot`` and the growth of ``e_dot`` alike, since ``g(t,x,e) - g(t,x,0) = [0; Delta]``);
* ``L2 = ||A||_inf = 10``: ``g(t, x, 0) - g(t, 0, 0) = A x``;
* ``c0 = sup_t |[qd_d; qdd_d]|_inf = max_i max(A_i w, A_i w^2)``;
* ``Gamma = int_0^inf max_i |k_i(t)|_1 dt`` with ``k_i`` the rows of ``e^{A t} [0; I]``, and
  ``gamma1 = L1 * Gamma``;
* ``L3 = sup_q ||M(q)^{-1}||_inf`` (``w`` enters ``e_dot`` as ``M(q)^{-1} w``).

Region
------
The plant state is in the safe set at time ``t`` (``|x|_inf <= r``) and the held measurement is
the plant state at an earlier time ``t_h`` that was in the safe set too:
``(qh, vh) = (q_d(t_h), qd_d(t_h)) + x_h``, ``|x_h|_inf <= r``. With ``q_d = A_i sin(w t)``,
every such position (plant or held) lies in ``[-(A_i + r), A_i + r]`` and every velocity in
``[-(A_i w + r), A_i w + r]``. The proof box is the product (6-D)::

    q2  in [-(A_2 + r), A_2 + r]            plant elbow angle (M(q)^{-1} depends on q2 only)
    qh1 in [-(A_1 + r), A_1 + r]            held (segment) positions
    qh2 in [-(A_2 + r), A_2 + r]
    vh1 in [-(A_1 w + r), A_1 w + r]        held (segment) velocities
    vh2 in [-(A_2 w + r), A_2 w + r]
    phase in [0, 2 pi]                      reference phase w t (q_d, qd_d, qdd_d at time t)

(endpoints rounded outwards). It is a product of intervals containing both the plant state
``(q, qd)`` and the held state ``(qh, vh)``, hence the whole segment between them.

Jacobian (mean-value form for L1)
---------------------------------
The plant's own ``V(q, qd), G(q)`` do not depend on the held measurement, so with ``p = (qh, vh)``
``Delta(e) = F(z - e) - F(z)``, ``F(p) = M(q)^{-1} (tau(p) - V(q, qd) - G(q))``, ``z = (q, qd)``, and
``|Delta|_inf <= sup_{s in [0,1]} ||J(z - s e)||_inf |e|_inf`` with ``J = dF/dp = M(q)^{-1} D``,
``D = d tau / d(qh1, qh2, vh1, vh2)`` (2x4). Writing ``c = cos qh2, s = sin qh2``,
``s12 = sin(qh1 + qh2)``, ``k = m2 a1 a2``,
``u = qdd_d - Kp (qh - q_d) - Kd (vh - qd_d)`` (the commanded acceleration; since
``q_d, qd_d, qdd_d`` are sinusoids of one phase ``phi``, ``u_i = R_i sin(phi + delta_i) - (Kp qh)_i - (Kd vh)_i``
with ``R_i sin(phi + delta_i) = (qdd_d + Kp q_d + Kd qd_d)_i``):

* ``D[:, qh1] = -(M(qh) Kp)[:, 0] + [-(m1 + m2) g a1 sin qh1 - m2 g a2 s12,  -m2 g a2 s12]``
* ``D[:, qh2] = -(M(qh) Kp)[:, 1] + [-k s (2 u1 + u2), -k s u1] + [-k c (2 vh1 vh2 + vh2^2), k c vh1^2] + [-m2 g a2 s12, -m2 g a2 s12]``
* ``D[:, vh1] = -(M(qh) Kd)[:, 0] + [-2 k s vh2,  2 k s vh1]``
* ``D[:, vh2] = -(M(qh) Kd)[:, 1] + [-2 k s (vh1 + vh2),  0]``

with ``M11 = (m1 + m2) a1^2 + m2 a2 (a2 + 2 a1 c)``, ``M12 = m2 a2 (a2 + a1 c)``, ``M22 = m2 a2^2``,
and ``M(q)^{-1} = [[M22, -M12], [-M12, M11]](q2) / det``, ``det = m2 a1^2 a2^2 (m1 + m2 sin^2 q2)``.
``L1 <= sup_box max_i sum_j |J_ij|``.

Branch and bound
----------------
``J`` is evaluated in ``arb`` ball arithmetic over a box (every input an interval); the upper
end of ``max_i sum_j |J_ij|`` is a rigorous bound over the box. Best-first: pop the box with the
largest bound, bisect its relatively widest coordinate, bound both halves; boxes whose bound is
already within the tolerance are set aside (their bound is kept). Stop when the largest bound is
``<= (1 + tolerance) x`` the best point value (numpy, box centres and a prior local search). The
proven value is the largest bound over all live and set-aside boxes, whose union is the box.

``Gamma``: per joint (``Kp = kp I, Kd = kd I``) the impulse response ``y`` of
``1 / (s^2 + kd s + kp)`` is ``(e^{r1 t} - e^{r2 t}) / (r1 - r2)``; ``max(|y|, |y'|)`` equals ``y'`` on
``[0, t_a]``, ``y`` on ``[t_a, t_b]`` and ``-y'`` on ``[t_b, inf)`` with the closed-form crossings
``t_a = ln((1 - r2)/(1 - r1)) / (r1 - r2)`` (``y = y'``) and ``t_b = ln((1 + r2)/(1 + r1)) / (r1 - r2)``
(``y = -y'``), and the zero ``t* = ln(r2 / r1) / (r1 - r2)`` of ``y'`` with ``t_a < t* < t_b``
(checked in ``arb``). Hence ``Gamma = y(t_a) + y(t_b) + Y(t_b) - Y(t_a)``, ``Y`` the antiderivative.

``python -m sddc_gym.certificate.validated --out sddc_gym/data/proven_constants.json`` regenerates
the shipped record; ``--coarse`` runs the quick proof.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

import flint
import numpy as np
from flint import arb

from .._validation import check_positive, check_positive_int
from ..arm import ArmParameters, mass_matrix
from .estimate import _theta_to_points, closed_loop_field, reference_offset

__all__ = [
    "BOX_VARIABLES",
    "COARSE_TOLERANCE",
    "DEFAULT_TOLERANCE",
    "ConstantProof",
    "ProofRecord",
    "gamma_integral",
    "jacobian_arb",
    "jacobian_norm_upper",
    "jacobian_numpy",
    "main",
    "prove_constants",
    "prove_gamma",
    "prove_L3",
    "proof_box",
    "ratio_witness",
    "sector_ratio",
    "write_record",
]

#: Coordinates of the L1 proof box, in order.
BOX_VARIABLES: tuple[str, ...] = ("q2", "qh1", "qh2", "vh1", "vh2", "phase")
#: Relative tolerance of the full proof (upper bound vs. best Jacobian norm at a point).
DEFAULT_TOLERANCE = 0.01
#: Relative tolerance of the quick proof used by the test suite.
COARSE_TOLERANCE = 0.25
COMMAND = "python -m sddc_gym.certificate.validated --out sddc_gym/data/proven_constants.json"


# --- small arb helpers --------------------------------------------------------------------------


def _float_upper(x: arb) -> float:
    """The least double found ``>=`` every point of the ball ``x`` (certified by an ``arb`` comparison)."""
    c = float(x.mid()) + float(x.rad())
    while not (x <= arb(c)):
        c = math.nextafter(c, math.inf) if abs(c) < 1e300 else math.inf
        if c == math.inf:
            break
    return c


def _float_lower(x: arb) -> float:
    """The largest double found ``<=`` every point of ``x``."""
    return -_float_upper(-x)


def _interval(lo: float, hi: float) -> arb:
    """A ball containing the real interval ``[lo, hi]`` (floats are exact binary numbers)."""
    if lo == hi:
        return arb(lo)
    return arb(lo).union(arb(hi))


def _check_params(params: Any) -> ArmParameters:
    if not isinstance(params, ArmParameters):
        raise ValueError(f"params: must be an ArmParameters, got {type(params).__name__}")
    if params.frequency <= 0.0:
        raise ValueError("params: frequency must be > 0 (the reference phase parameterises the proof box)")
    return params


@dataclass(frozen=True)
class _ArbConstants:
    """The model's parameters as exact balls (each float is exact), derived constants in ``arb``."""

    m1: arb
    m2: arb
    a1: arb
    a2: arb
    g: arb
    kp: tuple[tuple[arb, arb], tuple[arb, arb]]
    kd: tuple[tuple[arb, arb], tuple[arb, arb]]
    omega: arb
    amp: tuple[arb, arb]
    k: arb
    R: tuple[arb, arb]
    delta: tuple[arb, arb]


def _arb_constants(params: ArmParameters) -> _ArbConstants:
    m1, m2, a1, a2, g = (arb(float(v)) for v in (params.m1, params.m2, params.a1, params.a2, params.g))
    kp = ((arb(float(params.kp[0, 0])), arb(float(params.kp[0, 1]))), (arb(float(params.kp[1, 0])), arb(float(params.kp[1, 1]))))
    kd = ((arb(float(params.kd[0, 0])), arb(float(params.kd[0, 1]))), (arb(float(params.kd[1, 0])), arb(float(params.kd[1, 1]))))
    omega = 2 * arb.pi() * arb(float(params.frequency))
    amp = (arb(float(params.amplitude[0])), arb(float(params.amplitude[1])))
    R: list[arb] = []
    delta: list[arb] = []
    for i in range(2):
        # (qdd_d + Kp q_d + Kd qd_d)_i = alpha_i sin(phi) + beta_i cos(phi) = R_i sin(phi + delta_i)
        alpha = -amp[i] * omega * omega + kp[i][0] * amp[0] + kp[i][1] * amp[1]
        beta = (kd[i][0] * amp[0] + kd[i][1] * amp[1]) * omega
        R.append((alpha * alpha + beta * beta).sqrt())
        delta.append(arb.atan2(beta, alpha))
    return _ArbConstants(m1, m2, a1, a2, g, kp, kd, omega, amp, m2 * a1 * a2, (R[0], R[1]), (delta[0], delta[1]))


# --- region -------------------------------------------------------------------------------------


def proof_box(params: ArmParameters = ArmParameters(), r_safe: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The L1 proof box over :data:`BOX_VARIABLES`, endpoints rounded outwards.

    :param params: arm parameters (reference frequency ``> 0``).
    :param r_safe: safe-set radius ``> 0``.
    :return: ``(lo, hi)``, float arrays of shape ``(6,)``.
    """
    params = _check_params(params)
    r_safe = check_positive(r_safe, "r_safe")
    c = _arb_constants(params)
    r = arb(r_safe)
    qlim = [_float_upper(abs(c.amp[i]) + r) for i in range(2)]
    vlim = [_float_upper(abs(c.amp[i]) * c.omega + r) for i in range(2)]
    two_pi = _float_upper(2 * arb.pi())
    hi = np.array([qlim[1], qlim[0], qlim[1], vlim[0], vlim[1], two_pi])
    lo = -hi
    lo[5] = 0.0
    return lo, hi


def region_description(params: ArmParameters = ArmParameters(), r_safe: float = 0.5) -> dict[str, Any]:
    """JSON-ready description of the region and of the proof box.

    :param params: arm parameters.
    :param r_safe: safe-set radius ``> 0``.
    """
    lo, hi = proof_box(params, r_safe)
    return {
        "r_safe": float(r_safe),
        "norm": "inf",
        "definition": (
            "|x|_inf <= r_safe at time t and the held measurement (qh, vh) = (q_d(t_h), qd_d(t_h)) + x_h with "
            "|x_h|_inf <= r_safe for some earlier t_h; x = [q - q_d; qd - qd_d], e = [q - qh; qd - vh]"
        ),
        "box": {name: [float(a), float(b)] for name, a, b in zip(BOX_VARIABLES, lo, hi)},
        "box_note": (
            "product of intervals containing the plant state and the held state (hence the segment between them); "
            "positions |q_i| <= A_i + r, velocities |v_i| <= A_i w + r, reference phase w t in [0, 2 pi]"
        ),
    }


# --- the Jacobian dqdd/d(qh, vh) ----------------------------------------------------------------


def jacobian_numpy(
    q2: np.ndarray, qh: np.ndarray, vh: np.ndarray, phase: np.ndarray, params: ArmParameters = ArmParameters()
) -> np.ndarray:
    """``J = d qdd / d(qh1, qh2, vh1, vh2)`` (module docstring), vectorised, shape ``q2.shape + (2, 4)``.

    :param q2: plant elbow angle, shape ``(...)``.
    :param qh: held positions, shape ``(..., 2)``.
    :param vh: held velocities, shape ``(..., 2)``.
    :param phase: reference phase ``w t``, shape ``(...)``.
    :param params: arm parameters.
    """
    m1, m2, a1, a2, g = params.m1, params.m2, params.a1, params.a2, params.g
    k = m2 * a1 * a2
    om = 2.0 * np.pi * params.frequency
    A = params.amplitude
    q2, phase = np.asarray(q2, dtype=float), np.asarray(phase, dtype=float)
    qh, vh = np.asarray(qh, dtype=float), np.asarray(vh, dtype=float)
    sp, cp = np.sin(phase)[..., None], np.cos(phase)[..., None]
    q_d, v_d, a_d = A * sp, A * om * cp, -A * om * om * sp
    u = a_d - (qh - q_d) @ params.kp.T - (vh - v_d) @ params.kd.T
    c, s = np.cos(qh[..., 1]), np.sin(qh[..., 1])
    s12 = np.sin(qh[..., 0] + qh[..., 1])
    v1, v2 = vh[..., 0], vh[..., 1]
    Mh = mass_matrix(qh, params)
    MKp = Mh @ params.kp
    MKd = Mh @ params.kd
    D = np.empty(q2.shape + (2, 4))
    D[..., 0, 0] = -MKp[..., 0, 0] - (m1 + m2) * g * a1 * np.sin(qh[..., 0]) - m2 * g * a2 * s12
    D[..., 1, 0] = -MKp[..., 1, 0] - m2 * g * a2 * s12
    D[..., 0, 1] = -MKp[..., 0, 1] - k * s * (2.0 * u[..., 0] + u[..., 1]) - k * c * (2.0 * v1 * v2 + v2 * v2) - m2 * g * a2 * s12
    D[..., 1, 1] = -MKp[..., 1, 1] - k * s * u[..., 0] + k * c * v1 * v1 - m2 * g * a2 * s12
    D[..., 0, 2] = -MKd[..., 0, 0] - 2.0 * k * s * v2
    D[..., 1, 2] = -MKd[..., 1, 0] + 2.0 * k * s * v1
    D[..., 0, 3] = -MKd[..., 0, 1] - 2.0 * k * s * (v1 + v2)
    D[..., 1, 3] = -MKd[..., 1, 1]
    C, S = np.cos(q2), np.sin(q2)
    det = m2 * a1**2 * a2**2 * (m1 + m2 * S * S)
    M11 = (m1 + m2) * a1**2 + m2 * a2 * (a2 + 2.0 * a1 * C)
    M12 = m2 * a2 * (a2 + a1 * C)
    M22 = m2 * a2**2 * np.ones_like(C)
    Minv = np.stack([np.stack([M22, -M12], -1), np.stack([-M12, M11], -1)], -2) / det[..., None, None]
    return Minv @ D


def jacobian_norm_numpy(points: np.ndarray, params: ArmParameters = ArmParameters()) -> np.ndarray:
    """``||J||_inf`` (max row sum) at box points ``(q2, qh1, qh2, vh1, vh2, phase)``, shape ``(..., 6)`` -> ``(...)``.

    :param points: points of the proof box.
    :param params: arm parameters.
    """
    p = np.asarray(points, dtype=float)
    J = jacobian_numpy(p[..., 0], p[..., 1:3], p[..., 3:5], p[..., 5], params)
    return np.abs(J).sum(axis=-1).max(axis=-1)


def jacobian_arb(box: Sequence[arb], params: ArmParameters = ArmParameters(), _c: _ArbConstants | None = None) -> list[list[arb]]:
    """``J`` (2x4, module docstring) in ball arithmetic: every entry contains ``J`` over the box.

    :param box: six balls ``(q2, qh1, qh2, vh1, vh2, phase)``.
    :param params: arm parameters.
    """
    c = _arb_constants(params) if _c is None else _c
    q2, qh1, qh2, v1, v2, phase = box
    m1, m2, a1, a2, g, k = c.m1, c.m2, c.a1, c.a2, c.g, c.k
    kp, kd = c.kp, c.kd
    cs, sn = qh2.cos(), qh2.sin()
    s12 = (qh1 + qh2).sin()
    M11 = (m1 + m2) * a1 * a1 + m2 * a2 * (a2 + 2 * a1 * cs)
    M12 = m2 * a2 * (a2 + a1 * cs)
    M22 = m2 * a2 * a2
    Mh = ((M11, M12), (M12, M22))
    u = [c.R[i] * (phase + c.delta[i]).sin() - (kp[i][0] * qh1 + kp[i][1] * qh2) - (kd[i][0] * v1 + kd[i][1] * v2) for i in range(2)]
    MKp = [[Mh[i][0] * kp[0][j] + Mh[i][1] * kp[1][j] for j in range(2)] for i in range(2)]
    MKd = [[Mh[i][0] * kd[0][j] + Mh[i][1] * kd[1][j] for j in range(2)] for i in range(2)]
    gs12 = m2 * g * a2 * s12
    D = [
        [
            -MKp[0][0] - (m1 + m2) * g * a1 * qh1.sin() - gs12,
            -MKp[0][1] - k * sn * (2 * u[0] + u[1]) - k * cs * (v2 * (2 * v1 + v2)) - gs12,
            -MKd[0][0] - 2 * k * sn * v2,
            -MKd[0][1] - 2 * k * sn * (v1 + v2),
        ],
        [
            -MKp[1][0] - gs12,
            -MKp[1][1] - k * sn * u[0] + k * cs * (v1 * v1) - gs12,
            -MKd[1][0] + 2 * k * sn * v1,
            -MKd[1][1],
        ],
    ]
    C, S = q2.cos(), q2.sin()
    det = m2 * a1 * a1 * a2 * a2 * (m1 + m2 * (S * S))
    P11 = (m1 + m2) * a1 * a1 + m2 * a2 * (a2 + 2 * a1 * C)
    P12 = m2 * a2 * (a2 + a1 * C)
    Minv = ((M22 / det, -P12 / det), (-P12 / det, P11 / det))
    return [[Minv[i][0] * D[0][j] + Minv[i][1] * D[1][j] for j in range(4)] for i in range(2)]


class _Dual:
    """Forward-mode first derivatives over ``arb``: a value ball and its gradient balls (6 coordinates)."""

    __slots__ = ("v", "d")

    def __init__(self, v: arb, d: tuple[arb, ...]) -> None:
        self.v, self.d = v, d

    def __add__(self, o: Any) -> _Dual:
        if isinstance(o, _Dual):
            return _Dual(self.v + o.v, tuple(a + b for a, b in zip(self.d, o.d)))
        return _Dual(self.v + o, self.d)

    __radd__ = __add__

    def __neg__(self) -> _Dual:
        return _Dual(-self.v, tuple(-a for a in self.d))

    def __sub__(self, o: Any) -> _Dual:
        return self + (-o)

    def __rsub__(self, o: Any) -> _Dual:
        return (-self) + o

    def __mul__(self, o: Any) -> _Dual:
        if isinstance(o, _Dual):
            return _Dual(self.v * o.v, tuple(a * o.v + self.v * b for a, b in zip(self.d, o.d)))
        return _Dual(self.v * o, tuple(a * o for a in self.d))

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> _Dual:
        if isinstance(o, _Dual):
            inv = 1 / o.v
            return _Dual(self.v * inv, tuple((a * o.v - self.v * b) * inv * inv for a, b in zip(self.d, o.d)))
        return _Dual(self.v / o, tuple(a / o for a in self.d))

    def __rtruediv__(self, o: Any) -> _Dual:
        inv = 1 / self.v
        return _Dual(o * inv, tuple(-o * a * inv * inv for a in self.d))

    def sin(self) -> _Dual:
        c = self.v.cos()
        return _Dual(self.v.sin(), tuple(a * c for a in self.d))

    def cos(self) -> _Dual:
        s = -self.v.sin()
        return _Dual(self.v.cos(), tuple(a * s for a in self.d))


_ZERO = arb(0)
_ONE = arb(1)


def _dual_box(balls: Sequence[arb]) -> list[_Dual]:
    n = len(balls)
    return [_Dual(b, tuple(_ONE if k == i else _ZERO for k in range(n))) for i, b in enumerate(balls)]


def jacobian_norm_upper(
    lo: Sequence[float],
    hi: Sequence[float],
    params: ArmParameters = ArmParameters(),
    _c: _ArbConstants | None = None,
    mean_value: bool = True,
) -> float:
    """Rigorous upper bound of ``max_i sum_j |J_ij|`` over the box ``[lo, hi]`` (a double).

    :param lo: lower corner over :data:`BOX_VARIABLES`.
    :param hi: upper corner.
    :param params: arm parameters.
    :param mean_value: use the mean-value form (first derivatives by forward-mode duals over
        ``arb``) intersected with the natural enclosure; ``False``: natural enclosure only.
    """
    return _bound_and_split(lo, hi, params, _arb_constants(params) if _c is None else _c, mean_value)[0]


def _bound_and_split(
    lo: Sequence[float], hi: Sequence[float], params: ArmParameters, c: _ArbConstants, mean_value: bool = True
) -> tuple[float, int | None]:
    """Upper bound of ``max_i sum_j |J_ij|`` over the box and the coordinate to bisect next.

    The coordinate maximises ``sup |dJ/dx_d| * width_d`` over the entries of the row attaining the
    bound (``None`` without the mean-value form).
    """
    balls = [_interval(float(a), float(b)) for a, b in zip(lo, hi)]
    if not mean_value:
        J = jacobian_arb(balls, params, c)
        return max(_float_upper(abs(J[i][0]) + abs(J[i][1]) + abs(J[i][2]) + abs(J[i][3])) for i in range(2)), None
    # Mean-value form J(box) in J(m) + sum_d dJ/dx_d(box) (box_d - m_d), intersected with the
    # natural enclosure (the value part of the dual evaluation); m is a point (exact floats).
    m = [0.5 * (float(a) + float(b)) for a, b in zip(lo, hi)]
    widths = [float(b) - float(a) for a, b in zip(lo, hi)]
    Jm = jacobian_arb([arb(v) for v in m], params, c)
    # Duck typing: jacobian_arb's arithmetic runs unchanged on dual numbers.
    Jd: Any = jacobian_arb(_dual_box(balls), params, c)  # type: ignore[arg-type]  # _Dual quacks like arb
    offs = [balls[k] - m[k] for k in range(len(m))]
    best, best_row = -math.inf, 0
    for i in range(2):
        row = arb(0)
        for j in range(4):
            mv = Jm[i][j] + sum((g * o for g, o in zip(Jd[i][j].d, offs)), _ZERO)
            a_mv, a_nat = abs(mv), abs(Jd[i][j].v)
            row += a_mv if a_mv.upper() < a_nat.upper() else a_nat
        ub = _float_upper(row)
        if ub > best:
            best, best_row = ub, i
    score = [sum((float(abs(Jd[best_row][j].d[k]).upper()) for j in range(4)), 0.0) * widths[k] for k in range(len(m))]
    return best, int(np.argmax(score))


# --- witnesses (numpy) --------------------------------------------------------------------------


def sector_ratio(t: np.ndarray, x: np.ndarray, e: np.ndarray, params: ArmParameters = ArmParameters(), min_e: float = 1e-7) -> np.ndarray:
    """``|Delta(t, x, e)|_inf / |e|_inf`` from :func:`.estimate.closed_loop_field` (0 where ``|e| < min_e``).

    :param t: times, shape ``(...)``.
    :param x: tracking errors, shape ``(..., 4)``.
    :param e: network-induced errors, shape ``(..., 4)``.
    :param params: arm parameters.
    :param min_e: below this ``|e|_inf`` the ratio is rounding noise and is reported as 0.
    """
    f, _ = closed_loop_field(t, x, e, params)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-params.kp, -params.kd]])
    ex = np.max(np.abs(e), axis=-1)
    num = np.max(np.abs(f - x @ A.T), axis=-1)
    return np.where(ex > min_e, num / np.maximum(ex, min_e), 0.0)


def _region_points(theta: np.ndarray, params: ArmParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``theta = (t, t_h, x (4), x_h (4))`` -> ``(t, x, e)`` of the region (no shrinking)."""
    full = np.concatenate([theta, np.zeros(theta.shape[:-1] + (2,))], axis=-1)
    return _theta_to_points(full, params)


def _local_search(
    f, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator, iters: int, n_cand: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Batched (1+lambda) random search maximising ``f`` in the box ``[lo, hi]``, one start per row."""
    width = hi - lo
    theta = theta.copy()
    val = f(theta)
    step = np.full((theta.shape[0], 1, 1), 0.05)
    idx = np.arange(theta.shape[0])
    for _ in range(iters):
        cand = np.clip(theta[:, None, :] + step * width * rng.normal(size=(theta.shape[0], n_cand, theta.shape[1])), lo, hi)
        cv = f(cand)
        best = np.argmax(cv, axis=1)
        bv = cv[idx, best]
        ok = bv > val
        theta[ok] = cand[idx, best][ok]
        val = np.where(ok, bv, val)
        step = np.clip(step * np.where(ok, 1.3, 0.7)[:, None, None], 1e-7, 0.5)
    return theta, val


def ratio_witness(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    n_samples: int = 100_000,
    n_starts: int = 128,
    iters: int = 300,
    seed: int = 0,
) -> tuple[float, dict[str, Any]]:
    """The largest sector ratio ``|Delta|/|e|`` found at a point of the region.

    Random points ``(t, t_h, x, x_h)`` (half at vertices of the safe set), a batched local search
    from the best ``n_starts``, then ``scipy.optimize.minimize`` (L-BFGS-B) from the best few.

    :param params: arm parameters.
    :param r_safe: safe-set radius ``> 0``.
    :param n_samples: random points, an integer ``>= 1``.
    :param n_starts: local-search starts, an integer in ``[1, n_samples]``.
    :param iters: local-search iterations, an integer ``>= 1``.
    :param seed: seed ``>= 0``.
    :return: ``(value, point)`` with ``point = {"t", "x", "e"}`` as lists.
    """
    import scipy.optimize

    params = _check_params(params)
    r_safe = check_positive(r_safe, "r_safe")
    n_samples = check_positive_int(n_samples, "n_samples")
    n_starts = check_positive_int(n_starts, "n_starts")
    if n_starts > n_samples:
        raise ValueError(f"n_starts: must be <= n_samples ({n_samples}), got {n_starts}")
    iters = check_positive_int(iters, "iters")
    rng = np.random.default_rng(seed)
    period = 1.0 / params.frequency
    lo = np.concatenate([[0.0, 0.0], -r_safe * np.ones(8)])
    hi = np.concatenate([[period, period], r_safe * np.ones(8)])

    def f(th: np.ndarray) -> np.ndarray:
        return sector_ratio(*_region_points(th, params), params)

    theta = rng.uniform(lo, hi, (n_samples, 10))
    half = n_samples // 2
    theta[:half, 2:] = r_safe * rng.choice([-1.0, 1.0], (half, 8))
    vals = f(theta)
    top = np.argsort(vals)[-n_starts:]
    theta, vals = _local_search(f, theta[top], lo, hi, rng, iters)
    order = np.argsort(vals)[::-1][:8]
    best_val, best_th = float(vals[order[0]]), theta[order[0]]
    for i in order:
        res = scipy.optimize.minimize(lambda th: -float(f(th[None])[0]), theta[i], method="L-BFGS-B", bounds=list(zip(lo, hi)))
        if -res.fun > best_val:
            best_val, best_th = float(-res.fun), res.x
    t, x, e = _region_points(best_th[None], params)
    value = float(sector_ratio(t, x, e, params)[0])
    point = {"t": float(t[0]), "x": x[0].tolist(), "e": e[0].tolist()}
    small_value, small_point = _small_error_witness(params, r_safe, rng, n_samples, n_starts, iters)
    if small_value > value:
        return small_value, small_point
    return value, point


def _small_error_witness(
    params: ArmParameters, r_safe: float, rng: np.random.Generator, n_samples: int, n_starts: int, iters: int, size: float = 1e-5
) -> tuple[float, dict[str, Any]]:
    """The ratio where it peaks: ``e -> 0`` along the sign pattern of the worst row of ``J`` at ``e = 0``.

    As ``e -> 0`` the ratio tends to ``||J||_inf`` at the plant's own state, and a held measurement
    equal to the plant's state (``t_h = t``) is always in the region. The search maximises that
    limit over ``(t, x)``, then evaluates the ratio at a real region point: ``x`` pulled ``2 size``
    inside the safe set and ``e = size * sign(worst row)``, so that ``x_h = x - e`` is safe too.
    """
    om = 2.0 * np.pi * params.frequency
    period = 1.0 / params.frequency
    lo = np.concatenate([[0.0], -r_safe * np.ones(4)])
    hi = np.concatenate([[period], r_safe * np.ones(4)])

    def plant(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        phase = om * th[..., 0]
        q = params.amplitude * np.sin(phase)[..., None] + th[..., 1:3]
        qd = params.amplitude * om * np.cos(phase)[..., None] + th[..., 3:5]
        return phase, q, qd

    def limit(th: np.ndarray) -> np.ndarray:
        phase, q, qd = plant(th)
        return np.abs(jacobian_numpy(q[..., 1], q, qd, phase, params)).sum(axis=-1).max(axis=-1)

    theta = rng.uniform(lo, hi, (n_samples, 5))
    half = n_samples // 2
    theta[:half, 1:] = r_safe * rng.choice([-1.0, 1.0], (half, 4))
    vals = limit(theta)
    top = np.argsort(vals)[-min(n_starts, n_samples) :]
    theta, vals = _local_search(limit, theta[top], lo, hi, rng, iters)
    best = theta[int(np.argmax(vals))].copy()
    best[1:] = np.clip(best[1:], -r_safe + 2.0 * size, r_safe - 2.0 * size)
    phase, q, qd = plant(best[None])
    J = jacobian_numpy(q[..., 1], q, qd, phase, params)[0]
    row = int(np.argmax(np.abs(J).sum(axis=-1)))
    e = size * np.where(J[row] >= 0.0, 1.0, -1.0)
    t = np.array([best[0]])
    x = best[None, 1:]
    value = float(sector_ratio(t, x, e[None], params, min_e=0.1 * size)[0])
    return value, {"t": float(t[0]), "x": x[0].tolist(), "e": e.tolist(), "kind": "e -> 0 along the worst row's sign pattern, t_h = t"}


def jacobian_witness(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    n_samples: int = 100_000,
    n_starts: int = 64,
    iters: int = 300,
    seed: int = 0,
) -> tuple[float, np.ndarray]:
    """The largest ``||J||_inf`` found at a point of the proof box (random, vertex-heavy, local search).

    :param params: arm parameters.
    :param r_safe: safe-set radius ``> 0``.
    :param n_samples: random points, an integer ``>= 1``.
    :param n_starts: local-search starts, an integer in ``[1, n_samples]``.
    :param iters: local-search iterations, an integer ``>= 1``.
    :param seed: seed ``>= 0``.
    :return: ``(value, point)``.
    """
    lo, hi = proof_box(params, r_safe)
    n_samples = check_positive_int(n_samples, "n_samples")
    n_starts = min(check_positive_int(n_starts, "n_starts"), n_samples)
    rng = np.random.default_rng(seed)
    pts = rng.uniform(lo, hi, (n_samples, 6))
    half = n_samples // 2
    pts[:half, :5] = np.where(rng.random((half, 5)) < 0.5, lo[:5], hi[:5])
    vals = jacobian_norm_numpy(pts, params)
    top = np.argsort(vals)[-n_starts:]
    pts, vals = _local_search(lambda p: jacobian_norm_numpy(p, params), pts[top], lo, hi, rng, iters)
    i = int(np.argmax(vals))
    return float(vals[i]), pts[i]


# --- branch and bound for L1 --------------------------------------------------------------------


@dataclass(frozen=True)
class _BnBResult:
    proven: float
    best: float
    best_point: np.ndarray
    boxes: int
    converged: bool


def _branch_and_bound(
    params: ArmParameters,
    lo: np.ndarray,
    hi: np.ndarray,
    tolerance: float,
    max_boxes: int,
    best: float,
    best_point: np.ndarray,
    progress: bool,
) -> _BnBResult:
    """Best-first bisection of ``[lo, hi]`` until ``max upper <= (1 + tolerance) best`` (module docstring)."""
    c = _arb_constants(params)
    scale = hi - lo
    counter = 0
    ub0, d0 = _bound_and_split(lo.tolist(), hi.tolist(), params, c)
    heap: list[tuple[float, int, tuple[float, ...], tuple[float, ...], int | None]] = [(-ub0, counter, tuple(lo), tuple(hi), d0)]
    set_aside = -math.inf  # largest bound among boxes dropped as already within tolerance
    pending: list[np.ndarray] = []
    evaluated = 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_boxes, desc="L1 branch-and-bound", unit="box", mininterval=0.5, file=sys.stderr)
    converged = False
    try:
        while heap:
            top = -heap[0][0]
            if top <= (1.0 + tolerance) * best:
                converged = True
                break
            if evaluated >= max_boxes:
                break
            _, _, blo, bhi, d = heapq.heappop(heap)
            blo_a, bhi_a = np.array(blo), np.array(bhi)
            rel = (bhi_a - blo_a) / scale
            if d is None or rel[d] < 1e-3 * rel.max():  # no split hint, or keep boxes from becoming needles
                d = int(np.argmax(rel))
            mid = 0.5 * (blo_a[d] + bhi_a[d])
            pending.append(0.5 * (blo_a + bhi_a))
            for a, b in ((blo_a[d], mid), (mid, bhi_a[d])):
                clo, chi = blo_a.copy(), bhi_a.copy()
                clo[d], chi[d] = a, b
                ub, dn = _bound_and_split(clo.tolist(), chi.tolist(), params, c)
                evaluated += 1
                counter += 1
                if ub <= (1.0 + tolerance) * best:
                    set_aside = max(set_aside, ub)
                else:
                    heapq.heappush(heap, (-ub, counter, tuple(clo), tuple(chi), dn))
            if len(pending) >= 256 or not heap:
                pts = np.array(pending)
                vals = jacobian_norm_numpy(pts, params)
                i = int(np.argmax(vals))
                if vals[i] > best:
                    best, best_point = float(vals[i]), pts[i]
                pending = []
                if bar is not None:
                    bar.update(evaluated - bar.n)
                    bar.set_postfix(upper=f"{max(-heap[0][0] if heap else -math.inf, set_aside):.4f}", best=f"{best:.4f}", live=len(heap))
        if not heap:
            converged = True
    finally:
        if bar is not None:
            bar.update(evaluated - bar.n)
            bar.close()
    proven = max(-heap[0][0] if heap else -math.inf, set_aside)
    return _BnBResult(proven=proven, best=best, best_point=best_point, boxes=evaluated, converged=converged)


# --- Gamma, L3, L2, c0 --------------------------------------------------------------------------


def _gain_scalars(params: ArmParameters) -> tuple[float, float]:
    kp, kd = params.kp, params.kd
    if not (np.allclose(kp, kp[0, 0] * np.eye(2), rtol=0, atol=0) and np.allclose(kd, kd[0, 0] * np.eye(2), rtol=0, atol=0)):
        raise ValueError("params: the Gamma proof needs Kp = kp I and Kd = kd I (identical decoupled joints)")
    kpv, kdv = float(kp[0, 0]), float(kd[0, 0])
    if not (kpv > 0.0 and kdv * kdv > 4.0 * kpv):
        raise ValueError(f"params: the Gamma proof needs kp > 0 and kd^2 > 4 kp (two real poles), got kp={kpv}, kd={kdv}")
    return kpv, kdv


def prove_gamma(params: ArmParameters = ArmParameters()) -> tuple[arb, dict[str, arb]]:
    """``Gamma = int_0^inf max(|y|, |y'|) dt`` as a ball (closed form, module docstring).

    :param params: arm parameters with ``Kp = kp I``, ``Kd = kd I``, ``kd^2 > 4 kp``.
    :return: ``(Gamma, {"r1", "r2", "t_a", "t_star", "t_b"})``.
    :raises ValueError: gains not of that form, or the crossing order could not be certified.
    """
    params = _check_params(params)
    kpv, kdv = _gain_scalars(params)
    kp, kd = arb(kpv), arb(kdv)
    disc = (kd * kd - 4 * kp).sqrt()
    r1, r2 = (-kd + disc) / 2, (-kd - disc) / 2
    dr = r1 - r2

    def y(t: arb) -> arb:
        return ((r1 * t).exp() - (r2 * t).exp()) / dr

    def Y(t: arb) -> arb:
        return ((r1 * t).exp() / r1 - (r2 * t).exp() / r2) / dr

    t_a = ((1 - r2) / (1 - r1)).log() / dr
    t_star = (r2 / r1).log() / dr
    t_b = ((1 + r2) / (1 + r1)).log() / dr
    # (1 + r2)/(1 + r1) > 1 needs 1 + r1 < 0 (then both negative and |1 + r2| > |1 + r1|).
    if not (1 + r1 < 0 and t_a > 0 and t_a < t_star and t_star < t_b):
        raise ValueError("params: could not certify 0 < t_a < t* < t_b (needs r1 < -1); the piecewise Gamma formula does not apply")
    gamma = y(t_a) + y(t_b) + (Y(t_b) - Y(t_a))
    return gamma, {"r1": r1, "r2": r2, "t_a": t_a, "t_star": t_star, "t_b": t_b}


def gamma_integral(params: ArmParameters = ArmParameters(), horizon: float = 40.0, n: int = 400_001) -> float:
    """``int_0^horizon max(|y|, |y'|) dt`` by the numpy trapezoid rule (independent check of :func:`prove_gamma`).

    :param params: arm parameters with ``Kp = kp I``, ``Kd = kd I``.
    :param horizon: integration horizon (s), ``> 0``.
    :param n: grid points, an integer ``>= 2``.
    """
    kpv, kdv = _gain_scalars(_check_params(params))
    horizon = check_positive(horizon, "horizon")
    n = check_positive_int(n, "n")
    disc = math.sqrt(kdv * kdv - 4.0 * kpv)
    r1, r2 = (-kdv + disc) / 2.0, (-kdv - disc) / 2.0
    t = np.linspace(0.0, horizon, n)
    y = (np.exp(r1 * t) - np.exp(r2 * t)) / (r1 - r2)
    yd = (r1 * np.exp(r1 * t) - r2 * np.exp(r2 * t)) / (r1 - r2)
    return float(np.trapezoid(np.maximum(np.abs(y), np.abs(yd)), t))


def _gamma_quad(params: ArmParameters) -> float:
    """``Gamma`` by ``scipy.integrate.quad`` with the crossings located by ``brentq`` (float witness)."""
    import scipy.integrate
    import scipy.optimize

    kpv, kdv = _gain_scalars(params)
    disc = math.sqrt(kdv * kdv - 4.0 * kpv)
    r1, r2 = (-kdv + disc) / 2.0, (-kdv - disc) / 2.0

    def y(t: float) -> float:
        return (math.exp(r1 * t) - math.exp(r2 * t)) / (r1 - r2)

    def yd(t: float) -> float:
        return (r1 * math.exp(r1 * t) - r2 * math.exp(r2 * t)) / (r1 - r2)

    t_star = scipy.optimize.brentq(yd, 1e-9, 50.0)
    t_a = scipy.optimize.brentq(lambda t: y(t) - yd(t), 1e-9, t_star)
    t_b = scipy.optimize.brentq(lambda t: y(t) + yd(t), t_star, 50.0)
    f = lambda t: max(abs(y(t)), abs(yd(t)))  # noqa: E731
    pieces = [(0.0, t_a), (t_a, t_b), (t_b, 60.0)]
    total = sum(scipy.integrate.quad(f, a, b, epsabs=1e-15, epsrel=1e-13, limit=200)[0] for a, b in pieces)
    return total + abs(y(60.0))  # tail: int_60^inf |y'| = y(60)


def _minv_rownorm_arb(q2: arb, c: _ArbConstants) -> tuple[arb, arb]:
    m1, m2, a1, a2 = c.m1, c.m2, c.a1, c.a2
    C, S = q2.cos(), q2.sin()
    det = m2 * a1 * a1 * a2 * a2 * (m1 + m2 * (S * S))
    P11 = (m1 + m2) * a1 * a1 + m2 * a2 * (a2 + 2 * a1 * C)
    P12 = m2 * a2 * (a2 + a1 * C)
    P22 = m2 * a2 * a2
    return (abs(P22) + abs(P12)) / det, (abs(P12) + abs(P11)) / det


def prove_L3(
    params: ArmParameters = ArmParameters(), r_safe: float = 0.5, tolerance: float = 1e-6, max_boxes: int = 100_000
) -> tuple[float, float, int]:
    """``L3 = sup ||M(q)^{-1}||_inf`` over ``|q2| <= A_2 + r`` by 1-D best-first bisection in ``arb``.

    :param params: arm parameters.
    :param r_safe: safe-set radius ``> 0``.
    :param tolerance: relative tolerance ``> 0``.
    :param max_boxes: an integer ``>= 1``.
    :return: ``(witness, proven, boxes)``.
    """
    params = _check_params(params)
    tolerance = check_positive(tolerance, "tolerance")
    max_boxes = check_positive_int(max_boxes, "max_boxes")
    c = _arb_constants(params)
    lo, hi = proof_box(params, r_safe)
    a, b = float(lo[0]), float(hi[0])

    def upper(x0: float, x1: float) -> float:
        r = _minv_rownorm_arb(_interval(x0, x1), c)
        return max(_float_upper(r[0]), _float_upper(r[1]))

    grid = np.zeros((4001, 2))
    grid[:, 1] = np.linspace(a, b, 4001)
    Minv = np.linalg.inv(mass_matrix(grid, params))
    witness = float(np.max(np.abs(Minv).sum(axis=-1)))
    heap = [(-upper(a, b), a, b)]
    boxes = 1
    while -heap[0][0] > (1.0 + tolerance) * witness and boxes < max_boxes:
        _, x0, x1 = heapq.heappop(heap)
        m = 0.5 * (x0 + x1)
        for y0, y1 in ((x0, m), (m, x1)):
            heapq.heappush(heap, (-upper(y0, y1), y0, y1))
            boxes += 1
        q = np.array([[0.0, m]])
        witness = max(witness, float(np.abs(np.linalg.inv(mass_matrix(q, params))).sum(axis=-1).max()))
    return witness, -heap[0][0], boxes


def _L2(params: ArmParameters, r_safe: float) -> tuple[float, float]:
    """``(witness, proven)`` for ``L2 = ||A||_inf``; the witness is ``|A x|/|x|`` at ``x = (r, r, r, r)``."""
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-params.kp, -params.kd]])
    x = np.full(4, r_safe)
    witness = float(np.max(np.abs(A @ x)) / r_safe)
    rows = [sum((abs(arb(float(v))) for v in A[i]), arb(0)) for i in range(4)]
    proven = max(_float_upper(r) for r in rows)
    return witness, proven


def _c0(params: ArmParameters) -> tuple[float, float]:
    c = _arb_constants(params)
    vals = [abs(c.amp[i]) * c.omega for i in range(2)] + [abs(c.amp[i]) * c.omega * c.omega for i in range(2)]
    return reference_offset(params), max(_float_upper(v) for v in vals)


# --- the record ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConstantProof:
    """One proven constant.

    :param name: constant name.
    :param witness: a value attained (or, for ``Gamma``, numerically computed) - a lower estimate.
    :param proven: the rigorous upper bound.
    :param boxes: boxes evaluated in ``arb`` (0 for closed forms).
    :param seconds: wall time.
    :param method: one line.
    :param extra: further JSON-ready details.
    """

    name: str
    witness: float
    proven: float
    boxes: int
    seconds: float
    method: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ratio(self) -> float:
        """``proven / witness``."""
        return self.proven / self.witness if self.witness > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``witness, proven, ratio, boxes, seconds, method`` and the extras."""
        out = {
            "witness": self.witness,
            "proven": self.proven,
            "ratio": self.ratio,
            "boxes": self.boxes,
            "seconds": round(self.seconds, 3),
            "method": self.method,
        }
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class ProofRecord:
    """The result of :func:`prove_constants`.

    :param L1, L2, L3, gamma1, c0, Gamma: the constants.
    :param region: :func:`region_description`.
    :param tolerance: relative tolerance of the L1 branch and bound.
    :param max_boxes: its box budget.
    :param converged: whether it met the tolerance within the budget.
    :param seconds: total wall time.
    :param w_bar, w_lower: ``W(e) = |e|_inf``, so both are 1.
    """

    L1: ConstantProof
    L2: ConstantProof
    L3: ConstantProof
    gamma1: ConstantProof
    c0: ConstantProof
    Gamma: ConstantProof
    region: dict[str, Any]
    tolerance: float
    max_boxes: int
    converged: bool
    seconds: float
    w_bar: float = 1.0
    w_lower: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """The JSON structure of ``sddc_gym/data/proven_constants.json``."""
        constants = {name: getattr(self, name).to_dict() for name in ("L1", "L2", "L3", "gamma1", "c0")}
        constants["w_bar"] = self.w_bar
        constants["w_lower"] = self.w_lower
        return {
            "constants": constants,
            "Gamma": self.Gamma.to_dict(),
            "region": self.region,
            "tolerance": self.tolerance,
            "max_boxes": self.max_boxes,
            "converged": self.converged,
            "boxes": self.L1.boxes + self.L3.boxes,
            "seconds": round(self.seconds, 3),
            "library": f"python-flint {flint.__version__}",
            "command": COMMAND,
            "note": (
                "proven = rigorous upper bounds (arb ball arithmetic); witness = values attained at points "
                "(L1: sector ratio |Delta|/|e|; L1.jacobian_witness: largest ||J||_inf at a point of the proof box)"
            ),
        }


def write_record(record: ProofRecord | dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Write the record as JSON atomically (temporary file in the same directory, then ``os.replace``).

    :param record: a :class:`ProofRecord` or its dict.
    :param path: destination file.
    """
    if isinstance(record, ProofRecord):
        data = record.to_dict()
    elif isinstance(record, dict):
        data = record
    else:
        raise ValueError(f"record: must be a ProofRecord or dict, got {type(record).__name__}")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".proven_constants.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def prove_constants(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    tolerance: float = DEFAULT_TOLERANCE,
    max_boxes: int = 2_000_000,
    progress: bool = False,
    seed: int = 0,
    witness_samples: int = 100_000,
) -> ProofRecord:
    """Prove upper bounds of ``L1, L2, L3, Gamma, gamma1, c0`` for the arm over the region.

    :param params: arm parameters (reference frequency ``> 0``; ``Kp = kp I, Kd = kd I`` for Gamma).
    :param r_safe: safe-set radius, ``> 0``.
    :param tolerance: relative tolerance ``> 0`` of the L1 branch and bound (upper bound vs. the
        best Jacobian norm at a point); :data:`COARSE_TOLERANCE` for a quick proof.
    :param max_boxes: box budget, an integer ``>= 1`` (if exhausted the bound is still rigorous,
        only looser; ``converged`` is then ``False``).
    :param progress: show a tqdm progress bar on stderr.
    :param seed: seed of the witness searches, an integer ``>= 0``.
    :param witness_samples: random points of each witness search, an integer ``>= 1000``.
    """
    params = _check_params(params)
    r_safe = check_positive(r_safe, "r_safe")
    tolerance = check_positive(tolerance, "tolerance")
    max_boxes = check_positive_int(max_boxes, "max_boxes")
    if not isinstance(progress, bool):
        raise ValueError(f"progress: must be a bool, got {progress!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    witness_samples = check_positive_int(witness_samples, "witness_samples")
    if witness_samples < 1000:
        raise ValueError(f"witness_samples: must be an integer >= 1000, got {witness_samples}")
    t_start = time.perf_counter()

    # Gamma (closed form) first: cheap, and it checks the gains.
    t0 = time.perf_counter()
    gamma_ball, pts = prove_gamma(params)
    gamma_num = _gamma_quad(params)
    Gamma = ConstantProof(
        "Gamma",
        gamma_num,
        _float_upper(gamma_ball),
        0,
        time.perf_counter() - t0,
        "closed form int_0^inf max(|y|,|y'|) dt, piecewise at the crossings t_a, t_b (arb); witness: numpy trapezoid",
        {"ball": str(gamma_ball), **{k: float(v.mid()) for k, v in pts.items()}},
    )

    # L1
    t0 = time.perf_counter()
    rw, rpoint = ratio_witness(params, r_safe, n_samples=witness_samples, seed=int(seed))
    jw, jpoint = jacobian_witness(params, r_safe, n_samples=witness_samples, seed=int(seed))
    lo, hi = proof_box(params, r_safe)
    bnb = _branch_and_bound(params, lo, hi, tolerance, max_boxes, jw, jpoint, progress)
    L1 = ConstantProof(
        "L1",
        rw,
        bnb.proven,
        bnb.boxes,
        time.perf_counter() - t0,
        "mean-value bound: sup over the 6-D proof box of ||d qdd/d(qh, vh)||_inf, best-first branch and bound in arb",
        {
            "jacobian_witness": bnb.best,
            "jacobian_witness_point": dict(zip(BOX_VARIABLES, (float(v) for v in bnb.best_point))),
            "ratio_to_jacobian_witness": bnb.proven / bnb.best,
            "witness_point": rpoint,
            "witness_kind": "largest sector ratio |Delta(t,x,e)|_inf/|e|_inf found at a point of the region",
            "converged": bnb.converged,
        },
    )

    t0 = time.perf_counter()
    l3w, l3p, l3b = prove_L3(params, r_safe)
    L3 = ConstantProof(
        "L3", l3w, l3p, l3b, time.perf_counter() - t0, "sup over |q2| <= A_2 + r of ||M(q)^{-1}||_inf, 1-D bisection in arb; witness: grid"
    )

    l2w, l2p = _L2(params, r_safe)
    L2 = ConstantProof("L2", l2w, l2p, 0, 0.0, "||A||_inf exactly (g(t,x,0) - g(t,0,0) = A x); witness |A x|/|x| at x = (r, r, r, r)")
    c0w, c0p = _c0(params)
    c0 = ConstantProof("c0", c0w, c0p, 0, 0.0, "sup_t |[qd_d; qdd_d]|_inf = max_i max(A_i w, A_i w^2) (arb)")

    g1p = _float_upper(arb(L1.proven) * arb(Gamma.proven))
    gamma1 = ConstantProof(
        "gamma1",
        L1.witness * Gamma.witness,
        g1p,
        0,
        0.0,
        "L1 * Gamma: proven = L1.proven * Gamma.proven (rounded up); witness = L1.witness * Gamma (numerical)",
        {"jacobian_witness": bnb.best * Gamma.witness},
    )
    return ProofRecord(
        L1=L1,
        L2=L2,
        L3=L3,
        gamma1=gamma1,
        c0=c0,
        Gamma=Gamma,
        region=region_description(params, r_safe),
        tolerance=tolerance,
        max_boxes=max_boxes,
        converged=bnb.converged,
        seconds=time.perf_counter() - t_start,
    )


def summary(record: ProofRecord) -> str:
    """Human-readable table of a record.

    :param record: the proof record.
    """
    lines = [f"{'constant':8s} {'witness':>12s} {'proven':>12s} {'ratio':>8s} {'boxes':>9s} {'seconds':>8s}"]
    for name in ("L1", "L2", "L3", "Gamma", "gamma1", "c0"):
        p: ConstantProof = getattr(record, name)
        lines.append(f"{name:8s} {p.witness:12.6f} {p.proven:12.6f} {p.ratio:8.4f} {p.boxes:9d} {p.seconds:8.2f}")
    jw = record.L1.extra["jacobian_witness"]
    lines.append(f"L1 Jacobian witness {jw:.6f}; proven / Jacobian witness = {record.L1.proven / jw:.4f}; converged: {record.converged}")
    lines.append(f"total {record.seconds:.1f} s, tolerance {record.tolerance:g}, python-flint {flint.__version__}")
    return "\n".join(lines)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sddc_gym.certificate.validated [--coarse] [--out FILE] [--json]``.

    :param argv: arguments (default ``sys.argv[1:]``).
    :return: exit status (2 on bad arguments).
    """
    ap = _Parser(prog="python -m sddc_gym.certificate.validated", description="Prove the certificate constants with python-flint arb.")
    ap.add_argument("--coarse", action="store_true", help=f"quick proof (tolerance {COARSE_TOLERANCE:g})")
    ap.add_argument("--tolerance", type=float, default=None, help=f"relative tolerance of the L1 proof (default {DEFAULT_TOLERANCE:g})")
    ap.add_argument("--max-boxes", type=int, default=2_000_000)
    ap.add_argument("--out", default=None, help="write the JSON record here (atomically)")
    ap.add_argument("--json", action="store_true", help="print the JSON record on stdout")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    tol = args.tolerance if args.tolerance is not None else (COARSE_TOLERANCE if args.coarse else DEFAULT_TOLERANCE)
    try:
        rec = prove_constants(tolerance=tol, max_boxes=args.max_boxes, progress=not args.no_progress)
    except ValueError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    if args.out:
        write_record(rec, args.out)
    if args.json:
        print(json.dumps(rec.to_dict(), indent=2))
    else:
        print(summary(rec))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
