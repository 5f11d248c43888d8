"""The norm registry (sddc_gym/certificate/norms.py, docs/certificate.md section 10).

Every registered norm is held to a hand-written loop over states (so the one definition is itself
checked), to the formula of its row kind (what the oracle builds its constraints from), and numpy to
torch on random inputs. Its threshold is held to Theorem 1's formula written out here. No source file
outside the registry compares a norm's name.
"""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path
from typing import get_args

import numpy as np
import pytest

from sddc_gym.certificate import (
    CERT_TOL,
    FORMS,
    LIFTED_PROOF_FILES,
    NORM_MODES,
    NORMS,
    NOT_PROVEN,
    SOUND_NORMS,
    SPECTRAL,
    Certificate,
    CertificateNorm,
    LiftedNorm,
    NormMode,
    SafetyConstants,
    certificate_rows,
    get_norm,
    kappa,
    lifted_proofs,
)

ROOT = Path(__file__).resolve().parents[1]
REGISTRY = ROOT / "sddc_gym" / "certificate" / "norms.py"


# ---- independent references, one per norm -------------------------------------------------------
def _theta_eff(theta: np.ndarray, u: np.ndarray) -> list[float]:
    n, lv = theta.shape
    return [sum(u[s][l] * theta[s][l] for l in range(lv)) for s in range(n)]


