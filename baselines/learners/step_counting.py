"""Counting what the env shows, step by step: the part both model-estimating learners share.

``model-based`` and ``ppo-certificate-mf`` estimate the forklift transitions and the outages from the
env's per-step info only. SB3 calls ``_update_info_buffer`` after every env step of a rollout; this
mixin hooks it there, so each learner keeps SB3's own rollout loop.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from sddc_gym.envs.sb3 import SB3VecEnvAdapter

from .model_estimate import ModelCounts


class StepCounting:
    """Mixin (before the SB3 algorithm in the bases): count every step's transition and outage into ``model_counts``.

    :cvar learner_name: the learner's registry name, for the error when the env is not built on
        :class:`~sddc_gym.envs.sb3.SB3VecEnvAdapter` (the only env whose per-step info this reads).
    :cvar needs_step_cost: whether the per-step cost must be in the info (``model-based`` estimates the cost
        from it; ``ppo-certificate-mf`` does not use it).
    """

    learner_name: ClassVar[str] = "this learner"
    needs_step_cost: ClassVar[bool] = False
    env: Any
    model_counts: ModelCounts
    _adapter: SB3VecEnvAdapter | None
    _new_episode: np.ndarray | None

    def _find_adapter(self) -> SB3VecEnvAdapter:
        env: Any = self.env
        while not isinstance(env, SB3VecEnvAdapter):
            if not hasattr(env, "venv"):
                raise ValueError(f"env: {self.learner_name} needs a training env built on SB3VecEnvAdapter (its per-step info)")
            env = env.venv
        return env

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        """SB3 calls this after every env step of a rollout: count the step (what the env's info shows)."""
        super()._update_info_buffer(infos, dones)  # type: ignore[misc]  # the SB3 algorithm after this mixin
        if self._adapter is None:
            self._adapter = self._find_adapter()
        info = self._adapter.last_info
        if not info or "next_forklift_state" not in info:
            return
        s = np.asarray(info["forklift_state"])
        if self._new_episode is None or self._new_episode.shape != s.shape:
            self._new_episode = np.ones(s.shape, dtype=bool)
        if self._new_episode.any():
            self.model_counts.update_initial(s[self._new_episode])
        cost = info["step_cost"] if self.needs_step_cost else info.get("step_cost")
        self.model_counts.update(s, info["forklift_action"], info["power_level"], info["next_forklift_state"], info["outage"], cost)
        self._new_episode = np.zeros(s.shape, dtype=bool) if dones is None else np.asarray(dones, dtype=bool).copy()
