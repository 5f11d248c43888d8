"""Assumption 1: the ISS gain ``gamma1`` from ``e`` to ``x`` of the periodic linearisation (:mod:`.estimate`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..arm import ArmParameters
from .closed_loop import closed_loop_field, reference_period


def linearisation(t: float | np.ndarray, params: ArmParameters = ArmParameters(), step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """``A(t) = df/dx`` and ``B(t) = df/de`` at ``(x, e) = (0, 0)`` by central finite differences.

    :return: arrays of shape ``t.shape + (4, 4)`` each.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    n = t.size
    eye = np.eye(4) * step
    jac = []
    for which in ("x", "e"):
        pert = np.concatenate([eye, -eye])  # (8, 4)
        z0 = np.zeros((n, 8, 4))
        xs = z0 + (pert if which == "x" else 0.0)
        es = z0 + (pert if which == "e" else 0.0)
        f, _ = closed_loop_field(np.repeat(t[:, None], 8, axis=1), xs, es, params)
        jac.append(np.swapaxes((f[:, :4] - f[:, 4:]) / (2.0 * step), -1, -2))
    return jac[0], jac[1]


@dataclass(frozen=True, eq=False)
class Gamma1Breakdown:
    """Peak-to-peak gains from ``e`` to ``x`` (inf-induced; ``L1`` norms of impulse responses).

    :param frozen_time: ``max_t0 || e^{A s} B(t0) ||_{L1}`` (the LTI gain frozen at reference time
        ``t0``, maximised over a period); ``frozen_time_argmax`` is the maximising ``t0``.
    :param ltv: the exact ``L_inf`` gain of the periodic linearisation ``x_dot = A x + B(t) e``:
        ``sup_t max_i int_0^inf sum_j |(e^{A s} B(t - s))_ij| ds`` (``A`` is constant).
    :param product_bound: ``||e^{A s}[0; I]||_{L1} * sup_t ||B_v(t)||_inf``, a cruder rigorous bound
        on ``ltv``.
    :param sector: nonlinear, over the safe set: ``||e^{A s}[0; I]||_{L1} * sector_slope`` with
        ``sector_slope = sup |Delta(t, x, e)|_inf / |e|_inf`` over the samples, where
        ``x_dot = A x + [0; Delta]`` and ``Delta(t, x, 0) = 0`` exactly. Valid while ``x`` stays in
        the safe set and ``e`` in the error box (and up to sampling).
    :param semigroup_l1: ``||e^{A s}[0; I]||_{L1}``.
    :param used: which number went into ``constants.gamma1`` (times ``1 + margin``).
    :param A: the (constant) state matrix; ``horizon``, ``step``: quadrature grid;
        ``tail_bound``: bound on the neglected tail ``int_horizon^inf`` relative to the gain.
    """

    frozen_time: float
    frozen_time_argmax: float
    ltv: float
    product_bound: float
    sector: float
    sector_slope: float
    semigroup_l1: float
    used: str
    A: np.ndarray
    horizon: float
    step: float
    tail_bound: float


def impulse_l1_norm(A: np.ndarray, B: np.ndarray, horizon: float, step: float) -> np.ndarray:
    """Row sums ``sum_j int_0^horizon |(e^{A s} B)_ij| ds`` by the trapezoid rule; ``B`` may be stacked ``(..., n, m)``.

    The inf-induced ``L_inf -> L_inf`` gain of ``x_dot = A x + B u`` is the maximum row sum.
    """
    E = semigroup_samples(A, horizon, step)
    H = np.abs(np.einsum("sik,...kj->...sij", E, B))
    return np.trapezoid(H, dx=step, axis=-3).sum(axis=-1)


def semigroup_samples(A: np.ndarray, horizon: float, step: float) -> np.ndarray:
    """``e^{A k step}`` for ``k = 0 .. round(horizon / step)``, by repeated products of ``e^{A step}``.

    :param A: square matrix.
    :param horizon: last time sampled.
    :param step: sampling step, ``> 0``.
    :return: shape ``(n_steps + 1,) + A.shape``.
    """
    n_steps = int(round(horizon / step))
    Phi = scipy.linalg.expm(A * step)
    E = np.empty((n_steps + 1,) + A.shape)
    E[0] = np.eye(A.shape[0])
    for k in range(n_steps):
        E[k + 1] = E[k] @ Phi
    return E


def iss_gain(params: ArmParameters = ArmParameters(), n_time: int = 100, per_period: int = 1000, decades: float = 12.0) -> dict:
    """The linear gains of :class:`Gamma1Breakdown` (without the sector bound).

    :param n_time: reference/output times over one period at which gains are evaluated.
    :param per_period: quadrature steps per period (the grid is aligned with the period).
    :param decades: horizon chosen so that ``||e^{A s}||`` has decayed by ``10^-decades``.
    """
    period = reference_period(params)
    step = period / per_period
    times = np.arange(per_period) * step
    A_all, B_all = linearisation(times, params)
    A = A_all.mean(axis=0)
    if np.max(np.abs(A_all - A)) > 1e-5:
        raise ValueError(
            "params: the linearised state matrix is not constant over the reference; the feedback-linearising controller is assumed"
        )
    eig = np.linalg.eigvals(A)
    if np.max(eig.real) >= 0.0:
        raise ValueError(f"gain: the closed loop A = [[0, I], [-Kp, -Kd]] must be Hurwitz, eigenvalues {eig}")
    rate = -float(np.max(eig.real))
    horizon = np.ceil(decades * np.log(10.0) / rate / period) * period
    E = semigroup_samples(A, horizon, step)
    n_s = E.shape[0]
    # tail: e^{A(S+u)} = e^{AS} e^{Au}, so int_S^inf |e^{As} B| <= ||e^{AS}||_inf * int_0^inf |e^{Au} B|.
    tail_factor = float(np.max(np.abs(E[-1]).sum(axis=1)))
    tail_bound = tail_factor / max(1.0 - tail_factor, 1e-300)
    idx_t = np.linspace(0, per_period, n_time, endpoint=False).astype(int)
    frozen = np.abs(np.einsum("sik,tkj->tsij", E, B_all[idx_t]))
    frozen_gain = np.trapezoid(frozen, dx=step, axis=1).sum(axis=-1).max(axis=-1)  # (n_time,)
    k = np.arange(n_s)
    ltv = np.empty(n_time)
    for a, m in enumerate(idx_t):
        Bs = B_all[(m - k) % per_period]  # B(t_m - s_k), periodic
        H = np.abs(np.einsum("sik,skj->sij", E, Bs))
        ltv[a] = np.trapezoid(H, dx=step, axis=0).sum(axis=-1).max()
    semigroup = float(np.trapezoid(np.abs(E[:, :, 2:]), dx=step, axis=0).sum(axis=-1).max())
    sup_Bv = float(np.max(np.abs(B_all[:, 2:, :]).sum(axis=-1)))
    i_max = int(np.argmax(frozen_gain))
    return {
        "frozen_time": float(frozen_gain[i_max]),
        "frozen_time_argmax": float(times[idx_t[i_max]]),
        "ltv": float(ltv.max()),
        "product_bound": semigroup * sup_Bv,
        "semigroup_l1": semigroup,
        "A": A,
        "horizon": float(horizon),
        "step": float(step),
        "tail_bound": tail_bound,
        "B_top_max": float(np.max(np.abs(B_all[:, :2, :]))),
    }
