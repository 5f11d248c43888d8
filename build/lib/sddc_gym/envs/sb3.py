"""Stable-Baselines3 ``VecEnv`` view of :class:`~sddc_gym.envs.vector.ArmForkliftVectorEnv`.

SB3 does not accept Gymnasium vector envs; its ``VecEnv`` contract differs in two ways, both
handled here without a Python loop over sub-envs on the common path:

* **same-step autoreset**: when a sub-env ends, ``step_wait`` returns ``done = True`` and the
  *first observation of the next episode*; the last observation goes to
  ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` tells truncation
  from termination (what ``DummyVecEnv`` does);
* ``infos`` is a list of dicts. Only sub-envs that ended get keys by default; the batched
  per-step info of the vector env (``cost``, ``delivered``, ...) is always available as arrays in
  :attr:`SB3VecEnvAdapter.last_info`, and ``info_keys`` copies chosen keys into every dict
  (costs a Python loop over envs per key; leave it empty for speed).

Wrap with ``stable_baselines3.common.vec_env.VecMonitor`` to get episode returns in the logs.

Seeding: :meth:`seed` (or ``reset`` after ``seed``) seeds the single generator of the underlying
vector env with the first seed of the list; the sub-envs draw from that one stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from .vector import ArmForkliftVectorEnv


class SB3VecEnvAdapter(VecEnv):
    """Present an :class:`ArmForkliftVectorEnv` as an SB3 ``VecEnv`` (fast path for training).

    :param venv: the native vector env (owned by the adapter from now on).
    :param info_keys: keys of the vector env's info to copy into every per-env info dict.
    """

    def __init__(self, venv: ArmForkliftVectorEnv, info_keys: Sequence[str] = ()) -> None:
        if not isinstance(venv, ArmForkliftVectorEnv):
            raise ValueError(f"venv: must be an ArmForkliftVectorEnv, got {type(venv).__name__}")
        self.venv = venv
        self.info_keys = tuple(info_keys)
        self._actions: np.ndarray | None = None
        self._delivered: np.ndarray | None = None
        self.last_info: dict[str, np.ndarray] = {}
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    # --- core ----------------------------------------------------------------------------------

    def reset(self) -> np.ndarray:
        """Reset all sub-envs; uses the seed/options set by :meth:`seed` / :meth:`set_options` once."""
        seed = self._seeds[0]
        options = self._options[0] or None
        obs, _ = self.venv.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray, delivered: np.ndarray | None = None) -> None:
        """Store the actions (shape ``(num_envs, 2)``); ``delivered`` is the testing hook of the vector env."""
        self._actions = np.asarray(actions).reshape(self.num_envs, 2)
        self._delivered = delivered

    def step_wait(self) -> VecEnvStepReturn:
        """Advance, then reset every ended sub-env in the same call (SB3 semantics)."""
        if self._actions is None:
            raise RuntimeError("step_async must be called before step_wait")
        venv = self.venv
        reward, terminated, truncated, info = venv.advance(self._actions, self._delivered)
        self._actions = self._delivered = None
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for key in self.info_keys:
            for d, v in zip(infos, info[key].tolist()):
                d[key] = v
        if dones.any():
            final_obs = venv.observations()
            done_idx = np.flatnonzero(dones)
            venv.reset_envs(dones)
            for i in done_idx.tolist():
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i])
        self.last_info = info
        return venv.observations(), reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # --- attribute plumbing ----------------------------------------------------------------------

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute, once per requested index (all sub-envs share it)."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the vector env (shared by all sub-envs; ``indices`` is ignored)."""
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        """Call a method of the vector env once; its result is repeated per requested index."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Sub-envs are never wrapped."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)


def make_sb3_vec_env(num_envs: int = 8, seed: int | None = None, info_keys: Sequence[str] = (), **env_kwargs: Any) -> SB3VecEnvAdapter:
    """Build the native vector env and its SB3 adapter in one call.

    :param num_envs: number of sub-envs.
    :param seed: seed applied at the first ``reset``.
    :param info_keys: see :class:`SB3VecEnvAdapter`.
    :param env_kwargs: arguments of :class:`ArmForkliftVectorEnv`.
    """
    adapter = SB3VecEnvAdapter(ArmForkliftVectorEnv(num_envs=num_envs, **env_kwargs), info_keys=info_keys)
    if seed is not None:
        adapter.seed(seed)
    return adapter
