import numpy as np
import pytest
from conftest import binomial_halfwidth

from sddc_gym.channel import paper_channel
from sddc_gym.forklift import (
    FiniteMDP,
    discounted_cost,
    occupation_measure,
    paper_two_state,
    policy_transition_matrix,
    stationary_distribution,
    stay_policy,
)


def test_paper_instance_moves():
    mdp = paper_two_state()
    stay, go = mdp.transitions
    np.testing.assert_array_equal(stay, np.eye(2))
    np.testing.assert_array_equal(go, [[0, 1], [1, 0]])
    assert mdp.cost.tolist() == [[1.5, 0.5], [1.0, 1.0]]
    assert mdp.initial.tolist() == [0.5, 0.5]


def test_slip_mixes_the_moves():
    mdp = paper_two_state(slip=0.1)
    np.testing.assert_allclose(mdp.transitions[0], [[0.9, 0.1], [0.1, 0.9]])
    np.testing.assert_allclose(mdp.transitions[1], [[0.1, 0.9], [0.9, 0.1]])


def test_policy_transition_matrix_by_hand():
    mdp = paper_two_state()
    P_pi = policy_transition_matrix(mdp.transitions, stay_policy(0.6, 0.4))
    # s1 stays w.p. 0.6; s2 stays w.p. 0.4, i.e. moves to s1 w.p. 0.6.
    np.testing.assert_allclose(P_pi, [[0.6, 0.4], [0.6, 0.4]])


def test_occupation_measure_is_the_discounted_state_distribution():
    mdp = paper_two_state(slip=0.05)
    pi = stay_policy(0.3, 0.8)
    alpha = 0.8
    d = occupation_measure(mdp, pi, alpha)
    P_pi = policy_transition_matrix(mdp.transitions, pi)
    # Independent computation: truncated power series (1 - alpha) sum_k alpha^k D0 P^k.
    dist, series = mdp.initial.copy(), np.zeros(2)
    for k in range(400):
        series += (1 - alpha) * alpha**k * dist
        dist = dist @ P_pi
    np.testing.assert_allclose(d, series, atol=1e-12)
    assert d.sum() == pytest.approx(1.0)


def test_sample_next_frequencies(rng):
    mdp = FiniteMDP(
        transitions=[[[0.2, 0.3, 0.5], [1, 0, 0], [0.1, 0.1, 0.8]], [[0, 0, 1], [0.5, 0.5, 0], [1 / 3, 1 / 3, 1 / 3]]],
        cost=np.ones((3, 2)),
        initial=[1, 0, 0],
    )
    n = 100_000
    for a in range(2):
        for s in range(3):
            nxt = mdp.sample_next(np.full(n, s), np.full(n, a), rng)
            for s2 in range(3):
                p = mdp.transitions[a, s, s2]
                assert abs(np.mean(nxt == s2) - p) < binomial_halfwidth(p, n) + 1e-12


def monte_carlo_cost(mdp, channel, pi, u, alpha, weight, n_paths, horizon, rng):
    """Direct simulation of (1 - alpha) sum_k alpha^k [c(s_k, a_k) + lambda c_p(l_k)]."""
    s = rng.choice(mdp.n_states, size=n_paths, p=mdp.initial)
    total = np.zeros(n_paths)
    for k in range(horizon):
        a = (rng.random(n_paths)[:, None] > np.cumsum(pi[s], axis=1)).sum(axis=1)
        level = (rng.random(n_paths)[:, None] > np.cumsum(u[s], axis=1)).sum(axis=1)
        total += (1 - alpha) * alpha**k * (mdp.cost[s, a] + weight * channel.power_cost[level])
        cdf = np.cumsum(mdp.transitions[a, s], axis=1)
        s = (rng.random(n_paths)[:, None] > cdf).sum(axis=1)
    return total.mean(), total.std(ddof=1) / np.sqrt(n_paths)


