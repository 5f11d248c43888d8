"""The safety certificate: ``xi_F(T)``, the MATI, the certificate value ``kappa(pi, u)`` per norm,
the ultimate bound ``B`` and the verdict for a policy pair (docs/certificate.md, docs/model.md section 4).

A policy pair ``(pi, u)`` (forklift policy ``pi[s][a]``, power policy ``u[s][l]``) has the effective
outage ``theta_eff[s] = sum_l u[s][l] theta[s][l]`` and the forklift chain
``P_pi[s][s'] = sum_a pi[s][a] P[a][s][s']``. The certificate compares a *certificate value*
``kappa`` with the threshold ``xi_F(T)``; the norms differ in what ``kappa`` is and in the factor
``F`` the proof charges for closing the loop through the scalar plant:

============================  ===============================================  ==============  ======
norm                          ``kappa``                                        factor ``F``    sound
============================  ===============================================  ==============  ======
``"next_state"``              ``max_s sum_s' P_pi[s][s'] theta_eff[s']``        1               yes
``"aggregated_factor"``       ``max_s' sum_s P_pi[s][s'] theta_eff[s]``         ``N``           yes
``"aggregated"`` (printed)    the same rows                                    none            no
``"paper"`` (printed)         ``max_(s',l') u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``  none  no
============================  ===============================================  ==============  ======

and, for evaluation only, the spectral form (:func:`spectral_certificate`): ``rho(diag(theta_eff) P_pi)``
with ``F = max nu / min nu`` for its Perron vector ``nu``. "Sound" means the written proof
(docs/certificate.md) implies the conclusion; the printed forms are kept for reproducing the paper
and are not implied by it (the counterexamples are tests).

With ``a = L2 F gamma1`` and ``b = L1 w`` (``w`` the lower constant of ``W``; the printed forms use
``w_bar`` and ``F = 1`` as the paper does)::

    xi_F(T) = (exp(-L1 T) (a + b) - a) / b
    B(kappa, T) = F gamma1 c0 (1 - exp(-L1 T)) / (L1 w (xi_F(T) - kappa))      (kappa < xi_F(T))

``B`` is the ultimate bound on ``E |x(t)|_inf`` that the proof gives (``c0`` is the offset of the
error dynamics, the reference's peak acceleration). A :class:`Certificate` with a bound level ``b``
certifies a pair iff ``B(kappa, T) <= b``, that is ``kappa <= xi_F(T) - F gamma1 c0 (1 - e^{-L1 T}) / (L1 w b)``:
still a threshold on ``kappa``, so the oracle's structure does not change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .._validation import check_nonnegative_scalar, check_not_boolean, check_positive
from ..forklift import policy_transition_matrix

NormMode = Literal["next_state", "aggregated_factor", "aggregated", "paper"]
NORM_MODES: tuple[str, ...] = ("next_state", "aggregated_factor", "aggregated", "paper")
#: Norms whose condition the written proof implies (docs/certificate.md, sections 3-4).
SOUND_NORMS: tuple[str, ...] = ("next_state", "aggregated_factor")
#: Norms with a per-source-state row (``(N,)`` rows); ``paper`` has ``(N, L)`` rows.
STATE_ROW_NORMS: tuple[str, ...] = ("next_state", "aggregated_factor", "aggregated")
#: ``kappa <= threshold + CERT_TOL`` counts as certified (solvers land on the boundary up to ~1e-11).
CERT_TOL = 1e-9


@dataclass(frozen=True)
class SafetyConstants:
    """Constants of the two assumptions of the safety theorem (docs/certificate.md, section 2).

    :param L1: growth rate of the error Lyapunov function ``W`` (:math:`L_1`): the sector bound of the
        network-induced error ``e`` in the error dynamics.
    :param L2: coupling of the tracking error ``|x|`` into ``dW/dt`` (:math:`L_2`).
    :param gamma1: gain of the plant from ``W(e)`` to ``|x|`` as a positive linear kernel bound
        (:math:`\\bar\\gamma_1`).
    :param w_bar: upper constant ``W(e) <= w_bar |e|`` (:math:`\\bar w`), used by the printed forms.
    :param w_lower: lower constant ``w_lower |e| <= W(e)`` (:math:`\\underline w`), used by the sound
        forms; ``None`` means ``w_bar`` (true for ``W = |e|_inf``, where both are 1).
    :param offset: ``c0 = sup_t |g(t, 0, 0)|``, the offset of the error dynamics (0 for a constant
        reference). It scales the ultimate bound ``B``.
    :param L3: coupling of the disturbance ``|w|`` into ``dW/dt`` (:math:`L_3`), reported only.
    """

    L1: float = 5.0
    L2: float = 5.0
    gamma1: float = 1.0
    w_bar: float = 1.0
    w_lower: float | None = None
    offset: float = 0.0
    L3: float | None = None

    def __post_init__(self) -> None:
        for name in ("L1", "L2", "gamma1", "w_bar"):
            object.__setattr__(self, name, check_positive(check_not_boolean(getattr(self, name), f"safety.{name}"), f"safety.{name}"))
        w_lower = (
            self.w_bar if self.w_lower is None else check_positive(check_not_boolean(self.w_lower, "safety.w_lower"), "safety.w_lower")
        )
        if w_lower > self.w_bar:
            raise ValueError(f"safety.w_lower: must be <= w_bar ({self.w_bar:g}), got {w_lower:g}")
        object.__setattr__(self, "w_lower", w_lower)
        object.__setattr__(self, "offset", check_nonnegative_scalar(check_not_boolean(self.offset, "safety.c0"), "safety.c0"))
        if self.L3 is not None:
            object.__setattr__(self, "L3", check_positive(check_not_boolean(self.L3, "safety.L3"), "safety.L3"))

    @property
    def w(self) -> float:
        """The lower constant of ``W`` (``w_lower``), as a float."""
        return float(self.w_lower if self.w_lower is not None else self.w_bar)

    def to_dict(self) -> dict[str, float]:
        """The instance file's ``"safety"`` object (``c0`` for the offset)."""
        out = {"L1": self.L1, "L2": self.L2, "gamma1": self.gamma1, "w_bar": self.w_bar}
        if self.w != self.w_bar:
            out["w_lower"] = self.w
        if self.offset:
            out["c0"] = self.offset
        if self.L3 is not None:
            out["L3"] = float(self.L3)
        return out

    @classmethod
    def from_dict(cls, data: Any) -> SafetyConstants:
        """Read the instance file's ``"safety"`` object.

        :param data: a mapping with ``L1``, ``L2``, ``gamma1``, ``w_bar`` and optional ``w_lower``, ``c0``, ``L3``.
        """
        if not isinstance(data, dict):
            raise ValueError("safety: must be an object with keys L1, L2, gamma1, w_bar (and optional w_lower, c0, L3)")
        bad = sorted(set(data) - {"L1", "L2", "gamma1", "w_bar", "w_lower", "c0", "L3"})
        if bad:
            raise ValueError(f"safety: unknown key(s) {', '.join(bad)}")
        kwargs = {k: data[k] for k in ("L1", "L2", "gamma1", "w_bar", "w_lower", "L3") if k in data}
        if "c0" in data:
            kwargs["offset"] = data["c0"]
        return cls(**kwargs)


