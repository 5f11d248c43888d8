"""Random benchmark instances (the paper's instance is :func:`sddc_gym.model.paper_instance`).

Apart from :mod:`sddc_gym.model` (the problem data) because a random instance's ``T`` is set from
the exact least ``kappa`` and MDP optimum (:mod:`~sddc_gym.codesign.exact`), which itself depends
on the problem data: ``model <- exact <- instances``, no cycle.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_positive_int
from ..certificate import NormMode
from ..channel import SDDCChannel
from ..forklift import FiniteMDP
from ..model import CodesignInstance
from .exact import least_kappa, mdp_optimum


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
