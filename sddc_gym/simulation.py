"""Monte Carlo of the closed loop under stationary forklift and power policies.

One sample path = forklift chain ``s_k``, power levels ``l_k ~ u[s_k]``, deliveries
``~ Bernoulli(1 - theta[s_k][l_k])`` and the networked arm, over ``n_steps``
transmission intervals. All paths advance together (batched closed-form dynamics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from ._validation import check_positive, check_positive_int
from .arm import ArmParameters, LoopConfig, batched_step, reference, tracking_error
from .channel import SDDCChannel
from .forklift import FiniteMDP, check_policy

BACKENDS: tuple[str, ...] = ("compiled", "numpy")


@dataclass(frozen=True)
class PathBundle:
    """Sampled closed-loop paths.

    :param time: ``t_k``, shape ``(K + 1,)``.
    :param error: tracking error ``x(t_k) = [q - q_d; qd - qd_d]``, shape ``(P, K + 1, 4)``.
    :param forklift_state: ``s_k``, shape ``(P, K)``.
    :param power_level: ``l_k``, shape ``(P, K)``.
    :param delivered: delivery flags of the packets of ``t_k``, shape ``(P, K)``.
    """

    time: np.ndarray
    error: np.ndarray
    forklift_state: np.ndarray
    power_level: np.ndarray
    delivered: np.ndarray

    @property
    def error_norm(self) -> np.ndarray:
        """``|x(t_k)|_inf`` per path and time, shape ``(P, K + 1)``; ``inf`` once non-finite."""
        norm = np.abs(self.error).max(axis=-1)
        return np.where(np.isfinite(norm), norm, np.inf)


def sample_categorical(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per row of ``probs`` (shape ``(B, K)``) by inverse CDF."""
    return np.minimum((rng.random((probs.shape[0], 1)) >= np.cumsum(probs, axis=1)).sum(axis=1), probs.shape[1] - 1)


def _check_policy_batch(policy: np.ndarray, shape: tuple[int, int], n_paths: int, field: str) -> np.ndarray:
    """One policy ``(N, K)`` for all paths, or one per path ``(n_paths, N, K)``; returns the per-path form."""
    arr = np.asarray(policy, dtype=float)
    if arr.ndim == 3:
        if arr.shape[0] != n_paths:
            raise ValueError(f"{field}: a per-path policy needs shape ({n_paths}, {shape[0]}, {shape[1]}), got {arr.shape}")
        for i in range(arr.shape[0]):
            check_policy(arr[i], shape, f"{field}[{i}]")
        return arr
    return np.broadcast_to(np.asarray(check_policy(arr, shape, field)), (n_paths, *shape))


def _advance_fn(backend: str, params: ArmParameters, loop: LoopConfig):  # noqa: ANN202 - a closure over the backend
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    if backend == "compiled":
        from .kernels import arm_interval_numpy

        def advance(t, q, qd, qh, vh, delivered, w):  # noqa: ANN001, ANN202 - same signature as batched_step
            return arm_interval_numpy(params, loop, t, q, qd, qh, vh, delivered, w)

        return advance

    def advance_numpy(t, q, qd, qh, vh, delivered, w):  # noqa: ANN001, ANN202
        return batched_step(t, q, qd, qh, vh, delivered, params, loop, w)

    return advance_numpy


def _run(
    mdp: FiniteMDP,
    channel: SDDCChannel,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    n_paths: int,
    seconds: float,
    loop: LoopConfig,
    params: ArmParameters,
    perturbation: float,
    seed: int,
    progress: bool,
    backend: str,
):  # noqa: ANN202 - a generator of (k, s, level, delivered, x(t_{k+1}))
    """The one Monte Carlo loop: yields ``(k, s_k, l_k, delivered_k, x(t_{k+1}))`` per interval, after ``x(0)`` as ``k = -1``."""
    advance = _advance_fn(backend, params, loop)
    n_paths = check_positive_int(n_paths, "n_paths")
    seconds = check_positive(seconds, "seconds")
    pi = _check_policy_batch(forklift_policy, (mdp.n_states, mdp.n_actions), n_paths, "forklift_policy")
    u = _check_policy_batch(power_policy, (mdp.n_states, channel.n_levels), n_paths, "power_policy")
    rows = np.arange(n_paths)
    rng = np.random.default_rng(seed)
    n_steps = int(np.ceil(seconds / loop.T - 1e-9))
    q_ref, v_ref, _ = reference(0.0, params)
    q = q_ref + rng.uniform(-perturbation, perturbation, (n_paths, 2))
    qd = v_ref + rng.uniform(-perturbation, perturbation, (n_paths, 2))
    # The controller starts with a correct measurement of x(0).
    qh, vh = q.copy(), qd.copy()
    s = np.asarray(mdp.sample_initial(rng, size=n_paths))
    yield -1, None, None, None, tracking_error(0.0, q, qd, params)
    with np.errstate(all="ignore"):  # diverging paths overflow to inf/nan; reported via error norms
        for k in tqdm(range(n_steps), desc="simulate", disable=not progress, leave=False):
            t = k * loop.T
            level = sample_categorical(u[rows, s], rng)
            delivered = channel.sample_deliveries(s, level, rng)
            w = rng.uniform(-loop.disturbance, loop.disturbance, (n_paths, 2)) if loop.disturbance > 0 else None
            q, qd, qh, vh = advance(t, q, qd, qh, vh, delivered, w)
            action = sample_categorical(pi[rows, s], rng)
            s_now = s
            s = mdp.sample_next(s, action, rng)
            yield k, s_now, level, delivered, tracking_error(t + loop.T, q, qd, params)


