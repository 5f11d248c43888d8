"""The registered env ids ``evaluate.py --env`` scores on, and the co-design instance of each.

Every ``SDDC-*`` id in Gymnasium's registry is accepted (importing :mod:`sddc_gym` registers them): the
arm-forklift ids carry a certificate ``profile`` in their registry kwargs (``SDDC-ArmForklift-v0``: the
default profile, ``SDDC-ArmForklift-Emulation-v0``: ``proven-emulation``, ``SDDC-ArmForklift-Paper-v0``:
``paper``) and are the paper instance under it
(:func:`baselines.config.envs.make_instance`, so ``--T``, ``--norm`` and ``--constants`` apply); the factory
ids carry a ``rung`` and are the shipped rung instance, whose ``T``, norm and constants are fixed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sddc_gym.certificate import DEFAULT_PROFILE
from sddc_gym.model import CodesignInstance


def registered_env_ids() -> tuple[str, ...]:
    """Every ``SDDC-*`` id in Gymnasium's registry, sorted."""
    from gymnasium.envs.registration import registry

    import sddc_gym  # noqa: F401 - registers the ids

    return tuple(sorted(k for k in registry if k.startswith("SDDC-")))


def _registry_kwargs(env_id: str) -> dict[str, Any]:
    from gymnasium.envs.registration import registry

    import sddc_gym  # noqa: F401 - registers the ids

    if env_id not in registry or not env_id.startswith("SDDC-"):
        raise ValueError(f"--env: must be one of {', '.join(registered_env_ids())}, got {env_id!r}")
    return dict(registry[env_id].kwargs or {})


def profile_env_id(profile: str) -> str:
    """The arm-forklift id registered with ``profile`` (the env a ``train.py`` run under that profile trained on).

    :param profile: a certificate profile name.
    :raises ValueError: no id carries that profile.
    """
    for env_id in registered_env_ids():
        kwargs = _registry_kwargs(env_id)
        if "rung" not in kwargs and kwargs.get("profile", DEFAULT_PROFILE) == profile:
            return env_id
    raise ValueError(f"profile: no registered env id has profile {profile!r}")


@dataclass(frozen=True)
class EvalEnv:
    """Where policies are scored.

    :param env_id: the registered id.
    :param profile: the certificate profile of its instance.
    :param rung: the factory rung (``None`` for the arm-forklift ids).
    :param version: the factory ladder version of the rung (0 for the arm-forklift ids).
    """

    env_id: str
    profile: str
    rung: int | None = None
    version: int = 0


def resolve_env(env_id: str | None, profile: str | None, T: float | None, constants: str, norm: str | None) -> EvalEnv:
    """Check ``--env`` against the other certificate options and say which instance it is.

    :param env_id: ``--env`` (``None``: the id of ``profile``).
    :param profile: ``--profile`` as given (``None``: not given).
    :param T: ``--T``.
    :param constants: ``--constants``.
    :param norm: ``--norm``.
    :raises ValueError: unknown id, or an option that contradicts it (one line naming the option).
    """
    if env_id is None:
        profile = profile or DEFAULT_PROFILE
        return EvalEnv(profile_env_id(profile), profile)
    kwargs = _registry_kwargs(env_id)
    if "rung" in kwargs:
        given = [
            name for name, bad in (("--T", T is not None), ("--norm", norm is not None), ("--constants", constants != "default")) if bad
        ]
        if given:
            raise ValueError(f"{given[0]}: {env_id} is a factory rung whose instance fixes T, norm and constants; drop {given[0]}")
        inst = rung_instance(int(kwargs["rung"]), int(kwargs.get("version", 0)))
        env_profile = inst.profile or DEFAULT_PROFILE
    else:
        env_profile = str(kwargs.get("profile", DEFAULT_PROFILE))
    if profile is not None and profile != env_profile:
        raise ValueError(f"--profile: {env_id} is registered with profile {env_profile}, got --profile {profile} (drop one)")
    if "rung" not in kwargs:
        return EvalEnv(env_id, env_profile)
    return EvalEnv(env_id, env_profile, int(kwargs["rung"]), int(kwargs.get("version", 0)))


def rung_instance(n: int, version: int = 0) -> CodesignInstance:
    """The shipped instance of factory rung ``n`` of ladder ``version``.

    :param n: the rung.
    :param version: the ladder version (the id's ``version`` kwarg).
    """
    from sddc_gym.factory.rungs import rung_instance as load

    return load(n, version)


def env_instance(env_id: str | None, T: float | None, constants: str, profile: str, norm: str | None) -> CodesignInstance:
    """The co-design instance of ``env_id`` (``None``: the paper instance under ``profile``, today's default).

    :param env_id: a registered id or ``None``.
    :param T: transmission interval (arm-forklift ids only).
    :param constants: certificate constants (arm-forklift ids only).
    :param profile: certificate profile (arm-forklift ids; must agree with the id's).
    :param norm: certificate norm (arm-forklift ids only).
    """
    from ..config.envs import make_instance

    if env_id is not None:
        kwargs = _registry_kwargs(env_id)
        if "rung" in kwargs:
            return rung_instance(int(kwargs["rung"]), int(kwargs.get("version", 0)))
    return make_instance(T, constants, profile, norm)
