"""The reference policies scored beside the baselines (all stationary in the forklift state).

* ``oracle``: the co-design optimum (``sddc_gym.codesign`` ``solve``);
* ``separation_worst_case`` / ``separation_sequential``: the paper's separation design and its
  sequential variant (``sddc_gym.codesign`` ``separation``; skipped where infeasible);
* ``always_high_power``: the unconstrained forklift optimum with maximum power everywhere;
* ``random``: uniform actions and power levels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sddc_gym import policies
from sddc_gym.model import CodesignInstance

from .evaluation import StationaryScorable


@dataclass
class References:
    """The reference policies and the oracle's result.

    :param oracle_result: the oracle's ``CodesignResult`` (``None``: nothing is certifiable at this ``T``).
    :param policies: the reference policies, in report order.
    """

    oracle_result: Any
    policies: list[StationaryScorable]

    @property
    def oracle_cost(self) -> float | None:
        """The oracle's exact ``J`` (``None`` without an oracle)."""
        return None if self.oracle_result is None else float(self.oracle_result.cost)


def solve_oracle(instance: CodesignInstance) -> Any:
    """``sddc_gym.codesign.solve(instance)``; raises ``ValueError`` if the instance is infeasible.

    :param instance: the co-design instance.
    """
    from sddc_gym.codesign import least_kappa, solve

    from ..config.envs import certifiable

    ok, T_max = certifiable(instance)
    if not ok:  # checked first: the solver need not prove what the closed form shows
        raise ValueError(
            f"oracle: nothing is certifiable at T = {instance.T:g} s (threshold {instance.threshold:.4f} < least kappa "
            f"{least_kappa(instance)[0]:.4f}); the largest certifiable T is {T_max:.6g} s"
        )
    result = solve(instance)
    if result.forklift_policy is None:
        raise ValueError(
            f"oracle: the instance is infeasible at T = {instance.T} (least kappa {result.kappa:.4f} > threshold {instance.threshold:.4f})"
        )
    return result


def separation_designs(instance: CodesignInstance) -> list[StationaryScorable]:
    """The worst-case and sequential separation designs that exist at this ``T`` (infeasible ones are left out).

    :param instance: the co-design instance.
    """
    from sddc_gym.codesign import separation

    result = separation(instance)
    out = []
    for variant in policies.SEPARATION_VARIANTS:
        design = getattr(result, variant)
        if design.forklift_policy is None or design.power_policy is None:
            continue  # infeasible at this T: there is no design to score
        out.append(StationaryScorable(f"separation_{variant}", design.forklift_policy, design.power_policy))
    return out


def build_references(instance: CodesignInstance) -> References:
    """Solve the oracle and assemble every reference policy.

    Where nothing is certifiable at the instance's ``T`` there is no oracle and no separation
    design: the result has ``oracle_result = None`` and the uncertified references only.

    :param instance: the co-design instance.
    """
    from ..config.envs import certifiable

    refs: list[StationaryScorable] = []
    res = None
    if certifiable(instance)[0]:
        res = solve_oracle(instance)
        refs.append(StationaryScorable("oracle", res.forklift_policy, res.power_policy))
        refs += separation_designs(instance)
    hp = policies.always_high_power_policy(instance)
    refs.append(StationaryScorable("always_high_power", hp.forklift_policy, hp.power_policy))
    rnd = policies.random_policy(instance.n_states, instance.n_actions, instance.n_levels)
    refs.append(StationaryScorable("random", rnd.forklift_policy, rnd.power_policy))
    return References(oracle_result=res, policies=refs)
