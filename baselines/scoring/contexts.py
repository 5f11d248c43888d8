"""Certify only what the proof covers: policies that see more than the forklift state.

The certificate's proof (docs/certificate.md, section 3, step 2) uses the policy in one place: the
conditional probability that the *next* packet is lost, given everything up to now, is at most
``kappa``. A stationary forklift-state pair gives exactly the row ``(P_pi theta_eff)[s_k]``. A policy
whose action also depends on a *context* ``c`` (the arm's error, the age of the measurement, the
fate of the last packet: obs mode ``full``) can correlate that probability with the error it
multiplies, and its per-state *marginal* then proves nothing (docs/baselines.md, "Policies that see
more than the forklift state": a delivery-flag policy with marginal ``kappa`` 0.281 whose worst-case
mean grows x1.17 per step).

The sound replacement, for a policy with a finite set of contexts ``C``: the next packet is lost
with conditional probability ``theta_eff(s_{k+1}, c_{k+1}) <= thetamax[s_{k+1}] = max_c theta_eff(s_{k+1}, c)``,
and ``s_{k+1}`` is drawn from ``P_{pi(.|s_k, c_k)}[s_k]`` independently of the arm's path, so the
row bound is ``max_c sum_s' P_{pi(.|s, c)}[s][s'] thetamax[s']``. :func:`worst_context_tables` builds
a stationary pair whose rows are exactly those worst-context rows (per state, the power row of
the context with the largest outage and the forklift row of the context with the largest row), so
the instance's own certificate (``assess``) gives the verdict and ``B``. This needs a norm whose
rows are ``next``-state rows, increasing in ``theta_eff`` (``next_state``); any other norm, and any
policy whose context set is not finite (a network fed the continuous tracking error), is reported
*not certifiable* with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sddc_gym.forklift import policy_transition_matrix
from sddc_gym.model import CodesignInstance

#: The reason given for a policy that declares no finite context set.
NO_CONTEXTS = "its action depends on more than the forklift state and it declares no finite set of contexts"


@dataclass(frozen=True)
class ContextVerdict:
    """How a policy that is not stationary in the forklift state is certified.

    :param certifiable: whether the proof covers it (then ``forklift_policy`` and ``power_policy``
        are the worst-context tables the certificate is evaluated at).
    :param forklift_policy: worst-context ``pi[s][a]`` (``None`` if not certifiable).
    :param power_policy: worst-context ``u[s][l]`` (``None`` if not certifiable).
    :param reason: why it is not certifiable (``None`` if it is).
    :param n_contexts: the number of contexts enumerated (0 if none).
    """

    certifiable: bool
    forklift_policy: np.ndarray | None
    power_policy: np.ndarray | None
    reason: str | None
    n_contexts: int


def not_certifiable(reason: str) -> ContextVerdict:
    """The verdict for a policy the proof does not cover.

    :param reason: one line, for the table and ``summary.json``.
    """
    return ContextVerdict(False, None, None, reason, 0)


def worst_context_tables(instance: CodesignInstance, forklift_by_context: np.ndarray, power_by_context: np.ndarray) -> ContextVerdict:
    """The stationary pair whose certificate rows are the worst over every context (module docstring).

    :param instance: the co-design instance (its ``P``, ``theta`` and norm).
    :param forklift_by_context: ``pi[c][s][a]``, shape ``(C, N, M)``: the action probabilities in
        forklift state ``s`` under context ``c``, for *every* context the policy can see.
    :param power_by_context: ``u[c][s][l]``, shape ``(C, N, L)``.
    :raises ValueError: tables of the wrong shape or not row-stochastic (one line).
    """
    form = instance.certificate.form
    if form.row_kind != "next":
        return not_certifiable(f"the worst-context bound is proven for next-state rows only; norm {form.name!r} has {form.row_kind!r} rows")
    n, m, lv = instance.n_states, instance.n_actions, instance.n_levels
    pi_c = np.asarray(forklift_by_context, dtype=float)
    u_c = np.asarray(power_by_context, dtype=float)
    if pi_c.ndim != 3 or pi_c.shape[1:] != (n, m) or len(pi_c) == 0:
        raise ValueError(f"forklift_by_context: must have shape (C, {n}, {m}) with C >= 1, got {pi_c.shape}")
    if u_c.shape != (len(pi_c), n, lv):
        raise ValueError(f"power_by_context: must have shape ({len(pi_c)}, {n}, {lv}), got {u_c.shape}")
    for name, t in (("forklift_by_context", pi_c), ("power_by_context", u_c)):
        if not (np.all(np.isfinite(t)) and np.all(t >= 0) and np.allclose(t.sum(axis=2), 1.0, atol=1e-9)):
            raise ValueError(f"{name}: every row must be a probability vector")
    states = np.arange(n)
    # thetamax[s'] = max_c theta_eff(s', c): the power row of the worst context, per state
    theta_eff = (u_c * instance.theta[None]).sum(axis=2)  # (C, N)
    u_w = u_c[np.argmax(theta_eff, axis=0), states]
    # row s only involves pi[s]: per state, the forklift row of the context with the largest row
    rows = np.stack([np.asarray(form.rows(policy_transition_matrix(instance.P, pi), instance.theta, u_w)) for pi in pi_c])  # (C, N)
    pi_w = pi_c[np.argmax(rows, axis=0), states]
    return ContextVerdict(True, pi_w, u_w, None, len(pi_c))


def context_verdict(policy: object, instance: CodesignInstance) -> ContextVerdict:
    """The verdict for a policy that is not stationary in the forklift state.

    A policy declares its contexts with ``context_tables()`` (``(pi[c][s][a], u[c][s][l])`` over every
    context, or ``None`` if the set is not finite) and may say why with ``context_reason``.

    :param policy: the policy (a :class:`~baselines.scoring.evaluation.Scorable`).
    :param instance: the co-design instance.
    """
    get = getattr(policy, "context_tables", None)
    tables = get() if callable(get) else None
    if tables is None:
        return not_certifiable(str(getattr(policy, "context_reason", NO_CONTEXTS)))
    return worst_context_tables(instance, *tables)


class DeliveryFlagScorable:
    """A policy of the forklift state and the fate of the last packet (obs mode ``full``).

    Two contexts, the observation's ``last_delivered`` flag (1 at reset): ``pi[d][s][a]``, ``u[d][s][l]``.
    The smallest policy that sees more than the forklift state, so the smallest the marginal
    certificate is wrong for; its context set is finite, so the worst-context bound applies.

    :param name: report label.
    :param forklift_by_flag: ``pi[d][s][a]``, shape ``(2, N, M)`` (``d = 0``: the last packet was lost).
    :param power_by_flag: ``u[d][s][l]``, shape ``(2, N, L)``.
    """

    def __init__(self, name: str, forklift_by_flag: np.ndarray, power_by_flag: np.ndarray) -> None:
        self.name = name
        self.pi = np.asarray(forklift_by_flag, dtype=float)
        self.u = np.asarray(power_by_flag, dtype=float)
        if self.pi.ndim != 3 or self.pi.shape[0] != 2 or self.u.ndim != 3 or self.u.shape[:2] != self.pi.shape[:2]:
            raise ValueError(
                f"forklift_by_flag, power_by_flag: must have shapes (2, N, M) and (2, N, L), got {self.pi.shape}, {self.u.shape}"
            )

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.pi.shape[1]
        if obs.shape[1] != n + 6:
            raise ValueError(f"obs: a delivery-flag policy needs obs mode 'full' (dimension {n + 6}), got dimension {obs.shape[1]}")
        s = np.argmax(obs[:, :n], axis=1)
        d = (obs[:, n + 5] > 0.5).astype(int)
        return self.pi[d, s], self.u[d, s]

    def exact_tables(self) -> None:
        return None

    def context_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """``(pi[d][s][a], u[d][s][l])`` over both flags: every context the policy can see."""
        return self.pi, self.u
