"""Configuration, spaces and observation assembly shared by the scalar and the vector env.

Both environments build their observations with :func:`build_observation` on a batch
(the scalar env uses a batch of one), so the two cannot drift apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces

from .._validation import check_nonnegative_scalar, check_open_unit, check_positive, check_positive_int
from ..arm import ArmParameters, reference
from ..channel import SDDCChannel
from ..forklift import FiniteMDP

#: Observation modes: ``"full"`` (one-hot, scaled error, age, last flag) and ``"forklift"`` (one-hot only).
OBS_MODES: tuple[str, ...] = ("full", "forklift")
#: The scaled tracking error ``x / r_safe`` is clipped to ``[-OBS_ERROR_CLIP, OBS_ERROR_CLIP]``.
OBS_ERROR_CLIP = 10.0
#: The age of the held measurement (in intervals) is observed as ``min(age, AGE_CAP) / AGE_CAP``.
AGE_CAP = 50
#: Episode length in seconds; truncation after ``ceil(EPISODE_SECONDS / T)`` steps.
EPISODE_SECONDS = 8.0


@runtime_checkable
class InstanceLike(Protocol):
    """What the env needs from a co-design instance (``sddc_gym.codesign.problem.CodesignInstance`` fits).

    :ivar mdp: the forklift MDP (:class:`~sddc_gym.forklift.FiniteMDP`).
    :ivar channel: the SDDC (:class:`~sddc_gym.channel.SDDCChannel`).
    :ivar weight: ``lambda >= 0``, the weight of the power cost.
    :ivar alpha: discount factor in (0, 1) (used only for reporting / evaluation).
    :ivar T: transmission interval of the instance (s).
    """

    mdp: FiniteMDP
    channel: SDDCChannel
    weight: float
    alpha: float
    T: float


def paper_env_instance() -> InstanceLike:
    """The env's default: the oracle's paper instance (``sddc_gym.codesign.paper_instance()``, T = 0.05)."""
    from ..codesign.problem import paper_instance

    return paper_instance()


def check_instance(instance: Any) -> None:
    """Validate anything shaped like :class:`InstanceLike` (a clear ``ValueError`` per broken field)."""
    for name in ("mdp", "channel", "weight", "alpha", "T"):
        if not hasattr(instance, name):
            raise ValueError(f"instance: must have attribute {name!r} (mdp, channel, weight, alpha, T)")
    if not isinstance(instance.mdp, FiniteMDP):
        raise ValueError(f"instance.mdp: must be a sddc_gym.forklift.FiniteMDP, got {type(instance.mdp).__name__}")
    if not isinstance(instance.channel, SDDCChannel):
        raise ValueError(f"instance.channel: must be a sddc_gym.channel.SDDCChannel, got {type(instance.channel).__name__}")
    if instance.channel.n_states != instance.mdp.n_states:
        raise ValueError(
            f"instance.channel: outage table has {instance.channel.n_states} states, the MDP has {instance.mdp.n_states}"
        )
    check_nonnegative_scalar(instance.weight, "instance.weight")
    check_open_unit(instance.alpha, "instance.alpha")
    check_positive(instance.T, "instance.T")


@dataclass(frozen=True)
class EnvConfig:
    """Validated settings of :class:`~sddc_gym.envs.ArmForkliftEnv` and its vector twin.

    :param instance: co-design instance (:class:`InstanceLike`); ``None`` gives the paper's.
    :param T: transmission interval (s) ``> 0``; ``None`` takes ``instance.T``.
    :param n_sub: RK4 substeps per interval, positive integer.
    :param r_safe: radius of the safe set ``|x|_inf <= r_safe``, ``> 0``.
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param divergence_bound: the episode terminates when ``|x|_inf`` exceeds it (or ``x`` is
        non-finite); must be ``> r_safe``.
    :param init_q_noise: half-width (rad) of the uniform perturbation of ``q(0)`` around ``q_d(0)``, ``>= 0``.
    :param init_qd_noise: half-width (rad/s) of the perturbation of ``qd(0)`` around ``qd_d(0)``, ``>= 0``.
    :param disturbance: ``M_w >= 0``; torque ``w ~ U[-M_w, M_w]^2`` per interval (0: none, E1/P1).
    :param max_episode_steps: truncation horizon; ``None`` gives ``ceil(8 s / T)``.
    :param divergence_penalty: extra cost charged on the terminating (divergence) step, ``>= 0``;
        ``None`` charges the worst per-step cost for every step left until truncation, so that
        diverging is never cheaper than surviving.
    :param arm: arm and controller parameters.
    """

    instance: Any = None
    T: float | None = None
    n_sub: int = 10
    r_safe: float = 0.5
    obs_mode: str = "full"
    divergence_bound: float = 1e3
    init_q_noise: float = 0.05
    init_qd_noise: float = 0.05
    disturbance: float = 0.0
    max_episode_steps: int | None = None
    divergence_penalty: float | None = None
    arm: ArmParameters = field(default_factory=ArmParameters)

    def __post_init__(self) -> None:
        inst = paper_env_instance() if self.instance is None else self.instance
        check_instance(inst)
        object.__setattr__(self, "instance", inst)
        T = inst.T if self.T is None else self.T
        object.__setattr__(self, "T", check_positive(T, "T"))
        object.__setattr__(self, "n_sub", check_positive_int(self.n_sub, "n_sub"))
        object.__setattr__(self, "r_safe", check_positive(self.r_safe, "r_safe"))
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode: must be one of {OBS_MODES}, got {self.obs_mode!r}")
        bound = check_positive(self.divergence_bound, "divergence_bound")
        if bound <= self.r_safe:
            raise ValueError(f"divergence_bound: must exceed r_safe = {self.r_safe}, got {bound}")
        object.__setattr__(self, "divergence_bound", bound)
        for name in ("init_q_noise", "init_qd_noise", "disturbance"):
            object.__setattr__(self, name, check_nonnegative_scalar(getattr(self, name), name))
        steps = math.ceil(EPISODE_SECONDS / self.T - 1e-9) if self.max_episode_steps is None else self.max_episode_steps
        object.__setattr__(self, "max_episode_steps", check_positive_int(steps, "max_episode_steps"))
        if self.divergence_penalty is not None:
            object.__setattr__(self, "divergence_penalty", check_nonnegative_scalar(self.divergence_penalty, "divergence_penalty"))
        if not isinstance(self.arm, ArmParameters):
            raise ValueError(f"arm: must be a sddc_gym.arm.ArmParameters, got {type(self.arm).__name__}")

    # --- derived quantities ------------------------------------------------------------------

    @property
    def n_states(self) -> int:
        """Forklift states ``N``."""
        return self.instance.mdp.n_states

    @property
    def n_actions(self) -> int:
        """Forklift actions ``M``."""
        return self.instance.mdp.n_actions

    @property
    def n_levels(self) -> int:
        """Power levels ``L``."""
        return self.instance.channel.n_levels

    @property
    def obs_dim(self) -> int:
        """``N + 6`` in mode ``full``, ``N`` in mode ``forklift``."""
        return self.n_states + (6 if self.obs_mode == "full" else 0)

    @property
    def step_cost_table(self) -> np.ndarray:
        """``C[s][a][l] = c[s][a] + lambda c_p[l]``, shape ``(N, M, L)``."""
        inst = self.instance
        return inst.mdp.cost[:, :, None] + float(inst.weight) * inst.channel.power_cost[None, None, :]

    @property
    def max_step_cost(self) -> float:
        """Largest per-step cost ``max_{s,a,l} c[s][a] + lambda c_p[l]``."""
        return float(self.step_cost_table.max())

    def penalty(self, steps_taken: np.ndarray) -> np.ndarray:
        """Cost added on a divergence after ``steps_taken`` steps (including the diverging one)."""
        if self.divergence_penalty is not None:
            return np.full(np.shape(steps_taken), self.divergence_penalty)
        return self.max_step_cost * np.maximum(self.max_episode_steps - np.asarray(steps_taken), 0)


def make_spaces(cfg: EnvConfig) -> tuple[spaces.Box, spaces.MultiDiscrete]:
    """Single-env observation and action spaces."""
    if cfg.obs_mode == "full":
        low = np.concatenate([np.zeros(cfg.n_states), np.full(4, -OBS_ERROR_CLIP), [0.0, 0.0]])
        high = np.concatenate([np.ones(cfg.n_states), np.full(4, OBS_ERROR_CLIP), [1.0, 1.0]])
    else:
        low, high = np.zeros(cfg.n_states), np.ones(cfg.n_states)
    obs_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
    act_space = spaces.MultiDiscrete([cfg.n_actions, cfg.n_levels])
    return obs_space, act_space


def tracking_error_batch(cfg: EnvConfig, t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``x = [q - q_d(t); qd - qd_d(t)]`` for a batch, shape ``(B, 4)``."""
    q_ref, qd_ref, _ = reference(t, cfg.arm)
    return np.concatenate([q - q_ref, qd - qd_ref], axis=-1)


