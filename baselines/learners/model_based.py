"""``model-based``: estimate the forklift MDP and the outage from interaction, then solve the oracle on the pessimistic model.

What it is told: the sizes ``(N, M, L)``, the discount ``alpha`` (SB3's ``gamma``) and the certificate's
right-hand side (``T``, the safety constants, a norm with next-state rows, ``next_state`` or ``lifted``,
and the bound level: what the threshold is made of). What it sees: the env's per-step info like any agent (``forklift_state``,
``forklift_action``, ``power_level``, ``next_forklift_state``, ``outage``, ``step_cost``; the training
adapter's batched ``last_info``). It never reads the instance's ``P``, ``theta``, costs or ``D0``.

* **Exploration**: uniform over forklift actions and power levels in every state (the policy's
  ``forward``, which SB3's rollouts call; seeded by the run's torch generator). Simple, and every
  ``(s, a, l)`` cell a state-visiting chain reaches gets a share ``1 / (M L)`` of that state's visits.
* **Counts and confidence sets**: :class:`~baselines.learners.model_estimate.ModelCounts` and
  :func:`~baselines.learners.model_estimate.confidence_model`: per-entry anytime Bernoulli bounds
  (beta-binomial mixture confidence sequences) on every ``P[a,s,s']`` (both tails) and every
  ``theta[s,l]`` (upper tail), the level ``delta`` split evenly over the ``N L + 2 M N^2`` tails
  (union bound; docs/baselines.md, "model-based"). The outage bound is tightened along the power
  levels, ``theta_hi[s,l] <- min_{l' <= l} theta_hi[s,l']``, valid on the same event because the
  true table is non-increasing in ``l`` (docs/model.md, section 2).
* **Pessimistic solve** (:func:`pessimistic_design`, after every rollout): (1) the oracle
  (:func:`sddc_gym.codesign.solve`) on the estimated instance ``(P_hat, theta_hi, c_hat, D0_hat)``:
  the certificate with the worst outage of the set; (2) for its forklift policy and that policy's
  deterministic rounding, the exact **robust** power LP
  (:func:`~baselines.learners.certified_projection.cheapest_power`): the cheapest ``u`` (nominal
  ``J`` of the point estimates) whose every certificate row holds for the worst transitions of the
  box, ``sum_a pi[s,a] max_{q in box(a,s)} q . v <= threshold - margin`` with
  ``v[s'] = sum_l u[s',l] theta_hi[s',l]`` (LP dual of the box-simplex maximum, no gap). If no
  candidate is robustly feasible the oracle is re-run with the threshold lowered by the measured
  robust excess (at most :data:`RETRIES` times). Cost: the **nominal** point estimate (the step
  cost is a deterministic function of ``(s, a, l)`` in this env, so it is exact once a cell is seen;
  an unseen cell takes the largest cost seen).
* **Output**: a stationary table ``(pi, u)`` written exactly into a linear action head on the
  one-hot observation (:class:`TablePolicy`), so ``predict``, ``evaluate.py`` and the policy tables
  read it like any SB3 policy in obs mode ``forklift``. Until the first robustly feasible pair exists
  the table is the pessimistic least-``kappa`` fallback (maximum power), reported as uncertified.

On the confidence event (probability ``>= 1 - delta``) every interval holds at every count, so the
pessimistic rows bound the true ``kappa`` of every pair at once and a pair whose pessimistic rows are
``<= threshold`` is certified for the true instance (``kappa_next <= threshold``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy

from sddc_gym.certificate import SafetyConstants, get_norm
from sddc_gym.channel import SDDCChannel
from sddc_gym.envs.sb3 import SB3VecEnvAdapter
from sddc_gym.forklift import FiniteMDP
from sddc_gym.model import CodesignInstance

from .certified_projection import cheapest_power, estimated_cost, least_kappa_pair
from .model_estimate import ConfidenceModel, ModelCounts, confidence_model, pessimistic_kappa
from .registry import ModelBasedOptions
from .step_counting import StepCounting

_DEFAULT = ModelBasedOptions()  # the one default of every option (baselines.learners.registry)
#: Oracle re-runs with a lowered threshold when no candidate forklift policy is robustly feasible.
RETRIES = 3
#: Probabilities written into the table head are floored here (``log 0`` is not a weight).
FLOOR = 1e-30


class TablePolicy(ActorCriticPolicy):
    """SB3 actor-critic policy whose action head is a table on the one-hot forklift state; it explores uniformly.

    ``net_arch`` is forced to ``[]`` (the latent is the observation), so the head's column ``s`` is the
    logits of state ``s``: :meth:`set_tables` writes ``log pi[s]`` and ``log u[s]`` there exactly.
    ``forward`` (what SB3's rollouts call) samples uniformly over both action components instead:
    the exploration policy. ``predict`` and ``get_distribution`` give the table.

    :param args: :class:`~stable_baselines3.common.policies.ActorCriticPolicy`'s arguments.
    :param kwargs: its keyword arguments (``net_arch`` and ``ortho_init`` are overridden).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.update(net_arch=[], ortho_init=False)
        super().__init__(*args, **kwargs)
        with th.no_grad():
            self.head.weight.zero_()  # uniform until the first solve
            self.head.bias.zero_()

    @property
    def head(self) -> th.nn.Linear:
        """The action head (a linear layer on the observation, since ``net_arch = []``)."""
        head = self.action_net
        assert isinstance(head, th.nn.Linear)
        return head

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Uniform exploration: ``(actions, values, log_prob)`` as SB3's rollout expects.

        :param obs: a batch of observations.
        :param deterministic: ignored (exploration is always random).
        """
        n = obs.shape[0]
        logits = th.zeros(n, self.head.out_features, device=obs.device)
        dist = self.action_dist.proba_distribution(action_logits=logits)
        actions = dist.get_actions(deterministic=False)
        return actions, th.zeros(n, 1, device=obs.device), dist.log_prob(actions)

    def set_tables(self, forklift_policy: np.ndarray, power_policy: np.ndarray) -> None:
        """Write the stationary pair into the head (column ``s`` = logits of state ``s``; other inputs get 0).

        :param forklift_policy: ``pi``, ``(N, M)``.
        :param power_policy: ``u``, ``(N, L)``.
        """
        n = forklift_policy.shape[0]
        logits = np.log(np.clip(np.concatenate([forklift_policy, power_policy], axis=1), FLOOR, None))
        head = self.head
        with th.no_grad():
            head.weight.zero_()
            head.weight[:, :n] = th.as_tensor(logits.T, dtype=head.weight.dtype)
            head.bias.zero_()


@dataclass(frozen=True)
class Design:
    """The result of :func:`pessimistic_design`.

    :param forklift_policy: ``pi``, ``(N, M)``.
    :param power_policy: ``u``, ``(N, L)``.
    :param kappa_bound: the pessimistic ``kappa`` (an upper bound of the true one on the confidence event).
    :param J_est: ``J`` under the point estimates.
    :param certified: ``kappa_bound <= threshold``.
    :param oracle_runs: oracle solves used.
    """

    forklift_policy: np.ndarray
    power_policy: np.ndarray
    kappa_bound: float
    J_est: float
    certified: bool
    oracle_runs: int


def tighten_outage(conf: ConfidenceModel) -> ConfidenceModel:
    """The outage upper bounds made non-increasing in the level: ``min_{l' <= l} theta_hi[s,l']`` (same event).

    :param conf: the confidence model.
    """
    return replace(conf, theta_hi=np.minimum.accumulate(conf.theta_hi, axis=1))


def estimated_instance(conf: ConfidenceModel, alpha: float, rhs: dict[str, Any]) -> CodesignInstance:
    """The oracle's instance on the estimates: ``P_hat``, the outage's upper bounds, the nominal cost and ``D0_hat``.

    The step cost ``C[s,a,l] = c[s,a] + lambda c_p[l]`` is split as ``c = C[:, :, 0]`` and ``c_p[l]``
    = the mean of ``C[:, :, l] - C[:, :, 0]`` (exact for the env's additive cost), ``lambda = 1``.

    :param conf: the confidence model (its ``theta_hi`` already tightened).
    :param alpha: discount.
    :param rhs: ``T``, ``safety`` (:class:`~sddc_gym.certificate.SafetyConstants`), ``norm``, ``bound_level``, ``r_safe``.
    """
    cost = conf.cost_hat
    power = np.clip((cost - cost[:, :, :1]).mean(axis=(0, 1)), 0.0, None)
    power[0] = 0.0
    mdp = FiniteMDP(conf.P_hat, np.clip(cost[:, :, 0], 0.0, None), conf.initial_hat)
    theta = np.clip(conf.theta_hi, 1e-12, 1.0 - 1e-12)
    return CodesignInstance(mdp, SDDCChannel(theta, power), weight=1.0, alpha=alpha, **rhs)


def instance_at_threshold(inst: CodesignInstance, target: float) -> CodesignInstance:
    """An instance with the same rows as ``inst`` whose constraint is ``kappa <= target`` (the retry below the threshold).

    A norm held to Theorem 1's threshold moves ``T``: its threshold falls continuously with it. The
    ``lifted`` norm's threshold is a proof's number at its proven intervals only; its rows are the
    ``next_state`` rows, so the retry solves those rows held to ``target`` by Theorem 1's threshold
    (no bound level) at the ``T`` where it equals ``target``: only the right-hand side matters to the solve.

    :param inst: the estimated instance.
    :param target: the right-hand side wanted, below ``inst.threshold``.
    """
    T = inst.mati_of(target)
    if T > 0.0 and math.isclose(inst.with_T(T).threshold, target, rel_tol=1e-6, abs_tol=1e-9):
        return inst.with_T(T)
    twin = replace(inst, norm="next_state", bound_level=None)
    if twin.certificate.form.row_kind != inst.certificate.form.row_kind:
        raise ValueError(
            f"norm: {inst.norm!r} has {inst.certificate.form.row_kind!r} rows; the retry needs a norm whose threshold moves with T"
        )
    return twin.with_T(twin.mati_of(target))


def pessimistic_design(
    conf: ConfidenceModel,
    threshold: float,
    alpha: float,
    rhs: dict[str, Any],
    margin: float = _DEFAULT.margin,
    time_limit: float = _DEFAULT.oracle_time_limit,
) -> Design:
    """The two-stage pessimistic solve of the module docstring.

    :param conf: the confidence model (raw; the outage bound is tightened here).
    :param threshold: the certificate's right-hand side.
    :param alpha: discount.
    :param rhs: what the threshold is made of (see :func:`estimated_instance`).
    :param margin: robust rows are held at ``threshold - margin``.
    :param time_limit: seconds per oracle solve (a solve cut short returns its best certified pair).
    """
    from sddc_gym.codesign import solve

    conf = tighten_outage(conf)
    inst = estimated_instance(conf, alpha, rhs)
    target, runs = threshold, 0
    best: tuple[np.ndarray, np.ndarray] | None = None
    best_j = np.inf
    for _ in range(RETRIES + 1):
        if target <= 0.0:
            break
        res = solve(instance_at_threshold(inst, target) if target < threshold else inst, time_limit=time_limit)
        runs += 1
        if res.forklift_policy is None:
            break
        pi0 = np.asarray(res.forklift_policy, dtype=float)
        greedy = np.eye(pi0.shape[1])[np.argmax(pi0, axis=1)]
        for pi in (pi0, greedy):
            u = cheapest_power(conf, pi, threshold, alpha, margin, time_limit)
            if u is not None and pessimistic_kappa(conf, pi, u) <= threshold:
                j = estimated_cost(conf, pi, u, alpha)
                if j < best_j:
                    best, best_j = (pi, u), j
        if best is not None:
            break
        excess = pessimistic_kappa(conf, pi0, np.asarray(res.power_policy, dtype=float)) - threshold
        target = target - max(excess, 1e-6)
    if best is None:
        pi, u = least_kappa_pair(conf)
        k = pessimistic_kappa(conf, pi, u)
        return Design(pi, u, k, estimated_cost(conf, pi, u, alpha), bool(k <= threshold), runs)
    pi, u = best
    return Design(pi, u, pessimistic_kappa(conf, pi, u), float(best_j), True, runs)


class ModelBasedCertified(StepCounting, PPO):
    """The model-based certified learner (module docstring): SB3's rollout machinery, no gradient steps.

    :param policy: SB3 policy name (``"MlpPolicy"`` means :class:`TablePolicy`).
    :param env: the training VecEnv (built on :class:`sddc_gym.envs.sb3.SB3VecEnvAdapter`).
    :param n_states: ``N``.
    :param n_actions: ``M``.
    :param n_levels: ``L``.
    :param threshold: the certificate's right-hand side.
    :param xi: ``xi_F(T)`` (logged).
    :param norm: a norm with next-state rows (``"next_state"``, or ``"lifted"``, the default profile's).
    :param obs_mode: must be ``"forklift"`` (the output is a forklift-state table).
    :param T: transmission interval (part of the right-hand side; the default 0.005 is the former default's, callers pass the instance's).
    :param safety: the safety constants (part of the right-hand side).
    :param bound_level: the bound level (part of the right-hand side).
    :param r_safe: safe-set radius (carried into the oracle's instance).
    :param delta: level of the confidence statement, in ``(0, 1)``.
    :param prior: pseudo-count of the point estimates, ``> 0``.
    :param anytime: time-uniform bounds (valid at the data-dependent final count).
    :param margin: robust rows held at ``threshold - margin``, ``>= 0``.
    :param oracle_time_limit: seconds per oracle solve, ``> 0``.
    :param kwargs: SB3 PPO arguments (``n_steps``: env steps per sub-env between two solves).
    """

    learner_name = "model-based"
    needs_step_cost = True

    policy_aliases: ClassVar[dict[str, type[Any]]] = {"MlpPolicy": TablePolicy}

    def __init__(
        self,
        policy: Any,
        env: Any,
        n_states: int = 1,
        n_actions: int = 1,
        n_levels: int = 1,
        threshold: float = 0.0,
        xi: float = 0.0,
        norm: str = "next_state",
        obs_mode: str = "forklift",
        T: float = 0.005,
        safety: SafetyConstants | None = None,
        bound_level: float | None = None,
        r_safe: float = 0.5,
        delta: float = _DEFAULT.delta,
        prior: float = _DEFAULT.prior,
        anytime: bool = _DEFAULT.anytime,
        margin: float = _DEFAULT.margin,
        oracle_time_limit: float = _DEFAULT.oracle_time_limit,
        **kwargs: Any,
    ) -> None:
        if get_norm(norm).row_kind != "next":
            raise ValueError(f"norm: model-based bounds the next_state certificate only, got {norm!r}")
        if obs_mode != "forklift":
            raise ValueError(f"obs_mode: model-based outputs a forklift-state table and needs obs mode forklift, got {obs_mode!r}")
        if not 0.0 < float(delta) < 1.0:
            raise ValueError(f"learner.delta: must be in (0, 1), got {delta!r}")
        if not float(prior) > 0.0:
            raise ValueError(f"learner.prior: must be > 0, got {prior!r}")
        if not float(margin) >= 0.0:
            raise ValueError(f"learner.margin: must be >= 0, got {margin!r}")
        if not float(oracle_time_limit) > 0.0:
            raise ValueError(f"learner.oracle_time_limit: must be > 0, got {oracle_time_limit!r}")
        self.delta, self.prior, self.anytime, self.margin = float(delta), float(prior), bool(anytime), float(margin)
        self.oracle_time_limit = float(oracle_time_limit)
        self.threshold, self.xi = float(threshold), float(xi)
        self.rhs = dict(T=float(T), safety=safety or SafetyConstants(), norm=norm, bound_level=bound_level, r_safe=float(r_safe))
        self.model_counts = ModelCounts(int(n_states), int(n_actions), int(n_levels))
        self.design: Design | None = None
        self._adapter: SB3VecEnvAdapter | None = None
        self._new_episode: np.ndarray | None = None
        super().__init__(policy, env, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_adapter", "_new_episode", "design"]

    def extra_state(self) -> dict[str, Any]:
        """What a resume restores besides the SB3 model: the counts and the per-env episode-start flags."""
        flags = None if self._new_episode is None else self._new_episode.copy()
        return {"counts": self.model_counts.to_dict(), "new_episode": flags}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`.

        :param state: a mapping from :meth:`extra_state`.
        """
        self.model_counts = ModelCounts.from_dict(state["counts"])
        flags = state.get("new_episode")
        self._new_episode = None if flags is None else np.array(flags, dtype=bool, copy=True)

    def confidence(self) -> ConfidenceModel:
        """The confidence model of the counts so far (raw bounds)."""
        return confidence_model(self.model_counts, self.delta, self.prior, self.anytime)

    def train(self) -> None:
        """After each rollout: the pessimistic solve on all counts so far, written into the policy's table."""
        self.design = pessimistic_design(self.confidence(), self.threshold, self.gamma, self.rhs, self.margin, self.oracle_time_limit)
        assert isinstance(self.policy, TablePolicy)
        self.policy.set_tables(self.design.forklift_policy, self.design.power_policy)
        self._n_updates += 1
        self.logger.record("model_based/kappa_bound", self.design.kappa_bound)
        self.logger.record("model_based/J_est", self.design.J_est)
        self.logger.record("model_based/certified", float(self.design.certified))
        self.logger.record("model_based/oracle_runs", self.design.oracle_runs)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
