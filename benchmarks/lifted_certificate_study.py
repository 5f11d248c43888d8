"""How far a lifted sampled-data argument reaches on this arm: a study, **not a certificate**.

The default certificate (docs/certificate.md, sections 2-3) is an emulation bound: the arm is
replaced by Lipschitz constants, and it certifies nothing above ``T = 0.0074 s``. This script
measures what a structured argument gives instead, to say where the next certificate's room is and
which term takes it (docs/certificate.md, section 11).

The argument, per joint (both joints have the same gains; the nonlinear remainder couples them):

* state at the instant before packet ``k``: ``xi = (x_q, x_v, eh_q, eh_v)``, the tracking error and
  the held measurement minus the current reference;
* over one interval, with the held input, ``xi' = A xi + B_w w(t) + B_rho rho``: ``A`` is nilpotent
  (``A^3 = 0``), so the lifted maps ``Phi(T) J_delivered`` and ``Phi(T) J_lost`` are exact
  polynomials in ``T``; ``J_delivered`` resets ``eh := x`` and ``J_lost`` keeps it;
* ``w = (qd_d, qdd_d)`` is the reference's drift, a sinusoid: over an interval it adds
  ``G(T) (cos phi, sin phi)``, a **unit** input ``|(cos phi, sin phi)| = 1``;
* ``rho`` is the remainder of feedback linearisation on a stale measurement, with the sector bound
  ``|rho|_2 <= L_rho |e|_2`` (``e = x - eh``) over the region; ``L_rho`` is **sampled** here
  (a lower bound on the true sector constant, so every bound below is optimistic);
* the remainder's effect over the interval lies in ``span(e_1, e_2)`` and is bounded through a
  Gronwall step by ``sup |e|`` on the interval, which is ``O(T)`` after a delivery;
* a common quadratic ``V = xi' P xi`` with the S-procedure (one multiplier per mode) and the
  drift as a bounded-real input: ``E V_{k+1} <= rho E V_k + 2 gamma``. The loss probability given
  the past is the next-state row ``(P_pi theta_eff)(s)``, so the condition is a threshold on
  ``kappa_next``: the oracle's structure would be kept.

The bound ``B(kappa)`` on ``limsup E sup_interval |x|_inf`` is minimised over ``P`` and the decay
rate on a grid. Nothing here is validated arithmetic; the SDP is solved in floating point.

Run: ``python benchmarks/lifted_certificate_study.py --out results/lifted`` (a few minutes).
"""

from __future__ import annotations

import argparse
import csv
import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import cvxpy as cp
import numpy as np

from sddc_gym.arm import ArmParameters
from sddc_gym.certificate.closed_loop import closed_loop_field
from sddc_gym.certificate.validated.box import proof_box
from sddc_gym.certificate.validated.jacobian import jacobian_numpy
from sddc_gym.files import atomic_write_text

PARAMS = ArmParameters()
KP, KD = float(PARAMS.kp[0, 0]), float(PARAMS.kd[0, 0])
AMPLITUDE, OMEGA = float(PARAMS.amplitude[0]), float(2.0 * np.pi * PARAMS.frequency)
A = np.zeros((4, 4))
A[0, 1], A[1, 2], A[1, 3] = 1.0, -KP, -KD
A2 = A @ A
J_DELIVERED = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]], dtype=float)
J_LOST = np.eye(4)
C_E = np.array([[1, 0, -1, 0], [0, 1, 0, -1]], dtype=float)  # e = x - eh
B_W = -np.array([[0, 0], [0, 0], [1, 0], [0, 1]], dtype=float)  # eh' = -(qd_d, qdd_d)
E_RHO = np.array([[1, 0], [0, 1], [0, 0], [0, 0]], dtype=float)  # (int (T-u) rho, int rho) -> (x_q, x_v)


def phi(s: float) -> np.ndarray:
    """``e^{A s} = I + A s + A^2 s^2 / 2`` (``A`` is nilpotent of order 3)."""
    return np.eye(4) + s * A + 0.5 * s * s * A2


