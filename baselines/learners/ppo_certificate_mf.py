"""``ppo-certificate-mf``: ``ppo-certificate`` without the model: it estimates ``P`` and ``theta`` from its own steps.

The learner never reads the instance's transitions or outage (nor its costs or ``D0``). It knows
only the sizes ``(N, M, L)``, the certificate's right-hand side ``threshold`` and its norm (one with
the ``next_state`` rows: ``next_state`` or ``lifted``; the bound is derived for those rows only). After
every rollout it adds the rollout's steps, read from the training env's per-step info
(``forklift_state``, ``forklift_action``, ``power_level``, ``next_forklift_state``, ``outage``,
``step_cost``; the adapter's batched ``last_info``), to :class:`baselines.learners.model_estimate.ModelCounts`,
and rebuilds the confidence model (:func:`baselines.learners.model_estimate.confidence_model`, level
``cert_delta``, anytime beta-binomial mixture bounds). The constraint of the augmented Lagrangian is then
``kappa`` on the model ``cert_training`` names:

* ``"pessimistic"``: the confidence sets (:func:`baselines.learners.model_estimate.pessimistic_kappa_torch`),
  which bound the true ``kappa`` of every policy pair at once with probability ``>= 1 - cert_delta``. A
  rarely sampled cell has a wide interval, so the policy is pushed away from it and it stays rarely sampled:
  the sets starve cells the optimum needs (docs/baselines.md, "Training on the estimates");
* ``"estimate"``: the point estimates (a degenerate box at ``P_hat``, ``theta_hat``), so the policy heads for
  the plug-in optimum and samples the cells it uses; certification is left to the projection.

With ``final_projection`` (default on, obs mode ``forklift``) the end of ``learn`` runs
:func:`baselines.learners.certified_projection.project_policy` on the **confidence sets** in either mode: the
cheapest pair (estimated ``J``) whose pessimistic certificate holds, or the least-``kappa`` pair if none does.
Whether the pair is certified is decided by ``evaluate.py`` with the true instance; the learner's bound is a
confidence statement, not a proof.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

from sddc_gym.certificate import get_norm
from sddc_gym.envs.sb3 import SB3VecEnvAdapter

from .model_estimate import ConfidenceModel, ModelCounts, confidence_model, pessimistic_kappa_torch
from .ppo_certificate import PPOCertificate
from .registry import CertificateMFOptions
from .step_counting import StepCounting

_DEFAULT = CertificateMFOptions()  # the one default of every option (baselines.learners.registry)
TRAINING_MODELS = ("pessimistic", "estimate")


class PPOCertificateMF(StepCounting, PPOCertificate):
    """Model-free PPO-certificate (see module docstring).

    :param policy: SB3 policy name or class.
    :param env: the training VecEnv (built on :class:`sddc_gym.envs.sb3.SB3VecEnvAdapter`).
    :param n_states: ``N``.
    :param n_actions: ``M``.
    :param n_levels: ``L``.
    :param threshold: the certificate's right-hand side.
    :param xi: ``xi_F(T)`` (logged).
    :param norm: a norm with next-state rows (``"next_state"``, or ``"lifted"``, the default profile's).
    :param cert_delta: level of the confidence statement, in ``(0, 1)``.
    :param cert_prior: pseudo-count of the point estimates.
    :param cert_anytime: split the level over sample counts (valid at the data-dependent final count).
    :param final_projection: the end-of-training projection on the estimated model.
    :param cert_training: the model of the certificate term during training, ``"pessimistic"`` or ``"estimate"``.
    :param kwargs: the other :class:`~baselines.learners.ppo_certificate.PPOCertificate` / SB3 PPO arguments.
    """

    learner_name = "ppo-certificate-mf"

    def __init__(
        self,
        policy: Any,
        env: Any,
        n_states: int = 1,
        n_actions: int = 1,
        n_levels: int = 1,
        threshold: float | None = None,
        xi: float = 0.0,
        norm: str = "next_state",
        cert_delta: float = _DEFAULT.cert_delta,
        cert_prior: float = _DEFAULT.cert_prior,
        cert_anytime: bool = _DEFAULT.cert_anytime,
        final_projection: bool = _DEFAULT.final_projection,
        cert_training: str = _DEFAULT.cert_training,
        **kwargs: Any,
    ) -> None:
        if get_norm(norm).row_kind != "next":
            raise ValueError(f"norm: ppo-certificate-mf bounds the next_state certificate only, got {norm!r}")
        if not 0.0 < float(cert_delta) < 1.0:
            raise ValueError(f"cert_delta: must be in (0, 1), got {cert_delta!r}")
        if not float(cert_prior) > 0.0:
            raise ValueError(f"cert_prior: must be > 0, got {cert_prior!r}")
        if cert_training not in TRAINING_MODELS:
            raise ValueError(f"cert_training: must be one of {', '.join(TRAINING_MODELS)}, got {cert_training!r}")
        self.cert_training = str(cert_training)
        self.cert_delta = float(cert_delta)
        self.cert_prior = float(cert_prior)
        self.cert_anytime = bool(cert_anytime)
        self.model_counts = ModelCounts(int(n_states), int(n_actions), int(n_levels))
        self._n_states = int(n_states)
        self._conf: ConfidenceModel | None = None
        self._conf_t: tuple[th.Tensor, th.Tensor, th.Tensor] | None = None
        self._adapter: SB3VecEnvAdapter | None = None
        self._new_episode: np.ndarray | None = None
        # placeholders: the parent's model arrays are never filled with the instance's
        dummy_p, dummy_t = np.zeros((n_actions, n_states, n_states)), np.zeros((n_states, n_levels))
        super().__init__(
            policy,
            env,
            transitions=dummy_p,
            outage=dummy_t,
            threshold=threshold,
            xi=xi,
            norm=norm,
            final_projection=final_projection,
            **kwargs,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_conf", "_conf_t", "_adapter", "_new_episode"]

    @property
    def n_states(self) -> int:
        """``N``."""
        return self._n_states

    def extra_state(self) -> dict[str, Any]:
        """What a resume must restore besides the SB3 model: the parent's state (where it has one), the counts,
        the multiplier and the per-env episode-start flags (picklable)."""
        parent = getattr(super(), "extra_state", None)
        base = dict(parent()) if callable(parent) else {}
        base.update(
            counts=self.model_counts.to_dict(),
            cert_lambda=float(self.cert_lambda),
            new_episode=None if self._new_episode is None else self._new_episode.copy(),
        )
        return base

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`.

        :param state: a mapping from :meth:`extra_state`.
        """
        parent = getattr(super(), "set_extra_state", None)
        if callable(parent):
            parent(state)
        self.model_counts = ModelCounts.from_dict(state["counts"])
        self.cert_lambda = float(state["cert_lambda"])
        flags = state.get("new_episode")
        self._new_episode = None if flags is None else np.array(flags, dtype=bool, copy=True)
        self._refresh_model()

    def confidence(self) -> ConfidenceModel:
        """The current confidence model (from the counts so far)."""
        if self._conf is None:
            self._refresh_model()
        assert self._conf is not None
        return self._conf

    def _refresh_model(self) -> None:
        conf = self._conf = confidence_model(self.model_counts, self.cert_delta, self.cert_prior, self.cert_anytime)
        # "estimate": a degenerate box at the point estimate, so the training term is the plug-in kappa
        tables = (conf.P_lo, conf.P_hi, conf.theta_hi) if self.cert_training == "pessimistic" else (conf.P_hat, conf.P_hat, conf.theta_hat)
        self._conf_t = tuple(th.as_tensor(x, dtype=th.float32, device=self.device) for x in tables)  # type: ignore[assignment]

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """The parent's rollout, then rebuild the confidence model from the updated counts."""
        ok = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        self._refresh_model()
        return ok

    def _kappa_of(self, pi: th.Tensor, u: th.Tensor) -> th.Tensor:
        if self._conf_t is None:
            self._refresh_model()
        assert self._conf_t is not None
        return pessimistic_kappa_torch(*self._conf_t, pi, u)

    def _projection_model(self) -> ConfidenceModel | None:
        return self.confidence()