@pytest.mark.parametrize("pi_stay, u_high", [((0.6, 0.4), (1.0, 1.0)), ((0.1, 0.9), (0.3, 0.7)), ((1.0, 0.0), (0.0, 0.5))])
def test_discounted_cost_matches_monte_carlo(rng, pi_stay, u_high):
    mdp, ch = paper_two_state(), paper_channel()
    pi = stay_policy(*pi_stay)
    u = np.array([[1 - u_high[0], u_high[0]], [1 - u_high[1], u_high[1]]])
    exact = discounted_cost(mdp, ch, pi, u, alpha=0.8, weight=1.0)
    mean, se = monte_carlo_cost(mdp, ch, pi, u, 0.8, 1.0, n_paths=40_000, horizon=80, rng=rng)
    assert abs(mean - exact) < 1.96 * se * 2.0  # ~4 sigma: fails ~1e-4 of the time by chance


def test_discounted_cost_by_hand_for_a_frozen_forklift():
    mdp, ch = paper_two_state(), paper_channel()
    pi = stay_policy(1.0, 1.0)  # nobody moves: J = sum_s D0[s] (c[s, stay] + lambda u[s] c_p)
    u = np.array([[0.0, 1.0], [1.0, 0.0]])
    expected = 0.5 * (1.5 + 2.0) + 0.5 * (1.0 + 0.5)
    assert discounted_cost(mdp, ch, pi, u, alpha=0.8, weight=1.0) == pytest.approx(expected, abs=1e-12)


def test_stationary_distribution():
    P = np.array([[0.9, 0.1], [0.5, 0.5]])
    mu = stationary_distribution(P)
    np.testing.assert_allclose(mu, [5 / 6, 1 / 6], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(transitions=np.ones((2, 2, 2)), cost=np.ones((2, 2)), initial=[0.5, 0.5]), "transitions"),
        (dict(transitions=np.ones((2, 2, 3)) / 3, cost=np.ones((2, 2)), initial=[0.5, 0.5]), "transitions"),
        (dict(transitions=np.ones((2, 2)) / 2, cost=np.ones((2, 2)), initial=[0.5, 0.5]), "transitions"),
        (dict(transitions=[[[1.2, -0.2], [0, 1]]], cost=np.ones((2, 1)), initial=[0.5, 0.5]), "transitions"),
        (dict(transitions=np.ones((2, 2, 2)) / 2, cost=np.ones((2, 3)), initial=[0.5, 0.5]), "cost"),
        (dict(transitions=np.ones((2, 2, 2)) / 2, cost=-np.ones((2, 2)), initial=[0.5, 0.5]), "cost"),
        (dict(transitions=np.ones((2, 2, 2)) / 2, cost=np.ones((2, 2)), initial=[0.5, 0.6]), "initial"),
        (dict(transitions=np.ones((2, 2, 2)) / 2, cost=np.ones((2, 2)), initial=[1.0]), "initial"),
    ],
)
def test_mdp_rejects_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FiniteMDP(**kwargs)


def test_rows_within_tolerance_are_accepted_and_beyond_rejected():
    ok = np.array([[[0.5, 0.5 + 5e-10], [0, 1]]])
    FiniteMDP(transitions=ok, cost=np.ones((2, 1)), initial=[0.5, 0.5])
    bad = np.array([[[0.5, 0.5 + 5e-9], [0, 1]]])
    with pytest.raises(ValueError, match="sum to 1"):
        FiniteMDP(transitions=bad, cost=np.ones((2, 1)), initial=[0.5, 0.5])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(alpha=1.0), "alpha"),
        (dict(alpha=0.0), "alpha"),
        (dict(forklift_policy=[[0.5, 0.6], [1, 0]]), "forklift_policy"),
        (dict(power_policy=[[1.0], [1.0]]), "power_policy"),
    ],
)
def test_discounted_cost_rejects_bad_input(kwargs, field):
    args = dict(forklift_policy=stay_policy(0.5, 0.5), power_policy=[[0, 1], [0, 1]], alpha=0.8)
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        discounted_cost(paper_two_state(), paper_channel(), **args)


def test_slip_and_stay_policy_validation():
    with pytest.raises(ValueError, match="slip"):
        paper_two_state(slip=1.0)
    with pytest.raises(ValueError, match="stay_s2"):
        stay_policy(0.5, 1.5)