def build_observation(
    cfg: EnvConfig, state: np.ndarray, x: np.ndarray, age: np.ndarray, last_delivered: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Assemble a batch of observations (float32, always finite and inside the space).

    :param state: forklift states, int ``(B,)``.
    :param x: tracking errors, ``(B, 4)`` (may be non-finite after a divergence).
    :param age: intervals since the held measurement was taken, int ``(B,)``.
    :param last_delivered: fate of the last packet, bool ``(B,)``.
    :param out: optional float32 ``(B, obs_dim)`` buffer to fill.
    :return: ``(B, obs_dim)`` float32.
    """
    B = state.shape[0]
    obs = np.zeros((B, cfg.obs_dim), dtype=np.float32) if out is None else out
    if out is not None:
        obs[:, : cfg.n_states] = 0.0
    obs[np.arange(B), state] = 1.0
    if cfg.obs_mode == "full":
        n = cfg.n_states
        scaled = np.nan_to_num(x / cfg.r_safe, nan=OBS_ERROR_CLIP, posinf=OBS_ERROR_CLIP, neginf=-OBS_ERROR_CLIP)
        obs[:, n : n + 4] = np.clip(scaled, -OBS_ERROR_CLIP, OBS_ERROR_CLIP)
        obs[:, n + 4] = np.minimum(age, AGE_CAP) / AGE_CAP
        obs[:, n + 5] = last_delivered
    return obs


def sample_initial_arm(cfg: EnvConfig, rng: np.random.Generator, B: int) -> tuple[np.ndarray, np.ndarray]:
    """``q(0) = q_d(0) + U(+-init_q_noise)``, ``qd(0) = qd_d(0) + U(+-init_qd_noise)``, per joint, shape ``(B, 2)`` each."""
    q_ref, qd_ref, _ = reference(0.0, cfg.arm)
    u = rng.uniform(-1.0, 1.0, size=(B, 4))
    return q_ref + cfg.init_q_noise * u[:, :2], qd_ref + cfg.init_qd_noise * u[:, 2:]
