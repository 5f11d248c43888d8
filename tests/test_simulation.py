import numpy as np
import pytest
from conftest import binomial_halfwidth

from sddc_gym.arm import LoopConfig
from sddc_gym.channel import paper_channel
from sddc_gym.forklift import paper_two_state, stay_policy
from sddc_gym.kernels import inverse_cdf, sample_categorical
from sddc_gym.simulation import INTEGRATORS, simulate_paths, simulate_statistics

HIGH = np.array([[0.0, 1.0], [0.0, 1.0]])


def test_backends_agree_path_by_path():
    """Same seed, same draws: the compiled kernel and the numpy closed forms give the same paths."""
    args = (paper_two_state(), paper_channel(), stay_policy(0.6, 0.4), HIGH)
    a = simulate_paths(*args, n_paths=50, seconds=2.0, backend="compiled", seed=3)
    b = simulate_paths(*args, n_paths=50, seconds=2.0, backend="numpy", seed=3)
    np.testing.assert_array_equal(a.delivered, b.delivered)
    np.testing.assert_allclose(a.error, b.error, atol=1e-9, rtol=0)


def test_sampled_chain_and_channel_statistics():
    pi = stay_policy(0.6, 0.4)
    u = np.array([[0.3, 0.7], [0.5, 0.5]])
    paths = simulate_paths(paper_two_state(), paper_channel(), pi, u, n_paths=400, seconds=8.0, seed=1)
    s, lvl, dl = paths.forklift_state, paths.power_level, paths.delivered
    # Both rows of P_pi are (0.6, 0.4): after one step the state is s1 w.p. 0.6 regardless of s_0.
    n = s[:, 1:].size
    assert abs(np.mean(s[:, 1:] == 0) - 0.6) < binomial_halfwidth(0.6, n)
    theta = paper_channel().outage
    for state in range(2):
        mask = s == state
        p_high = u[state, 1]
        assert abs(lvl[mask].mean() - p_high) < binomial_halfwidth(p_high, int(mask.sum()))
        for level in range(2):
            m = mask & (lvl == level)
            p = 1.0 - theta[state, level]
            assert abs(dl[m].mean() - p) < binomial_halfwidth(p, int(m.sum()))


def test_simulation_is_deterministic_under_seed():
    args = (paper_two_state(), paper_channel(), stay_policy(0.6, 0.4), HIGH)
    a = simulate_paths(*args, n_paths=20, seconds=1.0, seed=9)
    b = simulate_paths(*args, n_paths=20, seconds=1.0, seed=9)
    np.testing.assert_array_equal(a.error, b.error)


@pytest.mark.parametrize("kwargs, field", [(dict(n_paths=0), "n_paths"), (dict(seconds=-1.0), "seconds"), (dict(backend="gpu"), "backend")])
def test_simulation_rejects_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        simulate_paths(paper_two_state(), paper_channel(), stay_policy(0.6, 0.4), HIGH, **kwargs)


def test_diverging_paths_are_reported_as_infinite_norm():
    low = np.array([[1.0, 0.0], [1.0, 0.0]])
    paths = simulate_paths(
        paper_two_state(), paper_channel(), stay_policy(0.0, 1.0), low, n_paths=100, seconds=8.0, loop=LoopConfig(T=0.1), seed=0
    )
    final = paths.error_norm[:, -1]
    assert np.all((final > 0) | np.isinf(final))
    assert np.mean(final > 0.5) > 0.5  # parked in the shadow on low power at T = 0.1: most paths leave the safe set


def test_backends_agree_path_by_path_with_a_disturbance():
    """The numpy oracle reads the env's disturbance draws, so the paths still agree with M_w > 0."""
    args = (paper_two_state(), paper_channel(), stay_policy(0.6, 0.4), HIGH)
    loop = LoopConfig(T=0.02, disturbance=5.0)
    a = simulate_paths(*args, n_paths=30, seconds=1.0, loop=loop, backend="compiled", seed=4)
    b = simulate_paths(*args, n_paths=30, seconds=1.0, loop=loop, backend="numpy", seed=4)
    np.testing.assert_allclose(a.error, b.error, atol=1e-9, rtol=0)
    quiet = simulate_paths(*args, n_paths=30, seconds=1.0, loop=LoopConfig(T=0.02), backend="compiled", seed=4)
    assert np.abs(a.error - quiet.error).max() > 1e-4  # the disturbance does act


def test_one_backend_vocabulary_without_aliases():
    assert INTEGRATORS == ("compiled", "numpy")
    for alias in ("env", "auto"):
        with pytest.raises(ValueError, match="backend"):
            simulate_paths(paper_two_state(), paper_channel(), stay_policy(0.6, 0.4), HIGH, n_paths=2, seconds=0.1, backend=alias)


def test_statistics_summarise_the_same_paths():
    """simulate_statistics keeps per-path summaries of exactly simulate_paths' paths (same seed)."""
    args = (paper_two_state(), paper_channel(), stay_policy(0.6, 0.4), np.array([[0.3, 0.7], [0.5, 0.5]]))
    paths = simulate_paths(*args, n_paths=25, seconds=2.0, seed=7)
    stats = simulate_statistics(*args, n_paths=25, seconds=2.0, late_seconds=0.5, seed=7)
    norm = paths.error_norm
    np.testing.assert_allclose(stats.peak, norm.max(axis=1), rtol=0, atol=0)
    late = paths.time > paths.time[-1] - 0.5 + 1e-12  # the samples of the last 0.5 s, (t_end - 0.5, t_end]
    np.testing.assert_allclose(stats.late_mean, norm[:, late].mean(axis=1), rtol=1e-12)
    np.testing.assert_allclose(stats.delivery_rate, paths.delivered.mean(axis=1), rtol=1e-12)


def test_inverse_cdf_matches_searchsorted_and_its_edges():
    """Against numpy's searchsorted (an independent inverse CDF), at the CDF's steps and past a short last entry."""
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.ones(5), size=200)
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(200)
    want = np.array([min(np.searchsorted(c, x, side="right"), 4) for c, x in zip(cdf, u)])
    np.testing.assert_array_equal(inverse_cdf(cdf, u), want)
    shared = np.array([0.2, 0.5, 0.99])  # a last entry below 1 (round-off): the draw clips to the last index
    np.testing.assert_array_equal(inverse_cdf(shared, np.array([0.0, 0.2, 0.49, 0.5, 0.995])), [0, 1, 1, 2, 2])


def test_sample_categorical_frequencies():
    probs = np.tile([0.1, 0.0, 0.6, 0.3], (20000, 1))
    draws = sample_categorical(probs, np.random.default_rng(3))
    n = draws.size
    for k, p in enumerate(probs[0]):
        assert abs(np.mean(draws == k) - p) <= binomial_halfwidth(p, n)  # exactly 0 for the empty category