def check_norm(norm: str) -> str:
    """Validate a norm name; returns it."""
    if not isinstance(norm, str) or norm not in NORM_MODES:
        raise ValueError(f"norm: must be one of {NORM_MODES}, got {norm!r}")
    return norm


def is_sound(norm: str) -> bool:
    """Whether the written proof implies the norm's condition (docs/certificate.md)."""
    return check_norm(norm) in SOUND_NORMS


def norm_factor(norm: str, n_states: int) -> float:
    """The factor ``F`` of the norm: 1 for ``next_state``, ``N`` for ``aggregated_factor``, 1 for the printed forms."""
    return float(n_states) if check_norm(norm) == "aggregated_factor" else 1.0


def _check_T(T: float | np.ndarray) -> np.ndarray:
    if isinstance(T, (bool, np.bool_)):
        raise ValueError(f"T: the transmission interval must be a number > 0, got {T!r}")
    T_arr = np.asarray(T, dtype=float)
    if np.any(~np.isfinite(T_arr)) or np.any(T_arr <= 0.0):
        raise ValueError(f"T: the transmission interval must be > 0, got {T!r}")
    return T_arr


def xi(
    T: float | np.ndarray,
    constants: SafetyConstants = SafetyConstants(),
    factor: float = 1.0,
    lower: bool = False,
) -> float | np.ndarray:
    """Certificate threshold ``xi_F(T) = (exp(-L1 T)(L2 F gamma1 + L1 w) - L2 F gamma1) / (L1 w)``.

    Decreasing in ``T``; ``xi_F(0) = 1``. Accepts arrays.

    :param T: transmission interval(s) ``> 0``.
    :param constants: the safety constants.
    :param factor: the factor ``F >= 1`` of the norm (1 for ``next_state`` and the printed forms).
    :param lower: use the lower constant ``w_lower`` (the sound forms) instead of ``w_bar`` (printed).
    """
    T_arr = _check_T(T)
    c = constants
    a = c.L2 * float(factor) * c.gamma1
    b = c.L1 * (c.w if lower else c.w_bar)
    # 1 + (a + b) expm1(-L1 T) / b: the same value, without cancelling two O(a) terms.
    out = 1.0 + (a + b) * np.expm1(-c.L1 * T_arr) / b
    return float(out) if out.ndim == 0 else out


