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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--T", type=float, nargs="+", default=[0.005, 0.01, 0.02])
    p.add_argument("--kappa", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    p.add_argument("--region", type=float, nargs="+", default=[0.5, 0.25, 0.125], help="region radii for L_rho")
    p.add_argument("--samples", type=int, default=400_000, help="points sampled per region for L_rho")
    p.add_argument("--out", type=Path, default=Path("results/lifted"))
    args = p.parse_args(argv)
    warnings.filterwarnings("ignore", module="cvxpy")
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
