"""Policies that see more than the forklift state (baselines/scoring/contexts.py, docs/baselines.md).

The checks run on the *held plant* of tests/test_certificate_soundness.py lifted to the context a
delivery-flag policy sees: the state is ``(s_k, d_{k-1})`` (forklift state, fate of the last
packet), and with ``a = exp(L1 T)``, ``c = L2 (a - 1) / L1`` the error before the next sample is
``W_{k+1} = (a 1{packet k lost} + c gamma1) W_k + eps c0``. Its mean recursion is exact and
linear, built here entry by entry, independently of :mod:`sddc_gym.certificate` and of the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.config.envs import make_instance
from baselines.scoring.contexts import DeliveryFlagScorable, context_verdict, worst_context_tables
from baselines.scoring.evaluation import score
from sddc_gym.certificate import SafetyConstants, ultimate_bound
from sddc_gym.codesign import paper_instance

#: The counterexample: go[d][s] = Pr(go), high[d][s] = Pr(high power); d = 0 after a lost packet.
#: After a loss: head for the shadow from the good state, stay there at low power.
#: After a delivery: go from the good state now and then, leave the shadow at high power.
GO = np.array([[1.0, 0.1], [0.2, 1.0]])
HIGH = np.array([[1.0, 0.0], [1.0, 1.0]])


def flag_tables(go: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pi[d][s][a]``, ``u[d][s][l]`` with actions (stay, go) and levels (low, high)."""
    return np.stack([1.0 - go, go], axis=-1), np.stack([1.0 - high, high], axis=-1)


def lifted_held_plant(P, theta, pi, u, c: SafetyConstants, T: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, G)`` over the states ``(s, d)`` (index ``2 s + d``), by loops.

    ``Q`` is the transition matrix of ``(s_k, d_{k-1})``; ``G[j][i]`` the weight of ``E[W_k 1{i}]`` in
    ``E[W_{k+1} 1{j}]`` (no offset).
    """
    n, m, levels = theta.shape[0], P.shape[0], theta.shape[1]
    a = np.exp(c.L1 * T)
    lin = c.L2 * (a - 1.0) / c.L1
    Q = np.zeros((2 * n, 2 * n))
    G = np.zeros((2 * n, 2 * n))
    for s in range(n):
        for d in range(2):
            lost = sum(u[d, s, lv] * theta[s, lv] for lv in range(levels))
            for s2 in range(n):
                move = sum(pi[d, s, act] * P[act, s, s2] for act in range(m))
                for d2, pr, gain in ((0, lost, a + lin * c.gamma1), (1, 1.0 - lost, lin * c.gamma1)):
                    Q[2 * s + d, 2 * s2 + d2] += move * pr
                    G[2 * s2 + d2, 2 * s + d] += move * pr * gain
    return Q, G


def stationary(Q: np.ndarray) -> np.ndarray:
    """The stationary law of ``Q`` (one linear solve with the normalisation row)."""
    k = Q.shape[0]
    A = np.vstack([Q.T - np.eye(k), np.ones(k)])
    return np.linalg.lstsq(A, np.r_[np.zeros(k), 1.0], rcond=None)[0]


def growth(G: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(G))))


def next_state_kappa_by_hand(P, theta, pi, u) -> float:
    """``max_s sum_a pi[s][a] sum_s' P[a][s][s'] sum_l u[s'][l] theta[s'][l]`` for a stationary pair."""
    n, m, levels = theta.shape[0], P.shape[0], theta.shape[1]
    te = [sum(u[s, lv] * theta[s, lv] for lv in range(levels)) for s in range(n)]
    return max(sum(pi[s, act] * P[act, s, s2] * te[s2] for act in range(m) for s2 in range(n)) for s in range(n))


def test_counterexample_marginals_would_certify_a_growing_mean():
    """The unsound rule, reproduced: the stationary marginals pass the emulation threshold, the held plant's mean grows."""
    inst = paper_instance(profile="proven-emulation")  # Theorem 1's held plant: its constants and T = 0.005
    pi, u = flag_tables(GO, HIGH)
    Q, G = lifted_held_plant(inst.P, inst.theta, pi, u, inst.safety, inst.T)
    mu = stationary(Q).reshape(2, 2)  # mu[s][d]
    pi_m = np.einsum("sd,dsa->sa", mu, pi) / mu.sum(axis=1)[:, None]
    u_m = np.einsum("sd,dsl->sl", mu, u) / mu.sum(axis=1)[:, None]
    k_marg = next_state_kappa_by_hand(inst.P, inst.theta, pi_m, u_m)
    assert k_marg <= inst.threshold - 0.05  # certified by the marginal rule, with room to spare ...
    B = ultimate_bound(k_marg, inst.T, inst.safety)
    assert 0 < B <= inst.bound_level
    assert growth(G) > 1.1  # ... yet the worst-case plant's mean error grows by more than 10 % per step