def mati(
    kappa: float | np.ndarray,
    constants: SafetyConstants = SafetyConstants(),
    factor: float = 1.0,
    lower: bool = False,
) -> float | np.ndarray:
    """Maximum allowable transmission interval ``tau*(kappa) = (1/L1) ln((a + b) / (a + b kappa))``.

    ``a = L2 F gamma1``, ``b = L1 w``. Positive iff ``kappa < 1``; ``0.0`` for ``kappa >= 1``
    (nothing is certified). Inverse of :func:`xi` on ``(0, 1)``.

    :param kappa: certificate value(s) ``>= 0``.
    :param constants: the safety constants.
    :param factor: the factor ``F`` of the norm.
    :param lower: use ``w_lower`` (sound forms) instead of ``w_bar``.
    """
    k = np.asarray(kappa, dtype=float)
    if np.any(~np.isfinite(k)) or np.any(k < 0.0):
        raise ValueError(f"kappa: must be a finite number >= 0, got {kappa!r}")
    c = constants
    a = c.L2 * float(factor) * c.gamma1
    b = c.L1 * (c.w if lower else c.w_bar)
    out = np.maximum(np.log1p(b * (1.0 - k) / (a + b * k)) / c.L1, 0.0)
    return float(out) if out.ndim == 0 else out


def ultimate_bound(
    kappa: float | np.ndarray,
    T: float | np.ndarray,
    constants: SafetyConstants,
    factor: float = 1.0,
) -> float | np.ndarray:
    """Ultimate bound ``B`` on ``limsup E |x(t)|_inf`` (docs/certificate.md, Theorem 1).

    ``B = F gamma1 c0 (1 - exp(-L1 T)) / (L1 w (xi_F(T) - kappa))`` for ``kappa < xi_F(T)`` and
    ``inf`` otherwise (the small-gain condition fails: no bound). Zero when ``c0 = 0``.

    :param kappa: certificate value(s) of a sound norm.
    :param T: transmission interval(s).
    :param constants: the safety constants (``offset`` is ``c0``).
    :param factor: the factor ``F`` of the norm.
    """
    k = np.asarray(kappa, dtype=float)
    T_arr = _check_T(T)
    c = constants
    margin = np.asarray(xi(T_arr, c, factor, lower=True)) - k
    num = float(factor) * c.gamma1 * c.offset * (-np.expm1(-c.L1 * T_arr)) / (c.L1 * c.w)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(margin > 0.0, num / np.where(margin > 0.0, margin, 1.0), np.inf)
    return float(out) if out.ndim == 0 else out


def certificate_rows(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    norm: NormMode = "next_state",
) -> np.ndarray:
    """The rows whose maximum is ``kappa``.

    ``next_state``: shape ``(N,)``, row ``s`` is ``sum_s' P_pi[s][s'] theta_eff[s']`` (the expected outage
    at the next state, from ``s``). ``aggregated`` / ``aggregated_factor``: shape ``(N,)``, row ``s'`` is
    ``sum_s P_pi[s][s'] theta_eff[s]``. ``paper``: shape ``(N, L)``, row ``(s', l')`` is
    ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``.
    """
    check_norm(norm)
    P_pi = policy_transition_matrix(transitions, forklift_policy)
    if norm == "paper":
        return power_policy * (P_pi.T @ outage.sum(axis=1))[:, None]
    theta_eff = np.einsum("sl,sl->s", power_policy, outage)
    return P_pi @ theta_eff if norm == "next_state" else P_pi.T @ theta_eff


