"""Reference policies for ``SDDC-ArmForklift-v0`` with a Stable-Baselines3-like ``predict``.

Every policy here is a stationary randomised pair ``(pi, u)``: forklift ``pi[s][a]`` and radio
``u[s][l]``, functions of the forklift state alone. The state is read from the one-hot at the
front of the observation, so the policies work with both observation modes (``full`` and
``forklift``) and on single ``(D,)`` or batched ``(B, D)`` observations. Each policy samples
from its own seeded generator (independent of the env's).

* :class:`StationaryPolicy` - the generic one;
* :func:`oracle_policy` - from the co-design oracle's result (``forklift_policy``, ``power_policy``);
* :func:`separation_policy` - the paper's separation baseline, worst-case or sequential variant;
* :func:`fixed_policy` - a given pair;
* :func:`always_high_power_policy` - the MDP's optimal forklift policy (ignoring power and safety,
  computed here by policy iteration) with maximum power everywhere;
* :func:`random_policy` - uniform over actions and power levels.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .forklift import FiniteMDP, check_policy, policy_transition_matrix
from .sampling import inverse_cdf


class StationaryPolicy:
    """Sample ``a ~ pi[s]`` and ``l ~ u[s]`` where ``s`` is the one-hot forklift state in the observation.

    :param forklift_policy: ``pi[s][a]``, shape ``(N, M)``, row-stochastic.
    :param power_policy: ``u[s][l]``, shape ``(N, L)``, row-stochastic.
    :param seed: seed of the policy's own generator (``None``: fresh entropy).
    :param name: label used in ``repr`` and reports.
    """

    def __init__(self, forklift_policy: np.ndarray, power_policy: np.ndarray, seed: int | None = None, name: str = "stationary") -> None:
        pi = np.asarray(forklift_policy, dtype=float)
        if pi.ndim != 2:
            raise ValueError(f"forklift_policy: must have shape (N, M), got {pi.shape}")
        self.forklift_policy = check_policy(pi, pi.shape, "forklift_policy")
        n_states = pi.shape[0]
        u = np.asarray(power_policy, dtype=float)
        if u.ndim != 2 or u.shape[0] != n_states:
            raise ValueError(f"power_policy: must have shape ({n_states}, L), got {u.shape}")
        self.power_policy = check_policy(u, u.shape, "power_policy")
        self.name = str(name)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._pi_cdf = np.cumsum(self.forklift_policy, axis=1)
        self._u_cdf = np.cumsum(self.power_policy, axis=1)

    @property
    def n_states(self) -> int:
        return self.forklift_policy.shape[0]

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the policy's generator."""
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def forklift_states(self, obs: np.ndarray) -> np.ndarray:
        """Forklift states read from the one-hot block ``obs[..., :N]``, shape ``(B,)``.

        :raises ValueError: if the observation is too short or the block is not one-hot.
        """
        obs = np.asarray(obs)
        n = self.n_states
        if obs.ndim not in (1, 2) or obs.shape[-1] < n:
            raise ValueError(f"obs: must have shape (D,) or (B, D) with D >= {n} (one-hot of {n} forklift states first), got {obs.shape}")
        block = obs.reshape(-1, obs.shape[-1])[:, :n]
        s = np.argmax(block, axis=1)
        if not (np.all(np.isin(block, (0.0, 1.0))) and np.all(block.sum(axis=1) == 1.0)):
            raise ValueError(f"obs: the first {n} entries must be a one-hot forklift state")
        return s

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        """Actions for one or a batch of observations (SB3 signature).

        :param observation: ``(D,)`` or ``(B, D)``.
        :param state: ignored (stationary policies are memoryless).
        :param episode_start: ignored.
        :param deterministic: take the most likely action / level in each state instead of sampling.
        :return: ``(actions, None)`` with ``actions`` int64 ``(2,)`` or ``(B, 2)``.
        """
        single = np.asarray(observation).ndim == 1
        s = self.forklift_states(observation)
        if deterministic:
            a = np.argmax(self.forklift_policy[s], axis=1)
            lvl = np.argmax(self.power_policy[s], axis=1)
        else:
            r = self.rng.random((2, s.shape[0]))
            a = inverse_cdf(self._pi_cdf[s], r[0])
            lvl = inverse_cdf(self._u_cdf[s], r[1])
        actions = np.stack([a, lvl], axis=1).astype(np.int64)
        return (actions[0] if single else actions), None

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """``predict(observation)[0]``."""
        return self.predict(observation)[0]

    def __repr__(self) -> str:
        return f"StationaryPolicy(name={self.name!r}, N={self.n_states}, seed={self.seed!r})"


def _get(obj: Any, key: str) -> Any:
    if isinstance(obj, dict):
        return obj.get(key)
    return getattr(obj, key, None)


def fixed_policy(forklift_policy: np.ndarray, power_policy: np.ndarray, seed: int | None = None) -> StationaryPolicy:
    """A given pair ``(pi, u)``."""
    return StationaryPolicy(forklift_policy, power_policy, seed, name="fixed")


