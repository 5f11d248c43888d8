"""``recurrent-ppo``: sb3-contrib's ``RecurrentPPO`` (``MlpLstmPolicy``) whose LSTM states at the rollout boundary are
part of the resume state (its own module: only this learner needs sb3-contrib)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy


class SequenceLstmPolicy(RecurrentActorCriticPolicy):
    """sb3-contrib's LSTM actor-critic (``MlpLstmPolicy``), with one change of speed, not of result.

    sb3-contrib runs the LSTM one step at a time over a minibatch of sequences whenever one of them holds an episode
    start (``_process_sequence``). Its rollout buffer cuts the training sequences at episode starts, so a start can
    only be a sequence's first step; resetting the states there and running the minibatch in one LSTM call is the
    same computation (up to float rounding) and, measured on this benchmark, several times faster
    (docs/baselines.md, "Other SB3 families"). A start later in a sequence, and data collection (sequences of one
    step), take the library's path unchanged. A zip saved with it names this class as its policy; sb3-contrib alone
    loads it with ``custom_objects={"policy_class": MlpLstmPolicy}``.
    """

    @staticmethod
    def _process_sequence(
        features: th.Tensor, lstm_states: tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor, lstm: th.nn.LSTM
    ) -> tuple[th.Tensor, th.Tensor]:
        """The library's ``_process_sequence``, with a first-step-only reset folded into the initial states.

        :param features: ``(n_seq * length, features)``, sequence-major as the library's.
        :param lstm_states: ``(h, c)``, each ``(layers, n_seq, hidden)``.
        :param episode_starts: ``(n_seq * length,)``, 1.0 where an episode starts.
        :param lstm: the LSTM.
        """
        n_seq = lstm_states[0].shape[1]
        starts = episode_starts.reshape((n_seq, -1))
        if starts.shape[1] > 1 and bool(th.all(starts[:, 1:] == 0.0)):
            keep = (1.0 - starts[:, 0]).view(1, n_seq, 1)
            reset = (keep * lstm_states[0], keep * lstm_states[1])
            return RecurrentActorCriticPolicy._process_sequence(features, reset, th.zeros_like(episode_starts), lstm)
        return RecurrentActorCriticPolicy._process_sequence(features, lstm_states, episode_starts, lstm)


class ResumableRecurrentPPO(RecurrentPPO):
    """sb3-contrib's ``RecurrentPPO``; the LSTM states at the rollout boundary are part of the resume state.

    ``"MlpPolicy"`` (every config's default policy name) and ``"MlpLstmPolicy"`` mean :class:`SequenceLstmPolicy`
    here: sb3-contrib's ``MlpLstmPolicy``, its training sequences run in one LSTM call each.

    :param policy: ``"MlpPolicy"`` or ``"MlpLstmPolicy"`` (the same LSTM actor-critic).
    :param env: the training VecEnv.
    :param kwargs: ``RecurrentPPO`` arguments.
    """

    policy_aliases: ClassVar[dict[str, type[Any]]] = {
        **RecurrentPPO.policy_aliases,
        "MlpPolicy": SequenceLstmPolicy,
        "MlpLstmPolicy": SequenceLstmPolicy,
    }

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
