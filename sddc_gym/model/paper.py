"""The paper's instance (docs/model.md, sections 1, 2 and 4): its forklift, its channel and a certificate profile."""

from __future__ import annotations

from ..certificate import NormMode, SafetyConstants, get_profile
from ..channel import paper_channel
from ..forklift import paper_two_state
from .instance import CodesignInstance


def paper_instance(
    T: float | None = None,
    norm: NormMode | None = None,
    slip: float = 0.0,
    weight: float = 1.0,
    safety: SafetyConstants | None = None,
    profile: str = "proven",
    bound_level: float | None | str = "profile",
) -> CodesignInstance:
    """The paper's two-state forklift with the paper's channel, ``alpha = 0.8``, ``lambda = 1``.

    The profile (docs/certificate.md, section 6) fixes the constants, the norm, the bound level and
    the default ``T``; the explicit arguments override it.

    :param T: transmission interval; ``None``: the profile's (``proven``: 0.015 s, ``proven-emulation``: 0.005 s, ``paper``: 0.05 s).
    :param norm: certificate norm; ``None``: the profile's.
    :param slip: forklift slip probability (0 gives the paper's deterministic moves).
    :param weight: ``lambda``.
    :param safety: certificate constants; ``None``: the profile's.
    :param profile: ``"proven"`` (default), ``"proven-emulation"`` or ``"paper"``.
    :param bound_level: ``b``; ``"profile"``: the profile's where the norm is the profile's, else none.
    """
    prof = get_profile(profile)
    norm_used = prof.norm if norm is None else norm
    if isinstance(bound_level, str):
        if bound_level != "profile":
            raise ValueError(f"bound_level: must be a number > 0, None or 'profile', got {bound_level!r}")
        level = prof.bound_level if norm_used == prof.norm else None
    else:
        level = bound_level
    return CodesignInstance(
        mdp=paper_two_state(slip),
        channel=paper_channel(),
        weight=weight,
        alpha=0.8,
        T=prof.T if T is None else T,
        norm=norm_used,
        safety=prof.constants if safety is None else safety,
        bound_level=level,
        r_safe=prof.r_safe,
        profile=profile,
    )
