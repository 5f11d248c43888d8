"""Environment construction for training and evaluation (the paper instance by default).

Training stack (SB3): ``SB3VecEnvAdapter`` (copies ``info["cost"]`` into the per-env infos)
-> :class:`~baselines.wrappers.EpisodeCostWrapper` -> ``VecMonitor`` (monitor CSV with
``episode_cost``) -> :class:`~baselines.wrappers.CostPenaltyWrapper` for ``ppo-penalty``
only, so the monitor always logs the true return. Evaluation uses the native
:class:`~sddc_gym.envs.vector.ArmForkliftVectorEnv` directly (no autoreset).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sddc_gym.certificate import SafetyConstants
from sddc_gym.codesign.problem import CodesignInstance, paper_instance
from sddc_gym.certificate.estimate import estimate_constants
from sddc_gym.envs.sb3 import SB3VecEnvAdapter
from sddc_gym.envs.vector import ArmForkliftVectorEnv

from .wrappers import CostPenaltyWrapper, EpisodeCostWrapper

OBS_MODES: tuple[str, ...] = ("full", "forklift")


CONSTANTS: tuple[str, ...] = ("default", "estimated")


@lru_cache(maxsize=1)
def _estimated_constants() -> SafetyConstants:
    # Deterministic (seed 0) and a few seconds: cached per process.
    return estimate_constants().constants


def make_instance(T: float = 0.05, constants: str = "default") -> CodesignInstance:
    """The paper's co-design instance at transmission interval ``T`` (aggregated norm).

    :param T: transmission interval in seconds, ``> 0``.
    :param constants: certificate constants: ``"default"`` (MODEL.md's L1 = L2 = 5,
        gamma1 = w_bar = 1) or ``"estimated"`` (measured on the arm by
        :func:`sddc_gym.certificate.estimate.estimate_constants`; certifies only T below about 0.0156 s).
    """
    if constants not in CONSTANTS:
        raise ValueError(f"constants: must be one of {CONSTANTS}, got {constants!r}")
    return paper_instance(T=T, safety=_estimated_constants() if constants == "estimated" else None)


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
    :param env_kwargs: further ``ArmForkliftVectorEnv`` arguments (``n_sub``, ``r_safe``, ...).
    """
    return ArmForkliftVectorEnv(num_envs=num_envs, instance=instance, T=instance.T, obs_mode=check_obs_mode(obs_mode), **env_kwargs)


def make_train_env(
    instance: CodesignInstance,
    n_envs: int,
    obs_mode: str,
    seed: int,
    monitor_path: str | Path | None = None,
    penalty_weight: float | None = None,
    **env_kwargs: Any,
) -> VecEnv:
    """The SB3 training env (see module docstring).

    :param instance: the co-design instance.
    :param n_envs: number of parallel sub-envs.
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param seed: seed of the env's generator (applied at the first reset).
    :param monitor_path: monitor CSV file (``None``: no file).
    :param penalty_weight: if set, train on ``r - penalty_weight * cost``.
    :param env_kwargs: further ``ArmForkliftVectorEnv`` arguments.
    """
    adapter = SB3VecEnvAdapter(make_vector_env(instance, n_envs, obs_mode, **env_kwargs), info_keys=("cost",))
    adapter.seed(int(seed))
    env: VecEnv = VecMonitor(EpisodeCostWrapper(adapter), filename=None if monitor_path is None else str(monitor_path), info_keywords=("episode_cost",))
    if penalty_weight is not None:
        env = CostPenaltyWrapper(env, penalty_weight)
    return env
