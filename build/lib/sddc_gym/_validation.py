"""Input validation shared by every constructor.

Each check raises one ``ValueError`` that names the field and the rule it broke,
so that bad input never surfaces as a traceback from deep inside numpy or cvxpy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

#: Tolerance for "rows sum to one" checks on probability tables.
STOCHASTIC_TOL = 1e-9


def as_float_array(value: Any, field: str, ndim: int | None = None, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
    """Convert ``value`` to a read-only float64 array and check its shape.

    :param value: anything ``numpy.asarray`` accepts.
    :param field: name used in error messages.
    :param ndim: required number of dimensions, if any.
    :param shape: required shape; ``None`` entries match any size.
    :return: a new, non-writeable float64 array.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field}: must be a numeric array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{field}: must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None and (arr.ndim != len(shape) or any(want is not None and got != want for got, want in zip(arr.shape, shape))):
        want_txt = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{field}: must have shape {want_txt}, got {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{field}: must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: must be finite")
    arr.setflags(write=False)
    return arr


def check_stochastic(arr: np.ndarray, field: str, axis: int = -1) -> None:
    """Entries in [0, 1] and every slice along ``axis`` summing to 1 within ``STOCHASTIC_TOL``."""
    if np.any(arr < 0.0) or np.any(arr > 1.0):
        raise ValueError(f"{field}: probabilities must lie in [0, 1]")
    sums = arr.sum(axis=axis)
    worst = float(np.max(np.abs(sums - 1.0)))
    if worst > STOCHASTIC_TOL:
        raise ValueError(f"{field}: rows must sum to 1 (tolerance {STOCHASTIC_TOL:g}); worst row is off by {worst:.3g}")


def check_nonnegative(arr: np.ndarray, field: str) -> None:
    if np.any(arr < 0.0):
        raise ValueError(f"{field}: must be >= 0")


def check_not_boolean(value: Any, field: str) -> Any:
    """``value`` unless it is a boolean (``True`` would read as 1 in the numeric checks).

    :param value: a value about to be read as a number.
    :param field: its name, for the message.
    :raises ValueError: one line naming the field.
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field}: must be a number, got {value!r}")
    return value


def _checked_float(value: Any, field: str, ok: Callable[[float], bool], number: str, rule: str) -> float:
    """``float(value)`` if ``ok`` holds for it; else one line naming the field.

    :param value: the value.
    :param field: its name.
    :param ok: the range rule as a test (false for NaN).
    :param number: what a non-number is told it must be, e.g. ``"a positive number"``.
    :param rule: what an out-of-range number must do, e.g. ``"be a finite number > 0"``.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: must be {number}, got {value!r}") from None
    if not ok(v):
        raise ValueError(f"{field}: must {rule}, got {value!r}")
    return v


def check_positive(value: float, field: str) -> float:
    """A finite number ``> 0``.

    :param value: the value.
    :param field: its name, for the message.
    """
    return _checked_float(value, field, lambda v: bool(np.isfinite(v)) and v > 0.0, "a positive number", "be a finite number > 0")


def check_nonnegative_scalar(value: float, field: str) -> float:
    """A finite number ``>= 0``.

    :param value: the value.
    :param field: its name, for the message.
    """
    return _checked_float(value, field, lambda v: bool(np.isfinite(v)) and v >= 0.0, "a number >= 0", "be a finite number >= 0")


def check_open_unit(value: float, field: str) -> float:
    """A number in ``(0, 1)``.

    :param value: the value.
    :param field: its name, for the message.
    """
    return _checked_float(value, field, lambda v: 0.0 < v < 1.0, "a number in (0, 1)", "lie in the open interval (0, 1)")


def check_positive_int(value: Any, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) <= 0:
        raise ValueError(f"{field}: must be a positive integer, got {value!r}")
    return int(value)
