"""SB3 VecEnv wrappers for the safety cost ``info["cost"]`` (per-step violation, 0/1)."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn


class VecEpisodeCostWrapper(VecEnvWrapper):
    """Keeps the last step's costs (``last_costs``) and writes ``info["episode_cost"]`` at episode ends.

    The SB3 ``VecEnv`` counterpart of :class:`sddc_gym.wrappers.EpisodeCostWrapper` (a Gymnasium
    scalar-env wrapper) for the training stack: it writes the total only where an episode ends
    (what ``VecMonitor`` copies) and keeps its running sums in plain arrays (what an exact resume
    restores). Place it below ``VecMonitor(info_keywords=("episode_cost",))`` so the monitor CSV
    records the episode's total safety cost next to its return.

    :param venv: the vectorised env; its infos must carry ``"cost"``.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.last_costs = np.zeros(self.num_envs)
        self._running = np.zeros(self.num_envs)

    def reset(self) -> VecEnvObs:
        self._running[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([float(info.get("cost", 0.0)) for info in infos])
        self.last_costs = costs
        self._running += costs
        for i in np.flatnonzero(dones):
            infos[i]["episode_cost"] = float(self._running[i])
            self._running[i] = 0.0
        return obs, rewards, dones, infos


class CostPenaltyWrapper(VecEnvWrapper):
    """Training reward ``r - weight * info["cost"]`` (the ``ppo-penalty`` baseline).

    :param venv: the vectorised env; its infos must carry ``"cost"``.
    :param weight: fixed penalty weight ``>= 0``.
    """

    def __init__(self, venv: VecEnv, weight: float) -> None:
        if not weight >= 0.0:
            raise ValueError(f"penalty_weight: must be >= 0, got {weight!r}")
        super().__init__(venv)
        self.weight = float(weight)

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([float(info.get("cost", 0.0)) for info in infos], dtype=np.float32)
        return obs, rewards - self.weight * costs, dones, infos
