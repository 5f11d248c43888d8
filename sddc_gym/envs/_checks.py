"""Input validation of ``step`` and ``reset`` shared by the scalar and the vector env (the slow, careful paths;
the envs keep a fast path for well-formed input)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

_ACTION_RULE = "an array-like of 2 integers (forklift action, power level)"


def _int_array(value: Any, field: str, what: str) -> np.ndarray:
    """``value`` as an int64 array: refuses None/str/bytes/mappings/sets, booleans, NaN/inf and non-integers."""
    if value is None or isinstance(value, (str, bytes, Mapping, set, frozenset)):
        raise ValueError(f"{field}: must be {what}, got {type(value).__name__} {value!r}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field}: must be {what} ({exc})") from None
    kind = arr.dtype.kind
    # a bool mixed with ints, (True, 0), gives an int array: the elements show it
    if kind == "b" or (
        isinstance(value, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in np.asarray(value, dtype=object).ravel())
    ):
        raise ValueError(f"{field}: must be integers, not booleans, got {value!r}")
    if kind not in "iuf":
        raise ValueError(f"{field}: must be {what}, got {type(value).__name__} {value!r}")
    if kind == "f":
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{field}: must be finite, got {value!r}")
        if not np.all(arr == np.round(arr)):
            raise ValueError(f"{field}: must be integers, got {value!r}")
    if kind == "u" and arr.size and arr.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{field}: out of range, got {value!r}")
    if kind == "f" and arr.size and np.abs(arr).max() >= 2.0**62:
        raise ValueError(f"{field}: out of range, got {value!r}")
    return arr.astype(np.int64)


def coerce_actions(action: Any, shape: tuple[int, ...], n_actions: int, n_levels: int, field: str = "action") -> np.ndarray:
    """Validate an action (``shape == (2,)``) or a batch of them (``(B, 2)``) and return it as int64.

    Rules, each a ``ValueError`` naming ``field``: an array-like of integers (integral floats are
    accepted; booleans, NaN/inf, strings, ``None``, mappings are not), the given shape, and
    ``0 <= a < M``, ``0 <= l < L`` (``MultiDiscrete([M, L])``).
    """
    arr = _int_array(action, field, _ACTION_RULE if len(shape) == 1 else f"an array of shape {shape} of integers")
    if arr.shape != shape:
        raise ValueError(
            f"{field}: must have shape {shape} ({_ACTION_RULE}{' per sub-env' if len(shape) > 1 else ''}), got shape {arr.shape}"
        )
    check_action_range(arr[..., 0], arr[..., 1], n_actions, n_levels, field, action)
    return arr


def check_action_range(a: Any, lvl: Any, n_actions: int, n_levels: int, field: str, action: Any) -> None:
    """``0 <= a < M`` and ``0 <= l < L`` (elementwise), else one ``ValueError``."""
    a, lvl = np.asarray(a), np.asarray(lvl)
    if np.any(a < 0) or np.any(a >= n_actions) or np.any(lvl < 0) or np.any(lvl >= n_levels):
        raise ValueError(
            f"{field}: out of range: forklift action must lie in 0..{n_actions - 1} and power level in 0..{n_levels - 1} "
            f"(MultiDiscrete([{n_actions}, {n_levels}])), got {np.asarray(action).tolist()!r}"
        )


def check_delivered(delivered: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """The ``delivered`` testing hook of ``step``, validated like a public argument: ``None`` or booleans of ``shape``
    (a scalar is broadcast); integers, strings and other objects are refused, as ``bool()`` would take any of them.

    :param delivered: the hook's value.
    :param shape: ``()`` for the scalar env, ``(num_envs,)`` for the vector env.
    :raises ValueError: one line naming ``delivered``.
    """
    if delivered is None:
        return None
    arr = np.asarray(delivered) if not isinstance(delivered, (str, bytes, Mapping, set, frozenset)) else np.asarray(None)
    if arr.dtype.kind != "b":
        raise ValueError(f"delivered: must be None or booleans (a testing hook), got {type(delivered).__name__} {delivered!r}")
    try:
        return np.array(np.broadcast_to(arr, shape))
    except ValueError:
        raise ValueError(f"delivered: must be a boolean or booleans of shape {shape}, got shape {arr.shape}") from None


RESET_OPTION_KEYS: tuple[str, ...] = ("forklift_state", "q", "qd")


def check_reset_options(options: Any, n_states: int, n: int | None) -> dict[str, np.ndarray] | None:
    """Validate ``reset(options=...)`` before anything changes; return the normalised options.

    :param options: ``None``, or a mapping with optional ``forklift_state`` (integer in
        ``0..N-1``), ``q`` and ``qd`` (finite joint angles / velocities).
    :param n_states: ``N``.
    :param n: ``None`` for the scalar env (``forklift_state`` a scalar, ``q``/``qd`` shape ``(2,)``);
        else the number of sub-envs being reset (also accepts ``(n,)`` states, ``(n, 2)`` arrays),
        and the result is broadcast to ``(n,)`` / ``(n, 2)``.
    :return: ``None`` (no options) or a dict with the given keys.
    :raises ValueError: one line naming ``options`` or ``options.<key>`` and the rule.
    """
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(f"options: must be a dict with keys among {RESET_OPTION_KEYS} or None, got {type(options).__name__} {options!r}")
    unknown = set(options) - set(RESET_OPTION_KEYS)
    if unknown:
        raise ValueError(f"options: unknown keys {sorted(map(str, unknown))} (allowed: forklift_state, q, qd)")
    out: dict[str, np.ndarray] = {}
    if "forklift_state" in options:
        s0 = _int_array(options["forklift_state"], "options.forklift_state", f"an integer in 0..{n_states - 1}")
        shapes: list[tuple[int, ...]] = [()] if n is None else [(), (n,)]
        if s0.shape not in shapes:
            raise ValueError(f"options.forklift_state: must have shape {' or '.join(map(str, shapes))}, got {s0.shape}")
        if np.any(s0 < 0) or np.any(s0 >= n_states):
            raise ValueError(f"options.forklift_state: must lie in 0..{n_states - 1}, got {s0.tolist()!r}")
        out["forklift_state"] = s0 if n is None else np.broadcast_to(s0, (n,)).copy()
    for key in ("q", "qd"):
        if key not in options:
            continue
        value = options[key]
        field_ = f"options.{key}"
        if value is None or isinstance(value, (str, bytes, Mapping)):
            raise ValueError(f"{field_}: must be 2 finite numbers (one per joint), got {type(value).__name__} {value!r}")
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{field_}: must be 2 finite numbers (one per joint) ({exc})") from None
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"{field_}: must be 2 finite numbers (one per joint), got {value!r}")
        shapes = [(2,)] if n is None else [(2,), (n, 2)]
        if arr.shape not in shapes:
            raise ValueError(f"{field_}: must have shape {' or '.join(map(str, shapes))}, got {arr.shape}")
        arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{field_}: must be finite, got {arr.tolist()!r}")
        out[key] = arr if n is None else np.broadcast_to(arr, (n, 2)).copy()
    return out