def kappa(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    norm: NormMode = "next_state",
) -> float:
    """Certificate value ``kappa(pi, u)`` in the chosen norm (see the module docstring)."""
    return float(np.max(certificate_rows(transitions, outage, forklift_policy, power_policy, norm)))


def spectral_certificate(
    transitions: np.ndarray,
    outage: np.ndarray,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    regularisation: float = 1e-9,
) -> tuple[float, float]:
    """The spectral form: ``(rho', F)`` with ``diag(theta_eff) P_pi nu <= rho' nu`` and ``F = max nu / min nu``.

    ``nu`` is the Perron vector of ``diag(theta_eff) P_pi + eps 11^T`` (``eps = regularisation``), positive
    even when the chain is reducible, and ``rho'`` its Perron root (at most ``eps N`` above
    ``rho(diag(theta_eff) P_pi)``). Certified at ``T`` iff ``rho' < xi_F(T)`` (docs/certificate.md, section 4).
    """
    P_pi = policy_transition_matrix(transitions, forklift_policy)
    theta_eff = np.einsum("sl,sl->s", power_policy, outage)
    n = P_pi.shape[0]
    mat = theta_eff[:, None] * P_pi + float(regularisation)
    vals, vecs = np.linalg.eig(mat)
    i = int(np.argmax(vals.real))
    nu = np.abs(vecs[:, i].real)
    rho = float(np.max(mat @ nu / nu))  # the exact sub-eigenvalue for this nu (>= the root, up to rounding)
    return rho, float(nu.max() / nu.min()) if n > 1 else 1.0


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
    :param norm: one of :data:`NORM_MODES`.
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
        check_norm(self.norm)
        object.__setattr__(self, "r_safe", check_positive(check_not_boolean(self.r_safe, "r_safe"), "r_safe"))
        if self.bound_level is not None:
            object.__setattr__(self, "bound_level", check_positive(check_not_boolean(self.bound_level, "bound_level"), "bound_level"))
            if not is_sound(self.norm):
                raise ValueError(
                    f"bound_level: needs a norm the proof supports {SOUND_NORMS}; norm {self.norm!r} is the printed form and has no bound"
                )

    @property
    def sound(self) -> bool:
        return is_sound(self.norm)

    def factor(self, n_states: int) -> float:
        """The factor ``F`` for ``N = n_states``."""
        return norm_factor(self.norm, n_states)

    def xi(self, T: float, n_states: int) -> float:
        """``xi_F(T)``: the small-gain threshold (sound norms use ``w_lower`` and ``F``)."""
        return float(xi(T, self.constants, self.factor(n_states), lower=self.sound))

    def threshold(self, T: float, n_states: int) -> float:
        """The largest certified ``kappa`` at ``T``: ``xi_F(T) - F gamma1 c0 (1 - e^{-L1 T}) / (L1 w b)``."""
        base = self.xi(T, n_states)
        if self.bound_level is None:
            return base
        c = self.constants
        F = self.factor(n_states)
        return base - F * c.gamma1 * c.offset * float(-np.expm1(-c.L1 * float(T))) / (c.L1 * c.w * self.bound_level)

    def bound(self, kappa_value: float, T: float, n_states: int) -> float | None:
        """``B(kappa, T)`` for sound norms (``inf`` when ``kappa >= xi_F(T)``); ``None`` for printed forms."""
        if not self.sound:
            return None
        return float(ultimate_bound(kappa_value, T, self.constants, self.factor(n_states)))

    def largest_T(self, kappa_value: float, n_states: int, T_max: float = 10.0) -> float:
        """The largest ``T`` whose threshold admits ``kappa_value`` (0 if none); bisection on the decreasing threshold."""
        lo, hi = 0.0, float(T_max)
        if self.threshold(1e-12, n_states) < kappa_value:
            return 0.0
        if self.threshold(hi, n_states) >= kappa_value:
            return hi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
            if self.threshold(max(mid, 1e-300), n_states) >= kappa_value:
                lo = mid
            else:
                hi = mid
        return lo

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
    return float(mati(k, constants, norm_factor(norm, n), lower=is_sound(norm)))
