"""Wrappers for the safety cost ``info["cost"]`` of ``SDDC-ArmForklift-v0`` (per-step violation, 0/1).

* :class:`EpisodeCostWrapper` (scalar env) and :class:`VectorEpisodeCostWrapper` (Gymnasium
  vector envs: the native one and ``vectorization_mode="sync"/"async"``) sum the cost over the
  episode: ``info["episode_cost"]`` is the running sum at every step, and at the episode's last
  step ``info["episode"]["c"]`` holds the total (merged into the ``"episode"`` dict of an inner
  ``RecordEpisodeStatistics``; apply these wrappers *outside* it, which overwrites ``"episode"``).
* :class:`FlattenActionWrapper`: the env's ``MultiDiscrete([M, L])`` action (forklift action, power
  level) as one ``Discrete(M L)`` index ``a L + l`` (value-based learners such as DQN), with the inverse map.
* :class:`SafetyGymnasiumAdapter`: Safety-Gymnasium's step API, ``step`` returns
  ``(obs, reward, cost, terminated, truncated, info)``; :class:`SafetyGymnasiumVectorAdapter` the same
  for a Gymnasium vector env, with ``(num_envs,)`` arrays (Safety-Gymnasium's vector API).

Logging the episode's summed cost with Stable-Baselines3's ``Monitor`` (``Monitor(env,
info_keywords=("cost",))`` records only the last step's 0/1, because ``Monitor`` copies the
keyword's value at the step the episode ends)::

    from stable_baselines3.common.monitor import Monitor
    env = Monitor(EpisodeCostWrapper(gym.make("SDDC-ArmForklift-v0")), filename, info_keywords=("episode_cost",))

``monitor.csv`` then has an ``episode_cost`` column and ``info["episode"]["episode_cost"]`` is the
summed cost of the episode (``Monitor`` writes its own ``info["episode"]``, replacing ``"c"``).

The other order works too: SB3's ``make_vec_env(..., wrapper_class=EpisodeCostWrapper,
monitor_kwargs={"info_keywords": ("episode_cost",)})`` applies the wrapper *outside* its ``Monitor``,
which reads ``info["episode_cost"]`` at the episode end; a wrapper around an env whose
``info_keywords`` name its key therefore does the summing *below* that monitor (see
:class:`EpisodeCostWrapper`), so the monitor finds the key.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

__all__ = [
    "EpisodeCostWrapper",
    "FlattenActionWrapper",
    "SafetyGymnasiumAdapter",
    "SafetyGymnasiumVectorAdapter",
    "VectorEpisodeCostWrapper",
    "flatten_action",
    "unflatten_action",
]


def _check_key(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{field}: must be a non-empty string, got {value!r}")
    return value


class EpisodeCostWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Sum ``info[cost_key]`` over each episode of a scalar env.

    Every ``step`` sets ``info[key]`` to the cost summed since the last ``reset`` (``np.float64``,
    including this step); ``reset`` sets it to 0. On the step that ends the episode
    (``terminated or truncated``) ``info["episode"]["c"]`` is the episode's total.

    :param env: the env (its step info must hold ``cost_key``).
    :param cost_key: the per-step cost key, default ``"cost"``.
    :param key: the running-sum key, default ``"episode_cost"``.

    If ``env`` is a wrapper with ``info_keywords`` containing ``key`` (an SB3 ``Monitor``, as
    ``make_vec_env(wrapper_class=...)`` builds it), the sum is done by a second instance placed directly
    below that wrapper, and this one passes its info through (with ``episode["c"]`` added at the end).
    """

    def __init__(self, env: gym.Env, cost_key: str = "cost", key: str = "episode_cost") -> None:
        gym.utils.RecordConstructorArgs.__init__(self, cost_key=cost_key, key=key)
        gym.Wrapper.__init__(self, env)
        self.cost_key = _check_key(cost_key, "cost_key")
        self.key = _check_key(key, "key")
        self.episode_cost = 0.0
        self._below: EpisodeCostWrapper | None = None
        if isinstance(env, gym.Wrapper) and key in tuple(getattr(env, "info_keywords", ())):
            # The monitor reads info[key] when the episode ends, before this (outer) wrapper could add it.
            self._below = EpisodeCostWrapper(env.env, cost_key=cost_key, key=key)
            env.env = self._below

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the running sum."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode_cost = 0.0
        info[self.key] = np.float64(0.0)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env and add ``info[cost_key]`` to the running sum."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._below is not None:
            self.episode_cost = self._below.episode_cost
        else:
            if self.cost_key not in info:
                raise KeyError(f"EpisodeCostWrapper: the step info has no {self.cost_key!r} key (keys: {sorted(info)})")
            self.episode_cost += float(info[self.cost_key])
        info[self.key] = np.float64(self.episode_cost)
        if terminated or truncated:
            episode = dict(info.get("episode", {}))
            episode["c"] = np.float64(self.episode_cost)
            info["episode"] = episode
        return obs, reward, terminated, truncated, info


