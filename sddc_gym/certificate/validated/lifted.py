"""A lifted sampled-data bound along the reference, with every number checked in ``arb`` (docs/certificate.md, section 12).

Per interval ``[t_k, t_k + T)`` the state just before packet ``k`` is ``xi = (x_q, x_v, eh_q, eh_v)`` (8-D:
the tracking error and the held measurement minus the current reference, both joints). With the
held input and ``e = x - eh``:

    x_q' = x_v,  x_v' = -Kp eh_q - Kd eh_v + J0c e + r,  eh' = -(qd_d, qdd_d)(t),

where ``J0c`` is ``J0 = d rho / d e`` (at ``x = e = 0`` on the reference) at the centre of a **phase
cell** and ``r = (J0(t) - J0c) e + r2`` collects the second-order remainder ``r2`` and the cell's
variation of ``J0``: on the region ``|r|_2 <= (L2nd + delta_cell) |e|_2``
(:mod:`.second_order` proves ``L2nd``; ``delta_cell`` is proven here). The drift is the
output of the oscillator ``w' = [[0, -w], [w, 0]] w`` with ``w(0) = (cos phi_k, sin phi_k)``, ``|w| = 1``,
so one cell's data covers every start phase in the cell. Everything below is a linear
time-invariant system per cell; its interval maps are matrix exponentials in ``arb``:

* ``exp(A_aug T) = [[Phi, G], [0, R]]`` (state and drift),
* ``Q = int_0^T e_lin' e_lin`` (Van Loan), ``e_lin(s) = C_E (Phi(s) J xi + G(s) w)``, per mode ``J``,
* ``W = int_0^T Phi(s) B B' Phi(s)' ds`` (Van Loan); ``eps(u) = int_0^u Phi(u - s) B r(s) ds`` lies in
  ``W(u)^{1/2} {|nu| <= ||r||_L2}`` and ``W(u) <= W(T)``; ``F F' >= W`` is checked,
* ``||r||_L2 <= L ||e||_L2 <= L gron ||e_lin||_L2``, ``gron = 1 / (1 - L T beta)``,
  ``beta >= sup_u ||C_E Phi(u) B||_2`` (Young's inequality for the causal convolution).

The LMI (common ``P``, S-procedure per mode, the drift as a unit input) is solved in floating
point, then **checked**: ``-L`` is shown positive definite in ``arb`` by a congruence with the
float eigenvectors and Gershgorin's theorem, at every cell, at outage 0 and ``kappa`` (the LMI is
affine in the outage, so every outage in ``[0, kappa]`` follows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
from flint import arb, arb_mat

from ...arm import ArmParameters
from .box import _arb_constants, _float_upper, _interval
from .jacobian import _dual_box, jacobian_arb

J_DELIVERED = np.block([[np.eye(4), np.zeros((4, 4))], [np.eye(4), np.zeros((4, 4))]])
J_LOST = np.eye(8)
MODES: tuple[str, ...] = ("delivered", "lost")
C_E = np.hstack([np.eye(4), -np.eye(4)])
B_R = np.vstack([np.zeros((2, 2)), np.eye(2), np.zeros((4, 2))])
NZ = 18  # z = (xi 8, nu_delivered 4, nu_lost 4, w 2)


# --- arb helpers ------------------------------------------------------------------------------


def _am(a: np.ndarray) -> arb_mat:
    """An exact ``arb_mat`` of a float array."""
    return arb_mat([[float(v) for v in row] for row in np.atleast_2d(a)])


def _mid(m: arb_mat) -> np.ndarray:
    return np.array([[float(m[i, j].mid()) for j in range(m.ncols())] for i in range(m.nrows())])


def _block(m: arb_mat, r0: int, r1: int, c0: int, c1: int) -> arb_mat:
    return arb_mat([[m[i, j] for j in range(c0, c1)] for i in range(r0, r1)])


def _upper(x: arb) -> float:
    return _float_upper(x)


def _sqrt_upper(x: arb) -> float:
    """Certified upper bound of ``sqrt(x)`` for a ball ``x`` of a non-negative quantity (its lower end may dip below 0)."""
    return _float_upper(arb(max(_float_upper(x), 0.0)).sqrt())


def is_positive_definite(S: arb_mat) -> bool:
    """Certified ``S > 0`` for a symmetric ball matrix: Gershgorin on ``V' S V`` (``V`` the float eigenvectors of ``mid S``).

    A congruence preserves definiteness; a strictly diagonally dominant symmetric matrix with a
    positive diagonal is positive definite (and ``V' S V`` cannot be so unless ``V`` is regular).

    :param S: the symmetric matrix (``arb_mat``).
    """
    Sm = _mid(S)
    _, V = np.linalg.eigh(0.5 * (Sm + Sm.T))
    T = _am(V).transpose() * S * _am(V)
    n = T.nrows()
    for i in range(n):
        off = sum((abs(T[i, j]) for j in range(n) if j != i), arb(0))
        if not (T[i, i] - off > 0):
            return False
    return True


def _lambda_max_upper(S: arb_mat, P: arb_mat | None = None) -> float:
    """Certified upper bound of ``lambda_max(S)`` (or of ``lambda_max(P^{-1} S)`` for ``P > 0``): ``mu P - S > 0``."""
    Pm = np.eye(S.nrows()) if P is None else _mid(P)
    Sm = _mid(S)
    L = np.linalg.cholesky(0.5 * (Pm + Pm.T))
    Li = np.linalg.inv(L)
    lam = float(np.linalg.eigvalsh(Li @ (0.5 * (Sm + Sm.T)) @ Li.T).max())
    mu = max(lam, 0.0) * (1.0 + 1e-6) + 1e-12
    Pa = _am(np.eye(S.nrows())) if P is None else P
    for _ in range(40):
        if is_positive_definite(arb(mu) * Pa - S):
            return mu
        mu *= 1.01
    return math.inf


# --- the reference's Jacobian and its variation over a phase cell ------------------------------


def _reference_args(phase: Any, c: Any) -> list[Any]:
    sn, cs = phase.sin(), phase.cos()
    return [c.amp[1] * sn, c.amp[0] * sn, c.amp[1] * sn, c.amp[0] * c.omega * cs, c.amp[1] * c.omega * cs, phase]


def reference_jacobian_mid(phase: float, params: ArmParameters = ArmParameters()) -> np.ndarray:
    """``J0(phase) = -(J + K)`` on the reference, as floats (midpoints of an ``arb`` evaluation).

    :param phase: the reference phase.
    :param params: arm parameters.
    """
    c = _arb_constants(params)
    J = jacobian_arb(_reference_args(arb(phase), c), params, c)
    K = np.hstack([params.kp, params.kd])
    return -(np.array([[float(J[i][j].mid()) for j in range(4)] for i in range(2)]) + K)


def cell_deviation(lo: float, hi: float, J0c: np.ndarray, params: ArmParameters = ArmParameters(), pieces: int = 4) -> float:
    """Certified ``sup_{phi in [lo, hi]} ||J0(phi) - J0c||_2`` (Frobenius upper bound, mean-value form per piece).

    ``J0c`` is the float matrix the cell's model uses, so the bound covers exactly what the model leaves out.

    :param lo: the phase interval's lower end.
    :param hi: its upper end.
    :param J0c: the cell's ``J0`` (2x4 floats).
    :param params: arm parameters.
    :param pieces: sub-intervals.
    """
    c = _arb_constants(params)
    K = np.hstack([params.kp, params.kd])
    worst = 0.0
    edges = np.linspace(lo, hi, pieces + 1)
    for a, b in zip(edges[:-1], edges[1:]):
        m = 0.5 * (a + b)
        Jm = jacobian_arb(_reference_args(arb(m), c), params, c)
        ball = _interval(float(a), float(b))
        (d,) = _dual_box([ball])
        Jd: Any = jacobian_arb(_reference_args(d, c), params, c)  # _Dual quacks like arb
        fro = arb(0)
        for i in range(2):
            for j in range(4):
                # J0(phi) - J0c = -(J(phi) + K) - J0c, J(phi) in J(m) + J'(piece) (piece - m)
                v = -(Jm[i][j] + Jd[i][j].d[0] * (ball - m) + arb(float(K[i, j]))) - arb(float(J0c[i, j]))
                fro += v * v
        worst = max(worst, _upper(fro))
    return _upper(arb(worst).sqrt())


# --- one phase cell's interval data ------------------------------------------------------------


@dataclass(frozen=True)
class CellData:
    """One phase cell's interval data, enclosed in ``arb`` (module docstring).

    :param lo: the cell's lowest start phase.
    :param hi: its highest start phase.
    :param delta: certified ``sup ||J0 - J0c||_2`` over ``[lo, hi + w T]``.
    :param Phi: ``Phi(T)`` (8x8).
    :param G: the drift map ``G(T)`` (8x2).
    :param F: a float factor with ``F F' >= W_x(T)`` (checked), 4x4.
    :param Q: ``int e_lin' e_lin`` over the interval per mode, on ``(xi, w)`` (10x10).
    :param beta: certified ``sup_u ||C_E Phi(u) B||_2``.
    :param E_sup: enclosures of ``exp(A_aug u)`` on sub-intervals of ``[0, T]`` (10x10 each).
    """

    lo: float
    hi: float
    delta: float
    Phi: arb_mat
    G: arb_mat
    F: np.ndarray
    Q: dict[str, arb_mat]
    beta: float
    E_sup: list[arb_mat] = field(repr=False)


def _cell_matrices(J0c: np.ndarray, params: ArmParameters) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((8, 8))
    A[0:2, 2:4] = np.eye(2)
    A[2:4, 4:6] = -params.kp
    A[2:4, 6:8] = -params.kd
    A[2:4, 0:4] += J0c
    A[2:4, 4:8] -= J0c
    om = 2.0 * np.pi * params.frequency
    amp = params.amplitude
    Bw = np.zeros((8, 2))
    Bw[4:6, 0] = -amp * om  # eh_q' = -qd_d = -A w cos(phi)
    Bw[6:8, 1] = amp * om * om  # eh_v' = -qdd_d = A w^2 sin(phi)
    Aug = np.zeros((10, 10))
    Aug[:8, :8], Aug[:8, 8:] = A, Bw
    Aug[8, 9], Aug[9, 8] = -om, om
    return A, Aug


def cell_data(T: float, lo: float, hi: float, params: ArmParameters = ArmParameters(), sub: int = 8) -> CellData:
    """Enclose one cell's interval data (module docstring).

    :param T: the interval.
    :param lo: the cell's lowest start phase.
    :param hi: its highest start phase.
    :param params: arm parameters.
    :param sub: sub-intervals of ``[0, T]`` for the intersample enclosures.
    """
    om = 2.0 * np.pi * params.frequency
    centre = 0.5 * (lo + hi + om * T)
    J0c = reference_jacobian_mid(centre, params)
    delta = cell_deviation(lo, hi + om * T, J0c, params)
    A, Aug = _cell_matrices(J0c, params)
    Ta = arb(T)
    E = (_am(Aug) * Ta).exp()
    Phi, G = _block(E, 0, 8, 0, 8), _block(E, 0, 8, 8, 10)
    # Van Loan: exp([[-Aug', C'C], [0, Aug]] T) = [[., F12], [0, F22]], int e^{Aug' s} C'C e^{Aug s} = F22' F12.
    Ca = np.hstack([C_E, np.zeros((4, 2))])
    H = np.zeros((20, 20))
    H[:10, :10], H[:10, 10:], H[10:, 10:] = -Aug.T, Ca.T @ Ca, Aug
    EH = (_am(H) * Ta).exp()
    Qaug = _block(EH, 10, 20, 10, 20).transpose() * _block(EH, 0, 10, 10, 20)
    Q = {}
    for mode, J in (("delivered", J_DELIVERED), ("lost", J_LOST)):
        D = np.zeros((10, 10))
        D[:8, :8], D[8:, 8:] = J, np.eye(2)
        Q[mode] = _am(D).transpose() * Qaug * _am(D)
    # Controllability Gramian: exp([[-A, BB'], [0, A']] T) = [[., G12], [0, G22]], W = G22' G12.
    H2 = np.zeros((16, 16))
    H2[:8, :8], H2[:8, 8:], H2[8:, 8:] = -A, B_R @ B_R.T, A.T
    EW = (_am(H2) * Ta).exp()
    W = _block(EW, 8, 16, 8, 16).transpose() * _block(EW, 0, 8, 8, 16)
    Wx = _block(W, 0, 4, 0, 4)
    Wm = _mid(Wx)
    scale = float(np.abs(Wm).max())
    F = np.linalg.cholesky(0.5 * (Wm + Wm.T) + 1e-6 * scale * np.eye(4))
    if not is_positive_definite(_am(F @ F.T) - Wx):
        raise RuntimeError("cell_data: F F' >= W could not be certified")
    E_sup = []
    beta = 0.0
    for j in range(sub):
        u = _interval(j * T / sub, (j + 1) * T / sub)
        Eu = (_am(Aug) * u).exp()
        E_sup.append(Eu)
        K = _am(C_E) * _block(Eu, 0, 8, 0, 8) * _am(B_R)  # 4x2
        beta = max(beta, math.sqrt(_lambda_max_upper(K.transpose() * K)) * (1.0 + 1e-12))
    return CellData(lo=lo, hi=hi, delta=delta, Phi=Phi, G=G, F=F, Q=Q, beta=beta, E_sup=E_sup)


def phase_cells(T: float, cells: int, params: ArmParameters = ArmParameters()) -> list[CellData]:
    """The ``cells`` equal phase cells covering ``[0, 2 pi]`` (the upper end rounded up).

    :param T: the interval.
    :param cells: number of cells.
    :param params: arm parameters.
    """
    two_pi = _float_upper(2 * arb.pi())
    edges = np.linspace(0.0, two_pi, cells + 1)
    return [cell_data(T, float(a), float(b), params) for a, b in zip(edges[:-1], edges[1:])]


# --- the LMI: solve in floats, check in arb ----------------------------------------------------


@dataclass(frozen=True)
class LmiSolution:
    """A solution of the lifted LMI, exact floats.

    :param P: the Lyapunov matrix (8x8).
    :param gamma: the drift's gain.
    :param taus: S-procedure multipliers per (cell, outage, mode).
    :param decay: the decay rate.
    :param kappa: the outage bound.
    :param gain: the total remainder gain per cell ``L2nd + delta``.
    :param gron: the Gronwall factor per cell.
    """

    P: np.ndarray
    gamma: float
    taus: dict[tuple[int, float, str], float]
    decay: float
    kappa: float
    gain: list[float]
    gron: list[float]


def _gains(cells: list[CellData], L2nd: float, T: float) -> tuple[list[float], list[float]]:
    gains, grons = [], []
    for cd in cells:
        L = _upper(arb(L2nd) + arb(cd.delta))
        denom = arb(1) - arb(L) * arb(T) * arb(cd.beta)
        if not (denom > 0):
            raise ValueError(f"gain: L T beta must be < 1 for the Gronwall step, got L = {L}, T = {T}")
        gains.append(L)
        grons.append(_upper(1 / denom))
    return gains, grons


def _lmi_blocks(cd: CellData) -> tuple[np.ndarray, np.ndarray]:
    Phi, G = _mid(cd.Phi), _mid(cd.G)
    Fe = np.vstack([cd.F, np.zeros((4, 4))])
    Md = np.hstack([Phi @ J_DELIVERED, Fe, np.zeros((8, 4)), G])
    Ml = np.hstack([Phi @ J_LOST, np.zeros((8, 4)), Fe, G])
    return Md, Ml


def _s_matrix(Q: np.ndarray, c: float, sel: slice) -> np.ndarray:
    S = np.zeros((NZ, NZ))
    idx = list(range(8)) + [16, 17]
    S[np.ix_(idx, idx)] = c * Q
    S[sel, sel] -= np.eye(4)
    return S


_SEL = {"delivered": slice(8, 12), "lost": slice(12, 16)}


def solve_lmi(
    cells: list[CellData], L2nd: float, T: float, kappa: float, decay: float, margin: float = 1e-7, P_fixed: np.ndarray | None = None
) -> LmiSolution | None:
    """Solve the lifted LMI in floating point with ``-L >= margin I`` (``None`` if infeasible).

    :param cells: the phase cells.
    :param L2nd: the proven second-order gain over the region.
    :param T: the interval.
    :param kappa: the outage bound.
    :param decay: the decay rate.
    :param margin: the definiteness margin kept for the check.
    :param P_fixed: a Lyapunov matrix to keep (only ``gamma`` and the multipliers are solved for), or ``None``.
    """
    gains, grons = _gains(cells, L2nd, T)
    cons: list[Any] = []
    P: Any
    if P_fixed is None:
        P = cp.Variable((8, 8), symmetric=True)
        cons += [P - np.outer(e, e) >> 0 for e in np.eye(8)[:4]]
    else:
        P = np.asarray(P_fixed, dtype=float)
    gamma = cp.Variable(nonneg=True)
    Pbig = cp.bmat([[P, np.zeros((8, NZ - 8))], [np.zeros((NZ - 8, 8)), np.zeros((NZ - 8, NZ - 8))]])
    Wbig = np.zeros((NZ, NZ))
    Wbig[16:, 16:] = np.eye(2)
    tv: dict[tuple[int, float, str], Any] = {}
    for ci, cd in enumerate(cells):
        Md, Ml = _lmi_blocks(cd)
        c = (gains[ci] * grons[ci]) ** 2
        for k in sorted({0.0, kappa}):
            lmi = (1 - k) * Md.T @ P @ Md + k * Ml.T @ P @ Ml - decay * Pbig - gamma * Wbig
            for mode in MODES:
                tv[ci, k, mode] = cp.Variable(nonneg=True)
                lmi = lmi + tv[ci, k, mode] * _s_matrix(_mid(cd.Q[mode]), c, _SEL[mode])
            cons.append(0.5 * (lmi + lmi.T) << -margin * np.eye(NZ))
    prob = cp.Problem(cp.Minimize(gamma), cons)
    try:
        prob.solve(solver="CLARABEL")
    except cp.SolverError:
        return None
    Pv = P if P_fixed is not None else P.value
    if prob.status not in ("optimal", "optimal_inaccurate") or Pv is None:
        return None
    Pv = 0.5 * (Pv + Pv.T)
    return LmiSolution(
        P=Pv,
        gamma=float(gamma.value or 0.0) * (1.0 + 1e-9) + 1e-12,
        taus={key: max(float(v.value), 0.0) for key, v in tv.items()},
        decay=decay,
        kappa=kappa,
        gain=gains,
        gron=grons,
    )


def check_lmi(cells: list[CellData], sol: LmiSolution) -> bool:
    """Certify the solution: ``P > 0`` and ``-L > 0`` at every cell and both outages, in ``arb`` (module docstring).

    :param cells: the phase cells (the same as for :func:`solve_lmi`).
    :param sol: the floating-point solution.
    """
    P = _am(sol.P)
    if not is_positive_definite(P):
        return False
    Pbig = arb_mat(NZ, NZ)
    for i in range(8):
        for j in range(8):
            Pbig[i, j] = P[i, j]
    Wbig = arb_mat(NZ, NZ)
    Wbig[16, 16] = Wbig[17, 17] = arb(1)
    for ci, cd in enumerate(cells):
        Fe = np.vstack([cd.F, np.zeros((4, 4))])
        Md = arb_mat(8, NZ)
        Ml = arb_mat(8, NZ)
        PJd, PJl = cd.Phi * _am(J_DELIVERED), cd.Phi * _am(J_LOST)
        for i in range(8):
            for j in range(8):
                Md[i, j], Ml[i, j] = PJd[i, j], PJl[i, j]
            for j in range(4):
                Md[i, 8 + j] = Ml[i, 12 + j] = arb(float(Fe[i, j]))
            for j in range(2):
                Md[i, 16 + j] = Ml[i, 16 + j] = cd.G[i, j]
        c = arb(sol.gain[ci]) * arb(sol.gron[ci])
        c = c * c
        for k in sorted({0.0, sol.kappa}):
            ka = arb(k)
            L = (1 - ka) * Md.transpose() * P * Md + ka * Ml.transpose() * P * Ml - arb(sol.decay) * Pbig - arb(sol.gamma) * Wbig
            for mode in MODES:
                S = arb_mat(NZ, NZ)
                idx = list(range(8)) + [16, 17]
                for a, ia in enumerate(idx):
                    for b, ib in enumerate(idx):
                        S[ia, ib] = c * cd.Q[mode][a, b]
                sel = _SEL[mode]
                for i in range(sel.start, sel.stop):
                    S[i, i] = S[i, i] - 1
                L = L + arb(sol.taus[ci, k, mode]) * S
            if not is_positive_definite(-L):
                return False
    return True


# --- the bounds -------------------------------------------------------------------------------


@dataclass(frozen=True)
class LiftedBound:
    """Certified coefficients: pathwise ``sup_interval |xi_i| <= Omega_i sqrt(V_k) + zeta_i`` in the region.

    :param omega_x: ``max_i Omega_i`` over the tracking error's coordinates (``|x|_inf``).
    :param zeta_x: ``max_i zeta_i`` over them.
    :param V_limit: ``gamma / (1 - decay)``: ``limsup E[V_k ; in the region]``.
    :param B: ``omega_x sqrt(V_limit) + zeta_x``: bound on ``limsup E[sup_interval |x|_inf ; in the region]``.
    :param lambda_region: ``V`` level below which an interval cannot leave the region.
    """

    omega_x: float
    zeta_x: float
    V_limit: float
    B: float
    lambda_region: float


def lifted_bound(cells: list[CellData], sol: LmiSolution, region: float) -> LiftedBound:
    """The certified bound of a checked solution (the caller must have run :func:`check_lmi`).

    :param cells: the phase cells.
    :param sol: the checked solution.
    :param region: the region's radius.
    """
    P = _am(sol.P)
    Pinv = P.inv()
    omega = [0.0] * 8
    zeta = [0.0] * 8
    for ci, cd in enumerate(cells):
        Lg = arb(sol.gain[ci]) * arb(sol.gron[ci])
        Wx_diag = cd.F @ cd.F.T  # F F' >= W_x(T) >= W_x(u)
        for mode, J in (("delivered", J_DELIVERED), ("lost", J_LOST)):
            Q = cd.Q[mode]
            h = arb(_lambda_max_upper(_block(Q, 0, 8, 0, 8), P)).sqrt()
            q = arb(_lambda_max_upper(_block(Q, 8, 10, 8, 10))).sqrt()
            for Eu in cd.E_sup:
                Ex = _block(Eu, 0, 8, 0, 8) * _am(J)
                Ew = _block(Eu, 0, 8, 8, 10)
                M = Ex * Pinv * Ex.transpose()
                for i in range(8):
                    rem = arb(float(Wx_diag[i, i])).sqrt() * Lg if i < 4 else arb(0)  # eps lives in the x block only
                    lin = arb(_sqrt_upper(M[i, i]))
                    wn = arb(_sqrt_upper(Ew[i, 0] * Ew[i, 0] + Ew[i, 1] * Ew[i, 1]))
                    omega[i] = max(omega[i], _upper(lin + rem * h))
                    zeta[i] = max(zeta[i], _upper(wn + rem * q))
    V = _upper(arb(sol.gamma) / (1 - arb(sol.decay)))
    ox, zx = max(omega[:4]), max(zeta[:4])
    B = _upper(arb(ox) * arb(V).sqrt() + arb(zx))
    lam = math.inf
    for i in range(8):
        if zeta[i] >= region:
            lam = 0.0
            break
        lam = min(lam, _lower_sq(region, zeta[i], omega[i]))
    return LiftedBound(omega_x=ox, zeta_x=zx, V_limit=V, B=B, lambda_region=lam)


def _lower_sq(region: float, zeta: float, omega: float) -> float:
    """Certified lower bound of ``((region - zeta) / omega)^2``."""
    v = (arb(region) - arb(zeta)) / arb(omega)
    v = v * v
    return -_float_upper(-v)


# --- the proof at one T: threshold kappa*, bound, exit probability -----------------------------


#: The decay grid's rates ``sigma`` (1/s; the decay per interval is ``exp(-sigma T)``) of the shipped records.
DECAY_RATES: tuple[float, ...] = (0.3, 0.6, 0.9)


def certified_bound(
    cells: list[CellData], L2nd: float, T: float, kappa: float, region: float, rates: tuple[float, ...] = DECAY_RATES
) -> tuple[LiftedBound, LmiSolution] | None:
    """The least certified ``B`` over the decay grid at outage bound ``kappa`` (solved, then checked), or ``None``.

    Every decay of the grid gives a valid bound once checked, so the grid only decides how good the least one is.

    :param cells: the phase cells.
    :param L2nd: the proven second-order gain.
    :param T: the interval.
    :param kappa: the outage bound.
    :param region: the region's radius.
    :param rates: the decay grid's rates ``sigma`` (1/s), each ``> 0``.
    """
    best: tuple[LiftedBound, LmiSolution] | None = None
    for d in (float(np.exp(-s * T)) for s in rates):
        sol = solve_lmi(cells, L2nd, T, kappa, d)
        if sol is None or not check_lmi(cells, sol):
            continue
        b = lifted_bound(cells, sol, region)
        if best is None or b.B < best[0].B:
            best = (b, sol)
    return best


def exit_probability_bound(V0: float, gamma: float, steps: int, lambda_region: float) -> float:
    """Ville's inequality for ``Y_k = V_{k and tau} + gamma (N - k)``: ``Pr(leave within N steps) <= (V0 + gamma N) / lambda``.

    :param V0: ``V`` at the start.
    :param gamma: the drift's gain (``E[V_{k+1} | F_k] <= decay V_k + gamma`` in the region).
    :param steps: ``N``.
    :param lambda_region: the ``V`` level below which an interval cannot leave the region.
    """
    return _upper((arb(V0) + arb(gamma) * arb(steps)) / arb(lambda_region)) if lambda_region > 0 else math.inf


def solution_from_record(rec: dict[str, Any]) -> LmiSolution:
    """The checked LMI solution stored in a :func:`prove_at` record.

    :param rec: one entry of the proof record's ``"proofs"``.
    """
    return LmiSolution(
        P=np.array(rec["P"], dtype=float),
        gamma=float(rec["gamma"]),
        taus={(int(ci), float(k), str(mode)): float(v) for ci, k, mode, v in rec["taus"]},
        decay=float(rec["decay"]),
        kappa=float(rec["kappa_star"]),
        gain=[float(v) for v in rec["gain"]],
        gron=[float(v) for v in rec["gron"]],
    )