def test_counterexample_growth_by_monte_carlo():
    """Sampled paths of the lifted held plant grow at the exact recursion's rate (no offset, W = 1 at the start).

    Started from the recursion's Perron vector, the exact mean after ``k`` steps is ``growth^k``.
    """
    inst = paper_instance(profile="proven-emulation")
    pi, u = flag_tables(GO, HIGH)
    c, T = inst.safety, inst.T
    a = np.exp(c.L1 * T)
    lin = c.L2 * (a - 1.0) / c.L1
    _, G = lifted_held_plant(inst.P, inst.theta, pi, u, c, T)
    vals, vecs = np.linalg.eig(G)
    top = int(np.argmax(np.abs(vals)))
    start = np.abs(vecs[:, top].real)
    rng = np.random.default_rng(3)
    n_paths, steps = 400_000, 15
    idx = rng.choice(4, n_paths, p=start / start.sum())
    s, d = idx // 2, idx % 2
    w = np.ones(n_paths)
    for _ in range(steps):
        high = rng.random(n_paths) < u[d, s, 1]
        lost = rng.random(n_paths) < np.where(high, inst.theta[s, 1], inst.theta[s, 0])
        go = rng.random(n_paths) < pi[d, s, 1]
        w = a * w * lost + lin * c.gamma1 * w
        s = np.where(go, 1 - s, s)  # the paper instance: go swaps the state, stay keeps it
        d = (~lost).astype(int)
    assert w.mean() == pytest.approx(growth(G) ** steps, rel=0.05)
    assert w.mean() ** (1.0 / steps) > 1.1  # sampled: the mean error grows by more than 10 % per step


def test_counterexample_is_not_certified_by_the_evaluation():
    """Scored on the env in obs mode full: the worst context is charged, not the marginal (at the emulation
    threshold 0.382, which both marginals pass; the lifted default's 0.184 refuses them anyway)."""
    inst = make_instance(profile="proven-emulation")
    pi, u = flag_tables(GO, HIGH)
    row = score(DeliveryFlagScorable("flag", pi, u), inst, None, "full", episodes=8, seed=0, batch=8)
    assert row.kappa_source == "contexts" and row.extra["contexts"] == 2
    assert not row.certified and row.ex_bound is None
    # by hand: from the good state after a loss the forklift goes to the shadow for sure, and the
    # shadow's worst power (low, after a loss) loses 0.9
    assert row.kappa == pytest.approx(inst.theta[1, 0], abs=1e-12)
    # what the old rule certified: both marginals of these very episodes are below the threshold
    assert max(row.extra["kappa_marginal"], row.extra["kappa_marginal_uniform"]) < inst.threshold


def random_flag_case(rng: np.random.Generator, n: int, m: int, levels: int):
    P = rng.dirichlet(np.full(n, 0.4), size=(m, n))
    theta = -np.sort(-rng.uniform(0.02, 0.95, size=(n, levels)), axis=1)
    pi = rng.dirichlet(np.full(m, 0.5), size=(2, n))
    u = rng.dirichlet(np.full(levels, 0.5), size=(2, n))
    return P, theta, pi, u


class _Inst:
    """The few instance attributes :func:`worst_context_tables` reads, for random ``P`` and ``theta``."""

    def __init__(self, P, theta, certificate):
        self.P, self.theta, self.certificate = P, theta, certificate
        self.n_actions, self.n_states, self.n_levels = P.shape[0], P.shape[1], theta.shape[1]


