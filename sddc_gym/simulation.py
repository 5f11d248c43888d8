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
    return np.minimum((rng.random(probs.shape[0])[:, None] >= np.cumsum(probs, axis=1)).sum(axis=1), probs.shape[1] - 1)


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

    :param perturbation: initial ``x(0)`` uniform on ``[-perturbation, perturbation]^4`` around the reference.
    :param seed: seeds the one generator used for everything.
    :param progress: show a progress bar.
    :param backend: arm dynamics: ``"compiled"`` (the numba kernel of :mod:`sddc_gym.kernels`)
        or ``"numpy"`` (:func:`sddc_gym.arm.batched_step`); equal to round-off.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    if backend == "compiled":
        from .kernels import arm_interval_numpy

        def advance(t, q, qd, qh, vh, delivered, w):  # noqa: ANN001, ANN202 - same signature as batched_step
            return arm_interval_numpy(params, loop, t, q, qd, qh, vh, delivered, w)
    else:

        def advance(t, q, qd, qh, vh, delivered, w):  # noqa: ANN001, ANN202
            return batched_step(t, q, qd, qh, vh, delivered, params, loop, w)

    n_paths = check_positive_int(n_paths, "n_paths")
    seconds = check_positive(seconds, "seconds")
    pi = check_policy(forklift_policy, (mdp.n_states, mdp.n_actions), "forklift_policy")
    u = check_policy(power_policy, (mdp.n_states, channel.n_levels), "power_policy")
    rng = np.random.default_rng(seed)
    n_steps = int(np.ceil(seconds / loop.T - 1e-9))
    q_ref, v_ref, _ = reference(0.0, params)
    q = q_ref + rng.uniform(-perturbation, perturbation, (n_paths, 2))
    qd = v_ref + rng.uniform(-perturbation, perturbation, (n_paths, 2))
    # The controller starts with a correct measurement of x(0).
    qh, vh = q.copy(), qd.copy()
    s = mdp.sample_initial(rng, size=n_paths)
    error = np.empty((n_paths, n_steps + 1, 4))
    states = np.empty((n_paths, n_steps), dtype=np.int64)
    levels = np.empty((n_paths, n_steps), dtype=np.int64)
    flags = np.empty((n_paths, n_steps), dtype=bool)
    error[:, 0] = tracking_error(0.0, q, qd, params)
    with np.errstate(all="ignore"):  # diverging paths overflow to inf/nan; reported via error_norm
        for k in tqdm(range(n_steps), desc="simulate", disable=not progress, leave=False):
            t = k * loop.T
            level = sample_categorical(u[s], rng)
            delivered = channel.sample_deliveries(s, level, rng)
            w = rng.uniform(-loop.disturbance, loop.disturbance, (n_paths, 2)) if loop.disturbance > 0 else None
            q, qd, qh, vh = advance(t, q, qd, qh, vh, delivered, w)
            action = sample_categorical(pi[s], rng)
            states[:, k], levels[:, k], flags[:, k] = s, level, delivered
            s = mdp.sample_next(s, action, rng)
            error[:, k + 1] = tracking_error(t + loop.T, q, qd, params)
    return PathBundle(time=np.arange(n_steps + 1) * loop.T, error=error, forklift_state=states, power_level=levels, delivered=flags)
