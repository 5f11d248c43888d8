"""Certificate profiles: the constants, the norm, the bound level and the default ``T`` (docs/certificate.md, section 6).

* ``proven`` (the default everywhere): the lifted sampled-data proof (docs/certificate.md, section 12):
  the ``lifted`` norm (the ``next_state`` rows held to the proof's ``kappa*``), the bound level
  ``b = r_safe / 4`` and ``T = 0.015 s``, the largest round interval the proof certifies on the safe set
  with the constraint binding (``kappa* = 0.184``; at 0.02 s it certifies nothing).
* ``proven-emulation``: the emulation proof of Theorem 1 with constants proven to bound the arm and
  its controller over the safe set (validated interval arithmetic,
  :mod:`sddc_gym.certificate.validated`), the ``next_state`` norm (sound, no factor), ``b = r_safe / 4``
  and ``T = 0.005 s`` (the first sound default: it almost never binds, docs/certificate.md, section 11).
* ``paper``: the paper's constants (``L1 = L2 = 5``, ``gamma1 = w_bar = 1``), the printed
  ``aggregated`` norm, ``T = 0.05 s``, no bound level. For reproducing the paper only: it is not a
  guarantee for this arm (the certified oracle leaves the safe set in about 20 % of 8 s episodes).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

from .core import Certificate
from .norms import NormMode, get_norm
from .theorem import SafetyConstants

PROFILE_NAMES: tuple[str, ...] = ("proven", "proven-emulation", "paper")
DEFAULT_PROFILE = "proven"
#: Package data written by ``python -m sddc_gym.certificate prove``.
PROVEN_CONSTANTS_FILE = "proven_constants.json"


@dataclass(frozen=True)
class Profile:
    """A named certificate setting.

    :param name: one of :data:`PROFILE_NAMES`.
    :param constants: the safety constants.
    :param norm: the certificate norm.
    :param T: the default transmission interval (s).
    :param bound_level: ``b`` (certified iff ``B <= b``), or ``None``.
    :param r_safe: radius of the safe set.
    :param proven: whether the constants are proven bounds for the arm (and the norm sound).
    :param description: one line for tables and ``--help``.
    """

    name: str
    constants: SafetyConstants
    norm: NormMode
    T: float
    bound_level: float | None
    r_safe: float
    proven: bool
    description: str

    def __post_init__(self) -> None:
        get_norm(self.norm)

    @property
    def certificate(self) -> Certificate:
        """The :class:`Certificate` this profile stands for."""
        return Certificate(self.constants, self.norm, self.bound_level, self.r_safe)


@lru_cache(maxsize=1)
def proven_record() -> dict[str, Any]:
    """The shipped proof record (``sddc_gym/data/proven_constants.json``): witness and proven value per constant."""
    text = resources.files("sddc_gym.data").joinpath(PROVEN_CONSTANTS_FILE).read_text()
    return json.loads(text)


def proven_constants() -> SafetyConstants:
    """The proven upper bounds of the shipped proof record, as :class:`SafetyConstants`."""
    rec = proven_record()
    c = rec["constants"]
    return SafetyConstants(
        L1=c["L1"]["proven"],
        L2=c["L2"]["proven"],
        gamma1=c["gamma1"]["proven"],
        w_bar=c["w_bar"],
        w_lower=c["w_lower"],
        offset=c["c0"]["proven"],
        L3=c["L3"]["proven"],
    )


def _paper_profile() -> Profile:
    """The ``paper`` profile (docs/certificate.md, section 6)."""
    return Profile(
        name="paper",
        constants=SafetyConstants(),
        norm="aggregated",
        T=0.05,
        bound_level=None,
        r_safe=0.5,
        proven=False,
        description="the paper's constants and printed norm at T = 0.05 s: for reproduction, not a guarantee for this arm",
    )


def _emulation_profile() -> Profile:
    """The ``proven-emulation`` profile (docs/certificate.md, section 6): Theorem 1 with the proven constants."""
    return Profile(
        name="proven-emulation",
        constants=proven_constants(),
        norm="next_state",
        T=0.005,
        bound_level=0.125,
        r_safe=0.5,
        proven=True,
        description="emulation proof: proven constants, next_state norm, ultimate bound E|x|_inf <= 0.125 = r_safe/4, T = 0.005 s",
    )


#: The default interval of ``proven``: the largest ``T`` the lifted proof reaches on the safe set with ``b = 0.125``.
LIFTED_DEFAULT_T = 0.015


def _proven_profile() -> Profile:
    """The ``proven`` profile (docs/certificate.md, sections 6 and 12): the lifted proof."""
    return Profile(
        name="proven",
        constants=proven_constants(),  # carried for reference: the lifted threshold does not use them
        norm="lifted",
        T=LIFTED_DEFAULT_T,
        bound_level=0.125,
        r_safe=0.5,
        proven=True,
        description=f"lifted proof: next_state rows held to kappa*(T), bound E|x|_inf <= 0.125 = r_safe/4, T = {LIFTED_DEFAULT_T} s",
    )


#: ``name -> builder`` of each profile (built on demand: the proven ones read the shipped proof records).
_PROFILES: dict[str, Callable[[], Profile]] = {
    "proven": _proven_profile,
    "proven-emulation": _emulation_profile,
    "paper": _paper_profile,
}


def get_profile(name: str = DEFAULT_PROFILE) -> Profile:
    """The profile called ``name``.

    :param name: one of :data:`PROFILE_NAMES`.
    :raises ValueError: unknown name (one line).
    """
    if not isinstance(name, str) or name not in PROFILE_NAMES:
        raise ValueError(f"profile: must be one of {PROFILE_NAMES}, got {name!r}")
    return _PROFILES[name]()
