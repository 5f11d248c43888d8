"""Witnesses (numpy): the largest sector ratio and Jacobian norm found at points of the region."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import check_positive, check_positive_int
from ...arm import ArmParameters
from ..estimate import closed_loop_field, theta_to_points
from .box import _check_params, proof_box
from .jacobian import jacobian_norm_numpy, jacobian_numpy


def sector_ratio(t: np.ndarray, x: np.ndarray, e: np.ndarray, params: ArmParameters = ArmParameters(), min_e: float = 1e-7) -> np.ndarray:
    """``|Delta(t, x, e)|_inf / |e|_inf`` from :func:`.estimate.closed_loop_field` (0 where ``|e| < min_e``).

    :param t: times, shape ``(...)``.
    :param x: tracking errors, shape ``(..., 4)``.
    :param e: network-induced errors, shape ``(..., 4)``.
    :param params: arm parameters.
    :param min_e: below this ``|e|_inf`` the ratio is rounding noise and is reported as 0.
    """
    f, _ = closed_loop_field(t, x, e, params)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-params.kp, -params.kd]])
    ex = np.max(np.abs(e), axis=-1)
    num = np.max(np.abs(f - x @ A.T), axis=-1)
    return np.where(ex > min_e, num / np.maximum(ex, min_e), 0.0)


def _region_points(theta: np.ndarray, params: ArmParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``theta = (t, t_h, x (4), x_h (4))`` -> ``(t, x, e)`` of the region (no shrinking)."""
    full = np.concatenate([theta, np.zeros(theta.shape[:-1] + (2,))], axis=-1)
    return theta_to_points(full, params)


