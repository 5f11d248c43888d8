"""Validated proof of the certificate constants (sddc_gym.certificate.validated)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from flint import arb

from sddc_gym.arm import ArmParameters, coriolis, forward_dynamics, gravity, mass_matrix
from sddc_gym.certificate import validated as V
from sddc_gym.certificate.estimate import closed_loop_field
from sddc_gym.certificate.profiles import proven_record

P = ArmParameters()
R = 0.5
#: proven / witness reached for L1 (the mean-value Jacobian bound vs. the sector ratio at a point);
#: the issue's 1.05 holds against the Jacobian witness, not against the ratio witness (see the record).
L1_RATIO_REACHED = 1.25


#: the whole module on one xdist worker (`--dist loadgroup`): the coarse proof record of the module fixture is made once, not once per worker
pytestmark = pytest.mark.xdist_group("certificate_validated")


#: Tolerances of the L1 branch and bound of the coarse proof: the package's COARSE_TOLERANCE (0.25, about 10 CPU-s)
#: in the slow tests; 0.5 (about 5 CPU-s; the other constants' proofs and the witness search are the same) in `make test`.
COARSE_TOLERANCES = [pytest.param(V.COARSE_TOLERANCE, marks=pytest.mark.slow, id="coarse"), pytest.param(0.5, id="half")]


@pytest.fixture(scope="module", params=COARSE_TOLERANCES)
def coarse(request: pytest.FixtureRequest) -> tuple[float, V.ProofRecord]:
    """``(tolerance, the proof record at it)``."""
    return request.param, V.prove_constants(tolerance=request.param, witness_samples=5000)


@pytest.fixture(scope="module")
def shipped() -> dict:
    return proven_record()["constants"]


def _fresh_ratios(n: int, seed: int) -> np.ndarray:
    """``|Delta|/|e|`` at random points of the region, straight from ``closed_loop_field``."""
    rng = np.random.default_rng(seed)
    om = 2.0 * np.pi * P.frequency
    t, th = rng.uniform(0, 2.0, n), rng.uniform(0, 2.0, n)
    x, xh = rng.uniform(-R, R, (n, 4)), rng.uniform(-R, R, (n, 4))
    k = n // 2
    x[:k] = R * rng.choice([-1.0, 1.0], (k, 4))
    xh[: k // 2] = x[: k // 2] - rng.uniform(-1e-3, 1e-3, (k // 2, 4))  # near e = 0
    th[: k // 2] = t[: k // 2]
    xh = np.clip(xh, -R, R)

    def z(tt: np.ndarray, xx: np.ndarray) -> np.ndarray:
        s, c = np.sin(om * tt)[:, None], np.cos(om * tt)[:, None]
        return np.concatenate([P.amplitude * s, P.amplitude * om * c], -1) + xx

    e = z(t, x) - z(th, xh)
    f, _ = closed_loop_field(t, x, e, P)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-P.kp, -P.kd]])
    ex = np.abs(e).max(-1)
    keep = ex > 1e-6
    return np.abs(f - x @ A.T).max(-1)[keep] / ex[keep]


def test_coarse_proof_reproves_an_upper_bound(coarse: tuple[float, V.ProofRecord], shipped: dict) -> None:
    tolerance, rec = coarse
    assert rec.converged
    assert rec.L1.proven >= shipped["L1"]["witness"]
    assert rec.L1.proven >= rec.L1.extra["jacobian_witness"] >= rec.L1.witness
    assert rec.L1.proven <= (1.0 + tolerance) * rec.L1.extra["jacobian_witness"] + 1e-9
    assert rec.L1.proven >= _fresh_ratios(20000, 7).max()
    assert rec.L3.proven >= shipped["L3"]["witness"]
    assert rec.gamma1.proven >= rec.L1.proven * rec.Gamma.witness - 1e-9
    d = rec.to_dict()
    assert set(d["constants"]) == {"L1", "L2", "L3", "gamma1", "c0", "w_bar", "w_lower"}
    json.dumps(d)


def test_shipped_record_bounds_fresh_samples(shipped: dict) -> None:
    ratios = _fresh_ratios(20000, 11)
    L1 = shipped["L1"]
    assert L1["proven"] >= ratios.max()
    assert L1["proven"] >= L1["witness"]
    assert L1["witness"] >= ratios.max() * 0.999  # the witness search is at least as good as random sampling
    assert L1["proven"] / L1["jacobian_witness"] <= 1.05
    assert L1["proven"] / L1["witness"] <= L1_RATIO_REACHED
    for name in ("L2", "L3", "gamma1", "c0"):
        assert shipped[name]["proven"] >= shipped[name]["witness"]
        limit = L1_RATIO_REACHED if name == "gamma1" else 1.05  # gamma1 = L1 * Gamma inherits L1's gap
        assert shipped[name]["proven"] / shipped[name]["witness"] <= limit
    assert "provisional" not in proven_record()
    assert shipped["gamma1"]["proven"] >= L1["proven"] * proven_record()["Gamma"]["proven"]


def test_shipped_L3_bounds_samples(shipped: dict) -> None:
    q = np.zeros((5000, 2))
    q[:, 1] = np.random.default_rng(3).uniform(-0.6, 0.6, 5000)
    assert np.abs(np.linalg.inv(mass_matrix(q, P))).sum(-1).max() <= shipped["L3"]["proven"]


def _qdd(q: np.ndarray, qd: np.ndarray, qh: np.ndarray, vh: np.ndarray, phase: np.ndarray) -> np.ndarray:
    om = 2.0 * np.pi * P.frequency
    s, c = np.sin(phase)[..., None], np.cos(phase)[..., None]
    qr, vr, ar = P.amplitude * s, P.amplitude * om * c, -P.amplitude * om * om * s
    cmd = ar - (qh - qr) @ P.kp.T - (vh - vr) @ P.kd.T
    tau = np.einsum("...ij,...j->...i", mass_matrix(qh, P), cmd) + coriolis(qh, vh, P) + gravity(qh, P)
    return forward_dynamics(q, qd, tau, P)


def test_arb_jacobian_contains_finite_differences() -> None:
    lo, hi = V.proof_box(P, R)
    rng = np.random.default_rng(5)
    pts = rng.uniform(lo, hi, (50, 6))
    q = np.column_stack([rng.uniform(-0.6, 0.6, 50), pts[:, 0]])
    qd = rng.uniform(-0.8, 0.8, (50, 2))
    h = 1e-5
    X = pts[:, 1:5]
    fd = np.empty((50, 2, 4))
    for j in range(4):
        dX = np.zeros(4)
        dX[j] = h
        fp = _qdd(q, qd, (X + dX)[:, :2], (X + dX)[:, 2:], pts[:, 5])
        fm = _qdd(q, qd, (X - dX)[:, :2], (X - dX)[:, 2:], pts[:, 5])
        fd[:, :, j] = (fp - fm) / (2 * h)
    for k in range(50):
        J = V.jacobian_arb([arb(float(v)) for v in pts[k]], P)
        for i in range(2):
            for j in range(4):
                ball = J[i][j] + arb(0, 1e-6 * (1 + abs(fd[k, i, j])))  # finite-difference error
                assert ball.contains(arb(float(fd[k, i, j]))), (k, i, j)
    # and the box bound dominates point values
    sub_lo, sub_hi = pts[0] - 0.01, pts[0] + 0.01
    assert V.jacobian_norm_upper(sub_lo, sub_hi, P) >= V.jacobian_norm_numpy(pts[0], P)


def test_L2_is_ten() -> None:
    rng = np.random.default_rng(9)
    t = rng.uniform(0, 2, 5000)
    x = rng.uniform(-R, R, (5000, 4))
    _, g = closed_loop_field(t, x, np.zeros_like(x), P)
    _, g0 = closed_loop_field(t, np.zeros_like(x), np.zeros_like(x), P)
    ratio = np.abs(g - g0).max(-1) / np.abs(x).max(-1)
    assert ratio.max() <= 10.0 + 1e-9
    xs = np.full((1, 4), R)
    _, g = closed_loop_field(np.zeros(1), xs, np.zeros_like(xs), P)
    _, g0 = closed_loop_field(np.zeros(1), np.zeros_like(xs), np.zeros_like(xs), P)
    assert np.abs(g - g0).max() / R == pytest.approx(10.0, abs=1e-9)
    assert V._L2(P, R)[1] == pytest.approx(10.0, abs=1e-12)


def test_gamma_ball_contains_trapezoid() -> None:
    ball, pts = V.prove_gamma(P)
    trap = V.gamma_integral(P, horizon=40.0, n=800_001)
    assert (ball + arb(0, 1e-8)).contains(arb(trap))  # trapezoid error ~ h^2: 1e-9 here
    assert float(ball.mid()) == pytest.approx(0.33967, abs=1e-5)
    assert pts["t_a"] < pts["t_star"] < pts["t_b"]


def test_c0_is_the_reference_sup() -> None:
    om = 2.0 * np.pi * P.frequency
    t = np.linspace(0.0, 2.0, 200_001)
    vals = np.max(np.abs(np.stack([P.amplitude[0] * om * np.cos(om * t), P.amplitude[0] * om * om * np.sin(om * t)])), axis=0)
    w, p = V._c0(P)
    assert vals.max() == pytest.approx(w, rel=1e-9)
    assert p >= w and p == pytest.approx(0.1 * np.pi**2, rel=1e-14)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"tolerance": 0.0}, "tolerance"),
        ({"tolerance": -1}, "tolerance"),
        ({"max_boxes": 0}, "max_boxes"),
        ({"r_safe": -0.5}, "r_safe"),
        ({"params": "arm"}, "params"),
        ({"seed": -1}, "seed"),
        ({"progress": "yes"}, "progress"),
        ({"witness_samples": 10}, "witness_samples"),
    ],
)
def test_bad_arguments(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        V.prove_constants(**kwargs)


def test_write_record_atomic(tmp_path) -> None:
    path = tmp_path / "rec.json"
    V.write_record({"constants": {}}, path)
    assert json.loads(path.read_text()) == {"constants": {}}
    assert [p.name for p in tmp_path.iterdir()] == ["rec.json"]
    with pytest.raises(ValueError, match="^record:"):
        V.write_record(3, path)


def test_main_bad_flag(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        V.main(["--bogus"])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
