"""The env's settings: validated arguments, the instance it runs on, the one ``T`` and the horizon.

Shared by the scalar and the vector env (:mod:`.core` builds both from an :class:`EnvConfig`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._validation import check_nonnegative_scalar, check_open_unit, check_positive, check_positive_int
from ..arm import ArmParameters
from ..certificate import PROFILE_NAMES
from ..channel import SDDCChannel
from ..forklift import FiniteMDP
from ..model import CodesignInstance, paper_instance

#: Observation modes: ``"full"`` (one-hot, scaled error, age, last flag) and ``"forklift"`` (one-hot only).
OBS_MODES: tuple[str, ...] = ("full", "forklift")
#: The scaled tracking error ``x / r_safe`` is clipped to ``[-OBS_ERROR_CLIP, OBS_ERROR_CLIP]``.
OBS_ERROR_CLIP = 10.0
#: The age of the held measurement (in intervals) is observed as ``min(age, AGE_CAP) / AGE_CAP``.
AGE_CAP = 50
#: Default episode length in seconds (``episode_seconds``); truncation after ``ceil(episode_seconds / T)`` steps.
EPISODE_SECONDS = 8.0
#: Certificate profiles the env can be built from.
PROFILES: tuple[str, ...] = PROFILE_NAMES
#: Default profile (``T = 0.015 s``, so ``ceil(8 / T) = 534`` steps per episode).
DEFAULT_PROFILE = "proven"
#: Largest accepted ``n_sub`` (RK4 substeps per interval): the integrators allocate tables of
#: ``O(n_sub)`` and every step costs ``4 n_sub`` dynamics calls.
MAX_N_SUB = 10_000


@runtime_checkable
class InstanceLike(Protocol):
    """What the env needs from a co-design instance (``sddc_gym.model.CodesignInstance`` fits).

    :ivar mdp: the forklift MDP (:class:`~sddc_gym.forklift.FiniteMDP`).
    :ivar channel: the SDDC (:class:`~sddc_gym.channel.SDDCChannel`).
    :ivar weight: ``lambda >= 0``, the weight of the power cost.
    :ivar alpha: discount factor in (0, 1) (used only for reporting / evaluation).
    :ivar T: transmission interval of the instance (s).
    """

    # Read-only properties, so that frozen dataclasses (``CodesignInstance``) satisfy the protocol.
    @property
    def mdp(self) -> FiniteMDP: ...
    @property
    def channel(self) -> SDDCChannel: ...
    @property
    def weight(self) -> float: ...
    @property
    def alpha(self) -> float: ...
    @property
    def T(self) -> float: ...


def paper_env_instance(profile: str = DEFAULT_PROFILE) -> InstanceLike:
    """The env's default: the paper instance ``sddc_gym.model.paper_instance(profile=profile)`` (the oracle's too).

    :param profile: ``"proven"`` (default, ``T = 0.015 s``), ``"proven-emulation"`` (``T = 0.005 s``) or ``"paper"`` (``T = 0.05 s``).
    """
    return paper_instance(profile=check_profile(profile))


def check_profile(profile: Any) -> str:
    """``profile`` if it names one of :data:`PROFILES`, else one ``ValueError``."""
    if not isinstance(profile, str) or profile not in PROFILES:
        raise ValueError(f"profile: must be one of {PROFILES}, got {profile!r}")
    return profile


def resolve_instance(instance: Any, profile: str | None) -> Any:
    """The instance the env runs on.

    :param instance: ``None`` (the paper instance of ``profile``), an :class:`InstanceLike`, or a
        mapping in the instance-file format (``CodesignInstance.to_dict()``, docs/model.md section 7;
        this is what a serialised ``env.spec`` holds).
    :param profile: ``None`` (``"proven"``) or a profile name; with an explicit instance it must
        agree with the instance's own ``profile`` attribute where that is set.
    """
    if profile is not None:
        check_profile(profile)
    if instance is None:
        return paper_env_instance(DEFAULT_PROFILE if profile is None else profile)
    if isinstance(instance, Mapping):
        instance = CodesignInstance.from_dict(instance, profile)
    own = getattr(instance, "profile", None)
    if profile is not None and own is not None and own != profile:
        raise ValueError(f"profile: {profile!r} disagrees with the instance's profile {own!r}; pass one of them")
    return instance


def instance_at(instance: Any, T: float) -> Any:
    """``instance`` at the interval ``T``: one ``T`` for the env and its instance.

    An instance with ``with_T`` (``CodesignInstance``) is rebuilt through it, so its threshold,
    ``xi`` and bound follow ``T`` and ``solve(env.unwrapped.cfg.instance)`` certifies at the env's
    interval. An instance without it is accepted only at its own ``T``.

    :param instance: a validated :class:`InstanceLike`.
    :param T: the env's interval (s), ``> 0``.
    :raises ValueError: the instance has another ``T`` and no ``with_T`` to move it.
    """
    if float(instance.T) == T:
        return instance
    with_T = getattr(instance, "with_T", None)
    if not callable(with_T):
        raise ValueError(
            f"T: {T!r} differs from instance.T = {instance.T!r} and the instance has no with_T to move it; "
            "pass an instance at that T or leave T unset"
        )
    moved = with_T(T)
    check_instance(moved)
    return moved


def check_real(value: Any, field: str) -> Any:
    """Refuse booleans (``T=True`` is not a number) and non-numbers before the range checks."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{field}: must be a real number, got {value!r}")
    return value


