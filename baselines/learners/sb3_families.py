"""The other SB3 families as learners, kept minimal: SB3's (and sb3-contrib's) own classes, our config and wrappers.

* ``a2c``: SB3's ``A2C`` as is (registry entry only).
* ``dqn``: :class:`FlatDQN`, SB3's ``DQN`` on the flattened action ``Discrete(M L)``
  (:class:`VecFlattenAction`, the VecEnv twin of :class:`sddc_gym.wrappers.FlattenActionWrapper`;
  flat action ``k`` is forklift action ``k // L``, power level ``k % L``). Its policy
  (:class:`FlatQPolicy`) answers ``get_distribution`` with the greedy action's two components, so the
  scoring's policy tables read it like the actor-critic learners. A resume restores its replay buffer.
* ``recurrent-ppo``: :class:`baselines.learners.recurrent_ppo.ResumableRecurrentPPO` (its own module: it needs sb3-contrib).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.dqn.policies import DQNPolicy

from sddc_gym.wrappers import unflatten_action

#: Replay-buffer arrays a resume restores (with ``pos`` and ``full``).
BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class VecFlattenAction(VecEnvWrapper):
    """A VecEnv with ``MultiDiscrete([M, L])`` actions seen as ``Discrete(M L)`` (row-major flat index).

    :param venv: the VecEnv.
    :raises ValueError: its action space is not ``MultiDiscrete``.
    """

    def __init__(self, venv: VecEnv) -> None:
        if not isinstance(venv.action_space, spaces.MultiDiscrete):
            raise ValueError(f"env: VecFlattenAction needs a MultiDiscrete action space, got {venv.action_space}")
        self.nvec = tuple(int(n) for n in venv.action_space.nvec)
        super().__init__(venv, action_space=spaces.Discrete(int(np.prod(self.nvec))))

    def reset(self) -> Any:
        """Reset the wrapped env."""
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        """Send the un-flattened actions, shape ``(num_envs, len(nvec))``.

        :param actions: flat indices, shape ``(num_envs,)``.
        """
        self.venv.step_async(unflatten_action(np.asarray(actions).reshape(self.num_envs), self.nvec))

    def step_wait(self) -> Any:
        """The wrapped env's step results."""
        return self.venv.step_wait()


class _Components:
    """What ``SB3Scorable`` reads of a distribution: ``.distribution``, one categorical per action component."""

    def __init__(self, probs: list[th.Tensor]) -> None:
        self.distribution = [th.distributions.Categorical(probs=p) for p in probs]


class FlatQPolicy(DQNPolicy):
    """SB3's ``DQNPolicy`` on the flat action, plus ``get_distribution``: the greedy flat action's components as one-hots.

    :param args: :class:`~stable_baselines3.dqn.policies.DQNPolicy`'s arguments.
    :param nvec: the sizes ``(M, L)`` of the un-flattened action (set by :class:`FlatDQN`).
    :param kwargs: its keyword arguments.
    """

    def __init__(self, *args: Any, nvec: tuple[int, ...] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.nvec = tuple(int(n) for n in nvec) or (int(self.action_space.n),)  # type: ignore[attr-defined]

    def get_distribution(self, obs: th.Tensor) -> _Components:
        """The greedy policy's components (``M`` and ``L`` one-hots) at ``obs``.

        :param obs: a batch of observations.
        """
        flat = self.q_net(obs).argmax(dim=1).cpu().numpy()
        parts = unflatten_action(flat, self.nvec)
        return _Components([th.nn.functional.one_hot(th.as_tensor(parts[:, i]), n).double() for i, n in enumerate(self.nvec)])

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "nvec": self.nvec}


class FlatDQN(DQN):
    """SB3's ``DQN`` on :class:`VecFlattenAction` of the training env (module docstring).

    :param policy: ``"MlpPolicy"`` (:class:`FlatQPolicy`).
    :param env: the training VecEnv with ``MultiDiscrete`` actions (wrapped here), or ``None`` (``load``).
    :param kwargs: SB3 ``DQN`` arguments.
    """

    policy_aliases: ClassVar[dict[str, type[Any]]] = {"MlpPolicy": FlatQPolicy}

    def __init__(self, policy: Any, env: Any, **kwargs: Any) -> None:
        if env is not None and isinstance(env.action_space, spaces.MultiDiscrete):
            nvec = tuple(int(n) for n in env.action_space.nvec)
            env = VecFlattenAction(env)
            kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}), "nvec": nvec}
        super().__init__(policy, env, **kwargs)

    def extra_state(self) -> dict[str, Any]:
        """What a resume restores besides the SB3 model: the replay buffer and the step counter of the target updates."""
        buf = self.replay_buffer
        arrays = {} if buf is None else {k: np.array(getattr(buf, k), copy=True) for k in BUFFER_ARRAYS}
        meta = {} if buf is None else {"pos": int(buf.pos), "full": bool(buf.full)}
        return {"buffer": arrays, "buffer_meta": meta, "n_calls": int(self._n_calls)}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`.

        :param state: a mapping from :meth:`extra_state`.
        """
        buf = self.replay_buffer
        if buf is not None and state.get("buffer"):
            for k in BUFFER_ARRAYS:
                getattr(buf, k)[...] = np.asarray(state["buffer"][k])
            buf.pos, buf.full = int(state["buffer_meta"]["pos"]), bool(state["buffer_meta"]["full"])
        self._n_calls = int(state.get("n_calls", 0))
