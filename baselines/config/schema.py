"""Baseline configurations: one validated type for the YAML files (``baselines/configs/<algo>.yaml``).

A config file is a mapping with these keys (every one optional but ``algo``'s value must match)::

    algo: ppo-certificate        # the baseline (baselines.learners.registry.ALGOS)
    policy: MlpPolicy            # SB3 policy name
    n_envs: 8                    # parallel sub-envs
    n_timesteps: 60000           # environment steps per run
    checkpoint_freq: 10000       # timesteps between checkpoints (learning curves)
    hyperparams: {...}           # keyword arguments of SB3's PPO (n_steps, batch_size, policy_kwargs, ...)
    learner: {...}               # the baseline's own options (its dataclass in baselines.learners.registry)

:func:`load_config` returns a frozen :class:`BaselineConfig`. Unknown keys are one-line errors naming
the key and where it is (``hyperparams.n_step``, ``learner.cert_penalt``); a learner option put
under ``hyperparams`` or at the top level is told where it goes. ``gamma`` is never taken from a
file: it is forced to the instance's ``alpha`` (docs/model.md, section 5). The defaults live in the
dataclasses (:class:`BaselineConfig` here, the learners' options in the registry); the shipped YAML
files and docs/baselines.md quote them, and ``tests/test_config.py`` fails if they disagree.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from ..learners.registry import ALGOS, learner

__all__ = ["ALGOS", "CONFIG_DIR", "BaselineConfig", "check_algo", "default_config_path", "load_config", "parse_config"]

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
#: SB3 PPO arguments a config cannot set: the run sets them (``gamma`` is the instance's ``alpha``).
RESERVED = ("policy", "env", "gamma", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model")


def check_algo(algo: str) -> str:
    """Return ``algo`` if it names a baseline, else raise a one-line ``ValueError``.

    :param algo: a baseline name, one of :data:`ALGOS`.
    """
    learner(algo)
    return algo


def default_config_path(algo: str) -> Path:
    """The shipped YAML file of a baseline.

    :param algo: a baseline name.
    """
    return CONFIG_DIR / f"{check_algo(algo)}.yaml"


@lru_cache(maxsize=8)
def sb3_arguments(base: str = "stable_baselines3:PPO") -> frozenset[str]:
    """The keyword arguments of an SB3 algorithm a config may set (all but :data:`RESERVED`).

    :param base: ``"module:Class"`` (a learner's ``sb3_base``; default SB3's ``PPO``).
    """
    import importlib

    module, name = base.split(":")
    cls = getattr(importlib.import_module(module), name)
    return frozenset(inspect.signature(cls.__init__).parameters) - {"self", *RESERVED}


def ppo_arguments() -> frozenset[str]:
    """The keyword arguments of SB3's ``PPO`` a config may set (all but :data:`RESERVED`)."""
    return sb3_arguments("stable_baselines3:PPO")


@dataclass(frozen=True)
class BaselineConfig:
    """A validated baseline config (module docstring); build it with :func:`parse_config` or :func:`load_config`.

    :param algo: the baseline.
    :param policy: SB3 policy name.
    :param n_envs: parallel sub-envs, ``>= 1``.
    :param n_timesteps: environment steps per run, ``>= 1``.
    :param checkpoint_freq: timesteps between checkpoints, ``>= 1``.
    :param hyperparams: SB3 ``PPO`` keyword arguments (names checked; values checked when the model is built).
    :param options: the learner's options dataclass (its registry entry's ``options``).
    """

    algo: str
    policy: str = "MlpPolicy"
    n_envs: int = 8
    n_timesteps: int = 60_000
    checkpoint_freq: int = 10_000
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    options: Any = None

    def env_kwargs(self) -> dict[str, Any]:
        """Extra training-env arguments of the learner (``penalty_weight`` of ``ppo-penalty``)."""
        return learner(self.algo).env_kwargs(self.options)

    def with_hyperparams(self, **changes: Any) -> BaselineConfig:
        """A copy with some SB3 arguments changed (names checked as in a file).

        :param changes: SB3 ``PPO`` keyword arguments.
        """
        return parse_config({**self.to_dict(), "hyperparams": {**self.hyperparams, **changes}}, self.algo)

    def with_learner(self, **changes: Any) -> BaselineConfig:
        """A copy with some learner options changed (names and types checked as in a file).

        :param changes: the learner's options.
        """
        return parse_config({**self.to_dict(), "learner": {**self._learner_dict(), **changes}}, self.algo)

    def replace(self, **changes: Any) -> BaselineConfig:
        """A copy with top-level fields changed (``n_envs``, ``n_timesteps``, ``checkpoint_freq``, ``policy``).

        :param changes: top-level fields.
        """
        return parse_config({**self.to_dict(), **changes}, self.algo)

    def _learner_dict(self) -> dict[str, Any]:
        out = {}
        for f in dataclasses.fields(self.options):
            value = getattr(self.options, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def to_dict(self) -> dict[str, Any]:
        """The config as plain YAML data (what a run folder's ``config.yaml`` starts with)."""
        return {
            "algo": self.algo,
            "policy": self.policy,
            "n_envs": self.n_envs,
            "n_timesteps": self.n_timesteps,
            "checkpoint_freq": self.checkpoint_freq,
            "hyperparams": dict(self.hyperparams),
            "learner": self._learner_dict(),
        }


TOP_LEVEL_KEYS = tuple(f.name for f in dataclasses.fields(BaselineConfig) if f.name != "options") + ("learner",)


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """``value`` as the option's type (int -> float where a float is wanted; a list -> a tuple), or a one-line error.

    :param value: the YAML value.
    :param hint: the field's type.
    :param where: the key's place, for the error.
    """
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(value, inner, where)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ValueError(f"{where}: must be true or false, got {value!r}")
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ValueError(f"{where}: must be an integer, got {value!r}")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise ValueError(f"{where}: must be a number, got {value!r}")
    if hint is str:
        if isinstance(value, str):
            return value
        raise ValueError(f"{where}: must be a string, got {value!r}")
    if typing.get_origin(hint) is tuple:
        if isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return tuple(value)
        raise ValueError(f"{where}: must be a list of integers, got {value!r}")
    raise TypeError(f"{where}: unsupported option type {hint!r}")  # pragma: no cover - a registry bug


def _options(algo: str, data: Any, where: str) -> Any:
    """The learner's options dataclass from the ``learner:`` mapping.

    :param algo: the baseline.
    :param data: the mapping (``None``: the defaults).
    :param where: the file, for the errors.
    """
    entry = learner(algo)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"config: {where}: learner must be a mapping, got {type(data).__name__}")
    names = entry.option_names()
    hints = typing.get_type_hints(entry.options)
    values = {}
    for key, value in data.items():
        if key not in names:
            known = f" (known: {', '.join(names)})" if names else f" ({algo} has no options)"
            raise ValueError(f"config: {where}: learner.{key}: unknown {algo} option{known}")
        values[key] = _coerce(value, hints[key], f"config: {where}: learner.{key}")
    return entry.options(**values)


