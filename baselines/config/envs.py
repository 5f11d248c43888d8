"""Instances and environments for training and evaluation (the paper instance under a certificate profile).

Training stack (SB3): ``SB3VecEnvAdapter`` (copies ``info["cost"]`` into the per-env infos)
-> :class:`~baselines.config.wrappers.VecEpisodeCostWrapper` -> ``VecMonitor`` (monitor CSV with
``episode_cost``) -> :class:`~baselines.config.wrappers.CostPenaltyWrapper` for ``ppo-penalty``
only, so the monitor always logs the true return. Evaluation uses the native
:class:`~sddc_gym.envs.vector.ArmForkliftVectorEnv` directly (no autoreset).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, TypeGuard

from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sddc_gym.certificate import CERT_TOL, DEFAULT_PROFILE, NORM_MODES, PROFILE_NAMES, SafetyConstants, get_norm, get_profile
from sddc_gym.certificate.core import NormMode
from sddc_gym.certificate.estimate import estimate_constants
from sddc_gym.envs import OBS_MODES
from sddc_gym.envs.sb3 import SB3VecEnvAdapter
from sddc_gym.envs.vector import ArmForkliftVectorEnv
from sddc_gym.model import CodesignInstance, paper_instance

from .wrappers import CostPenaltyWrapper, VecEpisodeCostWrapper

CONSTANTS: tuple[str, ...] = ("default", "estimated")


@lru_cache(maxsize=1)
def _estimated_constants() -> SafetyConstants:
    # Deterministic (seed 0) and a few seconds: cached per process.
    return estimate_constants().constants


def _is_norm_mode(norm: str) -> TypeGuard[NormMode]:
    """Whether ``norm`` is a certificate norm (what :func:`sddc_gym.certificate.check_norm` accepts)."""
    return norm in NORM_MODES


def make_instance(
    T: float | None = None,
    constants: str = "default",
    profile: str = DEFAULT_PROFILE,
    norm: str | None = None,
) -> CodesignInstance:
    """The paper's co-design instance under a certificate profile (docs/certificate.md, section 6).

    :param T: transmission interval in seconds, ``> 0``; ``None``: the profile's (``proven``: 0.015 s,
        ``proven-emulation``: 0.005 s, ``paper``: 0.05 s).
    :param constants: ``"default"`` (the profile's constants: proven bounds for ``proven``, the paper's
        L1 = L2 = 5, gamma1 = w_bar = 1 for ``paper``) or ``"estimated"`` (measured on the arm by
        :func:`sddc_gym.certificate.estimate.estimate_constants`; an estimate, not a proof).
    :param profile: one of :data:`~sddc_gym.certificate.PROFILE_NAMES` (default ``"proven"``).
    :param norm: certificate norm (``None``: the profile's); another norm than the profile's drops its bound level.
    :raises ValueError: unknown profile, constants or norm, or a bad ``T`` (one line naming it).
    """
    if constants not in CONSTANTS:
        raise ValueError(f"constants: must be one of {CONSTANTS}, got {constants!r}")
    if profile not in PROFILE_NAMES:
        raise ValueError(f"profile: must be one of {PROFILE_NAMES}, got {profile!r}")
    if norm is not None and not _is_norm_mode(norm):
        raise ValueError(f"norm: must be one of {NORM_MODES}, got {norm!r}")
    if constants == "estimated":
        used = get_norm(norm if norm is not None else get_profile(profile).norm)
        if not used.uses_constants:
            raise ValueError(
                f"constants: 'estimated' replaces Theorem 1's constants, which norm {used.name!r} (profile {profile!r}) does not use; "
                "take profile 'proven-emulation' or 'paper'"
            )
    safety = _estimated_constants() if constants == "estimated" else None
    return paper_instance(T=T, norm=norm, safety=safety, profile=profile)


def certifiable(instance: CodesignInstance) -> tuple[bool, float]:
    """Whether some policy pair is certified at the instance's ``T``, and the largest certifiable ``T``.

    :param instance: the co-design instance.
    :return: ``(threshold >= least kappa, largest T whose threshold admits the least kappa)`` (0.0: none).
    """
    from sddc_gym.codesign import least_kappa

    k_min = least_kappa(instance)[0]
    return bool(k_min <= instance.threshold + CERT_TOL), float(instance.mati_of(k_min))


def check_obs_mode(obs_mode: str) -> str:
    """Return ``obs_mode`` if valid, else raise a one-line ``ValueError``.

    :param obs_mode: ``"full"`` or ``"forklift"``.
    """
    if obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode: must be one of {', '.join(OBS_MODES)}, got {obs_mode!r}")
    return obs_mode


def make_vector_env(instance: CodesignInstance, num_envs: int, obs_mode: str, **env_kwargs: Any) -> ArmForkliftVectorEnv:
    """The native vector env on ``instance`` (its ``T``).

    :param instance: the co-design instance.
    :param num_envs: number of sub-envs.
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param env_kwargs: further ``ArmForkliftVectorEnv`` arguments (``n_sub``, ...); ``r_safe`` defaults to the
        instance's and the horizon to the env's ``ceil(8 s / T)``.
    """
    env_kwargs.setdefault("r_safe", instance.r_safe)
    return ArmForkliftVectorEnv(num_envs=num_envs, instance=instance, T=instance.T, obs_mode=check_obs_mode(obs_mode), **env_kwargs)


def make_train_env(
    instance: CodesignInstance,
    n_envs: int,
    obs_mode: str,
    seed: int,
    monitor_path: str | Path | None = None,
    penalty_weight: float | None = None,
    append_monitor: bool = False,
    **env_kwargs: Any,
) -> VecEnv:
    """The SB3 training env (see module docstring).

    :param instance: the co-design instance.
    :param n_envs: number of parallel sub-envs.
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param seed: seed of the env's generator (applied at the first reset).
    :param monitor_path: monitor CSV file (``None``: no file).
    :param penalty_weight: if set, train on ``r - penalty_weight * cost``.
    :param append_monitor: append to an existing monitor CSV (a resumed run) instead of starting it afresh.
    :param env_kwargs: further ``ArmForkliftVectorEnv`` arguments.
    """
    adapter = SB3VecEnvAdapter(make_vector_env(instance, n_envs, obs_mode, **env_kwargs), info_keys=("cost",))
    adapter.seed(int(seed))
    monitor = VecMonitor(VecEpisodeCostWrapper(adapter), filename=None, info_keywords=("episode_cost",))
    if monitor_path is not None:
        from stable_baselines3.common.monitor import ResultsWriter

        # VecMonitor always truncates its file; a resumed run appends to its history instead.
        append = append_monitor and Path(monitor_path).is_file()
        monitor.results_writer = ResultsWriter(
            str(monitor_path),
            header={"t_start": monitor.t_start, "env_id": "None"},
            extra_keys=("episode_cost",),
            override_existing=not append,
        )
    env: VecEnv = monitor
    if penalty_weight is not None:
        env = CostPenaltyWrapper(env, penalty_weight)
    return env
