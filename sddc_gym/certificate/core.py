"""The safety certificate: ``xi_F(T)``, the MATI, the certificate value ``kappa(pi, u)`` per norm,
the ultimate bound ``B`` and the verdict for a policy pair (docs/certificate.md, docs/model.md section 4).

A policy pair ``(pi, u)`` (forklift policy ``pi[s][a]``, power policy ``u[s][l]``) has the effective
outage ``theta_eff[s] = sum_l u[s][l] theta[s][l]`` and the forklift chain
``P_pi[s][s'] = sum_a pi[s][a] P[a][s][s']``. The certificate compares a *certificate value*
``kappa`` with the threshold ``xi_F(T)``. The norms (:mod:`.norms`, the registry: each norm's rows,
factor ``F``, soundness flag and threshold) differ in what ``kappa`` is and in the factor the proof
charges for closing the loop through the scalar plant; the formulas of ``xi_F(T)``, the MATI and
``B`` are in :mod:`.theorem`. This module applies them to numpy policy tables. "Sound" means the
written proof (docs/certificate.md) implies the conclusion; the printed forms are kept for
reproducing the paper and are not implied by it (the counterexamples are tests).

``B`` is the ultimate bound on ``E |x(t)|_inf`` that the proof gives (``c0`` is the offset of the
error dynamics, the reference's peak acceleration). A :class:`Certificate` with a bound level ``b``
certifies a pair iff ``B(kappa, T) <= b``, that is ``kappa <= xi_F(T) - F gamma1 c0 (1 - e^{-L1 T}) / (L1 w b)``:
still a threshold on ``kappa``, so the oracle's structure does not change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_not_boolean, check_positive
from ..forklift import policy_transition_matrix
from .norms import BOUND_NORMS, CERT_TOL, SPECTRAL, CertificateNorm, NormMode, get_norm
from .theorem import SafetyConstants


def check_norm(norm: str) -> str:
    """Validate a norm name; returns it (:func:`.norms.get_norm` resolves it to the norm).

    :param norm: a norm name.
    """
    return get_norm(norm).name


def is_sound(norm: str) -> bool:
    """Whether the written proof implies the norm's condition (docs/certificate.md).

    :param norm: a norm name.
    """
    return get_norm(norm).sound


def norm_factor(norm: str, n_states: int) -> float:
    """The factor ``F`` of the norm: 1 for ``next_state``, ``N`` for ``aggregated_factor``, 1 for the printed forms.

    :param norm: a norm name.
    :param n_states: ``N``.
    """
    return get_norm(norm).factor(n_states)


def certificate_rows(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    norm: NormMode = "next_state",
) -> np.ndarray:
    """The rows whose maximum is ``kappa``: :meth:`.norms.CertificateNorm.rows` on numpy arrays.

    ``next_state``: shape ``(N,)``, row ``s`` is ``sum_s' P_pi[s][s'] theta_eff[s']`` (the expected outage
    at the next state, from ``s``). ``aggregated`` / ``aggregated_factor``: shape ``(N,)``, row ``s'`` is
    ``sum_s P_pi[s][s'] theta_eff[s]``. ``paper``: shape ``(N, L)``, row ``(s', l')`` is
    ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``.

    :param transitions: ``P[a][s][s']``, shape ``(M, N, N)``.
    :param outage: ``theta[s][l]``, shape ``(N, L)``.
    :param forklift_policy: ``pi[s][a]``, shape ``(N, M)``.
    :param power_policy: ``u[s][l]``, shape ``(N, L)``.
    :param norm: a norm name (:data:`NORM_MODES`).
    """
    form = get_norm(norm)
    return np.asarray(form.rows(policy_transition_matrix(transitions, forklift_policy), outage, power_policy))


def kappa(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    norm: NormMode = "next_state",
) -> float:
    """Certificate value ``kappa(pi, u)`` in the chosen norm: the maximum of :func:`certificate_rows`.

    :param transitions: ``P[a][s][s']``.
    :param outage: ``theta[s][l]``.
    :param forklift_policy: ``pi[s][a]``.
    :param power_policy: ``u[s][l]``.
    :param norm: a norm name.
    """
    return float(np.max(certificate_rows(transitions, outage, forklift_policy, power_policy, norm)))


def spectral_certificate(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    regularisation: float = 1e-9,
) -> tuple[float, float]:
    """The spectral form (:data:`.norms.SPECTRAL`): ``(rho', F)`` with ``diag(theta_eff) P_pi nu <= rho' nu`` and ``F = max nu / min nu``.

    ``nu`` is the Perron vector of ``diag(theta_eff) P_pi + eps 11^T`` (``eps = regularisation``), positive
    even when the chain is reducible, and ``rho'`` its Perron root (at most ``eps N`` above
    ``rho(diag(theta_eff) P_pi)``). Certified at ``T`` iff ``rho' < xi_F(T)`` (docs/certificate.md, section 4).

    :param transitions: ``P[a][s][s']``.
    :param outage: ``theta[s][l]``.
    :param forklift_policy: ``pi[s][a]``.
    :param power_policy: ``u[s][l]``.
    :param regularisation: ``eps``.
    """
    P_pi = policy_transition_matrix(transitions, forklift_policy)
    return SPECTRAL.value(P_pi, np.einsum("sl,sl->s", power_policy, outage), regularisation)


def joint_chain_matrix(transitions: np.ndarray, forklift_policy: np.ndarray, power_policy: np.ndarray) -> np.ndarray:
    """The paper's ``Pm`` (eq. 15) over pairs ``(s, l)`` flattened as ``s * L + l``.

    ``Pm[(s',l')][(s,l)] = Pr{s', l' | s, l} = P_pi[s][s'] u[s'][l']`` (column-stochastic).
    """
    P_pi = policy_transition_matrix(transitions, forklift_policy)
    n, n_levels = power_policy.shape
    # rows (s', l'), columns (s, l); the source power level l does not enter.
    block = (P_pi.T[:, None, :, None] * power_policy[:, :, None, None]) * np.ones((1, 1, 1, n_levels))
    return block.reshape(n * n_levels, n * n_levels)


def paper_certificate_matrix(
    transitions: np.ndarray, outage: np.ndarray, forklift_policy: np.ndarray, power_policy: np.ndarray
) -> np.ndarray:
    """``Pm diag(theta)`` of the paper's theorem as printed; its induced inf-norm is ``kappa`` in mode ``paper``."""
    return joint_chain_matrix(transitions, forklift_policy, power_policy) * outage.reshape(-1)[None, :]


@dataclass(frozen=True)
class Assessment:
    """The certificate's verdict on one policy pair at one ``T``.

    :param norm: the norm used.
    :param sound: whether the proof implies the norm's condition.
    :param kappa: the certificate value.
    :param xi: ``xi_F(T)``, the small-gain threshold.
    :param threshold: the threshold the certificate demands (``xi_F(T)`` tightened by the bound level).
    :param certified: ``kappa <= threshold`` (and, for sound norms, ``B`` finite).
    :param margin: ``threshold - kappa`` (negative when not certified).
    :param bound: the ultimate bound ``B`` on ``E |x|_inf`` (``None`` for printed forms or when ``kappa >= xi_F``).
    :param bound_ratio: ``B / r_safe``: through Markov's inequality, a bound on ``limsup Pr(|x(t)|_inf > r_safe)``.
    """

    norm: str
    sound: bool
    kappa: float
    xi: float
    threshold: float
    certified: bool
    margin: float
    bound: float | None
    bound_ratio: float | None

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Certificate:
    """What *certified* means: the constants, the norm, an optional bound level and the safe radius.

    :param constants: the safety constants.
    :param norm: a norm name, one of :data:`NORM_MODES` (resolved by :func:`.norms.get_norm`; :attr:`form` is the object).
    :param bound_level: ``b``: certified iff ``B(kappa, T) <= b`` (sound norms only); ``None``: iff
        ``kappa <= xi_F(T)`` (strict, ``B`` finite, for sound norms).
    :param r_safe: radius of the safe set ``|x|_inf <= r_safe``, for ``B / r_safe``.
    """

    constants: SafetyConstants = SafetyConstants()
    norm: NormMode = "next_state"
    bound_level: float | None = None
    r_safe: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.constants, SafetyConstants):
            raise ValueError(f"safety: must be a SafetyConstants, got {type(self.constants).__name__}")
        form = get_norm(self.norm)
        object.__setattr__(self, "r_safe", check_positive(check_not_boolean(self.r_safe, "r_safe"), "r_safe"))
        if self.bound_level is not None:
            object.__setattr__(self, "bound_level", check_positive(check_not_boolean(self.bound_level, "bound_level"), "bound_level"))
            if not form.has_bound:
                raise ValueError(
                    f"bound_level: needs a norm the proof supports {BOUND_NORMS}; norm {self.norm!r} is the printed form and has no bound"
                )

    @property
    def form(self) -> CertificateNorm:
        """The norm object of :attr:`norm` (its rows, factor, soundness and threshold)."""
        return get_norm(self.norm)

    @property
    def sound(self) -> bool:
        """Whether the written proof implies this certificate's conclusion."""
        return self.form.sound

    def factor(self, n_states: int) -> float:
        """The factor ``F`` for ``N = n_states``.

        :param n_states: ``N``.
        """
        return self.form.factor(n_states)

    def xi(self, T: float, n_states: int) -> float:
        """``xi_F(T)``: the small-gain threshold (sound norms use ``w_lower`` and ``F``).

        :param T: transmission interval.
        :param n_states: ``N``.
        """
        return self.form.xi(T, self.constants, n_states)

    def threshold(self, T: float, n_states: int) -> float:
        """The largest certified ``kappa`` at ``T``: ``xi_F(T) - F gamma1 c0 (1 - e^{-L1 T}) / (L1 w b)``.

        :param T: transmission interval.
        :param n_states: ``N``.
        """
        return self.form.threshold(T, self.constants, n_states, self.bound_level)

    def bound(self, kappa_value: float, T: float, n_states: int) -> float | None:
        """``B(kappa, T)`` for sound norms (``inf`` when ``kappa >= xi_F(T)``); ``None`` for printed forms.

        :param kappa_value: a certificate value.
        :param T: transmission interval.
        :param n_states: ``N``.
        """
        return self.form.bound(kappa_value, T, self.constants, n_states)

    def largest_T(self, kappa_value: float, n_states: int, T_max: float = 10.0) -> float:
        """The largest ``T <= T_max`` whose threshold admits ``kappa_value`` (0 if none): :meth:`.norms.CertificateNorm.largest_T`.

        :param kappa_value: a certificate value.
        :param n_states: ``N``.
        :param T_max: the largest ``T`` considered.
        """
        return self.form.largest_T(kappa_value, self.constants, n_states, self.bound_level, T_max)

    def assess(
        self,
        transitions: np.ndarray,
        outage: np.ndarray,
        forklift_policy: np.ndarray,
        power_policy: np.ndarray,
        T: float,
        tol: float = CERT_TOL,
    ) -> Assessment:
        """The verdict on ``(pi, u)`` at ``T``: certified or not, margin, ``B`` and ``B / r_safe``."""
        n = int(np.asarray(outage).shape[0])
        k = kappa(transitions, outage, forklift_policy, power_policy, self.norm)
        thr = self.threshold(T, n)
        ok = k <= thr + tol
        bound = self.bound(k, T, n)
        if bound is not None and not np.isfinite(bound):
            ok = False
        return Assessment(
            norm=self.norm,
            sound=self.sound,
            kappa=k,
            xi=self.xi(T, n),
            threshold=thr,
            certified=bool(ok),
            margin=float(thr - k),
            bound=bound if bound is not None and np.isfinite(bound) else None,
            bound_ratio=bound / self.r_safe if bound is not None and np.isfinite(bound) else None,
        )


def largest_certified_interval(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    constants: SafetyConstants = SafetyConstants(),
    norm: NormMode = "aggregated",
) -> float:
    """The largest ``T`` the policy pair certifies without a bound level: ``mati(kappa)`` with the norm's factor."""
    n = int(np.asarray(outage).shape[0])
    k = kappa(transitions, outage, forklift_policy, power_policy, norm)
    return get_norm(norm).mati(k, constants, n)
