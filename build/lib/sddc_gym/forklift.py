"""Forklift MDP ``M = {S, s0, A, P, c}`` and exact stationary-policy quantities (docs/model.md, sections 1 and 5).

Conventions: ``transitions[a][s][s'] = Pr{s' | s, a}``, ``cost[s][a]``,
``initial[s] = D0(s)``. A stationary forklift policy is ``pi[s][a]``, a power
policy is ``u[s][l]``; both are row-stochastic arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_float_array, check_nonnegative, check_open_unit, check_stochastic
from .channel import SDDCChannel
from .sampling import inverse_cdf

STAY, GO = 0, 1


@dataclass(frozen=True)
class FiniteMDP:
    """A finite MDP with ``N`` states and ``M`` actions.

    :param transitions: ``P[a][s][s']``, shape ``(M, N, N)``, each ``P[a][s]`` a distribution.
    :param cost: ``c[s][a] >= 0``, shape ``(N, M)``.
    :param initial: ``D0[s]``, shape ``(N,)``, a distribution.
    """

    transitions: np.ndarray
    cost: np.ndarray
    initial: np.ndarray

    def __post_init__(self) -> None:
        P = as_float_array(self.transitions, "transitions", ndim=3)
        n_actions, n_states, n_next = P.shape
        if n_states != n_next:
            raise ValueError(f"transitions: must have shape (M, N, N), got {P.shape}")
        check_stochastic(P, "transitions", axis=2)
        cost = as_float_array(self.cost, "cost", shape=(n_states, n_actions))
        check_nonnegative(cost, "cost")
        d0 = as_float_array(self.initial, "initial", shape=(n_states,))
        check_stochastic(d0, "initial", axis=0)
        object.__setattr__(self, "transitions", P)
        object.__setattr__(self, "cost", cost)
        object.__setattr__(self, "initial", d0)

    @property
    def n_states(self) -> int:
        return self.transitions.shape[1]

    @property
    def n_actions(self) -> int:
        return self.transitions.shape[0]

    def sample_initial(self, rng: np.random.Generator, size: int | None = None) -> np.ndarray | int:
        """Draw ``s_0 ~ D0``."""
        out = rng.choice(self.n_states, size=size, p=self.initial)
        return int(out) if size is None else out

    def sample_next(self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draw ``s' ~ P[a][s]`` element-wise by inverse-CDF on one uniform per element."""
        states = np.asarray(states)
        cdf = np.cumsum(self.transitions[np.asarray(actions), states], axis=-1)
        u = rng.random(states.shape)
        return inverse_cdf(cdf.reshape(-1, self.n_states), u.reshape(-1)).reshape(states.shape)


def paper_two_state(slip: float = 0.0) -> FiniteMDP:
    """The paper's forklift: ``s1`` good region, ``s2`` shadow region; ``stay = 0`` keeps, ``go = 1`` switches.

    Costs ``c[s1] = (1.5, 0.5)``, ``c[s2] = (1.0, 1.0)``, ``D0 = (0.5, 0.5)``.

    :param slip: probability in [0, 1) that an action has the other action's effect
        (0 gives the paper's deterministic moves).
    """
    if not (0.0 <= float(slip) < 1.0):
        raise ValueError(f"slip: must lie in [0, 1), got {slip!r}")
    keep = np.eye(2)
    switch = keep[::-1]
    P = np.stack([(1 - slip) * keep + slip * switch, (1 - slip) * switch + slip * keep])
    return FiniteMDP(transitions=P, cost=np.array([[1.5, 0.5], [1.0, 1.0]]), initial=np.array([0.5, 0.5]))


def stay_policy(stay_s1: float, stay_s2: float) -> np.ndarray:
    """Two-state forklift policy from the paper's ``u_i = Pr{stay | s_i}``."""
    for name, v in (("stay_s1", stay_s1), ("stay_s2", stay_s2)):
        if not (0.0 <= float(v) <= 1.0):
            raise ValueError(f"{name}: must lie in [0, 1], got {v!r}")
    return np.array([[stay_s1, 1.0 - stay_s1], [stay_s2, 1.0 - stay_s2]])


def check_policy(policy: np.ndarray, shape: tuple[int, int], field: str) -> np.ndarray:
    """Validate a row-stochastic stationary policy of the given shape."""
    arr = as_float_array(policy, field, shape=shape)
    check_stochastic(arr, field, axis=1)
    return arr


def policy_transition_matrix(transitions: np.ndarray, forklift_policy: np.ndarray) -> np.ndarray:
    """``P_pi[s][s'] = sum_a pi[s][a] P[a][s][s']``."""
    return np.einsum("sa,ast->st", forklift_policy, transitions)


def occupation_measure(mdp: FiniteMDP, forklift_policy: np.ndarray, alpha: float) -> np.ndarray:
    """Discounted state occupation ``d = (1 - alpha) (I - alpha P_pi^T)^{-1} D0``; sums to 1."""
    P_pi = policy_transition_matrix(mdp.transitions, forklift_policy)
    return (1.0 - alpha) * np.linalg.solve(np.eye(mdp.n_states) - alpha * P_pi.T, mdp.initial)


def discounted_cost(
    mdp: FiniteMDP,
    channel: SDDCChannel,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    alpha: float,
    weight: float = 1.0,
) -> float:
    """Normalised discounted cost ``J(pi, u)`` of docs/model.md, section 5.

    ``J = sum_{s,a} delta[s][a] (c[s][a] + lambda sum_l u[s][l] c_p[l])`` with
    ``delta[s][a] = d[s] pi[s][a]``; equals ``(1 - alpha) sum_k alpha^k E[c(s_k, a_k) + lambda c_p(l_k)]``.

    :param weight: ``lambda >= 0``, the weight of the power cost.
    """
    alpha = check_open_unit(alpha, "alpha")
    pi = check_policy(forklift_policy, (mdp.n_states, mdp.n_actions), "forklift_policy")
    u = check_policy(power_policy, (mdp.n_states, channel.n_levels), "power_policy")
    d = occupation_measure(mdp, pi, alpha)
    per_state = np.einsum("sa,sa->s", pi, mdp.cost) + weight * u @ channel.power_cost
    return float(d @ per_state)


def stationary_distribution(P_pi: np.ndarray) -> np.ndarray:
    """A stationary distribution of ``P_pi`` (left eigenvector for eigenvalue 1, least squares)."""
    n = P_pi.shape[0]
    A = np.vstack([P_pi.T - np.eye(n), np.ones((1, n))])
    b = np.zeros(n + 1)
    b[-1] = 1.0
    return np.linalg.lstsq(A, b, rcond=None)[0]
