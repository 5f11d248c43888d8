"""Which certificates the proof supports (docs/certificate.md, sections 3-5).

The checks run on the *held plant*: the plant admissible under the theorem's hypotheses that holds
``|x| = gamma1 W(e(t_k^-))`` over each interval, with the error growing exactly at the rate the
assumption allows, ``dW/dt = L1 W + L2 |x| + c0``. Its mean recursion is exact and linear, built
here entry by entry, independently of :mod:`sddc_gym.certificate`:

``z_{k+1}(s') = sum_s P_pi[s][s'] ((a theta_eff[s] + c gamma1) z_k(s) + eps c0 p_k(s))``

with ``z_k(s) = E[W(e(t_k^-)) 1{s_k = s}]``, ``a = exp(L1 T)``, ``eps = (a - 1) / L1``, ``c = L2 eps``.
"""

from __future__ import annotations

import numpy as np
import pytest

from sddc_gym.certificate import (
    Certificate,
    SafetyConstants,
    certificate_rows,
    get_profile,
    kappa,
    spectral_certificate,
    ultimate_bound,
    xi,
)
from sddc_gym.codesign import paper_instance
from sddc_gym.forklift import policy_transition_matrix

PAPER = SafetyConstants()  # L1 = L2 = 5, gamma1 = w = 1


def held_plant_matrix(P_pi: np.ndarray, theta_eff: np.ndarray, c: SafetyConstants, T: float) -> np.ndarray:
    """``G[s'][s] = P_pi[s][s'] (a theta_eff[s] + c gamma1)``, built by loops."""
    a = np.exp(c.L1 * T)
    lin = c.L2 * (a - 1.0) / c.L1
    n = len(theta_eff)
    G = np.zeros((n, n))
    for s in range(n):
        for s2 in range(n):
            G[s2, s] = P_pi[s, s2] * (a * theta_eff[s] + lin * c.gamma1)
    return G


