"""``ppo-certificate``: PPO plus a Lagrangian term on the certificate ``kappa(pi, u) <= threshold``.

``kappa`` in the instance's norm (docs/certificate.md; ``next_state`` under the default ``proven``
profile) and the instance's ``threshold`` (``xi_F(T)`` tightened by the bound level, the right-hand
side the oracle uses; ``xi_F(T)`` itself only when the certificate has no bound level) are computed in torch from the policy's own action
probabilities per forklift state (:mod:`baselines.learners.certificate_torch`): exact rows from the
one-hot observations in obs mode ``"forklift"``; in mode ``"full"`` the per-state average
over the rollout buffer, each observation weighted by ``alpha^k`` (``k`` = its step within the
episode, ``cert_weighting="discounted"``), uniformly (``"uniform"``), or the larger of the two
kappas (``"both"``, the default, which is what ``evaluate.py`` certifies: a policy that sees the
arm can satisfy the discounted marginal early in the episode and violate it later). With ``g = kappa - (threshold - cert_margin)`` the
minibatch loss gains the augmented-Lagrangian term ``lam g + (rho / 2) max(g, 0)^2`` and
after every rollout ``lam <- clip(lam + cert_lambda_lr g, 0, cert_lambda_max)`` (dual ascent
on the deterministic constraint value), so the agent targets the oracle's constrained problem.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

from sddc_gym.certificate import get_norm
from sddc_gym.envs import OBS_MODES

from .certificate_torch import kappa_torch, policy_tables_torch
from .certified_projection import project_policy
from .extended_ppo import ExtendedPPO
from .model_estimate import ConfidenceModel
from .registry import CertificateOptions

_DEFAULT = CertificateOptions()  # the one default of every option (baselines.learners.registry)


class PPOCertificate(ExtendedPPO):
    """PPO with the certificate constraint (see module docstring).

    :param policy: SB3 policy name or class.
    :param env: the training VecEnv.
    :param transitions: forklift ``P[a][s][s']``, shape ``(M, N, N)``.
    :param outage: ``theta[s][l]``, shape ``(N, L)``.
    :param threshold: the constraint's right-hand side (``instance.threshold``); ``None``: ``xi``.
    :param xi: ``xi_F(T)`` of the instance (logged; the constraint when ``threshold`` is ``None``,
        which is how models saved before the threshold existed load).
    :param norm: certificate norm, one of :data:`baselines.learners.certificate_torch.TORCH_NORMS`.
    :param obs_mode: ``"forklift"`` (exact rows) or ``"full"`` (rollout-buffer averages).
    :param cert_margin: target ``threshold - cert_margin`` (a safety margin against update noise).
    :param cert_lambda_init: initial multiplier.
    :param cert_lambda_lr: dual-ascent step on ``g``.
    :param cert_lambda_max: upper clamp of the multiplier.
    :param cert_penalty: ``rho`` of the quadratic term on ``max(g, 0)``.
    :param cert_batch: rollout-buffer observations used per minibatch in mode ``"full"`` (a random
        subset when the buffer is larger).
    :param cert_weighting: ``"discounted"`` (``alpha^k``), ``"uniform"`` or ``"both"`` (max of the two kappas) in mode ``"full"``.
    :param final_projection: at the end of ``learn`` (obs mode ``forklift``), replace the pair by the
        cheapest certified one of :func:`baselines.learners.certified_projection.project_policy` (known model).
    :param step_cost: ``c[s][a] + lambda c_p[l]``, shape ``(N, M, L)`` (needed by ``final_projection``).
    :param initial: ``D0``, shape ``(N,)`` (needed by ``final_projection``).
    :param kwargs: passed to :class:`stable_baselines3.PPO`.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        transitions: np.ndarray | None = None,
        outage: np.ndarray | None = None,
        threshold: float | None = None,
        xi: float = 0.0,
        norm: str = "next_state",
        obs_mode: str = "forklift",
        cert_margin: float = _DEFAULT.cert_margin,
        cert_lambda_init: float = _DEFAULT.cert_lambda_init,
        cert_lambda_lr: float = _DEFAULT.cert_lambda_lr,
        cert_lambda_max: float = _DEFAULT.cert_lambda_max,
        cert_penalty: float = _DEFAULT.cert_penalty,
        cert_batch: int = _DEFAULT.cert_batch,
        cert_weighting: str = _DEFAULT.cert_weighting,
        final_projection: bool = _DEFAULT.final_projection,
        step_cost: np.ndarray | None = None,
        initial: np.ndarray | None = None,
        **kwargs: Any,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode: must be one of {OBS_MODES}, got {obs_mode!r}")
        get_norm(norm)  # one ValueError naming the field for an unknown norm
        if (transitions is None or outage is None) and kwargs.get("_init_setup_model", True):
            raise ValueError("transitions and outage are required (the instance's P and theta)")
        # (SB3's load() builds the object without them, then restores the saved attributes.)
        self.transitions = np.asarray(transitions if transitions is not None else np.zeros((1, 1, 1)), dtype=np.float32)
        self.outage = np.asarray(outage if outage is not None else np.zeros((1, 1)), dtype=np.float32)
        self.xi = float(xi)
        self.threshold: float | None = None if threshold is None else float(threshold)
        self.norm = norm
        self.obs_mode = obs_mode
        self.cert_margin = float(cert_margin)
        self.cert_lambda = float(cert_lambda_init)
        self.cert_lambda_lr = float(cert_lambda_lr)
        self.cert_lambda_max = float(cert_lambda_max)
        self.cert_penalty = float(cert_penalty)
        self.cert_batch = int(cert_batch)
        if cert_weighting not in ("discounted", "uniform", "both"):
            raise ValueError(f"cert_weighting: must be 'discounted', 'uniform' or 'both', got {cert_weighting!r}")
        self.cert_weighting = cert_weighting
        self.final_projection = bool(final_projection)
        self.step_cost = None if step_cost is None else np.asarray(step_cost, dtype=float)
        self.initial = None if initial is None else np.asarray(initial, dtype=float)
        self.projection: dict[str, Any] | None = None
        self._cert_data: tuple[th.Tensor, th.Tensor] | None = None
        self._episode_step: np.ndarray | None = None
        self.last_kappa = float("nan")
        super().__init__(policy, env, **kwargs)

    def learn(self, *args: Any, **kwargs: Any) -> PPOCertificate:
        """SB3's ``learn``; then, once the budget is spent, the final projection if enabled.

        :param args: passed to :meth:`stable_baselines3.PPO.learn`.
        :param kwargs: passed to :meth:`stable_baselines3.PPO.learn`.
        """
        super().learn(*args, **kwargs)
        if getattr(self, "final_projection", False) and self.obs_mode == "forklift" and self.num_timesteps >= self._total_timesteps:
            conf = self._projection_model()
            if conf is not None:
                self.projection = project_policy(self.policy, conf, self.constraint_threshold, self.gamma)
        return self

    def _projection_model(self) -> ConfidenceModel | None:
        """The model the projection trusts: the instance's, as a point (``None`` without ``step_cost``/``initial``)."""
        if getattr(self, "step_cost", None) is None or getattr(self, "initial", None) is None:
            return None
        P = self.transitions.astype(float)
        theta = self.outage.astype(float)
        return ConfidenceModel(P, theta, P, P, theta, np.asarray(self.initial, float), np.asarray(self.step_cost, float), 0.0)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_cert_data"]

    def extra_state(self) -> dict[str, Any]:
        """The dual variable and the per-env step counters (:class:`baselines.jobs.resume.Resumable`)."""
        return {
            "cert_lambda": self.cert_lambda,
            "last_kappa": self.last_kappa,
            "episode_step": None if self._episode_step is None else self._episode_step.copy(),
        }

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`extra_state`.

        :param state: the saved state.
        """
        self.cert_lambda = float(state["cert_lambda"])
        self.last_kappa = float(state["last_kappa"])
        self._episode_step = None if state["episode_step"] is None else np.array(state["episode_step"], copy=True)

    @property
    def constraint_threshold(self) -> float:
        """The right-hand side in use (``threshold``; ``xi`` for a model saved without one)."""
        thr = getattr(self, "threshold", None)
        return float(self.xi if thr is None else thr)

    @property
    def n_states(self) -> int:
        """``N``."""
        return int(self.outage.shape[0])

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """SB3's rollout, then (mode ``"full"``) cache the buffer's observations and their weights."""
        ok = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        if ok and self.obs_mode == "full":
            self._cache_cert_data()
        return ok

    def _cache_cert_data(self) -> None:
        """Observations ``(n_steps * n_envs, D)`` and weights ``alpha^k`` (``k``: step within the episode)."""
        buf = self.rollout_buffer
        starts = buf.episode_starts  # (n_steps, n_envs), 1 where an observation opens an episode
        step = np.zeros(self.n_envs) if self._episode_step is None else self._episode_step
        k = np.empty_like(starts)
        for t in range(starts.shape[0]):
            step = np.where(starts[t] > 0, 0.0, step)
            k[t] = step
            step = step + 1.0
        self._episode_step = step
        w = self.gamma**k
        obs = buf.observations.reshape(-1, buf.observations.shape[-1])
        self._cert_data = (
            th.as_tensor(obs, dtype=th.float32, device=self.device),
            th.as_tensor(w.reshape(-1), dtype=th.float32, device=self.device),
        )

    def _cert_obs(self, subsample: bool = True) -> tuple[th.Tensor | None, th.Tensor | None]:
        """Observations and weights for the stationary rows (``(None, None)``: the one-hot queries).

        :param subsample: draw ``cert_batch`` of them (minibatch terms) instead of all (multiplier update).
        """
        if self.obs_mode == "forklift" or self._cert_data is None:
            return None, None
        obs, w = self._cert_data
        if subsample and obs.shape[0] > self.cert_batch:
            idx = th.as_tensor(np.random.randint(0, obs.shape[0], size=self.cert_batch))
            return obs[idx], w[idx]
        return obs, w

    def certificate_value(self, obs: th.Tensor | None = None, weights: th.Tensor | None = None) -> th.Tensor:
        """Differentiable ``kappa`` of the current policy.

        :param obs: observations to average over (mode ``"full"``); ``None`` for the one-hot rows.
        :param weights: weight per observation (``None``: uniform).
        """
        if obs is None or weights is None:
            pi, u = policy_tables_torch(self.policy, self.n_states, obs)
            return self._kappa_of(pi, u)
        values = []
        if self.cert_weighting in ("discounted", "both"):
            values.append(self._kappa_of(*policy_tables_torch(self.policy, self.n_states, obs, weights)))
        if self.cert_weighting in ("uniform", "both"):
            values.append(self._kappa_of(*policy_tables_torch(self.policy, self.n_states, obs)))
        return th.stack(values).max()

    def _kappa_of(self, pi: th.Tensor, u: th.Tensor) -> th.Tensor:
        """The constrained ``kappa`` of rows ``(pi, u)``: the instance's (a pessimistic bound in the model-free subclass).

        :param pi: ``(N, M)``.
        :param u: ``(N, L)``.
        """
        P = th.as_tensor(self.transitions, device=self.device)
        theta = th.as_tensor(self.outage, device=self.device)
        return kappa_torch(P, theta, pi, u, self.norm)

    def _before_update(self) -> None:
        with th.no_grad():
            k = float(self.certificate_value(*self._cert_obs(subsample=False)))
        self.last_kappa = k
        g = k - (self.constraint_threshold - self.cert_margin)
        self.cert_lambda = float(np.clip(self.cert_lambda + self.cert_lambda_lr * g, 0.0, self.cert_lambda_max))
        self.logger.record("cert/kappa", k)
        self.logger.record("cert/xi", self.xi)
        self.logger.record("cert/threshold", self.constraint_threshold)
        self.logger.record("cert/lambda", self.cert_lambda)

    def _extra_loss(self) -> th.Tensor:
        g = self.certificate_value(*self._cert_obs()) - (self.constraint_threshold - self.cert_margin)
        return self.cert_lambda * g + 0.5 * self.cert_penalty * th.clamp(g, min=0.0) ** 2
