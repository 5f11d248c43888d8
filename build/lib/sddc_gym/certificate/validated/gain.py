"""``Gamma`` (closed form), ``L3`` (1-D bisection), ``L2`` and ``c0``."""

from __future__ import annotations

import heapq
import math

import numpy as np
from flint import arb

from ..._validation import check_positive, check_positive_int
from ...arm import ArmParameters, mass_matrix
from ..estimate import reference_offset
from .box import _arb_constants, _ArbConstants, _check_params, _float_upper, _interval, proof_box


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
