"""The formulas of Theorem 1 (docs/certificate.md, sections 3-4): the safety constants, ``xi_F(T)``, the MATI
and the ultimate bound ``B``.

With ``a = L2 F gamma1`` and ``b = L1 w`` (``w`` the lower constant of ``W``; the printed forms use
``w_bar`` and ``F = 1`` as the paper does)::

    xi_F(T) = (exp(-L1 T) (a + b) - a) / b
    B(kappa, T) = F gamma1 c0 (1 - exp(-L1 T)) / (L1 w (xi_F(T) - kappa))      (kappa < xi_F(T))

Which factor ``F`` and which ``w`` a certificate form uses is the form's business
(:mod:`sddc_gym.certificate.norms`); these functions take them as arguments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_nonnegative_scalar, check_not_boolean, check_positive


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
