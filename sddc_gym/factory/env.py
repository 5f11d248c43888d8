"""Gymnasium envs of the factory rungs: the arm-forklift env on a shipped rung instance.

Subclasses (not factory functions) so that ``env.spec`` keeps the JSON-able kwargs ``rung`` and ``version``
from which ``gym.make(env.spec)`` rebuilds the env.
"""

from __future__ import annotations

from typing import Any

from ..envs.arm_forklift import ArmForkliftEnv
from ..envs.vector import ArmForkliftVectorEnv
from .rungs import rung_instance


def _no_instance(kwargs: dict[str, Any]) -> None:
    if "instance" in kwargs:
        raise ValueError("instance: a factory env takes its instance from its rung; pass rung=n, not instance=")


class FactoryEnv(ArmForkliftEnv):
    """:class:`~sddc_gym.envs.ArmForkliftEnv` on the instance of a factory rung (ids ``SDDC-Factory-N{n}-v{version}``).

    :param rung: one of :data:`sddc_gym.factory.RUNGS`.
    :param version: the ladder version, one of :data:`sddc_gym.factory.rungs.VERSIONS`.
    :param kwargs: the other arguments of :class:`~sddc_gym.envs.ArmForkliftEnv` (not ``instance``).
    """

    def __init__(self, rung: int, version: int = 0, **kwargs: Any) -> None:
        _no_instance(kwargs)
        super().__init__(instance=rung_instance(rung, version), **kwargs)
        self.rung, self.version = rung, version


class FactoryVectorEnv(ArmForkliftVectorEnv):
    """:class:`~sddc_gym.envs.ArmForkliftVectorEnv` on the instance of a factory rung (``gym.make_vec``).

    :param num_envs: batch size.
    :param rung: one of :data:`sddc_gym.factory.RUNGS`.
    :param version: the ladder version.
    :param kwargs: the other arguments of :class:`~sddc_gym.envs.ArmForkliftVectorEnv` (not ``instance``).
    """

    def __init__(self, num_envs: int = 1, *, rung: int, version: int = 0, **kwargs: Any) -> None:
        _no_instance(kwargs)
        super().__init__(num_envs=num_envs, instance=rung_instance(rung, version), **kwargs)
        self.rung, self.version = rung, version