class VectorEpisodeCostWrapper(VectorWrapper):
    """Sum ``info[cost_key]`` over each sub-env's episode of a Gymnasium vector env.

    ``info[key]`` is the per-sub-env running sum (float64 ``(num_envs,)``) at every step; where a
    sub-env ends (``terminated | truncated``) ``info["episode"]["c"]`` holds its total (0 elsewhere),
    with the mask ``info["episode"]["_c"]`` and ``info["_episode"]``, as Gymnasium's
    ``RecordEpisodeStatistics`` lays out ``"r"`` and ``"l"``. Supports the ``NEXT_STEP`` autoreset
    of the native vector env and of ``SyncVectorEnv`` / ``AsyncVectorEnv`` (the autoreset step
    starts a new sum), and ``DISABLED``.

    :param env: the vector env.
    :param cost_key: the per-step cost key, default ``"cost"``.
    :param key: the running-sum key, default ``"episode_cost"``.
    """

    def __init__(self, env: VectorEnv, cost_key: str = "cost", key: str = "episode_cost") -> None:
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
            raise ValueError(f"env: autoreset mode {mode} is not supported (NEXT_STEP or DISABLED)")
        self.cost_key = _check_key(cost_key, "cost_key")
        self.key = _check_key(key, "key")
        self.episode_cost = np.zeros(self.num_envs)
        self._prev_done = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env (all sub-envs, or those in ``options["reset_mask"]``) and their running sums."""
        # VectorEnv.reset is annotated ``seed: int | None``, but Sync/AsyncVectorEnv also take a list of seeds.
        obs, info = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]  # list seeds: see above
        mask = None if options is None else options.get("reset_mask")
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.episode_cost[mask] = 0.0
        self._prev_done[mask] = False
        info[self.key] = self.episode_cost.copy()
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the env; the sums of sub-envs that autoreset on this step restart at 0."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self.cost_key not in info:
            raise KeyError(f"VectorEpisodeCostWrapper: the step info has no {self.cost_key!r} key (keys: {sorted(info)})")
        cost = np.asarray(info[self.cost_key], dtype=np.float64)
        self.episode_cost = np.where(self._prev_done, 0.0, self.episode_cost + cost)
        done = np.asarray(terminated) | np.asarray(truncated)
        info[self.key] = self.episode_cost.copy()
        if done.any():
            episode = dict(info.get("episode", {}))
            episode["c"] = np.where(done, self.episode_cost, 0.0)
            episode["_c"] = done.copy()
            info["episode"] = episode
            info["_episode"] = np.asarray(info.get("_episode", np.zeros(self.num_envs, dtype=bool))) | done
        self._prev_done = done
        return obs, reward, terminated, truncated, info


class SafetyGymnasiumAdapter(gym.Wrapper):
    """Safety-Gymnasium's API on a Gymnasium env with a cost in its info.

    ``step`` returns ``(obs, reward, cost, terminated, truncated, info)`` with
    ``cost = info[cost_key]`` (``np.float64``; the info keeps the key); ``reset`` is unchanged.
    Not a Gymnasium env any more (six-tuple), so it goes outermost.

    :param env: the env.
    :param cost_key: the per-step cost key, default ``"cost"``.
    """

    def __init__(self, env: gym.Env, cost_key: str = "cost") -> None:
        super().__init__(env)
        self.cost_key = _check_key(cost_key, "cost_key")

    def step(  # type: ignore[override]  # Safety-Gymnasium's six-tuple step, not Gymnasium's five-tuple
        self, action: Any
    ) -> tuple[Any, SupportsFloat, np.float64, bool, bool, dict[str, Any]]:
        """Step the env and split the cost out of the info."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.cost_key not in info:
            raise KeyError(f"SafetyGymnasiumAdapter: the step info has no {self.cost_key!r} key (keys: {sorted(info)})")
        return obs, reward, np.float64(info[self.cost_key]), terminated, truncated, info


