"""Baseline configurations: one RL-Zoo-style YAML file per baseline (``baselines/configs/<algo>.yaml``).

A config is a mapping with ``algo``, ``policy``, ``n_envs``, ``n_timesteps``,
``checkpoint_freq``, optional algorithm-level keys (``penalty_weight``) and
``hyperparams`` (keyword arguments of the SB3 algorithm class). ``gamma`` is never
taken from a file: it is forced to the instance's ``alpha`` (docs/model.md, section 5).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

#: The baselines, in the order they are reported.
ALGOS: tuple[str, ...] = ("ppo", "ppo-penalty", "ppo-lagrangian", "ppo-certificate", "ppo-certificate-mf")
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
TOP_LEVEL_KEYS = {"algo", "policy", "n_envs", "n_timesteps", "checkpoint_freq", "penalty_weight", "hyperparams"}


def check_algo(algo: str) -> str:
    """Return ``algo`` if it names a baseline, else raise a one-line ``ValueError``.

    :param algo: a baseline name, one of :data:`ALGOS`.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo: must be one of {', '.join(ALGOS)}, got {algo!r}")
    return algo


def default_config_path(algo: str) -> Path:
    """The shipped YAML file of a baseline.

    :param algo: a baseline name.
    """
    return CONFIG_DIR / f"{check_algo(algo)}.yaml"


def load_config(algo: str, path: str | Path | None = None) -> dict[str, Any]:
    """Read and validate a baseline config.

    :param algo: the baseline the config is for; the file's ``algo`` key must match.
    :param path: a YAML file; ``None`` reads the shipped default.
    :raises ValueError: missing/unreadable file, bad YAML, wrong ``algo``, unknown keys, ``gamma`` set.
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
    if not isinstance(data, dict):
        raise ValueError(f"config: {p} must hold a mapping")
    if data.get("algo", algo) != algo:
        raise ValueError(f"config: {p} is for algo {data.get('algo')!r}, not {algo!r}")
    unknown = sorted(set(data) - TOP_LEVEL_KEYS)
    if unknown:
        raise ValueError(f"config: {p} has unknown key(s) {', '.join(unknown)}")
    cfg = copy.deepcopy(data)
    cfg["algo"] = algo
    cfg.setdefault("policy", "MlpPolicy")
    cfg.setdefault("n_envs", 8)
    cfg.setdefault("n_timesteps", 50_000)
    cfg.setdefault("checkpoint_freq", 10_000)
    if not isinstance(cfg.get("hyperparams") or {}, dict):
        raise ValueError(f"config: {p}: hyperparams must be a mapping, got {type(cfg['hyperparams']).__name__}")
    cfg["hyperparams"] = dict(cfg.get("hyperparams") or {})
    if not isinstance(cfg["policy"], str):
        raise ValueError(f"config: {p}: policy must be a string, got {cfg['policy']!r}")
    if "gamma" in cfg["hyperparams"]:
        raise ValueError(f"config: {p} sets gamma; it is forced to the instance's alpha")
    if algo == "ppo-penalty":
        cfg.setdefault("penalty_weight", 10.0)
    elif "penalty_weight" in cfg:
        raise ValueError(f"config: penalty_weight only applies to ppo-penalty, not {algo}")
    for key in ("n_envs", "n_timesteps", "checkpoint_freq"):
        if not isinstance(cfg[key], int) or isinstance(cfg[key], bool) or cfg[key] < 1:
            raise ValueError(f"config: {key} must be a positive integer, got {cfg[key]!r}")
    return cfg