def _drift_rate(u: float) -> np.ndarray:
    """``(qd_d, qdd_d)(phi + omega u) = W(u) (cos phi, sin phi)`` of one joint."""
    c, s = np.cos(OMEGA * u), np.sin(OMEGA * u)
    a = AMPLITUDE
    return np.array([[a * OMEGA * c, -a * OMEGA * s], [-a * OMEGA**2 * s, -a * OMEGA**2 * c]])


def drift(u: float, n: int = 400) -> np.ndarray:
    """``G(u) = int_0^u Phi(u - r) B_w W(r) dr`` (4x2), the drift's effect after ``u`` seconds of an interval."""
    r = np.linspace(0.0, u, n + 1)
    return np.trapezoid(np.array([phi(u - v) @ B_W @ _drift_rate(v) for v in r]), r, axis=0)


def sampled_remainder_gain(region: float, samples: int = 400_000, seed: int = 0) -> float:
    """Sampled ``sup ||J + [Kp, Kd]||_2`` over the proof box of radius ``region``: a lower bound of ``L_rho``.

    :param region: radius of the region (``|x|_inf`` and the held state's error).
    :param samples: points drawn uniformly from the box.
    :param seed: the sampling seed.
    """
    lo, hi = proof_box(PARAMS, region)
    x = lo + (hi - lo) * np.random.default_rng(seed).random((samples, 6))
    jac = jacobian_numpy(x[:, 0], x[:, 1:3], x[:, 3:5], x[:, 5], PARAMS) + np.hstack([PARAMS.kp, PARAMS.kd])
    return float(np.linalg.norm(jac, 2, axis=(1, 2)).max())


@dataclass(frozen=True)
class Lifted:
    """The lifted data of one interval ``T`` for a remainder gain ``L_rho``."""

    T: float
    remainder_gain: float
    Phi: np.ndarray
    G: np.ndarray
    drift_e2: float  # sup_u |C_E G(u)|_2^2
    H_delivered: np.ndarray  # sup_u |C_E Phi(u) J xi|^2 <= xi' H xi
    H_lost: np.ndarray
    E_scaled: np.ndarray  # remainder effect = E_scaled @ R, |R|_2 <= sup |e|_2
    gronwall: float


def lifted(T: float, remainder_gain: float) -> Lifted:
    """Build the lifted data (module docstring).

    :param T: the transmission interval.
    :param remainder_gain: ``L_rho`` (0: the linear model).
    """
    us = np.linspace(0.0, T, 41)[1:]
    beta = 1.0 + T  # sup_u |C_E Phi(u) B_rho|_2, B_rho = e_2
    if remainder_gain * beta * T >= 1.0:
        raise ValueError(f"remainder_gain: L_rho * T must be < 1 for the Gronwall step, got {remainder_gain * T}")
    gron = 1.0 / (1.0 - remainder_gain * beta * T)

    def H(J: np.ndarray) -> np.ndarray:
        terms = [(1.0, C_E @ J), (T, C_E @ A @ J), (T * T, 0.5 * C_E @ A2 @ J)]
        terms = [(w, N) for w, N in terms if np.abs(N).max() > 0]
        return len(terms) * sum(w * w * N.T @ N for w, N in terms)

    k = np.sqrt(2.0) * remainder_gain * gron  # sqrt2: the two components of R share one bound
    return Lifted(
        T=T,
        remainder_gain=remainder_gain,
        Phi=phi(T),
        G=drift(T),
        drift_e2=max(float(np.linalg.norm(C_E @ drift(u, 100), 2)) for u in us) ** 2,
        H_delivered=H(J_DELIVERED),
        H_lost=H(J_LOST),
        E_scaled=E_RHO @ np.diag([k * T * T / 2, k * T]),
        gronwall=gron,
    )


