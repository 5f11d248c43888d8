"""One categorical sampler (:func:`sddc_gym.kernels.inverse_cdf`): it agrees with ``searchsorted(side="right")``
and with the scalar loop it replaced, ties and boundaries included, so the routed callers draw as before."""

from __future__ import annotations

import numpy as np

from sddc_gym.forklift import FiniteMDP
from sddc_gym.sampling import inverse_cdf, inverse_cdf_one


def _loop(cdf: np.ndarray, u: float) -> int:
    # the scalar env's former sampler
    k = 0
    while k < cdf.size - 1 and u >= cdf[k]:
        k += 1
    return k


def test_inverse_cdf_matches_searchsorted_and_the_loop_at_ties_and_boundaries():
    probs = np.array([0.0, 0.25, 0.0, 0.5, 0.25, 0.0])  # zero-mass entries make equal CDF values
    cdf = np.cumsum(probs)
    u = np.concatenate(
        [[0.0, 0.25, 0.75, 1.0 - 1e-16, np.nextafter(0.25, 0.0), np.nextafter(0.75, 1.0)], np.random.default_rng(0).random(500)]
    )
    got = inverse_cdf(cdf, u)
    ref = np.minimum(np.searchsorted(cdf, u, side="right"), cdf.size - 1)
    assert np.array_equal(got, ref)
    assert np.array_equal(got, [_loop(cdf, float(x)) for x in u])
    assert np.array_equal(got, [inverse_cdf_one(cdf.tolist(), float(x)) for x in u])
    assert probs[got].min() > 0.0  # a zero-mass entry is never drawn
    assert list(got[:4]) == [1, 3, 4, 4]  # u on a CDF value goes to the next index with mass


def test_forklift_sample_next_keeps_its_draws():
    rng = np.random.default_rng(1)
    P = rng.dirichlet(np.ones(4), size=(3, 4))
    P[:, :, 1] = 0.0
    P /= P.sum(axis=2, keepdims=True)
    mdp = FiniteMDP(P, rng.random((4, 3)), np.full(4, 0.25))
    states, actions = rng.integers(0, 4, size=(7, 5)), rng.integers(0, 3, size=(7, 5))
    got = mdp.sample_next(states, actions, np.random.default_rng(2))
    u = np.random.default_rng(2).random(states.shape)
    cdf = np.cumsum(P[actions, states], axis=-1)
    ref = np.minimum((u[..., None] >= cdf).sum(axis=-1), 3)  # the former inline inverse CDF
    assert got.shape == states.shape and np.array_equal(got, ref)
    assert not np.any(got == 1)
