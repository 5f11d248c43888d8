"""``env.spec``: the horizon and JSON-able kwargs, so ``env.spec.to_json()`` works and ``gym.make(env.spec)`` rebuilds the env."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..arm import ArmParameters


def normalise_spec(spec: Any, max_episode_steps: int) -> Any:
    """The ``EnvSpec`` the envs store when ``gym.make`` / ``gym.make_vec`` hands them one.

    * ``max_episode_steps`` is the env's own horizon where the spec has none (``gym.make`` always
      hands the unwrapped env a spec without one; a ``TimeLimit`` it adds reports its own limit in
      the wrapper's ``spec``);
    * an ``instance`` object with ``to_dict()`` (``CodesignInstance``) and an ``ArmParameters``
      ``arm`` are replaced by their JSON-able dicts, which the envs accept back, so
      ``env.spec.to_json()`` works and ``gym.make(env.spec)`` rebuilds the same env.

    :param spec: the spec ``gym.make`` / ``gym.make_vec`` sets, or ``None``.
    :param max_episode_steps: the env's horizon.
    """
    if spec is None:
        return None
    kwargs = dict(spec.kwargs)
    inst = kwargs.get("instance")
    if inst is not None and not isinstance(inst, Mapping) and callable(getattr(inst, "to_dict", None)):
        kwargs["instance"] = inst.to_dict()
    arm = kwargs.get("arm")
    if isinstance(arm, ArmParameters):
        kwargs["arm"] = arm_to_dict(arm)
    steps = spec.max_episode_steps if spec.max_episode_steps is not None else max_episode_steps
    return dataclasses.replace(spec, kwargs=kwargs, max_episode_steps=steps)


def arm_to_dict(arm: ArmParameters) -> dict[str, Any]:
    """``ArmParameters`` as a JSON-able dict (``ArmParameters(**d)`` rebuilds it)."""

    return {f.name: (v.tolist() if isinstance(v, np.ndarray) else v) for f in dataclasses.fields(arm) for v in [getattr(arm, f.name)]}