def solve_lmi(L: Lifted, kappa: float, decay: float) -> tuple[np.ndarray, float] | None:
    """``min gamma`` with ``E V_{k+1} <= decay V_k + gamma |w|^2`` at outage ``0`` and ``kappa`` (S-procedure), or ``None``.

    :param L: the lifted data.
    :param kappa: the next-state outage bound.
    :param decay: the decay rate ``rho`` of ``V``.
    """
    P = cp.Variable((4, 4), symmetric=True)
    gamma = cp.Variable(nonneg=True)
    cons = [P - np.outer(e, e) >> 0 for e in np.eye(4)[:2]]  # |x_i| <= sqrt(V) at the sample
    nz = L.remainder_gain > 0
    for k in sorted({0.0, kappa}):
        # z = (xi, R_delivered, R_lost, w)
        Md = np.hstack([L.Phi @ J_DELIVERED, L.E_scaled, np.zeros((4, 2)), L.G])
        Ml = np.hstack([L.Phi @ J_LOST, np.zeros((4, 2)), L.E_scaled, L.G])
        quad = (1 - k) * Md.T @ P @ Md + k * Ml.T @ P @ Ml
        Pbig = cp.bmat([[P, np.zeros((4, 6))], [np.zeros((6, 4)), np.zeros((6, 6))]])
        Wbig = np.zeros((10, 10))
        Wbig[8:, 8:] = np.eye(2)
        lmi = quad - decay * Pbig - gamma * Wbig
        if nz:
            for H, sel in ((L.H_delivered, slice(4, 6)), (L.H_lost, slice(6, 8))):
                S = np.zeros((10, 10))
                S[:4, :4] = 2.0 * H  # (a + b)^2 <= 2 a^2 + 2 b^2: the state's and the drift's part of sup |e|
                S[8:, 8:] = 2.0 * L.drift_e2 * np.eye(2)
                S[sel, sel] -= np.eye(2)
                tau = cp.Variable(nonneg=True)
                lmi = lmi + tau * S
        cons.append(0.5 * (lmi + lmi.T) << 0)
    prob = cp.Problem(cp.Minimize(gamma), cons)
    try:
        prob.solve(solver="CLARABEL")
    except cp.SolverError:
        return None
    if prob.status != "optimal" or P.value is None:
        return None
    Pv = 0.5 * (P.value + P.value.T)
    return (Pv, float(gamma.value)) if np.linalg.eigvalsh(Pv).min() > 0 else None


def bound(L: Lifted, P: np.ndarray, gamma: float, decay: float) -> float:
    """``limsup E sup_interval |x|_inf <= Omega sqrt(2 gamma / (1 - decay)) + zeta`` (two joints, unit drift input each)."""
    Lit = np.linalg.inv(np.linalg.cholesky(P)).T
    us = np.linspace(0.0, L.T, 41)
    k = np.sqrt(2.0) * L.remainder_gain * L.gronwall
    omega, zeta = 0.0, 0.0
    for J, H in ((J_DELIVERED, L.H_delivered), (J_LOST, L.H_lost)):
        h = np.sqrt(max(float(np.linalg.eigvalsh(Lit.T @ H @ Lit).max()), 0.0))
        for i in (0, 1):
            c = np.eye(4)[i]
            rem = k * (L.T * L.T / 2 if i == 0 else L.T)
            lin = max(float(np.linalg.norm(c @ phi(u) @ J @ Lit)) for u in us)
            omega = max(omega, lin + rem * h * np.sqrt(2.0))
            zeta = max(zeta, max(float(np.linalg.norm(c @ drift(u, 50))) for u in us[1:]) + rem * np.sqrt(2.0 * L.drift_e2))
    return omega * float(np.sqrt(2.0 * gamma / (1.0 - decay))) + zeta


def best_bound(L: Lifted, kappa: float, decays: np.ndarray) -> float:
    """The least bound over the decay-rate grid (``inf`` if no LMI is feasible)."""
    values = [bound(L, *sol, d) for d in decays if (sol := solve_lmi(L, kappa, float(d))) is not None]
    return min(values, default=float("inf"))


