"""The region and the L1 proof box, and the small ``arb`` helpers (outward rounding, exact constants)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from flint import arb

from ..._validation import check_positive
from ...arm import ArmParameters

#: Coordinates of the L1 proof box, in order.
BOX_VARIABLES: tuple[str, ...] = ("q2", "qh1", "qh2", "vh1", "vh2", "phase")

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
