"""The package's one categorical sampler: inverse CDF on given uniforms (pure numpy, no compiled code).

Every stochastic choice of the forklift side draws through :func:`inverse_cdf`: the scalar and vector envs,
:meth:`sddc_gym.forklift.FiniteMDP.sample_next`, :class:`sddc_gym.policies.StationaryPolicy`, the simulation
and the baselines' evaluation (the last two through :func:`sample_categorical`). It lives apart from
:mod:`sddc_gym.kernels` (which re-exports it) so that the light modules need not import numba and Pinocchio.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np

__all__ = ["inverse_cdf", "inverse_cdf_one", "sample_categorical"]


def inverse_cdf(cdf: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """Categorical draws by inverse CDF: per row, the first index whose cumulative probability exceeds the uniform.

    Rounding can leave a CDF's last entry just below 1; such a draw is clipped to the last index.

    :param cdf: cumulative probabilities, ``(B, K)`` (one distribution per row) or ``(K,)`` (shared).
    :param uniforms: ``U[0, 1)`` draws, ``(B,)``.
    :return: indices in ``0..K-1``, int64 ``(B,)``.
    """
    return np.minimum((uniforms[:, None] >= cdf).sum(axis=1), cdf.shape[-1] - 1)


def inverse_cdf_one(cdf: Sequence[float], uniform: float) -> int:
    """:func:`inverse_cdf` for one draw, on a Python list (the scalar env's per-step path, ~20x faster than
    building arrays): ``bisect_right`` counts the entries ``<= uniform``, the same rule, the same clipping.

    :param cdf: one distribution's cumulative probabilities, non-decreasing.
    :param uniform: a ``U[0, 1)`` draw.
    :return: an index in ``0..len(cdf)-1``.
    """
    return min(bisect.bisect_right(cdf, uniform), len(cdf) - 1)


def sample_categorical(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per row of ``probs`` (``(B, K)``), using ``B`` uniforms of ``rng``.

    :param probs: one distribution per row.
    :param rng: the generator.
    """
    return inverse_cdf(np.cumsum(probs, axis=1), np.asarray(rng.random(probs.shape[0])))
