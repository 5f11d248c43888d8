"""The ``info`` dict of every step and reset: one layout for the scalar env, the native vector env and Gymnasium's sync/async."""

from __future__ import annotations

from typing import Any

import numpy as np

#: Every ``info`` (scalar ``step`` and ``reset``, native vector ``step`` and ``reset``) has exactly
#: these keys, each of this dtype and per-env shape. Numbers are numpy scalars (``np.float64``,
#: ``np.int64``); booleans are 0-d ``bool`` arrays, because ``np.bool_`` is not an ``np.number`` and Gymnasium's sync/async vector envs would batch it
#: as an ``object`` array. A ``reset`` info
#: carries neutral step fields (cost 0, no packet, action and power level ``-1``, age 0, time 0)
#: and ``reset = True``, so the batched info of every vector mode has the same keys and dtypes
#: even on a step where every sub-env autoresets.
INFO_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "cost": (np.float64, ()),
    "step_cost": (np.float64, ()),
    "delivered": (np.bool_, ()),
    "outage": (np.bool_, ()),
    "forklift_state": (np.int64, ()),
    "forklift_action": (np.int64, ()),
    "power_level": (np.int64, ()),
    "next_forklift_state": (np.int64, ()),
    "tracking_error": (np.float64, (4,)),
    "diverged": (np.bool_, ()),
    "age": (np.int64, ()),
    "time": (np.float64, ()),
    "reset": (np.bool_, ()),
}


#: ``np.int64`` scalars of small ints (states, actions, levels, ages), built once: numpy scalars are
#: immutable, and ``np.int64(v)`` per key and step was a third of the scalar info's cost.
_I64 = tuple(np.int64(i) for i in range(-1, 257))


def _i64(value: int) -> np.int64:
    return _I64[value + 1] if -1 <= value < 256 else np.int64(value)


def _batch_array(value: Any, dtype: type, shape: tuple[int, ...]) -> np.ndarray:
    """A fresh array of ``dtype`` and ``shape`` (a copy of a matching array, else a broadcast)."""
    if type(value) is np.ndarray and value.dtype == dtype and value.shape == shape:
        return value.copy()
    if np.ndim(value) == 0:
        return np.full(shape, value, dtype=dtype)
    return np.array(np.broadcast_to(np.asarray(value, dtype=dtype), shape))


def make_info(
    batch: int | None,
    *,
    cost: Any,
    step_cost: Any,
    delivered: Any,
    forklift_state: Any,
    forklift_action: Any,
    power_level: Any,
    next_forklift_state: Any,
    tracking_error: Any,
    diverged: Any,
    age: Any,
    time: Any,
    reset: Any,
) -> dict[str, Any]:
    """The info dict of :data:`INFO_FIELDS` (the one builder of every info of both envs).

    :param batch: ``None`` for the scalar env (numpy scalars, 0-d bool arrays, a ``(4,)`` error);
        else the number of sub-envs ``B`` (fresh arrays of shape ``(B,)`` /
        ``(B, 4)``; scalars are broadcast). ``outage`` is derived as ``not delivered``.
    """
    if batch is None:
        dl = bool(delivered)
        return {
            "cost": np.float64(cost),
            "step_cost": np.float64(step_cost),
            "delivered": np.array(dl),
            "outage": np.array(not dl),
            "forklift_state": _i64(int(forklift_state)),
            "forklift_action": _i64(int(forklift_action)),
            "power_level": _i64(int(power_level)),
            "next_forklift_state": _i64(int(next_forklift_state)),
            "tracking_error": np.array(tracking_error, dtype=np.float64),
            "diverged": np.array(bool(diverged)),
            "age": _i64(int(age)),
            "time": np.float64(time),
            "reset": np.array(bool(reset)),
        }
    one, four = (batch,), (batch, 4)
    dl_b = _batch_array(delivered, np.bool_, one)
    return {
        "cost": _batch_array(cost, np.float64, one),
        "step_cost": _batch_array(step_cost, np.float64, one),
        "delivered": dl_b,
        "outage": ~dl_b,
        "forklift_state": _batch_array(forklift_state, np.int64, one),
        "forklift_action": _batch_array(forklift_action, np.int64, one),
        "power_level": _batch_array(power_level, np.int64, one),
        "next_forklift_state": _batch_array(next_forklift_state, np.int64, one),
        "tracking_error": _batch_array(tracking_error, np.float64, four),
        "diverged": _batch_array(diverged, np.bool_, one),
        "age": _batch_array(age, np.int64, one),
        "time": _batch_array(time, np.float64, one),
        "reset": _batch_array(reset, np.bool_, one),
    }


def reset_info(batch: int | None, state: Any, x: Any) -> dict[str, Any]:
    """The info of a reset (or of an autoreset step): no step taken, the new episode's start.

    :param batch: see :func:`make_info`.
    :param state: the new forklift state(s) ``s_0``.
    :param x: the new tracking error(s) ``x(0)``.
    """
    return make_info(
        batch,
        cost=0.0,
        step_cost=0.0,
        delivered=False,
        forklift_state=state,
        forklift_action=-1,
        power_level=-1,
        next_forklift_state=state,
        tracking_error=x,
        diverged=False,
        age=0,
        time=0.0,
        reset=True,
    )


def add_info_masks(info: dict[str, Any], batch: int) -> dict[str, Any]:
    """Add Gymnasium's ``"_key"`` masks (all ``True``: every sub-env reports every key), as ``SyncVectorEnv`` does.

    The masks are rows of one fresh ``(K, B)`` array: separate objects, one allocation.
    """
    masks = np.ones((len(INFO_FIELDS), batch), dtype=np.bool_)
    for row, key in enumerate(INFO_FIELDS):
        info["_" + key] = masks[row]
    return info
