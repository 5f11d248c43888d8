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
"""

from __future__ import annotations

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor

from sddc_gym.wrappers import EpisodeCostWrapper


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
