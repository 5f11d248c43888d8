"""Differentiable certificate ``kappa(pi, u)`` in every norm (docs/certificate.md) and policy tables of SB3 policies.

An SB3 policy on ``MultiDiscrete([M, L])`` outputs two independent categoricals given the
observation: the forklift action ``a`` and the power level ``l``. Per forklift state ``s``
(the one-hot in the first ``N`` observation entries) this gives ``pi[s][a]`` and ``u[s][l]``:

* obs mode ``"forklift"``: the observation *is* the one-hot, so the rows are exact;
* obs mode ``"full"``: the policy also sees the arm; its induced stationary rows are the
  per-state average of its probabilities over a batch of observations (a rollout buffer).
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch.distributions import Categorical

from sddc_gym.certificate import NORM_MODES, get_norm

#: Norms :func:`kappa_torch` supports: every registered norm (its rows are written once, for numpy and torch).
TORCH_NORMS: tuple[str, ...] = NORM_MODES


def certificate_rows_torch(
    transitions: torch.Tensor,
    outage: torch.Tensor,
    forklift_policy: torch.Tensor,
    power_policy: torch.Tensor,
    norm: str = "next_state",
) -> torch.Tensor:
    """The rows whose maximum is ``kappa``, differentiable: the norm's one definition
    (:meth:`sddc_gym.certificate.CertificateNorm.rows`) evaluated on torch tensors.

    With ``P_pi[s][s'] = sum_a pi[s][a] P[a][s][s']`` and ``theta_eff[s] = sum_l u[s][l] theta[s][l]``:

    * ``next_state``: row ``s`` is ``sum_s' P_pi[s][s'] theta_eff[s']``, shape ``(N,)``;
    * ``aggregated`` / ``aggregated_factor``: row ``s'`` is ``sum_s P_pi[s][s'] theta_eff[s]``, shape ``(N,)``
      (the factor ``N`` of ``aggregated_factor`` sits in the threshold, not in the rows);
    * ``paper``: row ``(s', l')`` is ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``, shape ``(N, L)``.

    :param transitions: ``P[a][s][s']``, shape ``(M, N, N)``.
    :param outage: ``theta[s][l]``, shape ``(N, L)``.
    :param forklift_policy: ``pi[s][a]``, shape ``(N, M)``.
    :param power_policy: ``u[s][l]``, shape ``(N, L)``.
    :param norm: one of :data:`TORCH_NORMS`.
    :raises ValueError: unknown norm (one line).
    """
    form = get_norm(norm)
    P_pi = torch.einsum("sa,ast->st", forklift_policy, transitions)
    return form.rows(P_pi, outage, power_policy)


def kappa_torch(
    transitions: torch.Tensor,
    outage: torch.Tensor,
    forklift_policy: torch.Tensor,
    power_policy: torch.Tensor,
    norm: str = "next_state",
) -> torch.Tensor:
    """``kappa(pi, u)``, the maximum of :func:`certificate_rows_torch`, as a differentiable torch scalar.

    :param transitions: ``P[a][s][s']``, shape ``(M, N, N)``.
    :param outage: ``theta[s][l]``, shape ``(N, L)``.
    :param forklift_policy: ``pi[s][a]``, shape ``(N, M)``.
    :param power_policy: ``u[s][l]``, shape ``(N, L)``.
    :param norm: one of :data:`TORCH_NORMS` (default ``next_state``, the ``proven-emulation`` profile's; the default ``proven`` profile's ``lifted`` has the same rows).
    """
    return certificate_rows_torch(transitions, outage, forklift_policy, power_policy, norm).max()


def action_probabilities(policy: ActorCriticPolicy, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forklift-action and power-level probabilities of an SB3 MultiDiscrete policy, with gradients.

    :param policy: an actor-critic policy on ``MultiDiscrete([M, L])``.
    :param obs: a batch of observations, shape ``(B, obs_dim)``.
    :return: ``(p_a, p_l)`` of shapes ``(B, M)`` and ``(B, L)``.
    """
    dist = policy.get_distribution(obs)
    cats = dist.distribution
    if not isinstance(cats, list) or len(cats) != 2:
        raise ValueError("policy: expected a MultiDiscrete([M, L]) action distribution")
    action, level = cats
    if not isinstance(action, Categorical) or not isinstance(level, Categorical):
        raise ValueError("policy: expected a MultiDiscrete([M, L]) action distribution")
    return action.probs, level.probs


def one_hot_observations(n_states: int, obs_dim: int) -> torch.Tensor:
    """The ``N`` observations ``[e_s, 0, ..., 0]`` (exact in mode ``"forklift"``, a fallback otherwise).

    :param n_states: ``N``.
    :param obs_dim: observation length (``N`` in mode ``"forklift"``).
    """
    obs = torch.zeros(n_states, obs_dim)
    obs[:, :n_states] = torch.eye(n_states)
    return obs


def policy_tables_torch(
    policy: ActorCriticPolicy,
    n_states: int,
    obs: torch.Tensor | None = None,
    weights: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Stationary rows ``(pi, u)`` induced by ``policy`` (differentiable).

    :param policy: the SB3 policy.
    :param n_states: ``N``; the forklift state of an observation is the argmax of its first ``N`` entries.
    :param obs: ``None`` queries the ``N`` one-hot observations (exact in mode ``"forklift"``);
        otherwise a batch whose per-state (weighted) average is returned; states absent from
        the batch fall back to the one-hot query.
    :param weights: optional non-negative weight per observation (e.g. discount ``alpha^k``).
    """
    obs_shape = policy.observation_space.shape
    if obs_shape is None:
        raise ValueError("policy: observation space without a shape")
    obs_dim = int(np.prod(obs_shape))
    base = one_hot_observations(n_states, obs_dim).to(policy.device)
    pa0, pl0 = action_probabilities(policy, base)
    if obs is None:
        return pa0, pl0
    pa, pl = action_probabilities(policy, obs)
    states = obs[:, :n_states].argmax(dim=1)
    w = torch.ones(obs.shape[0], device=obs.device) if weights is None else weights.to(obs.device)
    onehot = torch.nn.functional.one_hot(states, n_states).to(pa.dtype) * w[:, None]
    mass = onehot.sum(dim=0)
    seen = (mass > 0)[:, None]
    denom = torch.clamp(mass, min=1e-12)[:, None]
    pi = torch.where(seen, onehot.T @ pa / denom, pa0)
    u = torch.where(seen, onehot.T @ pl / denom, pl0)
    return pi, u


def policy_tables(
    policy: ActorCriticPolicy, n_states: int, obs: np.ndarray | None = None, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Numpy version of :func:`policy_tables_torch` (no gradients).

    :param policy: the SB3 policy.
    :param n_states: ``N``.
    :param obs: optional batch of observations.
    :param weights: optional weight per observation.
    """
    with torch.no_grad():
        o = None if obs is None else torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=policy.device)
        w = None if weights is None else torch.as_tensor(np.asarray(weights), dtype=torch.float32)
        pi, u = policy_tables_torch(policy, n_states, o, w)
    pi_np, u_np = pi.cpu().double().numpy(), u.cpu().double().numpy()
    return pi_np / pi_np.sum(axis=1, keepdims=True), u_np / u_np.sum(axis=1, keepdims=True)
