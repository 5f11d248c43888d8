"""Configuration, spaces and observation assembly shared by the scalar and the vector env.

Both environments build their observations with :func:`build_observation` on a batch
(the scalar env uses a batch of one), so the two cannot drift apart.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces

from .._validation import check_nonnegative_scalar, check_open_unit, check_positive, check_positive_int
from ..arm import ArmParameters, reference
from ..channel import SDDCChannel
from ..forklift import FiniteMDP
from ..model import CodesignInstance, paper_instance
from ._checks import check_action_range, check_reset_options, coerce_actions  # noqa: F401  (re-exported)

#: Observation modes: ``"full"`` (one-hot, scaled error, age, last flag) and ``"forklift"`` (one-hot only).
OBS_MODES: tuple[str, ...] = ("full", "forklift")
#: The scaled tracking error ``x / r_safe`` is clipped to ``[-OBS_ERROR_CLIP, OBS_ERROR_CLIP]``.
OBS_ERROR_CLIP = 10.0
#: The age of the held measurement (in intervals) is observed as ``min(age, AGE_CAP) / AGE_CAP``.
AGE_CAP = 50
#: Episode length in seconds; truncation after ``ceil(EPISODE_SECONDS / T)`` steps.
EPISODE_SECONDS = 8.0
#: Certificate profiles the env can be built from (``sddc_gym.certificate.PROFILE_NAMES``).
PROFILES: tuple[str, ...] = ("proven", "paper")
#: Default profile (``T = 0.005 s``, so ``ceil(8 / T) = 1600`` steps per episode).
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

    :param profile: ``"proven"`` (default, ``T = 0.005 s``) or ``"paper"`` (``T = 0.05 s``).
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


def horizon_of(T: float) -> int:
    """``ceil(EPISODE_SECONDS / T)``: the episode length in steps for an interval ``T`` (8 s simulated)."""
    steps = EPISODE_SECONDS / T - 1e-9
    if not math.isfinite(steps) or steps > 2**53:
        raise ValueError(f"T: {T!r} is too small (ceil(8 / T) steps would exceed 2**53)")
    return max(1, math.ceil(steps))


def time_limit_of_gym_make(cls: type) -> int | None:
    """The ``TimeLimit`` that ``gymnasium.make`` is about to wrap around an instance of ``cls``.

    ``gym.make(id, max_episode_steps=N)`` consumes ``N`` (it never reaches the constructor) and adds
    ``TimeLimit(N)``; so that the env's own horizon (truncation and the divergence penalty) agrees
    with that wrapper, the constructor asks here. It looks a few frames up for
    ``gymnasium.envs.registration.make`` building ``cls`` itself and returns the limit that call
    applies (its ``max_episode_steps``, else the spec's), or ``None`` (not built by ``gym.make``,
    no limit, or ``-1``).
    """
    try:
        from gymnasium.envs import registration

        make_code = registration.make.__code__
    except (ImportError, AttributeError):  # pragma: no cover - Gymnasium without make
        return None
    frame: FrameType | None = sys._getframe(1)
    for _ in range(8):
        if frame is None:
            return None
        if frame.f_code is make_code:
            loc = frame.f_locals
            if loc.get("env_creator") is not cls:
                return None
            n = loc.get("max_episode_steps")
            if n is None:
                n = getattr(loc.get("env_spec"), "max_episode_steps", None)
            if isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n > 0:
                return int(n)
            return None
        frame = frame.f_back
    return None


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
    :param max_episode_steps: truncation horizon; ``None`` gives ``ceil(8 s / T)``.
    :param divergence_penalty: extra cost charged on the terminating (divergence) step, ``>= 0``;
        ``None`` charges the worst per-step cost for every step left until truncation, so that
        diverging is never cheaper than surviving.
    :param arm: arm and controller parameters.
    :param profile: ``"proven"`` (default: ``T = 0.005 s``) or ``"paper"`` (``T = 0.05 s``), the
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
        steps = horizon_of(T) if self.max_episode_steps is None else self.max_episode_steps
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


# --- info dicts: one layout for the scalar env, the native vector env and Gymnasium's sync/async -------

#: Every ``info`` (scalar ``step`` and ``reset``, native vector ``step`` and ``reset``) has exactly
#: these keys, each of this dtype and per-env shape. Numbers are numpy scalars (``np.float64``,
#: ``np.int64``); booleans are 0-d ``bool`` arrays, because ``np.bool_`` is not an ``np.number`` and Gymnasium's sync/async vector envs would batch it
#: as an ``object`` array. A ``reset`` info
#: carries neutral step fields (cost 0, no packet, action and power level ``-1``, age 0, time 0)
#: and ``reset = True``, so the batched info of every vector mode has the same keys and dtypes
#: even on a step where every sub-env autoresets.
INFO_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "cost": (np.float64, ()),
    "step_cost": (np.float64, ()),
    "delivered": (np.bool_, ()),
    "outage": (np.bool_, ()),
    "forklift_state": (np.int64, ()),
    "forklift_action": (np.int64, ()),
    "power_level": (np.int64, ()),
    "next_forklift_state": (np.int64, ()),
    "tracking_error": (np.float64, (4,)),
    "diverged": (np.bool_, ()),
    "age": (np.int64, ()),
    "time": (np.float64, ()),
    "reset": (np.bool_, ()),
}


#: ``np.int64`` scalars of small ints (states, actions, levels, ages), built once: numpy scalars are
#: immutable, and ``np.int64(v)`` per key and step was a third of the scalar info's cost.
_I64 = tuple(np.int64(i) for i in range(-1, 257))


def _i64(value: int) -> np.int64:
    return _I64[value + 1] if -1 <= value < 256 else np.int64(value)


def _batch_array(value: Any, dtype: type, shape: tuple[int, ...]) -> np.ndarray:
    """A fresh array of ``dtype`` and ``shape`` (a copy of a matching array, else a broadcast)."""
    if type(value) is np.ndarray and value.dtype == dtype and value.shape == shape:
        return value.copy()
    if np.ndim(value) == 0:
        return np.full(shape, value, dtype=dtype)
    return np.array(np.broadcast_to(np.asarray(value, dtype=dtype), shape))


def make_info(
    batch: int | None,
    *,
    cost: Any,
    step_cost: Any,
    delivered: Any,
    forklift_state: Any,
    forklift_action: Any,
    power_level: Any,
    next_forklift_state: Any,
    tracking_error: Any,
    diverged: Any,
    age: Any,
    time: Any,
    reset: Any,
) -> dict[str, Any]:
    """The info dict of :data:`INFO_FIELDS` (the one builder of every info of both envs).

    :param batch: ``None`` for the scalar env (numpy scalars, 0-d bool arrays, a ``(4,)`` error);
        else the number of sub-envs ``B`` (fresh arrays of shape ``(B,)`` /
        ``(B, 4)``; scalars are broadcast). ``outage`` is derived as ``not delivered``.
    """
    if batch is None:
        dl = bool(delivered)
        return {
            "cost": np.float64(cost),
            "step_cost": np.float64(step_cost),
            "delivered": np.array(dl),
            "outage": np.array(not dl),
            "forklift_state": _i64(int(forklift_state)),
            "forklift_action": _i64(int(forklift_action)),
            "power_level": _i64(int(power_level)),
            "next_forklift_state": _i64(int(next_forklift_state)),
            "tracking_error": np.array(tracking_error, dtype=np.float64),
            "diverged": np.array(bool(diverged)),
            "age": _i64(int(age)),
            "time": np.float64(time),
            "reset": np.array(bool(reset)),
        }
    one, four = (batch,), (batch, 4)
    dl_b = _batch_array(delivered, np.bool_, one)
    return {
        "cost": _batch_array(cost, np.float64, one),
        "step_cost": _batch_array(step_cost, np.float64, one),
        "delivered": dl_b,
        "outage": ~dl_b,
        "forklift_state": _batch_array(forklift_state, np.int64, one),
        "forklift_action": _batch_array(forklift_action, np.int64, one),
        "power_level": _batch_array(power_level, np.int64, one),
        "next_forklift_state": _batch_array(next_forklift_state, np.int64, one),
        "tracking_error": _batch_array(tracking_error, np.float64, four),
        "diverged": _batch_array(diverged, np.bool_, one),
        "age": _batch_array(age, np.int64, one),
        "time": _batch_array(time, np.float64, one),
        "reset": _batch_array(reset, np.bool_, one),
    }


def reset_info(batch: int | None, state: Any, x: Any) -> dict[str, Any]:
    """The info of a reset (or of an autoreset step): no step taken, the new episode's start.

    :param batch: see :func:`make_info`.
    :param state: the new forklift state(s) ``s_0``.
    :param x: the new tracking error(s) ``x(0)``.
    """
    return make_info(
        batch,
        cost=0.0,
        step_cost=0.0,
        delivered=False,
        forklift_state=state,
        forklift_action=-1,
        power_level=-1,
        next_forklift_state=state,
        tracking_error=x,
        diverged=False,
        age=0,
        time=0.0,
        reset=True,
    )


def add_info_masks(info: dict[str, Any], batch: int) -> dict[str, Any]:
    """Add Gymnasium's ``"_key"`` masks (all ``True``: every sub-env reports every key), as ``SyncVectorEnv`` does.

    The masks are rows of one fresh ``(K, B)`` array: separate objects, one allocation.
    """
    masks = np.ones((len(INFO_FIELDS), batch), dtype=np.bool_)
    for row, key in enumerate(INFO_FIELDS):
        info["_" + key] = masks[row]
    return info


# --- env.spec: a horizon and JSON-able kwargs --------------------------------------------------------


def normalise_spec(spec: Any, max_episode_steps: int) -> Any:
    """The ``EnvSpec`` the envs store when ``gym.make`` / ``gym.make_vec`` hands them one.

    * ``max_episode_steps`` is the env's own horizon where the spec has none (``gym.make`` always
      hands the env a spec without one; the ``TimeLimit`` it may add agrees with the env's horizon,
      see :func:`time_limit_of_gym_make`);
    * an ``instance`` object with ``to_dict()`` (``CodesignInstance``) and an ``ArmParameters``
      ``arm`` are replaced by their JSON-able dicts, which the envs accept back, so
      ``env.spec.to_json()`` works and ``gym.make(env.spec)`` rebuilds the same env.
    """
    if spec is None:
        return None
    import dataclasses

    kwargs = dict(spec.kwargs)
    inst = kwargs.get("instance")
    if inst is not None and not isinstance(inst, Mapping) and callable(getattr(inst, "to_dict", None)):
        kwargs["instance"] = inst.to_dict()
    arm = kwargs.get("arm")
    if isinstance(arm, ArmParameters):
        kwargs["arm"] = arm_to_dict(arm)
    steps = spec.max_episode_steps if spec.max_episode_steps is not None else max_episode_steps
    return dataclasses.replace(spec, kwargs=kwargs, max_episode_steps=steps)


def arm_to_dict(arm: ArmParameters) -> dict[str, Any]:
    """``ArmParameters`` as a JSON-able dict (``ArmParameters(**d)`` rebuilds it)."""
    import dataclasses

    return {f.name: (v.tolist() if isinstance(v, np.ndarray) else v) for f in dataclasses.fields(arm) for v in [getattr(arm, f.name)]}
