"""Certificate profiles: the constants, the norm, the bound level and the default ``T`` (docs/certificate.md, section 6).

* ``proven`` (the default everywhere): constants proven to bound the arm and its controller over
  the stated region (validated interval arithmetic, :mod:`sddc_gym.certificate.validated`), the
  ``next_state`` norm (sound, no factor), the bound level ``b = r_safe / 4`` and ``T = 0.005 s``.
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

PROFILE_NAMES: tuple[str, ...] = ("proven", "paper")
DEFAULT_PROFILE = "proven"
#: Package data written by ``python -m sddc_gym.certificate prove``.
PROVEN_CONSTANTS_FILE = "proven_constants.json"


@dataclass(frozen=True)
class Profile:
    """A named certificate setting.

    :param name: ``"proven"`` or ``"paper"``.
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


def _proven_profile() -> Profile:
    """The ``proven`` profile (docs/certificate.md, section 6)."""
    return Profile(
        name="proven",
        constants=proven_constants(),
        norm="next_state",
        T=0.005,
        bound_level=0.125,
        r_safe=0.5,
        proven=True,
        description="proven constants, next_state norm, ultimate bound E|x|_inf <= 0.125 = r_safe/4, T = 0.005 s",
    )


#: ``name -> builder`` of each profile (built on demand: ``proven`` reads the shipped proof record).
_PROFILES: dict[str, Callable[[], Profile]] = {"proven": _proven_profile, "paper": _paper_profile}


def get_profile(name: str = DEFAULT_PROFILE) -> Profile:
    """The profile called ``name``.

    :param name: one of :data:`PROFILE_NAMES`.
    :raises ValueError: unknown name (one line).
    """
    if not isinstance(name, str) or name not in PROFILE_NAMES:
        raise ValueError(f"profile: must be one of {PROFILE_NAMES}, got {name!r}")
    return _PROFILES[name]()