def simulate_paths(
    mdp: FiniteMDP,
    channel: SDDCChannel,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    n_paths: int = 1000,
    seconds: float = 8.0,
    loop: LoopConfig = LoopConfig(),
    params: ArmParameters = ArmParameters(),
    perturbation: float = 0.05,
    seed: int = 0,
    progress: bool = False,
    backend: str = "compiled",
) -> PathBundle:
    """Sample ``n_paths`` closed-loop paths over ``ceil(seconds / T)`` intervals.

    :param forklift_policy: ``pi[s][a]``, shape ``(N, M)``, or one per path ``(n_paths, N, M)``.
    :param power_policy: ``u[s][l]``, shape ``(N, L)``, or one per path ``(n_paths, N, L)``.
    :param perturbation: initial ``x(0)`` uniform on ``[-perturbation, perturbation]^4`` around the reference.
    :param seed: seeds the one generator used for everything.
    :param progress: show a progress bar.
    :param backend: arm dynamics: ``"compiled"`` (the numba kernel of :mod:`sddc_gym.kernels`)
        or ``"numpy"`` (:func:`sddc_gym.arm.batched_step`); equal to round-off.
    """
    it = _run(mdp, channel, forklift_policy, power_policy, n_paths, seconds, loop, params, perturbation, seed, progress, backend)
    _, _, _, _, x0 = next(it)
    n_paths = x0.shape[0]
    n_steps = int(np.ceil(float(seconds) / loop.T - 1e-9))
    error = np.empty((n_paths, n_steps + 1, 4))
    states = np.empty((n_paths, n_steps), dtype=np.int64)
    levels = np.empty((n_paths, n_steps), dtype=np.int64)
    flags = np.empty((n_paths, n_steps), dtype=bool)
    error[:, 0] = x0
    for k, s, level, delivered, x in it:
        states[:, k], levels[:, k], flags[:, k] = s, level, delivered
        error[:, k + 1] = x
    return PathBundle(time=np.arange(n_steps + 1) * loop.T, error=error, forklift_state=states, power_level=levels, delivered=flags)


@dataclass(frozen=True)
class PathStatistics:
    """Per-path summaries of a Monte Carlo run, without storing the paths.

    :param peak: ``max_k |x(t_k)|_inf`` per path (``inf`` once non-finite), shape ``(P,)``.
    :param late_mean: time average of ``|x(t_k)|_inf`` over the last ``late_seconds`` per path, shape ``(P,)``.
    :param delivery_rate: fraction of packets delivered per path, shape ``(P,)``.
    :param late_seconds: length of the late window (s).
    """

    peak: np.ndarray
    late_mean: np.ndarray
    delivery_rate: np.ndarray
    late_seconds: float

    def violated(self, r_safe: float) -> np.ndarray:
        """Whether each path left the safe set ``|x|_inf <= r_safe`` at some ``t_k``."""
        return self.peak > r_safe


def simulate_statistics(
    mdp: FiniteMDP,
    channel: SDDCChannel,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    n_paths: int = 1000,
    seconds: float = 8.0,
    late_seconds: float = 2.0,
    loop: LoopConfig = LoopConfig(),
    params: ArmParameters = ArmParameters(),
    perturbation: float = 0.05,
    seed: int = 0,
    progress: bool = False,
    backend: str = "compiled",
) -> PathStatistics:
    """Like :func:`simulate_paths` (same paths for the same seed), keeping only per-path summaries.

    Memory is ``O(n_paths)``, so many policies can run in one batch (per-path policies).

    :param late_seconds: the late window: the last ``late_seconds`` of each path, ``0 < late_seconds <= seconds``.
    """
    late_seconds = check_positive(late_seconds, "late_seconds")
    if late_seconds > float(seconds):
        raise ValueError(f"late_seconds: must be <= seconds ({seconds}), got {late_seconds}")
    n_steps = int(np.ceil(float(seconds) / loop.T - 1e-9))
    first_late = n_steps - int(np.ceil(late_seconds / loop.T - 1e-9)) + 1  # sample index k + 1 of the window start
    it = _run(mdp, channel, forklift_policy, power_policy, n_paths, seconds, loop, params, perturbation, seed, progress, backend)
    _, _, _, _, x0 = next(it)

    def norm(x: np.ndarray) -> np.ndarray:
        v = np.abs(x).max(axis=-1)
        return np.where(np.isfinite(v), v, np.inf)

    peak = norm(x0)
    late_sum = np.zeros_like(peak)
    delivered_count = np.zeros_like(peak)
    for k, _, _, delivered, x in it:
        v = norm(x)
        peak = np.maximum(peak, v)
        delivered_count += delivered
        if k + 1 >= first_late:
            late_sum += v
    return PathStatistics(
        peak=peak, late_mean=late_sum / (n_steps + 1 - first_late), delivery_rate=delivered_count / n_steps, late_seconds=late_seconds
    )
