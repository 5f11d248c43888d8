"""The Jacobian ``J = d qdd / d(qh, vh)``: numpy, ``arb`` balls, forward-mode duals and the box bound."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from flint import arb

from ...arm import ArmParameters, mass_matrix
from .box import _arb_constants, _ArbConstants, _float_upper, _interval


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
