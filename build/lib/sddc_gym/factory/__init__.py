"""Factory-floor co-design instances and the ladder of rungs (docs/factory.md)."""

from .floor import FactoryFloor
from .instance import factory_instance
from .rungs import RUNGS, env_id, rung_floor, rung_instance, rung_path

__all__ = ["RUNGS", "FactoryFloor", "env_id", "factory_instance", "rung_floor", "rung_instance", "rung_path"]