def oracle_policy(result: Any, seed: int | None = None) -> StationaryPolicy:
    """The co-design oracle's policy.

    :param result: anything with ``forklift_policy`` (``N x M``) and ``power_policy`` (``N x L``),
        as attributes or dict keys: ``sddc_gym.codesign.solve(instance)``'s ``CodesignResult`` or
        the JSON of ``python -m sddc_gym.codesign solve --json``.
    :raises ValueError: if the result carries no policy (e.g. status ``"infeasible"``).
    """
    pi, u = _get(result, "forklift_policy"), _get(result, "power_policy")
    if pi is None or u is None:
        status = _get(result, "status")
        raise ValueError(f"result: has no forklift_policy/power_policy (status {status!r}); an infeasible instance has no oracle policy")
    return StationaryPolicy(pi, u, seed, name="oracle")


SEPARATION_VARIANTS: tuple[str, ...] = ("worst_case", "sequential")


def separation_policy(result: Any, variant: str = "worst_case", seed: int | None = None) -> StationaryPolicy:
    """The separation baseline (docs/model.md, section 6).

    :param result: the separation design: the worst-case pair at top level (``forklift_policy``,
        ``power_policy``) and the sequential one under ``sequential`` (attribute or key), as printed
        by ``python -m sddc_gym.codesign separation --json``. A bare pair is accepted too
        (with ``variant="worst_case"``).
    :param variant: ``"worst_case"`` or ``"sequential"``.
    """
    if variant not in SEPARATION_VARIANTS:
        raise ValueError(f"variant: must be one of {SEPARATION_VARIANTS}, got {variant!r}")
    src = result if variant == "worst_case" else _get(result, "sequential")
    if src is None:
        raise ValueError("result: has no 'sequential' design")
    pi, u = _get(src, "forklift_policy"), _get(src, "power_policy")
    if pi is None or u is None:
        raise ValueError(f"result: the {variant} separation design has no policy (status {_get(src, 'status')!r}: infeasible)")
    return StationaryPolicy(pi, u, seed, name=f"separation_{variant}")


def optimal_forklift_policy(mdp: FiniteMDP, alpha: float) -> np.ndarray:
    """Deterministic optimal policy of the forklift MDP alone (no power, no safety) by policy iteration.

    Minimises ``sum_k alpha^k c(s_k, a_k)``; ties go to the lowest action index.

    :param mdp: forklift MDP.
    :param alpha: discount in (0, 1).
    :return: ``pi[s][a]`` one-hot rows, shape ``(N, M)``.
    """
    if not (0.0 < float(alpha) < 1.0):
        raise ValueError(f"alpha: must lie in the open interval (0, 1), got {alpha!r}")
    n, m = mdp.n_states, mdp.n_actions
    act = np.zeros(n, dtype=int)
    for _ in range(10 * n * m + 10):
        pi = np.eye(m)[act]
        P_pi = policy_transition_matrix(mdp.transitions, pi)
        V = np.linalg.solve(np.eye(n) - alpha * P_pi, np.einsum("sa,sa->s", pi, mdp.cost))
        Q = mdp.cost + alpha * np.einsum("ast,t->sa", mdp.transitions, V)
        best = Q.min(axis=1, keepdims=True)
        # keep the current action unless another is better by more than rounding
        improve = Q[np.arange(n), act] > best[:, 0] + 1e-12 * (1.0 + np.abs(best[:, 0]))
        if not improve.any():
            return np.eye(m)[act]
        act = np.where(improve, np.argmax(best + 1e-12 * (1.0 + np.abs(best)) >= Q, axis=1), act)
    raise RuntimeError("policy iteration did not converge")  # pragma: no cover


def always_high_power_policy(instance: Any, seed: int | None = None) -> StationaryPolicy:
    """Unconstrained forklift (the MDP's optimal policy, ignoring power and safety) and maximum power everywhere.

    :param instance: anything with ``mdp``, ``channel`` and ``alpha`` (e.g. the env's ``cfg.instance``).
    """
    pi = optimal_forklift_policy(instance.mdp, instance.alpha)
    u = np.zeros((instance.mdp.n_states, instance.channel.n_levels))
    u[:, -1] = 1.0
    return StationaryPolicy(pi, u, seed, name="always_high_power")


def random_policy(n_states: int, n_actions: int, n_levels: int, seed: int | None = None) -> StationaryPolicy:
    """Uniform over forklift actions and power levels in every state."""
    for name, v in (("n_states", n_states), ("n_actions", n_actions), ("n_levels", n_levels)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise ValueError(f"{name}: must be a positive integer, got {v!r}")
    return StationaryPolicy(
        np.full((n_states, n_actions), 1.0 / n_actions), np.full((n_states, n_levels), 1.0 / n_levels), seed, name="random"
    )
