"""Smoke test of benchmarks/lifted_certificate_study.py (docs/certificate.md, section 11): its maths and one tiny run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.linalg
from _helpers import load_benchmark

ROOT = Path(__file__).resolve().parents[1]


def _study():
    return load_benchmark("lifted_certificate_study", "lifted_study")


def test_lifted_interval_map_is_the_matrix_exponential_and_the_drift_its_integral():
    study = _study()
    T = 0.02
    np.testing.assert_allclose(study.phi(T), scipy.linalg.expm(study.A * T), atol=1e-14)
    # The drift from its definition, integrated by an independent ODE step of the held loop:
    # eh' = -(qd_d, qdd_d), x' = [x_v; -Kp eh_q - Kd eh_v], from zero, phase 0 -> G(T) @ (1, 0).
    n = 4000
    dt = T / n
    xi = np.zeros(4)
    for i in range(n):  # midpoint rule on the exact linear ODE with the time-varying input
        t = (i + 0.5) * dt
        w = study._drift_rate(t) @ np.array([1.0, 0.0])
        xi = xi + dt * (study.A @ (xi + 0.5 * dt * (study.A @ xi + study.B_W @ w)) + study.B_W @ w)
    np.testing.assert_allclose(study.drift(T, n=4000) @ np.array([1.0, 0.0]), xi, rtol=1e-5, atol=1e-10)


def test_lifted_study_runs_and_the_linear_bound_covers_the_delivered_steady_state(tmp_path):
    study = _study()
    assert study.main(["--T", "0.02", "--kappa", "0.0", "--region", "0.5", "--samples", "20000", "--out", str(tmp_path)]) == 0
    rows = (tmp_path / "lifted.csv").read_text().splitlines()
    assert rows[0] == "T,region,L_rho_sampled,kappa,B" and len(rows) == 3
    linear = float(rows[1].split(",")[-1])
    # With every packet delivered the linear lifted loop has a periodic steady state; its peak |x|_inf
    # (simulated here over 20 s, past the transient) must lie under the bound the study reports.
    T = 0.02
    G = study.drift(T, n=200)
    xi = np.zeros(4)
    peak = 0.0
    for k in range(1000):
        xi = study.J_DELIVERED @ xi
        phase = study.OMEGA * k * T
        xi = study.phi(T) @ xi + G @ np.array([np.cos(phase), np.sin(phase)])
        if k > 500:
            peak = max(peak, float(np.abs(xi[:2]).max()))
    assert 0.0 < peak <= linear


def test_reference_jacobian_closed_form_matches_central_differences_of_the_closed_loop():
    study = _study()
    for phase in np.linspace(0.0, 2.0 * np.pi, 7):
        np.testing.assert_allclose(study.reference_jacobian(np.asarray(phase)), study.reference_jacobian_fd(float(phase)), atol=1e-6)


def test_reference_phase_map_is_the_flow_of_the_time_varying_ode():
    import scipy.integrate

    study = _study()
    T, phase0 = 0.02, 1.3
    (m,) = study.phase_maps(T, np.array([phase0]), n=32)

    def rhs(s, y):
        A8, b = study._ltv_matrix(np.asarray(phase0 + study.OMEGA * s))
        Y = y.reshape(8, 9)
        return np.hstack([A8 @ Y[:, :8], (A8 @ Y[:, 8] + b)[:, None]]).ravel()

    y0 = np.hstack([np.eye(8), np.zeros((8, 1))]).ravel()
    sol = scipy.integrate.solve_ivp(rhs, (0.0, T), y0, rtol=1e-11, atol=1e-13).y[:, -1].reshape(8, 9)
    np.testing.assert_allclose(m.Phi, sol[:, :8], atol=1e-9)
    np.testing.assert_allclose(m.d, sol[:, 8], atol=1e-11)


def test_second_order_remainder_is_below_the_sampled_sector_gain_and_shrinks_with_the_region():
    study = _study()
    g = [study.sampled_second_order_gain(r, 20_000) for r in (0.25, 0.125)]
    assert g[1] < g[0] < study.sampled_remainder_gain(0.25, 20_000)
