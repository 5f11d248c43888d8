"""The validated pieces of the lifted bound (sddc_gym.certificate.lifted, .validated.second_order; docs/certificate.md, section 12)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg
from flint import arb_mat

from sddc_gym.arm import ArmParameters
from sddc_gym.certificate.closed_loop import closed_loop_field
from sddc_gym.certificate.validated import lifted as lf
from sddc_gym.certificate.validated.second_order import prove_second_order_gain, second_order_box

PARAMS = ArmParameters()
K = np.hstack([PARAMS.kp, PARAMS.kd])
OMEGA = 2.0 * np.pi * PARAMS.frequency


def _remainder(phase, x, e):
    x_dot, _ = closed_loop_field(phase / OMEGA, x, e, PARAMS)
    return x_dot[..., 2:] + (x - e) @ K.T


def test_proven_second_order_gain_bounds_the_remainder_of_the_closed_loop():
    # A coarse proof (few boxes) is looser but still a bound; checked against the closed loop's own
    # remainder rho - J0 e, computed by an independent path (closed_loop_field, J0 by differences).
    r = 0.125
    proof = prove_second_order_gain(r, max_boxes=400, tolerance=0.1)
    assert proof.witness <= proof.proven < np.inf
    rng = np.random.default_rng(3)
    n = 3000
    phase = 2 * np.pi * rng.random(n)
    x = r * (2 * rng.random((n, 4)) - 1)
    eh = r * (2 * rng.random((n, 4)) - 1)
    e = x - eh
    h = 1e-6
    J0 = np.stack([(_remainder(phase, 0 * x, h * d + 0 * x) - _remainder(phase, 0 * x, -h * d + 0 * x)) / (2 * h) for d in np.eye(4)], -1)
    r2 = _remainder(phase, x, e) - np.einsum("nij,nj->ni", J0, e)
    ratio = np.linalg.norm(r2, axis=1) / np.linalg.norm(e, axis=1)
    assert ratio.max() <= proof.proven
    with pytest.raises(ValueError, match="region"):
        second_order_box(-1.0)


def test_positive_definite_check():
    assert lf.is_positive_definite(arb_mat([[2, 1], [1, 2]]))
    assert not lf.is_positive_definite(arb_mat([[1, 2], [2, 1]]))
    assert not lf.is_positive_definite(arb_mat([[1, 0], [0, 0]]))


def test_cell_data_encloses_the_matrix_exponential_and_the_gramians():
    T = 0.02
    cd = lf.cell_data(T, 0.5, 0.7)
    J0c = lf.reference_jacobian_mid(0.5 * (0.5 + 0.7 + OMEGA * T))
    A, Aug = lf._cell_matrices(J0c, PARAMS)
    E = scipy.linalg.expm(Aug * T)
    for i in range(8):
        for j in range(8):
            assert abs(float(cd.Phi[i, j].mid()) - E[i, j]) <= float(cd.Phi[i, j].rad()) + 1e-12
    s = np.linspace(0.0, T, 801)
    Ca = np.hstack([lf.C_E, np.zeros((4, 2))])
    N = np.array([Ca @ scipy.linalg.expm(Aug * u) for u in s])
    Q = np.trapezoid(np.einsum("sai,saj->sij", N, N), s, axis=0)
    D = scipy.linalg.block_diag(lf.J_LOST, np.eye(2))
    np.testing.assert_allclose(lf._mid(cd.Q["lost"]), D.T @ Q @ D, rtol=1e-4, atol=1e-12)
    Wx = np.trapezoid(np.array([(scipy.linalg.expm(A * u) @ lf.B_R)[:4] @ (scipy.linalg.expm(A * u) @ lf.B_R)[:4].T for u in s]), s, axis=0)
    assert np.linalg.eigvalsh(cd.F @ cd.F.T - Wx).min() >= -1e-12
    assert cd.beta >= 1.0  # C_E B = [0; I] at u = 0


def _solved(T=0.02, L2nd=0.5, kappa=0.2):
    warnings.filterwarnings("ignore", module="cvxpy")
    cells = lf.phase_cells(T, 4)
    return cells, lf.solve_lmi(cells, L2nd, T, kappa, float(np.exp(-0.6 * T)))


def test_checked_lmi_accepts_the_solution_and_rejects_a_perturbed_one():
    cells, sol = _solved()
    assert sol is not None and lf.check_lmi(cells, sol)
    bad = lf.LmiSolution(sol.P, 0.0, sol.taus, sol.decay, sol.kappa, sol.gain, sol.gron)  # no room for the drift
    assert not lf.check_lmi(cells, bad)
    slow = lf.LmiSolution(sol.P, sol.gamma, sol.taus, 0.5, sol.kappa, sol.gain, sol.gron)  # a decay V cannot have
    assert not lf.check_lmi(cells, slow)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_checked_lmi_and_its_bound_cover_the_nonlinear_arm():
    T, region, kappa = 0.02, 0.125, 0.2
    cells, sol = _solved(T, 0.5, kappa)
    assert sol is not None and lf.check_lmi(cells, sol)
    bound = lf.lifted_bound(cells, sol, region)
    # The nonlinear arm under i.i.d. drops at rate kappa, RK4 on the closed loop: its late mean
    # sup-interval |x|_inf must lie under B (those runs stay far inside the region here).
    rng = np.random.default_rng(0)
    runs, steps, sub = 64, 300, 10
    x = np.zeros((runs, 4))
    e = np.zeros((runs, 4))
    late = []
    for k in range(steps):
        lost = rng.random(runs) < kappa
        e[~lost] = 0.0
        peak = np.zeros(runs)
        h = T / sub
        for j in range(sub):
            t = k * T + j * h
            y = np.hstack([x, e])

            def f(tt, yy):
                xd, ed = closed_loop_field(np.full(runs, tt), yy[:, :4], yy[:, 4:], PARAMS)
                return np.hstack([xd, ed])

            k1 = f(t, y)
            k2 = f(t + h / 2, y + h / 2 * k1)
            k3 = f(t + h / 2, y + h / 2 * k2)
            k4 = f(t + h, y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x, e = y[:, :4], y[:, 4:]
            peak = np.maximum(peak, np.abs(x).max(axis=1))
        if k >= steps // 2:
            late.append(peak.mean())
    assert np.abs(x).max() < region
    assert 0.0 < max(late) <= bound.B


@pytest.mark.parametrize(
    "name",
    [
        "lifted_proof.json",
        "lifted_proof_r0.25.json",
        "lifted_proof_T0.01_r0.5.json",
        "lifted_proof_r0.5.json",
        "lifted_proof_rungs_r0.5.json",
    ],
)
def test_shipped_lifted_proof_record_rechecks(name: str):
    # Re-check the shipped solution: rebuild the cells in arb, check the LMI at 0 and kappa*, and
    # recompute its certified bound; the second-order gain is held to fresh points of the region.
    import json
    from importlib import resources

    record = json.loads(resources.files("sddc_gym.data").joinpath(name).read_text())
    gain = record["second_order_gain"]
    assert gain["witness"] <= gain["proven"]
    from sddc_gym.certificate.validated.second_order import difference_numpy

    r = record["region"]["radius"]
    lo, hi = second_order_box(r)
    pts = lo + (hi - lo) * np.random.default_rng(11).random((50_000, 6))
    assert difference_numpy(pts).max() <= gain["proven"]
    proofs = [p for p in record["proofs"] if p.get("kappa_star") is not None]
    assert proofs
    for rec in proofs:  # every proof in the record: the norm registry takes each one
        sol = lf.solution_from_record(rec)
        cells = lf.phase_cells(rec["T"], rec["cells"])
        gains, grons = lf._gains(cells, gain["proven"], rec["T"])
        assert all(g <= g_rec for g, g_rec in zip(gains, sol.gain))  # the recorded gains cover the recomputed ones
        assert all(g <= g_rec for g, g_rec in zip(grons, sol.gron))
        assert lf.check_lmi(cells, sol)
        bound = lf.lifted_bound(cells, sol, r).B
        assert bound <= rec["level"]
        assert bound == pytest.approx(rec["B_at_kappa_star"], rel=1e-9)


def test_a_faster_decay_in_the_grid_lowers_the_default_bound():
    """The shipped grid's fastest rate (0.9 1/s) is where the default's bound was found; at 1.5 1/s the checked bound
    at the same ``T`` and ``kappa*`` is lower (docs/certificate.md, section 12: 0.1044 against 0.1224)."""
    import json
    from importlib import resources

    record = json.loads(resources.files("sddc_gym.data").joinpath("lifted_proof_r0.5.json").read_text())
    rec = next(p for p in record["proofs"] if p["T"] == 0.015)
    cells = lf.phase_cells(rec["T"], rec["cells"])
    L2nd, kappa = record["second_order_gain"]["proven"], rec["kappa_star"]
    shipped = lf.certified_bound(cells, L2nd, rec["T"], kappa, 0.5, rates=(0.9,))  # the record's own decay
    faster = lf.certified_bound(cells, L2nd, rec["T"], kappa, 0.5, rates=(1.5,))
    assert shipped is not None and faster is not None  # both solved and checked in arb
    assert rec["decay"] == pytest.approx(np.exp(-0.9 * rec["T"]))
    assert abs(shipped[0].B - rec["B_at_kappa_star"]) <= 1e-6 * rec["B_at_kappa_star"]
    assert faster[0].B < 0.9 * shipped[0].B


def test_bad_decay_rates_are_one_line(capsys: pytest.CaptureFixture[str]):
    from sddc_gym.certificate import lifted

    with pytest.raises(SystemExit) as exc:
        lifted.main(["--decay-rates", "0.9", "0", "--out", "unused.json"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--decay-rates: every rate must be a finite number > 0" in err[-1]


def test_significant_grid_holds_every_three_digit_interval_in_range():
    from sddc_gym.certificate.lifted import significant_grid

    grid = significant_grid(0.0095, 0.0102)
    assert grid == sorted(grid) and grid[0] == 0.0095 and grid[-1] == 0.0102
    assert 0.00999 in grid and 0.01 in grid and 0.0101 in grid
    assert all(float(f"{t:.2e}") == t for t in grid)  # three significant digits, each once
    assert len(grid) == len(set(grid)) == 50 + 3  # 0.00950 ... 0.00999, then 0.0100 ... 0.0102
    with pytest.raises(ValueError, match=r"^T range: must satisfy 0 < lo <= hi"):
        significant_grid(0.02, 0.01)


@pytest.mark.parametrize(("edge", "expected"), [(0.01234, 0.0123), (0.001, None), (1.0, 0.03), (0.003, 0.003)])
def test_largest_T_search_returns_the_last_certified_grid_point(monkeypatch: pytest.MonkeyPatch, edge, expected):
    """The search over the 3-digit grid of ``[0.003, 0.03]`` against a certifiability that falls at ``edge``."""
    from sddc_gym.certificate import lifted

    asked: list[float] = []

    def certifies(T, kappa, L2nd, region, level, cells, rates):
        asked.append(T)
        return edge >= T

    monkeypatch.setattr(lifted, "_certifies", certifies)
    assert lifted.largest_T_for(0.3, 6.0, 0.5, 0.125, (0.003, 0.03)) == expected
    assert len(asked) <= 14  # a bisection of the 901 points, not a scan


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--kappa", "1.5"], "--kappa: every outage bound must be a number in [0, 1]"),
        (["--search-T", "0.01", "0.02"], "--search-T: needs --kappa and replaces --T"),
        (["--kappa", "0.3", "--T", "0.01", "--search-T", "0.01", "0.02"], "--search-T: needs --kappa and replaces --T"),
        (["--kappa", "0.3", "--search-T", "0.02", "0.01"], "--search-T: must satisfy 0 < LO <= HI"),
        (["--kappa", "0.3", "--search-T", "0.012341", "0.012349"], "--search-T: [0.012341, 0.012349] holds no interval"),
        (["--T", "0.01", "-1"], "--T: every interval must be a finite number > 0 (s)"),
        (["--T", "0"], "--T: every interval must be a finite number > 0 (s)"),
        (["--T", "nan"], "--T: every interval must be a finite number > 0 (s)"),
        (["--region", "-1"], "--region: must be a finite number > 0"),
        (["--level", "0"], "--level: must be a finite number > 0"),
        (["--level", "inf"], "--level: must be a finite number > 0"),
        (["--cells", "0"], "--cells: must be an integer >= 1"),
        (["--boxes", "0"], "--boxes: must be an integer >= 1"),
        (["--tol", "0"], "--tol: must be a number in (0, 1)"),
        (["--tol", "1"], "--tol: must be a number in (0, 1)"),
    ],
)
def test_bad_arguments_are_one_line_before_any_proof(capsys: pytest.CaptureFixture[str], argv, message):
    from sddc_gym.certificate import lifted

    with pytest.raises(SystemExit) as exc:
        lifted.main([*argv, "--out", "unused.json"])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


def test_a_range_without_a_three_digit_interval_is_refused_in_one_line():
    from sddc_gym.certificate.lifted import largest_T_for, significant_grid

    assert significant_grid(0.012341, 0.012349) == []
    with pytest.raises(ValueError, match=r"^T range: \(0.012341, 0.012349\) holds no number with 3 significant digits"):
        largest_T_for(0.3, 6.0, 0.5, 0.125, (0.012341, 0.012349))
    with pytest.raises(ValueError, match=r"^digits: must be an integer >= 1"):
        significant_grid(0.01, 0.02, digits=0)