def _next_state_loop(P_pi: np.ndarray, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
    """From ``s``: the expected outage at the next state."""
    n = P_pi.shape[0]
    te = _theta_eff(theta, u)
    return np.array([sum(P_pi[s][t] * te[t] for t in range(n)) for s in range(n)])


def _inflow_loop(P_pi: np.ndarray, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Into ``s'``: the outage-weighted inflow."""
    n = P_pi.shape[0]
    te = _theta_eff(theta, u)
    return np.array([sum(P_pi[s][t] * te[s] for s in range(n)) for t in range(n)])


def _paper_loop(P_pi: np.ndarray, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row ``(s', l')`` of the printed ``Pm diag(theta)``: ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``."""
    n, lv = theta.shape
    return np.array([[u[t][k] * sum(P_pi[s][t] * sum(theta[s]) for s in range(n)) for k in range(lv)] for t in range(n)])


#: ``name -> (hand loop, factor F as a function of N, uses w_lower)``: every registered norm needs one.
REFERENCE = {
    "next_state": (_next_state_loop, lambda n: 1.0, True),
    "aggregated_factor": (_inflow_loop, lambda n: float(n), True),
    "aggregated": (_inflow_loop, lambda n: 1.0, False),
    "paper": (_paper_loop, lambda n: 1.0, False),
    "lifted": (_next_state_loop, lambda n: 1.0, True),
}
#: The norms held to Theorem 1's threshold; the lifted norm's comes from its proof records (tested below).
THEOREM_ONE = tuple(name for name in NORM_MODES if not isinstance(get_norm(name), LiftedNorm))


def _random_case(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random stochastic ``P_pi`` (N x N), outage table and power policy (N x L)."""
    lv = int(rng.integers(1, 4))
    P_pi = rng.dirichlet(np.full(n, 0.7), size=n)
    theta = rng.uniform(0.0, 1.0, size=(n, lv))
    u = rng.dirichlet(np.ones(lv), size=n)
    return P_pi, theta, u


# ---- the registry ---------------------------------------------------------------------------------
def test_every_registered_norm_has_a_reference_a_literal_name_and_a_docs_row() -> None:
    assert set(REFERENCE) == set(NORMS), "a registered norm needs its hand-written reference here"
    assert tuple(NORMS) == NORM_MODES and set(get_args(NormMode)) == set(NORMS)
    assert all(NORMS[name].name == name for name in NORMS)
    doc = (ROOT / "docs" / "certificate.md").read_text().split("## 10. The norm registry", 1)[1]
    table = {m[0]: (m[1], m[2]) for m in re.findall(r"^\| `(\w+)` \| (yes|no) \| [^|]+ \| ([^|]+) \|", doc, re.M)}
    assert set(table) == set(FORMS), "docs/certificate.md section 10 lists every form"
    for name, form in FORMS.items():
        assert table[name][0] == ("yes" if form.sound else "no"), name
        if isinstance(form, CertificateNorm):
            assert table[name][1].strip() == f"`{form.row_kind}`", name


def test_soundness_flags_are_the_proofs() -> None:
    """docs/certificate.md: Theorem 1 (next_state) and section 4 (factor N, spectral) prove; section 5.1 refutes the printed two."""
    assert SOUND_NORMS == ("next_state", "aggregated_factor", "lifted")
    assert SPECTRAL.sound and "spectral" not in NORMS
    for norm in NORMS.values():
        assert norm.has_bound == norm.sound and norm.lower_w == norm.sound
        assert ("not implied" in norm.proof) == (not norm.sound)


@pytest.mark.parametrize("bad", ["nxt_state", "", "Paper", None, 3])
def test_a_bad_name_is_one_value_error_naming_the_field_and_the_names(bad: object) -> None:
    with pytest.raises(ValueError) as err:
        get_norm(bad)
    msg = str(err.value)
    assert msg.startswith("norm: must be one of") and "\n" not in msg
    assert all(name in msg for name in NORMS)
    with pytest.raises(ValueError, match="norm: must be one of"):
        Certificate(norm=bad)  # type: ignore[arg-type]


def test_the_spectral_form_is_named_as_evaluation_only() -> None:
    with pytest.raises(ValueError, match=r"norm: 'spectral' is evaluation only.*must be one of"):
        get_norm("spectral")


# ---- rows: the one definition ----------------------------------------------------------------------
@pytest.mark.parametrize("name", NORM_MODES)
def test_rows_match_a_hand_loop_and_the_formula_of_their_row_kind(name: str) -> None:
    """The loop checks the definition; the row-kind formula checks what the oracle assumes of it."""
    norm = get_norm(name)
    loop = REFERENCE[name][0]
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5, 8):
        for _ in range(5):
            P_pi, theta, u = _random_case(rng, n)
            rows = np.asarray(norm.rows(P_pi, theta, u))
            np.testing.assert_allclose(rows, loop(P_pi, theta, u), rtol=0, atol=1e-14)
            te = np.einsum("sl,sl->s", u, theta)
            by_kind = {
                "next": np.einsum("st,t->s", P_pi, te),
                "source": np.einsum("st,s->t", P_pi, te),
                "pair": np.einsum("tk,st,s->tk", u, P_pi, theta.sum(axis=1)),
            }[norm.row_kind]
            np.testing.assert_allclose(rows, by_kind, rtol=0, atol=1e-14)
            assert float(norm.kappa(P_pi, theta, u)) == float(rows.max())


@pytest.mark.parametrize("name", NORM_MODES)
def test_numpy_and_torch_evaluate_the_same_definition(name: str) -> None:
    torch = pytest.importorskip("torch")
    from baselines.learners.certificate_torch import certificate_rows_torch, kappa_torch

    norm = get_norm(name)
    rng = np.random.default_rng(19)
    for n in (1, 2, 4, 6, 9):
        for _ in range(5):
            m = int(rng.integers(1, 4))
            P_pi, theta, u = _random_case(rng, n)
            got = norm.rows(*(torch.as_tensor(x, dtype=torch.float64) for x in (P_pi, theta, u)))
            assert isinstance(got, torch.Tensor)
            np.testing.assert_allclose(got.numpy(), norm.rows(P_pi, theta, u), rtol=0, atol=1e-14)
            # the torch entry points over (P, pi): the same rows as the numpy ones
            P = rng.dirichlet(np.full(n, 0.7), size=(m, n))
            pi = rng.dirichlet(np.ones(m), size=n)
            t = [torch.as_tensor(x, dtype=torch.float64) for x in (P, theta, pi, u)]
            np.testing.assert_allclose(certificate_rows_torch(*t, norm=name).numpy(), certificate_rows(P, theta, pi, u, name), atol=1e-14)
            assert float(kappa_torch(*t, norm=name)) == pytest.approx(kappa(P, theta, pi, u, name), abs=1e-14)


# ---- thresholds ----------------------------------------------------------------------------------------
def _xi_by_hand(T: float, c: SafetyConstants, F: float, w: float) -> float:
    a, b = c.L2 * F * c.gamma1, c.L1 * w
    return (math.exp(-c.L1 * T) * (a + b) - a) / b


@pytest.mark.parametrize("name", THEOREM_ONE)
def test_threshold_is_theorem_ones_xi_with_the_norms_factor_and_w(name: str) -> None:
    norm = get_norm(name)
    _, factor, lower = REFERENCE[name]
    c = SafetyConstants(L1=18.26, L2=10.0, gamma1=6.2, w_bar=1.0, w_lower=0.8, offset=0.987)
    for n in (1, 2, 7):
        for T in (1e-4, 0.003, 0.05):
            want = _xi_by_hand(T, c, factor(n), c.w if lower else c.w_bar)
            assert norm.factor(n) == factor(n)
            assert norm.xi(T, c, n) == pytest.approx(want, rel=1e-12, abs=1e-12)
            assert norm.threshold(T, c, n) == norm.xi(T, c, n)
            assert Certificate(c, name).threshold(T, n) == norm.threshold(T, c, n)


@pytest.mark.parametrize("name", THEOREM_ONE)
def test_a_bound_level_tightens_the_threshold_to_where_the_bound_equals_it(name: str) -> None:
    norm = get_norm(name)
    c = SafetyConstants(L1=18.26, L2=10.0, gamma1=6.2, w_bar=1.0, w_lower=0.8, offset=0.987)
    T, n, b = 0.002, 3, 0.2
    if not norm.has_bound:
        assert norm.bound(0.1, T, c, n) is None
        with pytest.raises(ValueError, match="bound_level"):
            Certificate(c, name, bound_level=b)
        return
    thr = norm.threshold(T, c, n, bound_level=b)
    F = REFERENCE[name][1](n)
    # B(kappa, T) = F gamma1 c0 (1 - e^{-L1 T}) / (L1 w (xi_F - kappa)), written out: equal to b at the threshold
    B_by_hand = F * c.gamma1 * c.offset * (1 - math.exp(-c.L1 * T)) / (c.L1 * c.w * (_xi_by_hand(T, c, F, c.w) - thr))
    assert thr < norm.xi(T, c, n) and B_by_hand == pytest.approx(b, rel=1e-9)
    assert norm.bound(thr, T, c, n) == pytest.approx(b, rel=1e-9)
    assert Certificate(c, name, bound_level=b).threshold(T, n) == thr
    # the MATI inverts xi_F: the largest T at which kappa = xi_F(T)
    k = 0.4 * norm.xi(1e-3, c, n)
    assert norm.xi(norm.mati(k, c, n), c, n) == pytest.approx(k, abs=1e-12)


# ---- no norm-name comparison outside the registry --------------------------------------------------------
def _literals(node: ast.AST) -> set[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return set().union(*(_literals(e) for e in node.elts)) if node.elts else set()
    return set()


def norm_name_comparisons(source: str, names: set[str]) -> list[str]:
    """``line: code`` of every comparison (``==``, ``!=``, ``in``, ``match``) of anything with a norm-name literal.

    :param source: Python source.
    :param names: the names (every form's, the spectral form's included).
    """
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            if set().union(*(_literals(x) for x in (node.left, *node.comparators))) & names:
                found.append(f"{node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.MatchValue) and _literals(node.value) & names:
            found.append(f"{node.lineno}: case {ast.unparse(node.value)}")
    return found


def package_sources() -> list[Path]:
    files = [p for d in ("sddc_gym", "baselines", "benchmarks") for p in sorted((ROOT / d).rglob("*.py"))]
    files += [ROOT / name for name in ("train.py", "evaluate.py") if (ROOT / name).is_file()]
    return [f for f in files if "__pycache__" not in f.parts and f != REGISTRY]


def test_no_norm_name_is_compared_outside_the_registry() -> None:
    """Ask the norm object (``get_norm(name).sound``, ``.row_kind``, ...) instead. ``"paper"`` is a profile's name too:
    profiles are looked up by name (``get_profile``), not compared either."""
    names = set(FORMS)
    offenders = {str(f.relative_to(ROOT)): hits for f in package_sources() if (hits := norm_name_comparisons(f.read_text(), names))}
    assert offenders == {}


def test_the_scan_finds_each_form_of_comparison() -> None:
    """The scanner itself, on the shapes main had (``inst.norm == "paper"``, ``norm not in (...)``) and a ``match``."""
    names = set(FORMS)
    src = (
        'if inst.norm == "paper":\n    pass\n'
        'x = "next" if norm != "next_state" else "source"\n'
        'ok = norm not in ("aggregated", "aggregated_factor")\n'
        'match norm:\n    case "spectral":\n        pass\n'
        'fine = get_norm(norm).row_kind == "pair" or profile in PROFILE_NAMES\n'
    )
    assert sorted(int(hit.split(":")[0]) for hit in norm_name_comparisons(src, names)) == [1, 3, 4, 6]


# ---- the lifted norm: its threshold and bound are the proof records' numbers ------------------------------
def _records() -> list[dict]:
    """The shipped safe-set records, read here from the files (not through the registry)."""
    import json

    return [json.loads((ROOT / "sddc_gym" / "data" / name).read_text()) for name in LIFTED_PROOF_FILES]


def test_lifted_threshold_and_bound_are_the_records_numbers_at_the_proven_intervals() -> None:
    norm = get_norm("lifted")
    c = SafetyConstants()  # the lifted proof does not use Theorem 1's constants
    proofs = [(p, rec["region"]["radius"]) for rec in _records() for p in rec["proofs"] if p["kappa_star"] is not None]
    assert proofs and all(region == 0.5 for _, region in proofs), "the norm takes safe-set records only"
    for p, _ in proofs:
        T = p["T"]
        if any(q["T"] == T and q["kappa_star"] > p["kappa_star"] for q, _ in proofs):
            continue  # two proofs at one T: the norm holds the larger kappa* (checked below, at that one)
        k_star, B = p["kappa_star"], p["B_at_kappa_star"]
        thr = norm.threshold(T, c, 2, bound_level=0.125)
        assert thr == pytest.approx(k_star - CERT_TOL, abs=1e-15) and thr + CERT_TOL <= k_star
        assert norm.bound(thr + CERT_TOL, T, c, 2) == B <= 0.125  # the solver's tolerance stays inside the proof
        assert norm.bound(k_star + 1e-6, T, c, 2) == math.inf
        assert norm.bound(0.0, T, c, 5) == B  # the LMI is affine in the outage: kappa* covers [0, kappa*]
        assert norm.threshold(T, c, 2, bound_level=B * 0.999) == NOT_PROVEN  # a level below the proof's B: not proven
        assert norm.largest_T(0.5 * k_star, c, 2, 0.125) >= T


@pytest.mark.parametrize("T", [0.005, 0.0099, 0.0101, 0.02, 0.05])
def test_lifted_certifies_nothing_at_an_interval_without_a_proof(T: float) -> None:
    """A zero-outage pair is refused too: the proof at 0.01 says nothing about 0.005 or 0.02."""
    norm = get_norm("lifted")
    assert all(not math.isclose(T, p.T) for p in lifted_proofs())
    assert norm.threshold(T, SafetyConstants(), 2, 0.125) == NOT_PROVEN < 0.0
    assert norm.bound(0.0, T, SafetyConstants(), 2) == math.inf
    P = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    theta = np.zeros((2, 1))
    verdict = Certificate(SafetyConstants(), "lifted", bound_level=0.125).assess(P, theta, np.ones((2, 1)), np.ones((2, 1)), T)
    assert not verdict.certified and verdict.bound is None


def test_lifted_largest_T_is_the_largest_proven_interval_admitting_kappa() -> None:
    norm, c = get_norm("lifted"), SafetyConstants()
    proofs = sorted(lifted_proofs(), key=lambda p: p.T)
    top = proofs[-1]
    assert norm.largest_T(0.0, c, 2, None) == top.T
    assert norm.largest_T(max(p.kappa_star for p in proofs) + 0.01, c, 2, None) == 0.0
    assert norm.mati(0.0, c, 2) == top.T
    assert norm.largest_T(0.0, c, 2, None, T_max=top.T * 0.5) == max((p.T for p in proofs if p.T <= top.T * 0.5), default=0.0)