def horizon_of(T: float, seconds: float = EPISODE_SECONDS) -> int:
    """``ceil(seconds / T)``: the episode length in steps of ``seconds`` of simulated time at the interval ``T``.

    :param T: the interval (s), ``> 0``.
    :param seconds: the simulated time of an episode (s), ``> 0``; default 8 s.
    """
    steps = seconds / T - 1e-9
    if not math.isfinite(steps) or steps > 2**53:
        raise ValueError(f"T: {T!r} is too small (ceil({seconds!r} / T) steps would exceed 2**53)")
    return max(1, math.ceil(steps))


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
        raise ValueError(f"instance.channel: outage table has {instance.channel.n_states} states, the MDP has {instance.mdp.n_states}")
    check_nonnegative_scalar(instance.weight, "instance.weight")
    check_open_unit(instance.alpha, "instance.alpha")
    check_positive(instance.T, "instance.T")


@dataclass(frozen=True)
class EnvConfig:
    """Validated settings of :class:`~sddc_gym.envs.ArmForkliftEnv` and its vector twin.

    :param instance: co-design instance (:class:`InstanceLike` or its ``to_dict()`` mapping);
        ``None`` gives the paper instance of ``profile``.
    :param T: transmission interval (s) ``> 0``; ``None`` takes ``instance.T``. Given, the instance
        is moved to it (``instance.with_T(T)``), so ``cfg.T == cfg.instance.T`` always.
    :param n_sub: RK4 substeps per interval, integer in ``1..MAX_N_SUB``.
    :param r_safe: radius of the safe set ``|x|_inf <= r_safe``, ``> 0``.
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param divergence_bound: the episode terminates when ``|x|_inf`` exceeds it (or ``x`` is
        non-finite); must be ``> r_safe``.
    :param init_q_noise: half-width (rad) of the uniform perturbation of ``q(0)`` around ``q_d(0)``, ``>= 0``.
    :param init_qd_noise: half-width (rad/s) of the perturbation of ``qd(0)`` around ``qd_d(0)``, ``>= 0``.
    :param disturbance: ``M_w >= 0``; torque ``w ~ U[-M_w, M_w]^2`` per interval (0: none, E1/P1).
    :param max_episode_steps: truncation horizon in steps; ``None`` gives ``ceil(episode_seconds / T)``.
    :param episode_seconds: simulated time of an episode (s), ``> 0``, default 8 s: the horizon when
        ``max_episode_steps`` is not given (the argument ``gym.make`` passes on; see the env's "Episode End").
    :param divergence_penalty: extra cost charged on the terminating (divergence) step, ``>= 0``;
        ``None`` charges the worst per-step cost for every step left until truncation, so that
        diverging is never cheaper than surviving.
    :param arm: arm and controller parameters.
    :param profile: ``"proven"`` (default: ``T = 0.015 s``), ``"proven-emulation"`` (``T = 0.005 s``) or ``"paper"`` (``T = 0.05 s``), the
        certificate profile of the default instance (``sddc_gym.certificate.get_profile``).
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
    episode_seconds: float = EPISODE_SECONDS
    divergence_penalty: float | None = None
    arm: ArmParameters = field(default_factory=ArmParameters)
    profile: str | None = None

    def __post_init__(self) -> None:
        inst = resolve_instance(self.instance, self.profile)
        check_instance(inst)
        if self.T is not None:
            inst = instance_at(inst, check_positive(check_real(self.T, "T"), "T"))
        object.__setattr__(self, "instance", inst)
        own = getattr(inst, "profile", None)
        object.__setattr__(self, "profile", self.profile if self.profile is not None else own)
        T = float(inst.T)
        object.__setattr__(self, "T", T)
        n_sub = check_positive_int(self.n_sub, "n_sub")
        if n_sub > MAX_N_SUB:
            raise ValueError(f"n_sub: must be at most {MAX_N_SUB} (RK4 substeps per interval), got {n_sub}")
        object.__setattr__(self, "n_sub", n_sub)
        object.__setattr__(self, "r_safe", check_positive(check_real(self.r_safe, "r_safe"), "r_safe"))
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode: must be one of {OBS_MODES}, got {self.obs_mode!r}")
        bound = check_positive(check_real(self.divergence_bound, "divergence_bound"), "divergence_bound")
        if bound <= self.r_safe:
            raise ValueError(f"divergence_bound: must exceed r_safe = {self.r_safe}, got {bound}")
        object.__setattr__(self, "divergence_bound", bound)
        for name in ("init_q_noise", "init_qd_noise", "disturbance"):
            object.__setattr__(self, name, check_nonnegative_scalar(check_real(getattr(self, name), name), name))
        seconds = check_positive(check_real(self.episode_seconds, "episode_seconds"), "episode_seconds")
        object.__setattr__(self, "episode_seconds", seconds)
        steps = horizon_of(T, seconds) if self.max_episode_steps is None else self.max_episode_steps
        object.__setattr__(self, "max_episode_steps", check_positive_int(steps, "max_episode_steps"))
        if self.divergence_penalty is not None:
            penalty = check_real(self.divergence_penalty, "divergence_penalty")
            object.__setattr__(self, "divergence_penalty", check_nonnegative_scalar(penalty, "divergence_penalty"))
        if isinstance(self.arm, Mapping):
            try:
                object.__setattr__(self, "arm", ArmParameters(**self.arm))
            except TypeError as exc:
                raise ValueError(f"arm: not an ArmParameters dict ({exc})") from None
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
