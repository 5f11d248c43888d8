"""Gymnasium environments of sddc-gym.

* :class:`ArmForkliftEnv` - the scalar env (Pinocchio plant), ids ``SDDC-ArmForklift-v0``
  (profile ``proven``, ``T = 0.005 s``) and ``SDDC-ArmForklift-Paper-v0`` (profile ``paper``, ``T = 0.05 s``);
* :class:`ArmForkliftVectorEnv` - its native vector env (next-step autoreset, numba kernel);
* both build one :class:`EnvCore` (:mod:`.core`: tables, spaces, start draws, observations) from an
  :class:`EnvConfig` (:mod:`.config`: settings, the one ``T``, the horizon) and report the infos of
  :mod:`.info`; :mod:`.spec` keeps ``env.spec`` JSON-able;
* :class:`SB3VecEnvAdapter` / :func:`make_sb3_vec_env` - the vector env as a Stable-Baselines3
  ``VecEnv`` (imported lazily: importing this package does not import SB3 or torch).
"""

from __future__ import annotations

from typing import Any

from .arm_forklift import ArmForkliftEnv
from .config import (
    AGE_CAP,
    DEFAULT_PROFILE,
    EPISODE_SECONDS,
    MAX_N_SUB,
    OBS_ERROR_CLIP,
    OBS_MODES,
    PROFILES,
    EnvConfig,
    InstanceLike,
    paper_env_instance,
)
from .core import EnvCore
from .info import INFO_FIELDS
from .vector import ArmForkliftVectorEnv

ENV_ID = "SDDC-ArmForklift-v0"
PAPER_ENV_ID = "SDDC-ArmForklift-Paper-v0"

__all__ = [
    "AGE_CAP",
    "DEFAULT_PROFILE",
    "ENV_ID",
    "EPISODE_SECONDS",
    "INFO_FIELDS",
    "MAX_N_SUB",
    "OBS_ERROR_CLIP",
    "OBS_MODES",
    "PAPER_ENV_ID",
    "PROFILES",
    "ArmForkliftEnv",
    "ArmForkliftVectorEnv",
    "EnvConfig",
    "EnvCore",
    "InstanceLike",
    "SB3VecEnvAdapter",
    "make_sb3_vec_env",
    "paper_env_instance",
]


def __getattr__(name: str) -> Any:
    if name in ("SB3VecEnvAdapter", "make_sb3_vec_env"):
        from . import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