# --- linearisation along the reference (docs/certificate.md, section 11, "along the reference") ---------
#
# Both joints in one 8-D state xi = (x_q, x_v, eh_q, eh_v) (each a 2-vector). Between instants, with
# e = x - eh and the remainder split as rho = J0(t) e + r2 (J0 = d rho / d e at x = e = 0 on the
# reference, a periodic function of the phase):
#   x_q' = x_v,  x_v' = -Kp eh_q - Kd eh_v + J0(t) (x - eh) + r2,  eh' = -(qd_d, qdd_d)(t).
# eh does not depend on x, so every effect of r2 stays in the x block. Over one interval from phase
# phi0 the LTV flow gives xi(u) = Phi(u) J xi + d(u) + eps(u), with eps(u) = int_0^u Phi(u, s) B r2(s) ds.
# The reachable set of eps(T) under ||r2||_L2 <= R is the ellipsoid W(T)^{1/2} {|nu| <= R} (W the
# controllability Gramian of (A(t), B) over the interval), and ||r2||_L2 <= L2nd ||e||_L2 with
# ||e||_L2 <= ||e_lin||_L2 / (1 - L2nd ||K||_HS) (Gronwall in L2; K the Volterra kernel C_E Phi(s, r) B).
# So the remainder enters through nu with the S-procedure constraint |nu|^2 <= c [xi; w]' Q [xi; w],
# Q = int_0^T e_lin' e_lin (exact Gram matrix of the linear error), c = (L2nd gron)^2.

K_GAIN = np.hstack([PARAMS.kp, PARAMS.kd])
C_E8 = np.hstack([np.eye(4), -np.eye(4)])  # e = x - eh
B_R8 = np.zeros((8, 2))
B_R8[2:4] = np.eye(2)
J_DELIVERED8 = np.block([[np.eye(4), np.zeros((4, 4))], [np.eye(4), np.zeros((4, 4))]])
J_LOST8 = np.eye(8)
AMP = PARAMS.amplitude


def _reference_state(phase: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q_d, qd_d, qdd_d)`` at the reference phase, each shape ``phase.shape + (2,)``."""
    s, c = np.sin(phase)[..., None], np.cos(phase)[..., None]
    return AMP * s, AMP * OMEGA * c, -AMP * OMEGA**2 * s


def reference_jacobian(phase: np.ndarray) -> np.ndarray:
    """``J0(phase) = d rho / d e`` at ``x = 0, e = 0`` on the reference (closed form), shape ``phase.shape + (2, 4)``.

    ``rho = Delta - K e`` and ``Delta(e) = F(z - e) - F(z)``, so ``d rho / d e = -dF/dp - K = -(J + K)``
    with ``J`` from :func:`jacobian_numpy` at the plant's and the held state both on the reference.

    :param phase: reference phase(s) ``w t``.
    """
    phase = np.asarray(phase, dtype=float)
    q_d, v_d, _ = _reference_state(phase)
    return -(jacobian_numpy(q_d[..., 1], q_d, v_d, phase, PARAMS) + K_GAIN)


def remainder(phase: np.ndarray, x: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``rho(t, x, e) = x_v' + K (x - e)`` from the closed-loop field (an independent path to ``J0``).

    :param phase: reference phase(s).
    :param x: tracking error(s), shape ``(..., 4)``.
    :param e: network-induced error(s), shape ``(..., 4)``.
    """
    t = np.asarray(phase, dtype=float) / OMEGA
    x_dot, _ = closed_loop_field(t, x, e, PARAMS)
    return x_dot[..., 2:] + (x - e) @ K_GAIN.T


def reference_jacobian_fd(phase: float, h: float = 1e-6) -> np.ndarray:
    """``J0(phase)`` by central differences of :func:`remainder` in ``e`` at ``x = 0``.

    :param phase: the reference phase.
    :param h: the step.
    """
    x = np.zeros(4)
    cols = [(remainder(np.asarray(phase), x, h * d) - remainder(np.asarray(phase), x, -h * d)) / (2 * h) for d in np.eye(4)]
    return np.stack(cols, axis=-1)


def sampled_second_order_gain(region: float, samples: int = 400_000, seed: int = 0) -> float:
    """Sampled ``sup |d rho / d e (t, x, y) - J0(t)|_2``: a lower bound of the gain of ``r2 = rho - J0 e``.

    The region is ``|x|_inf <= region`` and ``|eh|_inf <= region`` (``eh`` = held minus the current
    reference); the mean-value segment from the plant to the held state then stays in
    ``|y|_inf <= region`` (``y`` = segment point minus the reference), and the plant's ``q2`` is the
    reference's plus ``x_q2``: the phase is coupled, unlike the L1 proof box.

    :param region: radius of the region.
    :param samples: points drawn uniformly.
    :param seed: the sampling seed.
    """
    rng = np.random.default_rng(seed)
    phase = 2.0 * np.pi * rng.random(samples)
    x = region * (2.0 * rng.random((samples, 4)) - 1.0)
    y = region * (2.0 * rng.random((samples, 4)) - 1.0)
    q_d, v_d, _ = _reference_state(phase)
    jac = jacobian_numpy(q_d[:, 1] + x[:, 1], q_d + y[:, :2], v_d + y[:, 2:], phase, PARAMS)
    jac0 = jacobian_numpy(q_d[:, 1], q_d, v_d, phase, PARAMS)
    return float(np.linalg.norm(jac - jac0, 2, axis=(1, 2)).max())