def policies(go: tuple[float, float], high: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    pi = np.array([[1.0 - go[0], go[0]], [1.0 - go[1], go[1]]])
    u = np.array([[1.0 - high[0], high[0]], [1.0 - high[1], high[1]]])
    return pi, u


@pytest.mark.parametrize(
    ("go", "high", "printed"),
    [((1.0, 0.6), (0.7, 0.0), "aggregated"), ((1.0, 0.5), (0.9, 0.0), "spectral")],
)
def test_printed_certificates_accept_a_growing_mean(go, high, printed):
    """The counterexamples: the printed condition holds at T = 0.05, yet the held plant's mean grows."""
    inst = paper_instance(T=0.05, norm="aggregated", profile="paper")
    pi, u = policies(go, high)
    P_pi = policy_transition_matrix(inst.P, pi)
    theta_eff = (u * inst.theta).sum(axis=1)
    if printed == "aggregated":
        value = kappa(inst.P, inst.theta, pi, u, "aggregated")
    else:
        value = float(np.max(np.abs(np.linalg.eigvals(np.diag(theta_eff) @ P_pi))))
    assert value <= xi(0.05, PAPER)
    growth = float(np.max(np.abs(np.linalg.eigvals(held_plant_matrix(P_pi, theta_eff, PAPER, 0.05)))))
    assert growth > 1.02
    # Every sound form refuses both policies.
    for norm in ("next_state", "aggregated_factor"):
        assert not Certificate(PAPER, norm).assess(inst.P, inst.theta, pi, u, 0.05).certified
    rho, F = spectral_certificate(inst.P, inst.theta, pi, u)
    assert rho >= xi(0.05, PAPER, F, lower=True)


def test_counterexample_growth_by_monte_carlo():
    """Sampled held-plant paths agree with the exact recursion's growth (first counterexample)."""
    inst = paper_instance(T=0.05, norm="aggregated", profile="paper")
    pi, u = policies((1.0, 0.6), (0.7, 0.0))
    P_pi = policy_transition_matrix(inst.P, pi)
    theta_eff = (u * inst.theta).sum(axis=1)
    a = np.exp(PAPER.L1 * 0.05)
    lin = PAPER.L2 * (a - 1.0) / PAPER.L1
    rng = np.random.default_rng(0)
    n_paths, steps = 400_000, 30
    s = rng.integers(0, 2, n_paths)
    w = np.ones(n_paths)
    for _ in range(steps):
        dropped = rng.random(n_paths) < theta_eff[s]
        w = a * w * dropped + lin * w
        s = np.where(rng.random(n_paths) < P_pi[s, 0], 0, 1)
    z = np.full(2, 0.5)
    G = held_plant_matrix(P_pi, theta_eff, PAPER, 0.05)
    for _ in range(steps):
        z = G @ z
    assert z.sum() > 1.5  # the exact mean grows ...
    assert w.mean() == pytest.approx(z.sum(), rel=0.1)  # ... and the samples agree


def random_case(rng: np.random.Generator, n: int, m: int, levels: int):
    P = rng.dirichlet(np.full(n, 0.4), size=(m, n))
    theta = -np.sort(-rng.uniform(0.02, 0.95, size=(n, levels)), axis=1)
    pi = rng.dirichlet(np.full(m, 0.5), size=n)
    u = rng.dirichlet(np.full(levels, 0.5), size=n)
    return P, theta, pi, u


@pytest.mark.parametrize("seed", range(4))
def test_sound_certificates_never_accept_a_growing_mean(seed):
    """Over random instances, policies and constants: whatever a sound form certifies, the held plant's mean decays."""
    rng = np.random.default_rng(seed)
    accepted = {"next_state": 0, "aggregated_factor": 0, "spectral": 0}
    for _ in range(400):
        n = int(rng.integers(2, 6))
        P, theta, pi, u = random_case(rng, n, int(rng.integers(1, 4)), int(rng.integers(1, 4)))
        c = SafetyConstants(L1=float(rng.uniform(1, 20)), L2=float(rng.uniform(1, 12)), gamma1=float(rng.uniform(0.1, 6)))
        T = float(rng.uniform(0.0005, 0.05))
        P_pi = policy_transition_matrix(P, pi)
        theta_eff = (u * theta).sum(axis=1)
        growth = float(np.max(np.abs(np.linalg.eigvals(held_plant_matrix(P_pi, theta_eff, c, T)))))
        verdicts = {norm: Certificate(c, norm).assess(P, theta, pi, u, T).certified for norm in ("next_state", "aggregated_factor")}
        rho, F = spectral_certificate(P, theta, pi, u)
        verdicts["spectral"] = rho < xi(T, c, F, lower=True)
        for name, ok in verdicts.items():
            if ok:
                accepted[name] += 1
                assert growth < 1.0, (name, growth)
    assert min(accepted.values()) > 0  # each form certified something, so the check had teeth


def test_next_state_rows_by_loops():
    rng = np.random.default_rng(7)
    P, theta, pi, u = random_case(rng, 4, 3, 2)
    rows = certificate_rows(P, theta, pi, u, "next_state")
    for s in range(4):
        want = sum(pi[s, a] * P[a, s, s2] * sum(u[s2, l] * theta[s2, l] for l in range(2)) for a in range(3) for s2 in range(4))
        assert rows[s] == pytest.approx(want, abs=1e-14)


def test_staying_in_the_shadow_does_not_lower_next_state():
    """The inf-norm game: the aggregated rows fall when the forklift parks in the shadow state; next_state's do not."""
    inst = paper_instance(T=0.05, profile="paper")
    low = np.array([[1.0, 0.0], [1.0, 0.0]])
    free = np.array([[0.0, 1.0], [0.0, 1.0]])  # always go
    park = np.array([[0.0, 1.0], [0.25, 0.75]])  # go to the shadow, stay there a quarter of the time
    assert kappa(inst.P, inst.theta, park, low, "aggregated") < kappa(inst.P, inst.theta, free, low, "aggregated")
    assert kappa(inst.P, inst.theta, park, low, "next_state") >= kappa(inst.P, inst.theta, free, low, "next_state")


def held_plant_limit(P_pi: np.ndarray, theta_eff: np.ndarray, c: SafetyConstants, T: float) -> float:
    """``limsup E|x|`` of the held plant with offset ``c0``: ``gamma1 * 1^T z_inf``, by a linear solve."""
    n = len(theta_eff)
    vals, vecs = np.linalg.eig(P_pi.T)
    p = np.abs(vecs[:, int(np.argmin(np.abs(vals - 1.0)))].real)
    p = p / p.sum()
    eps = np.expm1(c.L1 * T) / c.L1
    G = held_plant_matrix(P_pi, theta_eff, c, T)
    z = np.linalg.solve(np.eye(n) - G, eps * c.offset * (P_pi.T @ p))
    return float(c.gamma1 * z.sum())


@pytest.mark.parametrize("seed", range(3))
def test_ultimate_bound_holds_for_the_held_plant_with_offset(seed):
    """``B`` bounds the held plant's limit mean under every next_state-certified policy (it is tight in F = 1)."""
    rng = np.random.default_rng(100 + seed)
    c = get_profile("proven").constants
    checked = 0
    for _ in range(300):
        P, theta, pi, u = random_case(rng, int(rng.integers(2, 5)), 2, 2)
        T = float(rng.uniform(0.001, 0.012))
        k = kappa(P, theta, pi, u, "next_state")
        B = ultimate_bound(k, T, c)
        if not np.isfinite(B):
            continue
        P_pi = policy_transition_matrix(P, pi)
        limit = held_plant_limit(P_pi, (u * theta).sum(axis=1), c, T)
        assert limit <= B * (1 + 1e-9)
        checked += 1
    assert checked > 20


def test_bound_level_is_a_threshold_on_kappa():
    """``B(kappa, T) <= b`` exactly when ``kappa <= threshold``, at the emulation profile's numbers (Theorem 1)."""
    prof = get_profile("proven-emulation")
    cert = prof.certificate
    thr = cert.threshold(prof.T, 2)
    assert ultimate_bound(thr, prof.T, prof.constants) == pytest.approx(prof.bound_level, rel=1e-12)
    assert ultimate_bound(thr - 1e-3, prof.T, prof.constants) < prof.bound_level < ultimate_bound(thr + 1e-3, prof.T, prof.constants)


def test_proven_default_binds_and_is_not_vacuous():
    """At the proven default the unconstrained optimum is not certified, the least kappa is, and b / r_safe <= 1/4."""
    prof = get_profile("proven")
    inst = paper_instance()
    assert inst.T == prof.T and inst.norm == "lifted"
    free = np.array([[0.0, 1.0], [0.0, 1.0]])
    low = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert not inst.is_certified(free, low)
    stay_good = np.array([[1.0, 0.0], [0.0, 1.0]])
    high = np.array([[0.0, 1.0], [0.0, 1.0]])
    assert inst.is_certified(stay_good, high)
    assert prof.bound_level / prof.r_safe <= 0.25


def test_certified_policies_stay_within_their_bound_on_the_arm():
    """On the simulated arm (proven profile, default T): every certified policy's late mean error is <= B."""
    from sddc_gym.arm import LoopConfig
    from sddc_gym.simulation import simulate_statistics

    inst = paper_instance()
    rng = np.random.default_rng(5)
    pis, us = [], []
    while len(pis) < 6:
        pi = rng.dirichlet(np.full(2, 0.3), size=2)
        u = rng.dirichlet(np.full(2, 0.3), size=2)
        if inst.is_certified(pi, u):
            pis.append(pi)
            us.append(u)
    per = 40
    stats = simulate_statistics(
        inst.mdp,
        inst.channel,
        np.repeat(pis, per, axis=0),
        np.repeat(us, per, axis=0),
        n_paths=per * len(pis),
        seconds=8.0,
        late_seconds=2.0,
        loop=LoopConfig(T=inst.T),
        seed=1,
    )
    for i, (pi, u) in enumerate(zip(pis, us)):
        late = stats.late_mean[i * per : (i + 1) * per]
        B = inst.bound(inst.kappa(pi, u))
        assert B is not None and inst.bound_level * (1 + 1e-9) >= B
        assert np.all(np.isfinite(late)) and late.mean() <= B


def test_printed_paper_norm_accepts_a_growing_mean():
    """The printed joint-chain norm is false too: one power level (paper = aggregated there), growth 1.042."""
    P_pi = np.array([[0.4498, 0.5502], [0.9804, 0.0196]])
    theta = np.array([[0.994], [0.104]])
    P, pi, u = P_pi[None], np.ones((2, 1)), np.ones((2, 1))
    printed = kappa(P, theta, pi, u, "paper")
    # the printed norm by hand: max_s' u[s'] sum_s P_pi[s][s'] theta[s]
    assert printed == pytest.approx(max(P_pi[0, j] * 0.994 + P_pi[1, j] * 0.104 for j in range(2)), abs=1e-12)
    assert printed <= xi(0.05, PAPER)
    growth = float(np.max(np.abs(np.linalg.eigvals(held_plant_matrix(P_pi, theta[:, 0], PAPER, 0.05)))))
    assert growth > 1.04
    assert not Certificate(PAPER, "next_state").assess(P, theta, pi, u, 0.05).certified
