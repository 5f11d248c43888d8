"""``recurrent-ppo``: sb3-contrib's ``RecurrentPPO`` (``MlpLstmPolicy``) whose LSTM states at the rollout boundary are
part of the resume state (its own module: only this learner needs sb3-contrib)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy


class ResumableRecurrentPPO(RecurrentPPO):
    """sb3-contrib's ``RecurrentPPO``; the LSTM states at the rollout boundary are part of the resume state.

    ``"MlpPolicy"`` (every config's default policy name) means sb3-contrib's ``MlpLstmPolicy`` here.

    :param policy: ``"MlpPolicy"`` or ``"MlpLstmPolicy"`` (the same LSTM actor-critic).
    :param env: the training VecEnv.
    :param kwargs: ``RecurrentPPO`` arguments.
    """

    policy_aliases: ClassVar[dict[str, type[Any]]] = {**RecurrentPPO.policy_aliases, "MlpPolicy": RecurrentActorCriticPolicy}

    def extra_state(self) -> dict[str, Any]:
        """The actor's and critic's LSTM states ``(h, c)`` (arrays)."""
        states = getattr(self, "_last_lstm_states", None)
        if states is None:
            return {}
        return {"pi": [t.detach().cpu().numpy().copy() for t in states.pi], "vf": [t.detach().cpu().numpy().copy() for t in states.vf]}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`.

        :param state: a mapping from :meth:`extra_state`.
        """
        if not state or getattr(self, "_last_lstm_states", None) is None:
            return
        from sb3_contrib.common.recurrent.type_aliases import RNNStates

        pi = tuple(th.as_tensor(np.asarray(x), device=self.device) for x in state["pi"])
        vf = tuple(th.as_tensor(np.asarray(x), device=self.device) for x in state["vf"])
        self._last_lstm_states: Any = RNNStates(pi, vf)
