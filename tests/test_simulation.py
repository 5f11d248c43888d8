import numpy as np
import pytest
from conftest import binomial_halfwidth

from sddc_gym.arm import LoopConfig
from sddc_gym.channel import paper_channel
from sddc_gym.forklift import paper_two_state, stay_policy
from sddc_gym.simulation import simulate_paths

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