class SafetyGymnasiumVectorAdapter(VectorWrapper):
    """Safety-Gymnasium's vector API on a Gymnasium vector env with a cost in its info.

    ``step`` returns ``(obs, reward, cost, terminated, truncated, info)`` with ``cost`` the float64
    ``(num_envs,)`` array ``info[cost_key]`` (the info keeps the key); ``reset`` is unchanged. Works on
    ``gym.make_vec(..., vectorization_mode="vector_entry_point" | "sync" | "async")``. Not a Gymnasium
    vector env any more (six-tuple), so it goes outermost.

    :param env: the vector env.
    :param cost_key: the per-step cost key, default ``"cost"``.
    """

    def __init__(self, env: VectorEnv, cost_key: str = "cost") -> None:
        super().__init__(env)
        self.cost_key = _check_key(cost_key, "cost_key")

    def step(  # type: ignore[override]  # Safety-Gymnasium's six-tuple step, not Gymnasium's five-tuple
        self, actions: Any
    ) -> tuple[Any, Any, np.ndarray, Any, Any, dict[str, Any]]:
        """Step the env and split the cost array out of the info."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self.cost_key not in info:
            raise KeyError(f"SafetyGymnasiumVectorAdapter: the step info has no {self.cost_key!r} key (keys: {sorted(info)})")
        cost = np.asarray(info[self.cost_key], dtype=np.float64).reshape(self.num_envs)
        return obs, reward, cost, terminated, truncated, info


def flatten_action(action: Any, nvec: Any) -> Any:
    """The flat index of a ``MultiDiscrete(nvec)`` action (row-major: ``a L + l`` for ``nvec = (M, L)``).

    :param action: the components, shape ``(..., len(nvec))``.
    :param nvec: the sizes of the components.
    """
    arr = np.asarray(action, dtype=np.int64)
    return np.ravel_multi_index(tuple(np.moveaxis(arr, -1, 0)), tuple(int(n) for n in nvec))


def unflatten_action(index: Any, nvec: Any) -> np.ndarray:
    """The inverse of :func:`flatten_action`: the components of flat indices, shape ``(..., len(nvec))``.

    :param index: flat indices in ``0 .. prod(nvec) - 1``.
    :param nvec: the sizes of the components.
    :raises ValueError: an index out of range (one line naming it).
    """
    idx = np.asarray(index, dtype=np.int64)
    size = int(np.prod(nvec))
    if idx.size and (idx.min() < 0 or idx.max() >= size):
        raise ValueError(f"action: a flat action must be in 0..{size - 1}, got {index!r}")
    return np.stack(np.unravel_index(idx, tuple(int(n) for n in nvec)), axis=-1).astype(np.int64)


class FlattenActionWrapper(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """``MultiDiscrete([M, L])`` -> ``Discrete(M L)``: flat action ``k`` is forklift action ``k // L``, power level ``k % L``.

    The env's trajectory under a seed is the same as with the un-flattened actions
    (:meth:`action` only re-indexes). :meth:`reverse_action` is the inverse map.

    :param env: an env with a ``MultiDiscrete`` action space (``SDDC-ArmForklift-v0``).
    :raises ValueError: the action space is not ``MultiDiscrete``.
    """

    def __init__(self, env: gym.Env) -> None:
        if not isinstance(env.action_space, gym.spaces.MultiDiscrete):
            raise ValueError(f"env: FlattenActionWrapper needs a MultiDiscrete action space, got {env.action_space}")
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.nvec = tuple(int(n) for n in env.action_space.nvec)
        self.action_space = gym.spaces.Discrete(int(np.prod(self.nvec)))

    def action(self, action: Any) -> np.ndarray:
        """The env's ``(a, l)`` of flat action ``action``.

        :param action: an integer in ``0 .. M L - 1``.
        """
        return unflatten_action(int(np.asarray(action).reshape(())), self.nvec)

    def reverse_action(self, action: Any) -> int:
        """The flat index of the env's action ``(a, l)``.

        :param action: the pair.
        """
        return int(flatten_action(action, self.nvec))