def parse_config(data: Any, algo: str, where: str = "config") -> BaselineConfig:
    """Validate a config mapping.

    :param data: the parsed YAML.
    :param algo: the baseline it is for; ``data["algo"]``, if present, must match.
    :param where: the file's name, for the errors.
    :raises ValueError: one line naming the key and its place.
    """
    entry = learner(check_algo(algo))
    if not isinstance(data, dict):
        raise ValueError(f"config: {where} must hold a mapping")
    if data.get("algo", algo) != algo:
        raise ValueError(f"config: {where} is for algo {data.get('algo')!r}, not {algo!r}")
    options = entry.option_names()
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            hint = f"; a {algo} option goes under learner:" if key in options else f" (known: {', '.join(TOP_LEVEL_KEYS)})"
            raise ValueError(f"config: {where}: {key}: unknown top-level key{hint}")
    hyper = data.get("hyperparams") or {}
    if not isinstance(hyper, dict):
        raise ValueError(f"config: {where}: hyperparams must be a mapping, got {type(hyper).__name__}")
    for key in hyper:
        if key == "gamma":
            raise ValueError(f"config: {where}: hyperparams.gamma: not settable, it is forced to the instance's alpha")
        if key in options:
            raise ValueError(f"config: {where}: hyperparams.{key}: a {algo} option, not an SB3 one; put it under learner:")
        if key not in sb3_arguments(entry.sb3_base):
            base = entry.sb3_base.replace(":", " ")
            raise ValueError(f"config: {where}: hyperparams.{key}: not a keyword argument of {base}")
    defaults = BaselineConfig(algo)
    top: dict[str, Any] = {}
    for key in ("n_envs", "n_timesteps", "checkpoint_freq"):
        value = data.get(key, getattr(defaults, key))
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"config: {where}: {key}: must be a positive integer, got {value!r}")
        top[key] = value
    policy = data.get("policy", defaults.policy)
    if not isinstance(policy, str):
        raise ValueError(f"config: {where}: policy: must be a string, got {policy!r}")
    return BaselineConfig(algo, policy, hyperparams=dict(hyper), options=_options(algo, data.get("learner"), where), **top)


def load_config(algo: str, path: str | Path | None = None) -> BaselineConfig:
    """Read and validate a baseline config.

    :param algo: the baseline the config is for; the file's ``algo`` key must match.
    :param path: a YAML file; ``None`` reads the shipped default.
    :raises ValueError: missing/unreadable file, bad YAML, wrong ``algo``, unknown keys, ``gamma`` set, a bad value.
    """
    check_algo(algo)
    p = Path(path) if path is not None else default_config_path(algo)
    try:
        data = yaml.safe_load(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"config: file not found: {p}") from None
    except IsADirectoryError:
        raise ValueError(f"config: {p} is a folder, not a YAML file") from None
    except OSError as exc:
        raise ValueError(f"config: cannot read {p} ({exc.strerror or type(exc).__name__})") from None
    except UnicodeDecodeError:
        raise ValueError(f"config: {p} is not a text file") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"config: {p} is not valid YAML ({str(exc).splitlines()[0]})") from None
    return parse_config(data, algo, str(p))
