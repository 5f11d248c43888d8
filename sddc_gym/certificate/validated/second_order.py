"""Validated gain of the second-order remainder along the reference (docs/certificate.md, section 11).

Along the reference the remainder of feedback linearisation on a stale measurement is split as
``rho(t, x, e) = J0(t) e + r2(t, x, e)`` with ``J0(t) = d rho / d e`` at ``x = e = 0`` (a periodic
function of the phase ``phi = w t``). Since ``rho(t, x, 0) = 0``, the mean-value theorem gives
``|r2|_2 <= sup_s ||D(phi, x_q2, y(s))||_2 |e|_2`` with

    D(phi, x_q2, y) = J(q_d2(phi) + x_q2, q_d(phi) + y_q, qd_d(phi) + y_v, phi) - J(q_d2(phi), q_d(phi), qd_d(phi), phi),

``J = d qdd / d(qh, vh)`` (:mod:`.jacobian`), ``y = (1 - s) x + s eh`` a point of the segment from the
plant to the held measurement, each minus the current reference. On the **region**
``|x|_inf <= r, |eh|_inf <= r`` (``eh`` = held measurement minus the current reference) every
``y`` has ``|y|_inf <= r``. The coordinates of the proof box are ``(phi, x_q2, y_q1, y_q2, y_v1, y_v2)``
in ``[0, 2 pi] x [-r, r]^5``: the phase stays coupled to the plant's and the held state, unlike the
L1 box.

Each box's bound: ``D`` is enclosed by its mean-value form in the six coordinates (first
derivatives by forward-mode duals over ``arb``), intersected with the natural enclosure, and
``||D||_2^2 = lambda_max(D D^T)`` (a 2x2 symmetric matrix, closed form) is evaluated in ``arb``. Best-first
bisection stops when the largest bound is within ``tolerance`` of the largest ``||D||_2`` found at
a box centre.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from flint import arb

from ...arm import ArmParameters
from .box import _arb_constants, _ArbConstants, _check_params, _float_upper, _interval
from .jacobian import _Dual, _dual_box, jacobian_arb, jacobian_numpy

#: Coordinates of the second-order proof box, in order.
SECOND_ORDER_VARIABLES: tuple[str, ...] = ("phase", "x_q2", "y_q1", "y_q2", "y_v1", "y_v2")


def second_order_box(region: float) -> tuple[np.ndarray, np.ndarray]:
    """The proof box ``[0, 2 pi] x [-r, r]^5`` over :data:`SECOND_ORDER_VARIABLES` (``2 pi`` rounded up).

    :param region: the region's radius ``r > 0``.
    """
    if not (isinstance(region, (int, float)) and math.isfinite(region) and region > 0):
        raise ValueError(f"region: must be a finite number > 0, got {region!r}")
    hi = np.full(6, float(region))
    hi[0] = _float_upper(2 * arb.pi())
    lo = -hi
    lo[0] = 0.0
    return lo, hi


def _arguments(c6: Sequence[Any], c: _ArbConstants) -> tuple[list[Any], list[Any]]:
    """The two argument lists of ``J`` (plant/held point and reference point) from the six coordinates."""
    phase, xq2, yq1, yq2, yv1, yv2 = c6
    sn, cs = phase.sin(), phase.cos()
    qd1, qd2 = c.amp[0] * sn, c.amp[1] * sn
    vd1, vd2 = c.amp[0] * c.omega * cs, c.amp[1] * c.omega * cs
    return [qd2 + xq2, qd1 + yq1, qd2 + yq2, vd1 + yv1, vd2 + yv2, phase], [qd2, qd1, qd2, vd1, vd2, phase]


def difference_numpy(points: np.ndarray, params: ArmParameters = ArmParameters()) -> np.ndarray:
    """``||D||_2`` at points of the box, shape ``(..., 6)`` -> ``(...)``.

    :param points: points over :data:`SECOND_ORDER_VARIABLES`.
    :param params: arm parameters.
    """
    p = np.asarray(points, dtype=float)
    om = 2.0 * np.pi * params.frequency
    phase = p[..., 0]
    q_d = params.amplitude * np.sin(phase)[..., None]
    v_d = params.amplitude * om * np.cos(phase)[..., None]
    J = jacobian_numpy(q_d[..., 1] + p[..., 1], q_d + p[..., 2:4], v_d + p[..., 4:6], phase, params)
    J0 = jacobian_numpy(q_d[..., 1], q_d, v_d, phase, params)
    return np.linalg.norm(J - J0, 2, axis=(-2, -1))


def _lambda_max_sqrt_upper(D: list[list[arb]]) -> float:
    """Upper bound of ``sqrt(lambda_max(D D^T))`` over a 2x4 ball matrix (certified in ``arb``)."""
    a = sum((D[0][j] * D[0][j] for j in range(4)), arb(0))
    b = sum((D[0][j] * D[1][j] for j in range(4)), arb(0))
    cc = sum((D[1][j] * D[1][j] for j in range(4)), arb(0))
    # Upper ends only: lambda_max = (a + c)/2 + sqrt(((a - c)/2)^2 + b^2) grows in a + c, |a - c| and |b|,
    # and ||D||_2 <= ||D||_F = sqrt(a + c); the balls of a and c may reach below 0, their upper ends may not.
    a_up, c_up = max(_float_upper(a), 0.0), max(_float_upper(cc), 0.0)
    h_up, b_up = _float_upper(abs(a - cc)) / 2, _float_upper(abs(b))
    lam = (arb(a_up) + arb(c_up)) / 2 + (arb(h_up) * arb(h_up) + arb(b_up) * arb(b_up)).sqrt()
    return min(_float_upper(lam.sqrt()), _float_upper((arb(a_up) + arb(c_up)).sqrt()))


def _bound_and_split(lo: Sequence[float], hi: Sequence[float], params: ArmParameters, c: _ArbConstants) -> tuple[float, int]:
    """Upper bound of ``||D||_2`` over the box, and the coordinate to bisect next."""
    balls = [_interval(float(a), float(b)) for a, b in zip(lo, hi)]
    m = [0.5 * (float(a) + float(b)) for a, b in zip(lo, hi)]
    widths = [float(b) - float(a) for a, b in zip(lo, hi)]
    pm, rm = _arguments([arb(v) for v in m], c)
    Jm, J0m = jacobian_arb(pm, params, c), jacobian_arb(rm, params, c)
    duals = _dual_box(balls)
    pd, rd = _arguments(duals, c)
    Jd: Any = jacobian_arb(pd, params, c)  # _Dual quacks like arb
    J0d: Any = jacobian_arb(rd, params, c)
    offs = [balls[k] - m[k] for k in range(6)]
    D: list[list[arb]] = [[arb(0)] * 4 for _ in range(2)]
    score = [0.0] * 6
    for i in range(2):
        for j in range(4):
            diff: _Dual = Jd[i][j] - J0d[i][j]
            mv = (Jm[i][j] - J0m[i][j]) + sum((g * o for g, o in zip(diff.d, offs)), arb(0))
            nat = diff.v
            D[i][j] = mv if mv.rad() < nat.rad() else nat
            for k in range(6):
                score[k] += float(abs(diff.d[k]).upper()) * widths[k]
    return _lambda_max_sqrt_upper(D), int(np.argmax(score))


@dataclass(frozen=True)
class SecondOrderProof:
    """The validated second-order gain over one region.

    :param region: the region's radius.
    :param proven: rigorous upper bound of ``sup ||D||_2`` over the box.
    :param witness: the largest ``||D||_2`` found at a point of the box.
    :param boxes: boxes evaluated.
    :param converged: whether the tolerance was reached within the box budget.
    """

    region: float
    proven: float
    witness: float
    boxes: int
    converged: bool


def prove_second_order_gain(
    region: float,
    params: ArmParameters = ArmParameters(),
    tolerance: float = 0.05,
    max_boxes: int = 200_000,
    seed: int = 0,
) -> SecondOrderProof:
    """Best-first branch and bound of ``sup ||D||_2`` over :func:`second_order_box` (module docstring).

    :param region: the region's radius ``r > 0``.
    :param params: arm parameters.
    :param tolerance: stop when the largest bound is ``<= (1 + tolerance)`` x the witness.
    :param max_boxes: the box budget (the bound stays rigorous when it is hit, only looser).
    :param seed: seed of the initial sampled witness.
    """
    params = _check_params(params)
    lo, hi = second_order_box(region)
    if not (isinstance(tolerance, (int, float)) and tolerance > 0):
        raise ValueError(f"tolerance: must be a number > 0, got {tolerance!r}")
    if not (isinstance(max_boxes, int) and max_boxes >= 1):
        raise ValueError(f"max_boxes: must be an integer >= 1, got {max_boxes!r}")
    c = _arb_constants(params)
    pts = lo + (hi - lo) * np.random.default_rng(seed).random((20_000, 6))
    corners = np.array(np.meshgrid(*[[a, b] for a, b in zip(lo[1:], hi[1:])])).reshape(5, -1).T
    phases = np.linspace(0.0, 2.0 * np.pi, 256)
    pts = np.vstack([pts, np.hstack([np.repeat(phases, len(corners))[:, None], np.tile(corners, (len(phases), 1))])])
    best = float(difference_numpy(pts, params).max())
    scale = hi - lo
    ub0, d0 = _bound_and_split(lo.tolist(), hi.tolist(), params, c)
    heap: list[tuple[float, int, tuple[float, ...], tuple[float, ...], int]] = [(-ub0, 0, tuple(lo), tuple(hi), d0)]
    set_aside, evaluated, counter = -math.inf, 1, 0
    pending: list[np.ndarray] = []
    converged = False
    while heap:
        if -heap[0][0] <= (1.0 + tolerance) * best:
            converged = True
            break
        if evaluated >= max_boxes:
            break
        _, _, blo, bhi, d = heapq.heappop(heap)
        blo_a, bhi_a = np.array(blo), np.array(bhi)
        rel = (bhi_a - blo_a) / scale
        if rel[d] < 1e-3 * rel.max():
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
            best = max(best, float(difference_numpy(np.array(pending), params).max()))
            pending = []
    if not heap:
        converged = True
    proven = max(-heap[0][0] if heap else -math.inf, set_aside)
    return SecondOrderProof(region=float(region), proven=float(proven), witness=best, boxes=evaluated, converged=converged)