def _ltv_matrix(phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A(t)`` (``(..., 8, 8)``) and the drift ``b(t)`` (``(..., 8)``) of the reference-linearised interval at ``phase``."""
    phase = np.asarray(phase, dtype=float)
    J0 = reference_jacobian(phase)
    A8 = np.zeros(phase.shape + (8, 8))
    A8[..., 0:2, 2:4] = np.eye(2)
    A8[..., 2:4, 4:6] = -PARAMS.kp
    A8[..., 2:4, 6:8] = -PARAMS.kd
    A8[..., 2:4, 0:4] += J0
    A8[..., 2:4, 4:8] -= J0
    _, v_d, a_d = _reference_state(phase)
    b = np.zeros(phase.shape + (8,))
    b[..., 4:6], b[..., 6:8] = -v_d, -a_d
    return A8, b


@dataclass(frozen=True)
class PhaseMap:
    """The reference-linearised lifted data of one interval starting at one phase (module section)."""

    phase: float
    Phi: np.ndarray  # Phi(T) (8x8)
    d: np.ndarray  # the drift's effect d(T) (8)
    W_sqrt: np.ndarray  # W(T)^{1/2}, x block (4x4): eps(T) = [W_sqrt nu; 0], |nu| <= ||r2||_L2
    Q: dict[str, np.ndarray]  # mode -> int_0^T [C_E Phi(s) J, C_E d(s)]' [...] ds (9x9)
    hs: float  # ||C_E Phi(s, r) B||_HS over 0 <= r <= s <= T (the Gronwall step's operator norm bound)
    x_lin: dict[str, np.ndarray]  # mode -> rows c_i Phi(u) J at the u grid, shape (n+1, 4, 8)
    x_drift: np.ndarray  # c_i d(u), shape (n+1, 4)
    x_rem: np.ndarray  # sqrt(c_i W(u) c_i'), shape (n+1, 4)


def phase_maps(T: float, phases: np.ndarray, n: int = 64) -> list[PhaseMap]:
    """Integrate each interval's LTV flow, drift and Gramian by RK4 with ``n`` steps (Simpson for the integrals).

    :param T: the interval.
    :param phases: the phases at the intervals' starts, shape ``(m,)``.
    :param n: RK4 steps (even).
    """
    phases = np.asarray(phases, dtype=float)
    h = T / n
    BB = B_R8 @ B_R8.T

    def field(s: float, Y: np.ndarray) -> np.ndarray:
        A8, b = _ltv_matrix(phases + OMEGA * s)
        Phi, d, W = Y[..., :8], Y[..., 8:9], Y[..., 9:]
        AW = A8 @ W
        return np.concatenate([A8 @ Phi, A8 @ d + b[..., None], AW + np.swapaxes(AW, -1, -2) + BB], axis=-1)

    Y = np.zeros(phases.shape + (8, 17))
    Y[..., :8] = np.eye(8)
    traj = [Y]
    for j in range(n):
        s = j * h
        k1 = field(s, Y)
        k2 = field(s + h / 2, Y + h / 2 * k1)
        k3 = field(s + h / 2, Y + h / 2 * k2)
        k4 = field(s + h, Y + h * k3)
        Y = Y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        traj.append(Y)
    tr = np.stack(traj, axis=1)  # (m, n+1, 8, 17)
    simpson = np.ones(n + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    simpson *= h / 3
    lower = np.tril(np.ones((n + 1, n + 1)))
    out = []
    for i, phase0 in enumerate(phases):
        Phis, ds, Ws = tr[i, :, :, :8], tr[i, :, :, 8], tr[i, :, :, 9:]
        Q = {}
        x_lin = {}
        for mode, J in (("delivered", J_DELIVERED8), ("lost", J_LOST8)):
            N = np.concatenate([C_E8 @ Phis @ J, (C_E8 @ ds.T).T[:, :, None]], axis=2)  # (n+1, 4, 9)
            Q[mode] = np.einsum("j,jai,jak->ik", simpson, N, N)
            x_lin[mode] = (Phis @ J)[:, :4, :]
        left = C_E8 @ Phis  # (n+1, 4, 8)
        right = np.linalg.inv(Phis) @ B_R8  # (n+1, 8, 2)
        kern = np.einsum("sab,rbc->srac", left, right)  # C_E Phi(s) Phi(r)^{-1} B
        hs = float(np.sqrt(simpson @ ((kern**2).sum(axis=(2, 3)) * lower) @ simpson))
        Wx = 0.5 * (Ws[-1, :4, :4] + Ws[-1, :4, :4].T)
        lam, vec = np.linalg.eigh(Wx)
        out.append(
            PhaseMap(
                phase=float(phase0),
                Phi=Phis[-1],
                d=ds[-1],
                W_sqrt=vec @ np.diag(np.sqrt(np.clip(lam, 0.0, None))) @ vec.T,
                Q=Q,
                hs=hs,
                x_lin=x_lin,
                x_drift=ds[:, :4],
                x_rem=np.sqrt(np.clip(np.einsum("jii->ji", Ws[:, :4, :4]), 0.0, None)),
            )
        )
    return out


def solve_reference_lmi(maps: list[PhaseMap], gain: float, kappa: float, decay: float) -> tuple[np.ndarray, float, float] | None:
    """Common ``P`` over the phase grid: ``E V_{k+1} <= decay V_k + gamma`` at outage 0 and ``kappa``; ``None`` if infeasible.

    :param maps: the phase grid's interval data.
    :param gain: the second-order remainder gain ``L2nd`` (0: the linear LTV model).
    :param kappa: the next-state outage bound.
    :param decay: the decay rate.
    :return: ``(P, gamma, gron)``.
    """
    hs = max(m.hs for m in maps)
    if gain * hs >= 1.0:
        return None
    gron = 1.0 / (1.0 - gain * hs)
    c = (gain * gron) ** 2
    P = cp.Variable((8, 8), symmetric=True)
    gamma = cp.Variable(nonneg=True)
    cons = [P - np.outer(e, e) >> 0 for e in np.eye(8)[:4]]  # |x_i| <= sqrt(V) at the sample
    n = 17 if gain > 0 else 9  # z = (xi 8, nu_delivered 4, nu_lost 4, w 1); the linear model has no nu
    Pbig = cp.bmat([[P, np.zeros((8, n - 8))], [np.zeros((n - 8, 8)), np.zeros((n - 8, n - 8))]])
    Wbig = np.zeros((n, n))
    Wbig[n - 1, n - 1] = 1.0
    for m in maps:
        Ew = np.vstack([m.W_sqrt, np.zeros((4, 4))])
        if gain > 0:
            Md = np.hstack([m.Phi @ J_DELIVERED8, Ew, np.zeros((8, 4)), m.d[:, None]])
            Ml = np.hstack([m.Phi @ J_LOST8, np.zeros((8, 4)), Ew, m.d[:, None]])
        else:
            Md = np.hstack([m.Phi @ J_DELIVERED8, m.d[:, None]])
            Ml = np.hstack([m.Phi @ J_LOST8, m.d[:, None]])
        for k in sorted({0.0, kappa}):
            lmi = (1 - k) * Md.T @ P @ Md + k * Ml.T @ P @ Ml - decay * Pbig - gamma * Wbig
            if gain > 0:
                for mode, sel in (("delivered", slice(8, 12)), ("lost", slice(12, 16))):
                    if k == 0.0 and mode == "lost":
                        continue
                    S = np.zeros((n, n))
                    idx = list(range(8)) + [16]
                    S[np.ix_(idx, idx)] = c * m.Q[mode]
                    S[sel, sel] -= np.eye(4)
                    lmi = lmi + cp.Variable(nonneg=True) * S
            cons.append(0.5 * (lmi + lmi.T) << 0)
    prob = cp.Problem(cp.Minimize(gamma), cons)
    try:
        prob.solve(solver="CLARABEL")
    except cp.SolverError:
        return None
    if prob.status != "optimal" or P.value is None:
        return None
    Pv = 0.5 * (P.value + P.value.T)
    return (Pv, float(gamma.value), gron) if np.linalg.eigvalsh(Pv).min() > 0 else None


def reference_bound(maps: list[PhaseMap], gain: float, P: np.ndarray, gamma: float, gron: float, decay: float) -> float:
    """``limsup E sup_interval |x|_inf <= Omega sqrt(gamma / (1 - decay)) + zeta`` (pathwise coefficients, sampled in ``u``).

    Pathwise on the interval after mode ``J``: ``|x_i(u)| <= |c_i Phi(u) J xi| + |c_i d(u)| + sqrt(c_i W(u) c_i') ||r2||_L2``
    and ``||r2||_L2 <= gain gron (||N xi||_L2 + ||D w||_L2)``; ``E sqrt(V) <= sqrt(E V)``.
    """
    Lit = np.linalg.inv(np.linalg.cholesky(P)).T  # P^{-1/2} up to a rotation
    omega, zeta = 0.0, 0.0
    for m in maps:
        for mode in ("delivered", "lost"):
            Q = m.Q[mode]
            h = np.sqrt(max(float(np.linalg.eigvalsh(Lit.T @ Q[:8, :8] @ Lit).max()), 0.0))
            qw = np.sqrt(max(float(Q[8, 8]), 0.0))
            lin = np.linalg.norm(m.x_lin[mode] @ Lit, axis=2)  # (n+1, 4)
            rem = gain * gron * m.x_rem
            omega = max(omega, float((lin + rem * h).max()))
            zeta = max(zeta, float((np.abs(m.x_drift) + rem * qw).max()))
    return omega * float(np.sqrt(gamma / (1.0 - decay))) + zeta


def best_reference_bound(maps: list[PhaseMap], gain: float, kappa: float, decays: np.ndarray) -> float:
    """The least :func:`reference_bound` over the decay grid (``inf`` if no LMI is feasible)."""
    values = []
    for d in decays:
        sol = solve_reference_lmi(maps, gain, kappa, float(d))
        if sol is not None:
            values.append(reference_bound(maps, gain, sol[0], sol[1], sol[2], float(d)))
    return min(values, default=float("inf"))


def reference_decays(T: float) -> np.ndarray:
    """The decay-rate grid ``exp(-sigma T)``, ``sigma`` in 0.3, 0.6, 0.9 s^-1 (the loop's slow pole is 1.38 s^-1)."""
    return np.exp(-np.array([0.3, 0.6, 0.9]) * T)


def reference_kappa_star(maps: list[PhaseMap], gain: float, level: float, decays: np.ndarray, lo: float = 0.1, tol: float = 0.01) -> float:
    """The largest ``kappa`` (to ``tol``) with ``B <= level``, by bisection on ``[lo, 1]``; ``nan`` if ``B(lo) > level``.

    ``B`` grows with ``kappa`` (the LMI at ``kappa`` implies the one at every smaller ``kappa``).
    """
    if best_reference_bound(maps, gain, lo, decays) > level:
        return float("nan")
    hi = 1.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if best_reference_bound(maps, gain, mid, decays) <= level else (lo, mid)
    return lo


def _write_table(out: Path, stem: str, rows: list[dict], header: str) -> None:
    lines = [header, "|" + "---:|" * len(rows[0])]
    lines += ["| " + " | ".join(str(v) for v in r.values()) + " |" for r in rows]
    atomic_write_text(out / f"{stem}.md", "\n".join(lines) + "\n")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / f"{stem}.csv", buf.getvalue())


def reference_study(args: argparse.Namespace) -> int:
    """The reference-linearised study (``--reference``): ``J0``, the second-order gain, ``B(kappa)``, the largest ``T``."""
    phases = np.linspace(0.0, 2.0 * np.pi, args.phases, endpoint=False)
    J0 = reference_jacobian(phases)
    fd = np.array([reference_jacobian_fd(float(p)) for p in phases])
    norms = np.linalg.norm(J0, 2, axis=(1, 2))
    diff = np.abs(J0 - fd).max()
    print(
        f"J0: sampled |J0|_2 over {args.phases} phases in [{norms.min():.4f}, {norms.max():.4f}]; closed form vs differences max |diff| {diff:.2e}"
    )
    gains = {0.0: 0.0, **{r: sampled_second_order_gain(r, args.samples) for r in args.region}}
    print("sampled second-order gains:", {k: round(v, 4) for k, v in gains.items()}, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for T in args.T:
        maps = phase_maps(T, phases)
        for region, gain in gains.items():
            for kappa in args.kappa:
                B = best_reference_bound(maps, gain, kappa, reference_decays(T))
                rows.append({"T": T, "region": region or "linear", "L2nd_sampled": round(gain, 4), "kappa": kappa, "B": round(B, 4)})
                print(rows[-1], flush=True)
    _write_table(args.out, "lifted_reference", rows, "| T (s) | region | sampled L2nd | kappa | B |")
    sweep = []
    for T in args.sweep_T:
        maps = phase_maps(T, phases)
        for region, gain in gains.items():
            if region and region not in args.sweep_region:
                continue
            B01 = best_reference_bound(maps, gain, 0.1, reference_decays(T))
            ks = float("nan")
            if args.level >= B01 and T in args.kappa_star_T:
                ks = reference_kappa_star(maps, gain, args.level, reference_decays(T))
            sweep.append({"T": T, "region": region or "linear", "B_at_kappa_0.1": round(B01, 4), "kappa_star": round(ks, 3)})
            print(sweep[-1], flush=True)
    if sweep:
        _write_table(args.out, "lifted_reference_sweep", sweep, f"| T (s) | region | B at kappa 0.1 | kappa* (B <= {args.level}) |")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--T", type=float, nargs="+", default=[0.005, 0.01, 0.02])
    p.add_argument("--kappa", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    p.add_argument("--region", type=float, nargs="+", default=[0.5, 0.25, 0.125], help="region radii for L_rho")
    p.add_argument("--samples", type=int, default=400_000, help="points sampled per region for L_rho")
    p.add_argument("--out", type=Path, default=Path("results/lifted"))
    p.add_argument("--reference", action="store_true", help="linearise along the reference (phase-dependent lifted LMI)")
    p.add_argument("--phases", type=int, default=32, help="--reference: phase grid of the common-P LMI")
    p.add_argument("--sweep-T", type=float, nargs="*", default=[], help="--reference: T values for the largest-T sweep")
    p.add_argument("--sweep-region", type=float, nargs="*", default=[0.25, 0.125], help="--reference: regions in the sweep")
    p.add_argument("--kappa-star-T", type=float, nargs="*", default=[], help="--reference: sweep T values where kappa* is bisected")
    p.add_argument("--level", type=float, default=0.125, help="--reference: the bound level b for kappa*")
    args = p.parse_args(argv)
    warnings.filterwarnings("ignore", module="cvxpy")
    if args.reference:
        return reference_study(args)
    decays = np.array([0.97, 0.98, 0.99, 0.995, 0.998])
    gains = {0.0: 0.0, **{r: sampled_remainder_gain(r, args.samples) for r in args.region}}
    rows = []
    for T in args.T:
        for region, gain in gains.items():
            L = lifted(T, gain)
            for kappa in args.kappa:
                B = best_bound(L, kappa, decays)
                rows.append({"T": T, "region": region or "linear", "L_rho_sampled": round(gain, 4), "kappa": kappa, "B": round(B, 4)})
                print(rows[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    lines = ["| T (s) | region | sampled L_rho | kappa | B |", "|---:|---|---:|---:|---:|"]
    lines += [f"| {r['T']} | {r['region']} | {r['L_rho_sampled']} | {r['kappa']} | {r['B']} |" for r in rows]
    atomic_write_text(args.out / "lifted.md", "\n".join(lines) + "\n")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(args.out / "lifted.csv", buf.getvalue())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
