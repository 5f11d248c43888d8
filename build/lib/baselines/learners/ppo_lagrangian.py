"""``ppo-lagrangian``: PPO-Lagrangian on the per-step safety cost ``info["cost"]`` (OmniSafe's PPOLag).

* A separate cost critic ``V_c`` (MLP) is fitted to GAE(``cost_gae_lambda``) returns of the
  cost with discount ``cost_gamma`` (OmniSafe default 1.0; every episode end, truncation
  included, is treated as terminal for the cost, so ``V_c`` estimates the remaining episode cost).
* Before each policy update the multiplier takes one step of :class:`baselines.learners.lagrange.Lagrange`
  with ``Jc`` = mean undiscounted cost of the episodes finished during the rollout (OmniSafe's
  ``Metrics/EpCost``); if none finished, the multiplier is left as is.
* The surrogate uses ``(adv_r - lambda adv_c) / (1 + lambda)``, with ``adv_r`` standardised
  over the rollout and ``adv_c`` centred (OmniSafe's ``standardized_rew_adv`` and
  ``standardized_cost_adv``); PPO's own minibatch normalisation is then switched off.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from .extended_ppo import ExtendedPPO
from .lagrange import Lagrange
from .registry import LagrangianOptions

_DEFAULT = LagrangianOptions()  # the one default of every option (baselines.learners.registry)


class _CostTap(BaseCallback):
    """Wraps the training callback and records ``info["cost"]`` at every rollout step."""

    def __init__(self, inner: BaseCallback, algo: PPOLagrangian) -> None:
        super().__init__()
        self.inner = inner
        self.algo = algo
        self._step_locals: dict[str, Any] = {}

    def update_locals(self, locals_: dict[str, Any]) -> None:
        self._step_locals = locals_
        self.inner.update_locals(locals_)

    def on_rollout_start(self) -> None:
        self.inner.on_rollout_start()

    def on_rollout_end(self) -> None:
        self.inner.on_rollout_end()

    def on_step(self) -> bool:
        self.algo._record_costs(self._step_locals["infos"], self._step_locals["dones"])
        return self.inner.on_step()

    def _on_step(self) -> bool:  # pragma: no cover - on_step is overridden
        return True


class PPOLagrangian(ExtendedPPO):
    """PPO-Lagrangian (see module docstring).

    :param policy: SB3 policy name or class.
    :param env: the training VecEnv; infos must carry ``"cost"``.
    :param cost_limit: ``Jc <= cost_limit`` per episode (OmniSafe's 25 is per 1000 steps; defaults: the registry's options).
    :param lagrangian_multiplier_init: initial multiplier (OmniSafe 0.001).
    :param lambda_lr: multiplier learning rate (OmniSafe 0.035).
    :param lambda_optimizer: ``torch.optim`` name (OmniSafe ``"Adam"``).
    :param lagrangian_upper_bound: optional clamp of the multiplier.
    :param cost_gamma: discount of the cost critic (OmniSafe 1.0).
    :param cost_gae_lambda: GAE lambda of the cost (OmniSafe ``lam_c`` 0.95).
    :param cost_vf_learning_rate: Adam learning rate of the cost critic.
    :param cost_vf_epochs: epochs of cost-critic regression per update.
    :param cost_vf_net_arch: hidden layers of the cost critic.
    :param kwargs: passed to :class:`stable_baselines3.PPO` (``normalize_advantage`` is handled here).
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        cost_limit: float = _DEFAULT.cost_limit,
        lagrangian_multiplier_init: float = _DEFAULT.lagrangian_multiplier_init,
        lambda_lr: float = _DEFAULT.lambda_lr,
        lambda_optimizer: str = _DEFAULT.lambda_optimizer,
        lagrangian_upper_bound: float | None = _DEFAULT.lagrangian_upper_bound,
        cost_gamma: float = _DEFAULT.cost_gamma,
        cost_gae_lambda: float = _DEFAULT.cost_gae_lambda,
        cost_vf_learning_rate: float = _DEFAULT.cost_vf_learning_rate,
        cost_vf_epochs: int = _DEFAULT.cost_vf_epochs,
        cost_vf_net_arch: tuple[int, ...] = _DEFAULT.cost_vf_net_arch,
        **kwargs: Any,
    ) -> None:
        self.lagrange_kwargs: dict[str, Any] = dict(
            cost_limit=cost_limit,
            lagrangian_multiplier_init=lagrangian_multiplier_init,
            lambda_lr=lambda_lr,
            lambda_optimizer=lambda_optimizer,
            lagrangian_upper_bound=lagrangian_upper_bound,
        )
        self.cost_gamma = float(cost_gamma)
        self.cost_gae_lambda = float(cost_gae_lambda)
        self.cost_vf_learning_rate = float(cost_vf_learning_rate)
        self.cost_vf_epochs = int(cost_vf_epochs)
        self.cost_vf_net_arch = tuple(int(h) for h in cost_vf_net_arch)
        self.standardize_reward_advantage = bool(kwargs.pop("normalize_advantage", True))
        super().__init__(policy, env, normalize_advantage=False, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.lagrange = Lagrange(**self.lagrange_kwargs)
        obs_shape = self.observation_space.shape
        if obs_shape is None:
            raise ValueError("observation space without a shape")
        obs_dim = int(np.prod(obs_shape))
        layers: list[th.nn.Module] = []
        width = obs_dim
        for h in self.cost_vf_net_arch:
            layers += [th.nn.Linear(width, h), th.nn.Tanh()]
            width = h
        layers.append(th.nn.Linear(width, 1))
        self.cost_critic = th.nn.Sequential(*layers).to(self.device)
        self.cost_critic_optimizer = th.optim.Adam(self.cost_critic.parameters(), lr=self.cost_vf_learning_rate)
        self._running_cost = np.zeros(self.n_envs)
        self._rollout_costs: list[np.ndarray] = []
        self._finished_episode_costs: list[float] = []
        self.last_episode_cost = float("nan")

    # ---- exact resume (baselines.jobs.resume.Resumable) -------------------------------------
    def extra_state(self) -> dict[str, Any]:
        """What ``_setup_model`` rebuilds on load: the multiplier and its optimizer, the cost critic and its optimizer, running costs."""
        return {
            "multiplier": self.lagrange.multiplier.detach().clone(),
            "lambda_optimizer": self.lagrange.optimizer.state_dict(),
            "cost_critic": self.cost_critic.state_dict(),
            "cost_critic_optimizer": self.cost_critic_optimizer.state_dict(),
            "running_cost": self._running_cost.copy(),
            "last_episode_cost": self.last_episode_cost,
        }

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`extra_state`.

        :param state: the saved state.
        """
        with th.no_grad():
            self.lagrange.multiplier.copy_(state["multiplier"])
        self.lagrange.optimizer.load_state_dict(state["lambda_optimizer"])
        self.cost_critic.load_state_dict(state["cost_critic"])
        self.cost_critic_optimizer.load_state_dict(state["cost_critic_optimizer"])
        self._running_cost = np.array(state["running_cost"], copy=True)
        self.last_episode_cost = float(state["last_episode_cost"])

    # ---- rollout -------------------------------------------------------------------
    def _record_costs(self, infos: list[dict], dones: np.ndarray) -> None:
        costs = np.array([float(info.get("cost", 0.0)) for info in infos])
        self._rollout_costs.append(costs)
        self._running_cost += costs
        for i in np.flatnonzero(dones):
            self._finished_episode_costs.append(float(self._running_cost[i]))
            self._running_cost[i] = 0.0

    def collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        self._rollout_costs = []
        self._finished_episode_costs = []
        ok = super().collect_rollouts(env, _CostTap(callback, self), rollout_buffer, n_rollout_steps)
        if ok:
            self._compute_cost_advantage()
        return ok

    def _cost_values(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            flat = th.as_tensor(obs.reshape(-1, obs.shape[-1]), dtype=th.float32, device=self.device)
            return self.cost_critic(flat).cpu().numpy().reshape(obs.shape[:-1])

    def _compute_cost_advantage(self) -> None:
        """GAE of the cost on the rollout just collected (every episode end is terminal for the cost)."""
        buf = self.rollout_buffer
        costs = np.stack(self._rollout_costs)  # (n_steps, n_envs)
        values = self._cost_values(buf.observations)
        last_values = self._cost_values(np.asarray(self._last_obs)[None])[0]
        starts = buf.episode_starts
        adv = np.zeros_like(costs)
        last_gae = np.zeros(self.n_envs)
        last_starts = self._last_episode_starts
        if last_starts is None:
            raise RuntimeError("cost advantages before any rollout")
        n = costs.shape[0]
        for t in reversed(range(n)):
            if t == n - 1:
                non_terminal = 1.0 - last_starts.astype(float)
                next_values = last_values
            else:
                non_terminal = 1.0 - starts[t + 1]
                next_values = values[t + 1]
            delta = costs[t] + self.cost_gamma * next_values * non_terminal - values[t]
            last_gae = delta + self.cost_gamma * self.cost_gae_lambda * non_terminal * last_gae
            adv[t] = last_gae
        self._cost_adv = adv
        self._cost_returns = adv + values

    # ---- update --------------------------------------------------------------------
    def _fit_cost_critic(self) -> float:
        obs = th.as_tensor(
            self.rollout_buffer.observations.reshape(-1, self.rollout_buffer.observations.shape[-1]), dtype=th.float32, device=self.device
        )
        target = th.as_tensor(self._cost_returns.reshape(-1), dtype=th.float32, device=self.device)
        n = obs.shape[0]
        loss = th.zeros(())
        for _ in range(self.cost_vf_epochs):
            perm = th.randperm(n)
            for start in range(0, n, self.batch_size):
                idx = perm[start : start + self.batch_size]
                loss = th.nn.functional.mse_loss(self.cost_critic(obs[idx]).flatten(), target[idx])
                self.cost_critic_optimizer.zero_grad()
                loss.backward()
                self.cost_critic_optimizer.step()
        return float(loss.detach())

    def _before_update(self) -> None:
        if self._finished_episode_costs:
            self.last_episode_cost = float(np.mean(self._finished_episode_costs))
            self.lagrange.update(self.last_episode_cost)
        lam = self.lagrange.value
        buf = self.rollout_buffer
        adv_r = buf.advantages
        if self.standardize_reward_advantage:
            adv_r = (adv_r - adv_r.mean()) / (adv_r.std() + 1e-8)
        adv_c = self._cost_adv - self._cost_adv.mean()
        buf.advantages = ((adv_r - lam * adv_c) / (1.0 + lam)).astype(np.float32)
        vf_loss = self._fit_cost_critic()
        self.logger.record("lagrange/multiplier", lam)
        self.logger.record("lagrange/ep_cost", self.last_episode_cost)
        self.logger.record("lagrange/cost_limit", self.lagrange.cost_limit)
        self.logger.record("lagrange/cost_value_loss", vf_loss)
