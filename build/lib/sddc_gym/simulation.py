"""Monte Carlo of the closed loop under stationary forklift and power policies: the one Monte Carlo path.

One sample path = forklift chain ``s_k``, power levels ``l_k ~ u[s_k]``, deliveries
``~ Bernoulli(1 - theta[s_k][l_k])`` and the networked arm, over ``n_steps`` transmission
intervals. Every path advances through the native vector env's
:meth:`~sddc_gym.envs.vector.ArmForkliftVectorEnv.advance` (no autoreset; a diverging path keeps
going as inf/nan): the env draws the initial states, the packet fates, the forklift moves and the
disturbances from its own generator, the policies draw from a second one (both spawned from
``seed``), so a path depends only on the seed, not on the backend.

Backends (:data:`INTEGRATORS`) name the arm integrator: ``"compiled"``, the env's numba kernel
(:func:`sddc_gym.kernels.arm_interval`), and ``"numpy"``, the closed forms of
:func:`sddc_gym.arm.batched_step` integrated alongside from the same initial state, deliveries and
disturbances: the reference the compiled kernel is tested against (equal to round-off).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ._validation import check_positive, check_positive_int
from .arm import ArmParameters, LoopConfig, batched_step, tracking_error
from .channel import SDDCChannel
from .envs.vector import ArmForkliftVectorEnv
from .forklift import FiniteMDP, check_policy
from .kernels import sample_categorical

#: Arm integrators: the compiled kernel of the vector env, and the numpy closed forms (test oracle).
INTEGRATORS: tuple[str, ...] = ("compiled", "numpy")


def check_backend(backend: str) -> str:
    """``backend`` if it is one of :data:`INTEGRATORS`, else one ``ValueError`` naming the field."""
    if backend not in INTEGRATORS:
        raise ValueError(f"backend: must be one of {INTEGRATORS}, got {backend!r}")
    return backend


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


@dataclass(frozen=True)
class _Plant:
    """The part of a co-design instance the vector env needs (weight and discount only price the rewards, unused here)."""

    mdp: FiniteMDP
    channel: SDDCChannel
    T: float
    weight: float = 0.0
    alpha: float = 0.5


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


def n_intervals(seconds: float, T: float) -> int:
    """``ceil(seconds / T)`` transmission intervals (a hair of tolerance for round-off in ``seconds / T``)."""
    return int(np.ceil(float(seconds) / T - 1e-9))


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
) -> Iterator[tuple[int, Any, Any, Any, np.ndarray]]:  # Any: None for k = -1, else arrays
    """The one Monte Carlo loop: yields ``(k, s_k, l_k, delivered_k, x(t_{k+1}))`` per interval, after ``x(0)`` as ``k = -1``.

    Validates every argument before anything runs (one ``ValueError`` naming the field).
    """
    check_backend(backend)
    n_paths = check_positive_int(n_paths, "n_paths")
    seconds = check_positive(seconds, "seconds")
    pi = _check_policy_batch(forklift_policy, (mdp.n_states, mdp.n_actions), n_paths, "forklift_policy")
    u = _check_policy_batch(power_policy, (mdp.n_states, channel.n_levels), n_paths, "power_policy")
    n_steps = n_intervals(seconds, loop.T)
    venv = ArmForkliftVectorEnv(
        num_envs=n_paths,
        instance=_Plant(mdp, channel, loop.T),
        T=loop.T,
        n_sub=loop.n_sub,
        max_episode_steps=n_steps,
        disturbance=loop.disturbance,
        init_q_noise=perturbation,
        init_qd_noise=perturbation,
        arm=params,
        divergence_bound=1e300,  # no termination: diverging paths are reported through their norms
        parallel=False,
    )
    env_seed, policy_seed = np.random.SeedSequence(seed).spawn(2)
    venv.reset(seed=int(env_seed.generate_state(1)[0]))
    rng = np.random.default_rng(policy_seed)
    rows = np.arange(n_paths)
    actions = np.empty((n_paths, 2), dtype=np.int64)
    # numpy oracle: (q, qd, qh, vh), starting like the env with a correct measurement of x(0)
    oracle = (venv.q.copy(), venv.qd.copy(), venv.q.copy(), venv.qd.copy()) if backend == "numpy" else None
    yield -1, None, None, None, venv.x.copy()
    try:
        with np.errstate(all="ignore"):  # diverging paths overflow to inf/nan; reported via error norms
            for k in tqdm(range(n_steps), desc="simulate", disable=not progress, leave=False):
                s = venv.state
                actions[:, 1] = sample_categorical(u[rows, s], rng)
                actions[:, 0] = sample_categorical(pi[rows, s], rng)
                _, _, _, info = venv.advance(actions)
                x = info["tracking_error"]
                if oracle is not None:
                    w = venv.disturbance_torque if loop.disturbance > 0 else None
                    oracle = batched_step(k * loop.T, *oracle, info["delivered"], params, loop, w)
                    x = tracking_error((k + 1) * loop.T, oracle[0], oracle[1], params)
                yield k, info["forklift_state"], info["power_level"], info["delivered"], x
    finally:
        venv.close()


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
    :param seed: seeds the env's and the policies' generators (:class:`numpy.random.SeedSequence` spawn).
    :param progress: show a progress bar.
    :param backend: arm integrator (:data:`INTEGRATORS`): ``"compiled"`` (the vector env's numba kernel)
        or ``"numpy"`` (:func:`sddc_gym.arm.batched_step`, the test oracle); same draws, paths equal to round-off.
    """
    it = _run(mdp, channel, forklift_policy, power_policy, n_paths, seconds, loop, params, perturbation, seed, progress, backend)
    _, _, _, _, x0 = next(it)
    n_paths = x0.shape[0]
    n_steps = n_intervals(seconds, loop.T)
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
    n_steps = n_intervals(seconds, loop.T)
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
