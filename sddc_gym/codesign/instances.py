"""Instance factories: the paper's instance and random benchmark instances.

Apart from :mod:`~sddc_gym.codesign.problem` (the problem data) because a random instance's ``T`` is
set from the exact least ``kappa`` and MDP optimum (:mod:`~sddc_gym.codesign.exact`), which itself
depends on the problem data: ``problem <- exact <- instances``, no cycle.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_positive_int
from ..certificate import NormMode, SafetyConstants, get_profile
from ..channel import SDDCChannel, paper_channel
from ..forklift import FiniteMDP, paper_two_state
from .exact import least_kappa, mdp_optimum
from .problem import CodesignInstance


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

    :param T: transmission interval; ``None``: the profile's (``proven``: 0.005 s, ``paper``: 0.05 s).
    :param norm: certificate norm; ``None``: the profile's.
    :param slip: forklift slip probability (0 gives the paper's deterministic moves).
    :param weight: ``lambda``.
    :param safety: certificate constants; ``None``: the profile's.
    :param profile: ``"proven"`` (default) or ``"paper"``.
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


def random_instance(
    n_states: int,
    n_actions: int,
    n_levels: int,
    seed: int,
    tightness: float = 0.5,
    norm: NormMode = "aggregated",
    alpha: float = 0.8,
) -> CodesignInstance:
    """A random, feasible instance whose safety constraint is (usually) binding.

    Transitions are Dirichlet(0.5) rows, costs uniform on [0, 2], outage rows sorted
    decreasing in (0.02, 0.95), power costs increasing. ``T`` is chosen so that
    ``xi(T) = k_min + tightness (k_free - k_min)``, where ``k_min`` is the least
    achievable ``kappa`` and ``k_free`` is ``kappa`` of the unconstrained MDP optimum
    with the cheapest power; ``tightness`` in (0, 1) keeps it feasible and binding.

    :param n_states: ``N >= 1``.
    :param n_actions: ``M >= 1``.
    :param n_levels: ``L >= 1``.
    :param seed: seed of ``numpy.random.default_rng``.
    :param tightness: position of ``xi`` between ``k_min`` and ``k_free``.
    :param norm: certificate norm mode.
    :param alpha: discount factor.
    """
    n, m, lv = (check_positive_int(v, f) for v, f in ((n_states, "n_states"), (n_actions, "n_actions"), (n_levels, "n_levels")))
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.full(n, 0.5), size=(m, n))
    P = P / P.sum(axis=2, keepdims=True)
    cost = np.round(rng.uniform(0.0, 2.0, size=(n, m)), 3)
    theta = -np.sort(-rng.uniform(0.02, 0.95, size=(n, lv)), axis=1)
    theta = np.round(theta, 3).clip(0.01, 0.99)
    power_cost = np.round(np.sort(rng.uniform(0.0, 2.0, size=lv)), 3)
    d0 = rng.dirichlet(np.ones(n))
    d0 = d0 / d0.sum()
    inst = CodesignInstance(
        mdp=FiniteMDP(transitions=P, cost=cost, initial=d0),
        channel=SDDCChannel(outage=theta, power_cost=power_cost),
        weight=1.0,
        alpha=alpha,
        T=0.01,
        norm=norm,
    )
    k_min = least_kappa(inst)[0]
    pi_free = mdp_optimum(inst)[0]
    u_cheap = np.zeros((n, lv))
    u_cheap[:, int(np.argmin(power_cost))] = 1.0
    k_free = inst.kappa(pi_free, u_cheap)
    target = k_min + float(tightness) * max(k_free - k_min, 0.0)
    target = min(target, 0.999)
    T = max(inst.mati_of(target), 1e-6) if target > k_min else max(inst.mati_of(k_min) * 0.999, 1e-6)
    return inst.with_T(T)
