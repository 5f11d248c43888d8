"""RL Baselines3 Zoo support: log the per-episode safety cost in the zoo's monitor CSVs.

The zoo builds its envs with SB3's ``make_vec_env``, which wraps every env in ``Monitor``
FIRST and applies the yaml's ``env_wrapper`` AFTER (outside) it. So with
``env_wrapper: sddc_gym.wrappers.EpisodeCostWrapper`` the Monitor sees the raw env's info, which
has the step ``cost`` but no ``episode_cost``, and ``monitor_kwargs: {info_keywords:
[episode_cost]}`` fails with ``KeyError: 'episode_cost'`` at the first episode end.

:func:`episode_cost_monitor` is an ``env_wrapper`` that puts the order right: it takes the
Monitor ``make_vec_env`` made, drops it, and returns ``Monitor(EpisodeCostWrapper(env))`` writing
the same file (``<log folder>/<rank>.monitor.csv``) with the same ``info_keywords``. Use it in
the zoo yaml (``baselines/configs/zoo/ppo.yml``)::

    env_wrapper: baselines.config.zoo.episode_cost_monitor
    monitor_kwargs: "dict(info_keywords=('episode_cost',))"

:func:`zoo_configs` validates such a file with the baselines' config type (``tests/test_zoo.py``).
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml
from stable_baselines3.common.monitor import Monitor

from sddc_gym.wrappers import EpisodeCostWrapper

from .schema import CONFIG_DIR, BaselineConfig, parse_config


def episode_cost_monitor(env: gym.Env, cost_key: str = "cost", key: str = "episode_cost") -> gym.Env:
    """``Monitor(EpisodeCostWrapper(env))`` in place of ``EpisodeCostWrapper(Monitor(env))`` (see module docstring).

    :param env: what ``make_vec_env`` built: ``Monitor(raw env)`` (anything else is wrapped as is, with a Monitor outside).
    :param cost_key: the per-step cost key of the env's info.
    :param key: the running episode-cost key the Monitor logs (added to its ``info_keywords`` if missing).
    :return: the re-ordered env; at episode end its info holds ``episode_cost`` (the summed cost) and
        ``episode`` (``r``, ``l``, ``t``, ``episode_cost``).
    """
    filename: str | None = None
    info_keywords: tuple[str, ...] = ()
    kwargs: dict = {}
    if isinstance(env, Monitor):
        if env.results_writer is not None:
            filename = env.results_writer.file_handler.name
            env.results_writer.close()
        info_keywords = tuple(env.info_keywords)
        kwargs = {"allow_early_resets": env.allow_early_resets, "reset_keywords": tuple(env.reset_keywords)}
        env = env.env
    if key not in info_keywords:
        info_keywords = (*info_keywords, key)
    return Monitor(EpisodeCostWrapper(env, cost_key=cost_key, key=key), filename=filename, info_keywords=info_keywords, **kwargs)


#: The shipped RL Zoo file (keyed by env id, as the zoo wants).
ZOO_CONFIG = CONFIG_DIR / "zoo" / "ppo.yml"
#: Keys the zoo consumes itself (rl_zoo3's ExperimentManager); the others are SB3 PPO arguments.
ZOO_ONLY = ("normalize", "monitor_kwargs", "env_kwargs", "frame_stack", "env_wrapper", "vec_env_wrapper", "callback")


def _zoo_value(text: Any) -> Any:
    """A zoo value: a string ``"dict(k=literal, ...)"`` (which the zoo evaluates) as the dict, else the value as is.

    :param text: the YAML value.
    """
    if not isinstance(text, str) or not text.startswith("dict("):
        return text
    call = ast.parse(text, mode="eval").body
    if not isinstance(call, ast.Call) or call.args:
        raise ValueError(f"not a dict(key=value, ...) call: {text!r}")
    return {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}


def zoo_configs(path: str | Path = ZOO_CONFIG, alpha: float = 0.8) -> dict[str, BaselineConfig]:
    """Every entry of an RL Zoo PPO file as a validated ``ppo`` :class:`~baselines.config.schema.BaselineConfig`.

    The zoo keys an entry by env id and puts SB3's arguments next to its own (:data:`ZOO_ONLY`, set
    aside here); ``n_timesteps`` may be a float (``!!float 2e5``). The zoo does not force ``gamma``,
    so the file must set it, to the instance's ``alpha``.

    :param path: the zoo file.
    :param alpha: the discount the file's ``gamma`` must equal.
    :raises ValueError: one line naming the entry and the key.
    """
    data = yaml.safe_load(Path(path).read_text())
    if not isinstance(data, dict):
        raise ValueError(f"config: {path} must hold a mapping of env ids")
    out = {}
    for env_id, entry in data.items():
        where = f"{path} [{env_id}]"
        if not isinstance(entry, dict):
            raise ValueError(f"config: {where} must be a mapping")
        sb3 = {k: _zoo_value(v) for k, v in entry.items() if k not in (*ZOO_ONLY, "policy", "n_envs", "n_timesteps", "gamma")}
        if entry.get("gamma") != alpha:
            raise ValueError(f"config: {where}: gamma: must be the instance's alpha {alpha}, got {entry.get('gamma')!r}")
        steps = entry.get("n_timesteps")
        top = {k: entry[k] for k in ("policy", "n_envs") if k in entry}
        if isinstance(steps, float) and steps.is_integer():
            steps = int(steps)
        out[env_id] = parse_config({**top, "n_timesteps": steps, "hyperparams": sb3}, "ppo", where)
    return out