@pytest.mark.parametrize("seed", range(3))
def test_worst_context_certificate_bounds_the_lifted_held_plant(seed):
    """Whatever the worst-context rule certifies, the lifted held plant's mean decays and its limit is <= B."""
    rng = np.random.default_rng(40 + seed)
    cert = make_instance(profile="proven-emulation").certificate  # Theorem 1's bound, held to the lifted held plant
    c = cert.constants
    checked = 0
    for _ in range(300):
        n = int(rng.integers(2, 5))
        P, theta, pi, u = random_flag_case(rng, n, int(rng.integers(1, 4)), int(rng.integers(1, 4)))
        T = float(rng.uniform(0.001, 0.012))
        v = worst_context_tables(_Inst(P, theta, cert), pi, u)
        a = cert.assess(P, theta, v.forklift_policy, v.power_policy, T)
        # the worst-context kappa by hand: the largest outage per state, then the largest row per state
        tmax = [max(sum(u[d, s, lv] * theta[s, lv] for lv in range(theta.shape[1])) for d in range(2)) for s in range(n)]
        want = max(
            sum(pi[d, s, act] * P[act, s, s2] * tmax[s2] for act in range(P.shape[0]) for s2 in range(n))
            for d in range(2)
            for s in range(n)
        )
        assert a.kappa == pytest.approx(want, abs=1e-12)
        B = ultimate_bound(a.kappa, T, c)
        if not np.isfinite(B):
            continue
        Q, G = lifted_held_plant(P, theta, pi, u, c, T)
        assert growth(G) < 1.0
        eps = np.expm1(c.L1 * T) / c.L1
        mu = stationary(Q)
        z = np.linalg.solve(np.eye(2 * n) - G, eps * c.offset * mu)  # the limit of E[W_k 1{state}]
        assert c.gamma1 * z.sum() <= B * (1 + 1e-9)
        checked += 1
    assert checked > 20


def test_context_free_tables_certify_exactly_as_the_stationary_pair():
    """A flag policy that ignores the flag is the stationary pair: same kappa, verdict and B."""
    inst = make_instance()
    pi = np.array([[1.0, 0.0], [0.0, 1.0]])
    u = np.array([[0.0, 1.0], [0.3, 0.7]])
    v = worst_context_tables(inst, np.stack([pi, pi]), np.stack([u, u]))
    np.testing.assert_array_equal(v.forklift_policy, pi)
    np.testing.assert_array_equal(v.power_policy, u)
    assert inst.certificate.assess(inst.P, inst.theta, v.forklift_policy, v.power_policy, inst.T) == inst.certificate.assess(
        inst.P, inst.theta, pi, u, inst.T
    )


def test_not_certifiable_without_contexts_or_with_other_rows():
    inst = make_instance()
    pi, u = flag_tables(GO, HIGH)

    class Opaque:
        name = "opaque"

    v = context_verdict(Opaque(), inst)
    assert not v.certifiable and "finite set of contexts" in (v.reason or "")
    agg = paper_instance(T=0.005, norm="aggregated_factor", profile="proven-emulation")
    v = worst_context_tables(agg, pi, u)
    assert not v.certifiable and "aggregated_factor" in (v.reason or "")
    with pytest.raises(ValueError, match="forklift_by_context"):
        worst_context_tables(inst, pi[:, :1], u)


def test_full_mode_network_is_reported_not_certifiable():
    """An SB3 model in obs mode full: uncertified, with the reason, whatever its marginal kappa."""
    from baselines.config.envs import make_train_env
    from baselines.config.schema import load_config
    from baselines.learners.registry import build_learner
    from baselines.scoring.evaluation import SB3Scorable

    inst = make_instance(0.05, profile="paper")
    env = make_train_env(inst, 2, "full", seed=0)
    model = build_learner("ppo", env, load_config("ppo"), inst, "full", seed=0)
    row = score(SB3Scorable("ppo/0", model, inst.n_states, "full"), inst, None, "full", episodes=4, seed=0, batch=4).to_dict()
    env.close()
    assert row["certified"] is False and row["certifiable"] is False and row["kappa_source"] == "marginal"
    assert "obs mode full" in row["cert_reason"] and row["ex_bound"] is None


def test_table_marks_not_certifiable_rows_with_one_reason_line():
    from rich.console import Console

    from baselines.scoring.report import print_table

    base = dict(
        cost_mean=1.0, cost_ci95=0.1, exact_cost=None, regret=None, regret_pct=None, kappa=0.3, violation_rate=0.0, diverged_rate=0.0
    )
    nc = dict(base, kappa_source="marginal", certified=False, certifiable=False, cert_reason="obs mode full: no contexts")
    rows = [
        dict(nc, name="ppo/0"),
        dict(nc, name="ppo/1"),
        dict(base, name="flag", kappa_source="contexts", certified=True, certifiable=True),
    ]
    console = Console(record=True, width=200)
    print_table(
        dict(T=0.005, threshold=0.38, xi=0.5, oracle_cost=None, episodes=8, profile="proven", norm="next_state", policies=rows), console
    )
    text = console.export_text()
    assert text.count("n/c") >= 3 and "0.3000^" in text and "0.3000*" in text
    assert [line for line in text.splitlines() if line.startswith("n/c (")] == ["n/c (ppo/0, ppo/1): obs mode full: no contexts"]
