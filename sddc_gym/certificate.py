"""Safety certificate of Theorem 3.1: MATI, ``xi(T)`` and ``kappa(pi, u)`` (MODEL.md section 4).

A policy pair is *certified* for transmission interval ``T`` when
``kappa(pi, u) <= xi(T)``, equivalently ``T <= mati(kappa(pi, u))``.

Two norm modes:

* ``"aggregated"`` (default, what "certified" means): ``theta_eff[s] = sum_l u[s][l] theta[s][l]``,
  ``kappa = max_s' sum_s P_pi[s][s'] theta_eff[s]``. The proof of Theorem 3.1 goes through
  with ``W_k(s) = E[W(e(t_k)) 1{s_k = s}]`` because ``l_k`` is drawn given ``s_k`` alone.
* ``"paper"`` (Theorem 3.1 as printed, for reproduction): the joint chain over ``(s, l)``,
  ``kappa = ||Pm diag(theta)||_inf`` with ``Pm[(s',l')][(s,l)] = P_pi[s][s'] u[s'][l']``.
  In this mode power never lowers the outage term, it only splits mass across rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._validation import check_positive
from .forklift import policy_transition_matrix

NormMode = Literal["aggregated", "paper"]
NORM_MODES: tuple[str, ...] = ("aggregated", "paper")


@dataclass(frozen=True)
class SafetyConstants:
    """Constants of Assumptions 1 and 2.

    :param L1: growth rate of the error Lyapunov function ``W`` (:math:`L_1`).
    :param L2: coupling of ``|x|`` into ``dW/dt`` (:math:`L_2`).
    :param gamma1: ISS gain from ``e`` to ``x`` (:math:`\\bar\\gamma_1`).
    :param w_bar: upper bound ``W(e) <= w_bar |e|`` (:math:`\\bar w`).
    """

    L1: float = 5.0
    L2: float = 5.0
    gamma1: float = 1.0
    w_bar: float = 1.0

    def __post_init__(self) -> None:
        for name in ("L1", "L2", "gamma1", "w_bar"):
            object.__setattr__(self, name, check_positive(getattr(self, name), f"safety.{name}"))


def check_norm(norm: str) -> str:
    if norm not in NORM_MODES:
        raise ValueError(f"norm: must be one of {NORM_MODES}, got {norm!r}")
    return norm


def xi(T: float | np.ndarray, constants: SafetyConstants = SafetyConstants()) -> float | np.ndarray:
    """Certificate threshold ``xi(T) = (exp(-L1 T)(L2 gamma1 + L1 w_bar) - L2 gamma1) / (L1 w_bar)``.

    Decreasing in ``T``; ``xi(0) = 1``. Accepts arrays.
    """
    T_arr = np.asarray(T, dtype=float)
    if np.any(~np.isfinite(T_arr)) or np.any(T_arr <= 0.0):
        raise ValueError(f"T: the transmission interval must be > 0, got {T!r}")
    c = constants
    a = c.L2 * c.gamma1
    # 1 + (a + L1 wb) expm1(-L1 T) / (L1 wb): the same value, without cancelling two O(a) terms.
    out = 1.0 + (a + c.L1 * c.w_bar) * np.expm1(-c.L1 * T_arr) / (c.L1 * c.w_bar)
    return float(out) if out.ndim == 0 else out


def mati(kappa: float | np.ndarray, constants: SafetyConstants = SafetyConstants()) -> float | np.ndarray:
    """Maximum allowable transmission interval ``tau*(kappa) = (1/L1) ln((L2 g1 + L1 wb) / (L2 g1 + L1 wb kappa))``.

    Positive iff ``kappa < 1``; returns ``0.0`` for ``kappa >= 1`` (nothing is certified).
    Inverse of :func:`xi` on ``(0, 1)``.
    """
    k = np.asarray(kappa, dtype=float)
    if np.any(~np.isfinite(k)) or np.any(k < 0.0):
        raise ValueError(f"kappa: must be a finite number >= 0, got {kappa!r}")
    c = constants
    a = c.L2 * c.gamma1
    b = c.L1 * c.w_bar
    out = np.maximum(np.log1p(b * (1.0 - k) / (a + b * k)) / c.L1, 0.0)
    return float(out) if out.ndim == 0 else out


def certificate_rows(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    norm: NormMode = "aggregated",
) -> np.ndarray:
    """The row sums whose maximum is ``kappa``.

    ``aggregated``: shape ``(N,)``, row ``s'`` is ``sum_s P_pi[s][s'] theta_eff[s]``.
    ``paper``: shape ``(N, L)``, row ``(s', l')`` is ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``.
    """
    check_norm(norm)
    P_pi = policy_transition_matrix(transitions, forklift_policy)
    if norm == "aggregated":
        theta_eff = np.einsum("sl,sl->s", power_policy, outage)
        return P_pi.T @ theta_eff
    return power_policy * (P_pi.T @ outage.sum(axis=1))[:, None]


def kappa(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    norm: NormMode = "aggregated",
) -> float:
    """Certificate value ``kappa(pi, u)`` in the chosen norm mode (see module docstring)."""
    return float(np.max(certificate_rows(transitions, outage, forklift_policy, power_policy, norm)))


def joint_chain_matrix(transitions: np.ndarray, forklift_policy: np.ndarray, power_policy: np.ndarray) -> np.ndarray:
    """The paper's ``Pm`` (eq. 15) over pairs ``(s, l)`` flattened as ``s * L + l``.

    ``Pm[(s',l')][(s,l)] = Pr{s', l' | s, l} = P_pi[s][s'] u[s'][l']`` (column-stochastic).
    """
    P_pi = policy_transition_matrix(transitions, forklift_policy)
    n, n_levels = power_policy.shape
    # rows (s', l'), columns (s, l); the source power level l does not enter.
    block = (P_pi.T[:, None, :, None] * power_policy[:, :, None, None]) * np.ones((1, 1, 1, n_levels))
    return block.reshape(n * n_levels, n * n_levels)


def paper_certificate_matrix(transitions: np.ndarray, outage: np.ndarray, forklift_policy: np.ndarray, power_policy: np.ndarray) -> np.ndarray:
    """``Pm diag(theta)`` of Theorem 3.1 as printed; its induced inf-norm is ``kappa`` in mode ``paper``."""
    return joint_chain_matrix(transitions, forklift_policy, power_policy) * outage.reshape(-1)[None, :]


def largest_certified_interval(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    constants: SafetyConstants = SafetyConstants(),
    norm: NormMode = "aggregated",
) -> float:
    """The largest ``T`` the policy pair certifies: ``mati(kappa(pi, u))`` (0 if ``kappa >= 1``)."""
    return float(mati(kappa(transitions, outage, forklift_policy, power_policy, norm), constants))
