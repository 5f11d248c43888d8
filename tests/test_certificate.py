import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sddc_gym.certificate import (
    SafetyConstants,
    certificate_rows,
    joint_chain_matrix,
    kappa,
    largest_certified_interval,
    mati,
    paper_certificate_matrix,
    xi,
)
from sddc_gym.channel import paper_channel
from sddc_gym.forklift import paper_two_state, stay_policy

HIGH = np.array([[0.0, 1.0], [0.0, 1.0]])


def test_paper_monte_carlo_policy_kappa_both_modes():
    """docs/model.md: Pr(stay|s1)=0.6, Pr(stay|s2)=0.4, pH everywhere -> 0.3 aggregated, 1.08 paper."""
    mdp, ch = paper_two_state(), paper_channel()
    pi = stay_policy(0.6, 0.4)
    assert kappa(mdp.transitions, ch.outage, pi, HIGH, "aggregated") == pytest.approx(0.3, abs=1e-12)
    assert kappa(mdp.transitions, ch.outage, pi, HIGH, "paper") == pytest.approx(1.08, abs=1e-12)


def test_defaults_certify_the_paper_monte_carlo_interval():
    """docs/model.md, section 4: the defaults are chosen so that T = 0.05 lies below that policy's MATI."""
    mdp, ch = paper_two_state(), paper_channel()
    T_max = largest_certified_interval(mdp.transitions, ch.outage, stay_policy(0.6, 0.4), HIGH)
    # By hand: (1/5) ln(10 / (5 + 5 * 0.3)).
    assert T_max == pytest.approx(np.log(10 / 6.5) / 5, rel=1e-12)
    assert T_max > 0.05
    assert xi(0.05) >= 0.3


def joint_chain_by_loops(P, pi, u):
    """Pm[(s',l')][(s,l)] = sum_a Pr{s'|a,s} Pr{a|s} Pr{l'|s'} from Theorem 3.1, element by element."""
    n_actions, n, _ = P.shape
    n_levels = u.shape[1]
    Pm = np.zeros((n * n_levels, n * n_levels))
    for s2, l2, s, l in itertools.product(range(n), range(n_levels), range(n), range(n_levels)):
        Pm[s2 * n_levels + l2, s * n_levels + l] = sum(P[a, s, s2] * pi[s, a] for a in range(n_actions)) * u[s2, l2]
    return Pm


def random_case(rng, n=3, m=2, n_levels=3):
    P = rng.dirichlet(np.ones(n), size=(m, n))
    pi = rng.dirichlet(np.ones(m), size=n)
    u = rng.dirichlet(np.ones(n_levels), size=n)
    theta = np.sort(rng.uniform(0.05, 0.95, size=(n, n_levels)), axis=1)[:, ::-1]
    return P, pi, u, theta


@pytest.mark.parametrize("seed", range(5))
def test_paper_mode_is_the_inf_norm_of_the_printed_matrix(seed):
    P, pi, u, theta = random_case(np.random.default_rng(seed))
    Pm = joint_chain_by_loops(P, pi, u)
    np.testing.assert_allclose(joint_chain_matrix(P, pi, u), Pm, atol=1e-15)
    np.testing.assert_allclose(Pm.sum(axis=0), 1.0)  # column-stochastic chain
    A = Pm @ np.diag(theta.reshape(-1))
    np.testing.assert_allclose(paper_certificate_matrix(P, theta, pi, u), A, atol=1e-15)
    assert kappa(P, theta, pi, u, "paper") == pytest.approx(np.linalg.norm(A, np.inf), abs=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_aggregated_mode_is_the_inf_norm_of_the_state_matrix(seed):
    P, pi, u, theta = random_case(np.random.default_rng(seed))
    P_pi = sum(pi[:, [a]] * P[a] for a in range(P.shape[0]))
    theta_eff = (u * theta).sum(axis=1)
    Mk = P_pi.T * theta_eff[None, :]  # Mk[s'][s] = P_pi[s][s'] theta_eff[s]
    assert kappa(P, theta, pi, u, "aggregated") == pytest.approx(np.linalg.norm(Mk, np.inf), abs=1e-14)
    assert certificate_rows(P, theta, pi, u, "aggregated").shape == (3,)
    assert certificate_rows(P, theta, pi, u, "paper").shape == (3, 3)


def test_more_power_never_hurts_in_aggregated_mode():
    mdp, ch = paper_two_state(), paper_channel()
    pi = stay_policy(0.3, 0.7)
    low = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert kappa(mdp.transitions, ch.outage, pi, HIGH) < kappa(mdp.transitions, ch.outage, pi, low)


constants_st = st.builds(
    SafetyConstants,
    L1=st.floats(0.1, 50),
    L2=st.floats(0.1, 50),
    gamma1=st.floats(0.1, 10),
    w_bar=st.floats(0.1, 10),
)


@settings(max_examples=200, deadline=None)
@given(c=constants_st, k=st.floats(1e-6, 1 - 1e-6))
def test_mati_inverts_xi(c, k):
    T = mati(k, c)
    assert T > 0
    # xi maps (0, T_max] onto (0, 1): an absolute error of 1e-9 on that scale is round-off.
    assert xi(T, c) == pytest.approx(k, rel=1e-9, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(c=constants_st, T=st.floats(1e-4, 0.5))
def test_xi_inverts_mati(c, T):
    x = xi(T, c)
    if 0 < x < 1:
        assert mati(x, c) == pytest.approx(T, rel=1e-8)


def test_xi_is_decreasing_and_starts_at_one():
    T = np.linspace(1e-6, 0.5, 200)
    values = xi(T)
    assert values[0] == pytest.approx(1.0, abs=1e-5)
    assert np.all(np.diff(values) < 0)


def test_mati_is_zero_without_contraction():
    assert mati(1.0) == 0.0
    assert mati(1.5) == 0.0
    assert mati(0.0) == pytest.approx(np.log(10 / 5) / 5)  # no outage: Nesic-Teel style bound


@pytest.mark.parametrize("field", ["L1", "L2", "gamma1", "w_bar"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "x"])
def test_constants_reject_nonpositive(field, bad):
    with pytest.raises(ValueError, match=field):
        SafetyConstants(**{field: bad})


@pytest.mark.parametrize("T", [0.0, -0.1, float("inf")])
def test_xi_rejects_nonpositive_T(T):
    with pytest.raises(ValueError, match="T"):
        xi(T)


def test_kappa_rejects_unknown_norm():
    mdp, ch = paper_two_state(), paper_channel()
    with pytest.raises(ValueError, match="norm"):
        kappa(mdp.transitions, ch.outage, stay_policy(0.5, 0.5), HIGH, "frobenius")


def test_mati_rejects_negative_kappa():
    with pytest.raises(ValueError, match="kappa"):
        mati(-0.1)
