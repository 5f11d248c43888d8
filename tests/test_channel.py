import numpy as np
import pytest
from conftest import binomial_halfwidth

from sddc_gym.channel import SDDCChannel, paper_channel, rayleigh_outage


def test_paper_table():
    ch = paper_channel()
    assert ch.outage.tolist() == [[0.4, 0.1], [0.9, 0.4]]
    assert ch.power_cost.tolist() == [0.5, 2.0]
    assert (ch.n_states, ch.n_levels) == (2, 2)


def test_sampled_delivery_rates_match_one_minus_theta(rng):
    ch = paper_channel()
    n = 200_000
    for s in range(2):
        for level in range(2):
            delivered = ch.sample_deliveries(np.full(n, s), np.full(n, level), rng)
            p = 1.0 - ch.outage[s, level]
            assert abs(delivered.mean() - p) < binomial_halfwidth(p, n)


def test_sampling_is_vectorised_over_mixed_pairs(rng):
    ch = paper_channel()
    states = rng.integers(0, 2, size=(400, 500))
    levels = rng.integers(0, 2, size=(400, 500))
    delivered = ch.sample_deliveries(states, levels, rng)
    assert delivered.shape == states.shape and delivered.dtype == bool
    for s in range(2):
        for level in range(2):
            mask = (states == s) & (levels == level)
            p = 1.0 - ch.outage[s, level]
            assert abs(delivered[mask].mean() - p) < binomial_halfwidth(p, int(mask.sum()))


def test_sampling_is_deterministic_under_seed():
    ch = paper_channel()
    s = np.array([0, 1, 1, 0] * 50)
    a = ch.sample_deliveries(s, s, np.random.default_rng(7))
    b = ch.sample_deliveries(s, s, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_effective_outage():
    ch = paper_channel()
    u = np.array([[0.25, 0.75], [1.0, 0.0]])
    np.testing.assert_allclose(ch.effective_outage(u), [0.25 * 0.4 + 0.75 * 0.1, 0.9])


@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.0])
def test_rayleigh_closed_form_matches_monte_carlo(rng, sigma):
    shadow = np.array([1.0, 0.6, 0.3])
    power = np.array([0.5, 1.0, 4.0])
    n0, gamma0 = 0.8, 1.5
    theta = rayleigh_outage(shadow, power, noise_power=n0, snr_threshold=gamma0, sigma=sigma)
    n = 200_000
    h = rng.rayleigh(scale=sigma, size=n)  # small-scale amplitude, independent of the closed form
    for i, psi in enumerate(shadow):
        for j, p in enumerate(power):
            snr = p * (psi * h) ** 2 / n0
            mc = np.mean(snr < gamma0)
            assert abs(mc - theta[i, j]) < binomial_halfwidth(theta[i, j], n) + 1e-12


def test_rayleigh_outage_grows_with_shadow_depth_and_falls_with_power():
    theta = rayleigh_outage([1.0, 0.5, 0.2], [1.0, 2.0, 8.0])
    assert np.all(np.diff(theta, axis=0) > 0)  # deeper shadow (smaller psi): more outage
    assert np.all(np.diff(theta, axis=1) < 0)  # more power: less outage


def test_from_rayleigh_builds_a_valid_channel():
    ch = SDDCChannel.from_rayleigh([1.0, 0.4], [1.0, 4.0], [0.5, 2.0], snr_threshold=0.5)
    assert ch.outage.shape == (2, 2)
    assert np.all((ch.outage > 0) & (ch.outage < 1))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(outage=[[0.4, 0.1], [1.0, 0.4]], power_cost=[0.5, 2.0]), "outage"),
        (dict(outage=[[0.4, 0.1], [0.0, 0.0]], power_cost=[0.5, 2.0]), "outage"),
        (dict(outage=[[0.1, 0.4], [0.9, 0.4]], power_cost=[0.5, 2.0]), "non-increasing"),
        (dict(outage=[0.4, 0.1], power_cost=[0.5, 2.0]), "outage"),
        (dict(outage=[[0.4, 0.1], [0.9, 0.4]], power_cost=[0.5]), "power_cost"),
        (dict(outage=[[0.4, 0.1], [0.9, 0.4]], power_cost=[-0.5, 2.0]), "power_cost"),
        (dict(outage=[[0.4, np.nan], [0.9, 0.4]], power_cost=[0.5, 2.0]), "outage"),
        (dict(outage=[[0.4, 0.1], [0.9, 0.4]], power_cost=[0.5, 2.0], power_levels=[1.0, 1.0]), "power_levels"),
        (dict(outage="abc", power_cost=[0.5, 2.0]), "outage"),
    ],
)
def test_channel_rejects_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SDDCChannel(**kwargs)


@pytest.mark.parametrize(
    "args, field",
    [
        (dict(shadow=[1.2], power_levels=[1.0]), "shadow"),
        (dict(shadow=[0.0], power_levels=[1.0]), "shadow"),
        (dict(shadow=[0.5], power_levels=[0.0]), "power_levels"),
        (dict(shadow=[0.5], power_levels=[2.0, 1.0]), "power_levels"),
        (dict(shadow=[0.5], power_levels=[1.0], noise_power=0.0), "noise_power"),
        (dict(shadow=[0.5], power_levels=[1.0], snr_threshold=-1.0), "snr_threshold"),
        (dict(shadow=[0.5], power_levels=[1.0], sigma=0.0), "sigma"),
    ],
)
def test_rayleigh_rejects_bad_input(args, field):
    with pytest.raises(ValueError, match=field):
        rayleigh_outage(**args)