def _local_search(
    f, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator, iters: int, n_cand: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Batched (1+lambda) random search maximising ``f`` in the box ``[lo, hi]``, one start per row."""
    width = hi - lo
    theta = theta.copy()
    val = f(theta)
    step = np.full((theta.shape[0], 1, 1), 0.05)
    idx = np.arange(theta.shape[0])
    for _ in range(iters):
        cand = np.clip(theta[:, None, :] + step * width * rng.normal(size=(theta.shape[0], n_cand, theta.shape[1])), lo, hi)
        cv = f(cand)
        best = np.argmax(cv, axis=1)
        bv = cv[idx, best]
        ok = bv > val
        theta[ok] = cand[idx, best][ok]
        val = np.where(ok, bv, val)
        step = np.clip(step * np.where(ok, 1.3, 0.7)[:, None, None], 1e-7, 0.5)
    return theta, val


def ratio_witness(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    n_samples: int = 100_000,
    n_starts: int = 128,
    iters: int = 300,
    seed: int = 0,
) -> tuple[float, dict[str, Any]]:
    """The largest sector ratio ``|Delta|/|e|`` found at a point of the region.

    Random points ``(t, t_h, x, x_h)`` (half at vertices of the safe set), a batched local search
    from the best ``n_starts``, then ``scipy.optimize.minimize`` (L-BFGS-B) from the best few.

    :param params: arm parameters.
    :param r_safe: safe-set radius ``> 0``.
    :param n_samples: random points, an integer ``>= 1``.
    :param n_starts: local-search starts, an integer in ``[1, n_samples]``.
    :param iters: local-search iterations, an integer ``>= 1``.
    :param seed: seed ``>= 0``.
    :return: ``(value, point)`` with ``point = {"t", "x", "e"}`` as lists.
    """
    import scipy.optimize

    params = _check_params(params)
    r_safe = check_positive(r_safe, "r_safe")
    n_samples = check_positive_int(n_samples, "n_samples")
    n_starts = check_positive_int(n_starts, "n_starts")
    if n_starts > n_samples:
        raise ValueError(f"n_starts: must be <= n_samples ({n_samples}), got {n_starts}")
    iters = check_positive_int(iters, "iters")
    rng = np.random.default_rng(seed)
    period = 1.0 / params.frequency
    lo = np.concatenate([[0.0, 0.0], -r_safe * np.ones(8)])
    hi = np.concatenate([[period, period], r_safe * np.ones(8)])

    def f(th: np.ndarray) -> np.ndarray:
        return sector_ratio(*_region_points(th, params), params)

    theta = rng.uniform(lo, hi, (n_samples, 10))
    half = n_samples // 2
    theta[:half, 2:] = r_safe * rng.choice([-1.0, 1.0], (half, 8))
    vals = f(theta)
    top = np.argsort(vals)[-n_starts:]
    theta, vals = _local_search(f, theta[top], lo, hi, rng, iters)
    order = np.argsort(vals)[::-1][:8]
    best_val, best_th = float(vals[order[0]]), theta[order[0]]
    for i in order:
        res = scipy.optimize.minimize(lambda th: -float(f(th[None])[0]), theta[i], method="L-BFGS-B", bounds=list(zip(lo, hi)))
        if -res.fun > best_val:
            best_val, best_th = float(-res.fun), res.x
    t, x, e = _region_points(best_th[None], params)
    value = float(sector_ratio(t, x, e, params)[0])
    point = {"t": float(t[0]), "x": x[0].tolist(), "e": e[0].tolist()}
    small_value, small_point = _small_error_witness(params, r_safe, rng, n_samples, n_starts, iters)
    if small_value > value:
        return small_value, small_point
    return value, point


def _small_error_witness(
    params: ArmParameters, r_safe: float, rng: np.random.Generator, n_samples: int, n_starts: int, iters: int, size: float = 1e-5
) -> tuple[float, dict[str, Any]]:
    """The ratio where it peaks: ``e -> 0`` along the sign pattern of the worst row of ``J`` at ``e = 0``.

    As ``e -> 0`` the ratio tends to ``||J||_inf`` at the plant's own state, and a held measurement
    equal to the plant's state (``t_h = t``) is always in the region. The search maximises that
    limit over ``(t, x)``, then evaluates the ratio at a real region point: ``x`` pulled ``2 size``
    inside the safe set and ``e = size * sign(worst row)``, so that ``x_h = x - e`` is safe too.
    """
    om = 2.0 * np.pi * params.frequency
    period = 1.0 / params.frequency
    lo = np.concatenate([[0.0], -r_safe * np.ones(4)])
    hi = np.concatenate([[period], r_safe * np.ones(4)])

    def plant(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        phase = om * th[..., 0]
        q = params.amplitude * np.sin(phase)[..., None] + th[..., 1:3]
        qd = params.amplitude * om * np.cos(phase)[..., None] + th[..., 3:5]
        return phase, q, qd

    def limit(th: np.ndarray) -> np.ndarray:
        phase, q, qd = plant(th)
        return np.abs(jacobian_numpy(q[..., 1], q, qd, phase, params)).sum(axis=-1).max(axis=-1)

    theta = rng.uniform(lo, hi, (n_samples, 5))
    half = n_samples // 2
    theta[:half, 1:] = r_safe * rng.choice([-1.0, 1.0], (half, 4))
    vals = limit(theta)
    top = np.argsort(vals)[-min(n_starts, n_samples) :]
    theta, vals = _local_search(limit, theta[top], lo, hi, rng, iters)
    best = theta[int(np.argmax(vals))].copy()
    best[1:] = np.clip(best[1:], -r_safe + 2.0 * size, r_safe - 2.0 * size)
    phase, q, qd = plant(best[None])
    J = jacobian_numpy(q[..., 1], q, qd, phase, params)[0]
    row = int(np.argmax(np.abs(J).sum(axis=-1)))
    e = size * np.where(J[row] >= 0.0, 1.0, -1.0)
    t = np.array([best[0]])
    x = best[None, 1:]
    value = float(sector_ratio(t, x, e[None], params, min_e=0.1 * size)[0])
    return value, {"t": float(t[0]), "x": x[0].tolist(), "e": e.tolist(), "kind": "e -> 0 along the worst row's sign pattern, t_h = t"}


def jacobian_witness(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    n_samples: int = 100_000,
    n_starts: int = 64,
    iters: int = 300,
    seed: int = 0,
) -> tuple[float, np.ndarray]:
    """The largest ``||J||_inf`` found at a point of the proof box (random, vertex-heavy, local search).

    :param params: arm parameters.
    :param r_safe: safe-set radius ``> 0``.
    :param n_samples: random points, an integer ``>= 1``.
    :param n_starts: local-search starts, an integer in ``[1, n_samples]``.
    :param iters: local-search iterations, an integer ``>= 1``.
    :param seed: seed ``>= 0``.
    :return: ``(value, point)``.
    """
    lo, hi = proof_box(params, r_safe)
    n_samples = check_positive_int(n_samples, "n_samples")
    n_starts = min(check_positive_int(n_starts, "n_starts"), n_samples)
    rng = np.random.default_rng(seed)
    pts = rng.uniform(lo, hi, (n_samples, 6))
    half = n_samples // 2
    pts[:half, :5] = np.where(rng.random((half, 5)) < 0.5, lo[:5], hi[:5])
    vals = jacobian_norm_numpy(pts, params)
    top = np.argsort(vals)[-n_starts:]
    pts, vals = _local_search(lambda p: jacobian_norm_numpy(p, params), pts[top], lo, hi, rng, iters)
    i = int(np.argmax(vals))
    return float(vals[i]), pts[i]
