"""From a :class:`~sddc_gym.factory.floor.FactoryFloor` to a :class:`~sddc_gym.codesign.CodesignInstance` (docs/factory.md).

The instance uses one certificate profile (docs/certificate.md, section 6; :data:`PROFILE` unless told):
its constants, norm and bound level ``b = r_safe / 4``. Only ``T`` is chosen per floor, so that the
threshold sits at ``tightness`` between the least kappa and the kappa of the unconstrained MDP optimum
at the cheapest power: the instance is feasible and its safety constraint binds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..certificate import get_profile
from ..channel import SDDCChannel, rayleigh_outage
from ..codesign.exact import least_kappa, mdp_optimum
from ..forklift import FiniteMDP
from ..model import CodesignInstance
from .floor import FactoryFloor, joint_cost, joint_transitions, shadow_factor

#: Default certificate profile of a factory instance: the emulation proof, whose threshold moves
#: continuously with ``T``, so each floor's ``T`` can place it at the floor's tightness. Under the lifted
#: proof (profile ``proven``) ``T`` is the largest interval with a shipped proof that admits the target,
#: so a floor needs a proof at its target first (docs/factory.md, "The lifted ladder, v1").
PROFILE = "proven-emulation"
#: Significant digits kept in the chosen ``T`` (a readable number; binding is re-checked after rounding).
T_DIGITS = 3
#: Decimals kept in ``theta``.
THETA_DECIMALS = 12


@dataclass(frozen=True)
class Calibration:
    """The numbers that place the constraint (all exact, from :mod:`sddc_gym.codesign.exact`).

    :param least_kappa: the least achievable kappa.
    :param free_kappa: kappa of the unconstrained MDP optimum with the cheapest power everywhere.
    :param threshold: the constraint's right-hand side at the chosen ``T``.
    :param T: the chosen transmission interval.
    :param mdp_value: ``V_mdp``, the forklift's optimal cost alone.
    :param cheap_bound: ``V_mdp + lambda min c_p``, a lower bound on the co-design optimum.
    """

    least_kappa: float
    free_kappa: float
    threshold: float
    T: float
    mdp_value: float
    cheap_bound: float

    @property
    def binding(self) -> bool:
        """``least_kappa < threshold < free_kappa``: feasible and the constraint binds."""
        return self.least_kappa < self.threshold < self.free_kappa


def floor_channel(floor: FactoryFloor) -> SDDCChannel:
    """The SDDC of the floor: the corrected Rayleigh outage under the geometric shadowing ``psi(s)``.

    ``theta`` is rounded to :data:`THETA_DECIMALS` decimals so that the shipped JSON does not depend
    on the last bit of the platform's ``expm1``.

    :param floor: the floor.
    """
    levels = np.array(floor.power_levels)
    theta = rayleigh_outage(shadow_factor(floor), levels, floor.noise_power, floor.snr_threshold, floor.sigma)
    return SDDCChannel(outage=np.round(theta, THETA_DECIMALS), power_cost=np.array(floor.power_cost), power_levels=levels)


def floor_mdp(floor: FactoryFloor) -> FiniteMDP:
    """The joint forklift MDP: Kronecker-product transitions, summed per-forklift costs, uniform ``D0``.

    :param floor: the floor.
    """
    n = floor.n_states
    return FiniteMDP(transitions=joint_transitions(floor), cost=joint_cost(floor), initial=np.full(n, 1.0 / n))


def _instance_at(floor: FactoryFloor, T: float, profile: str = PROFILE) -> CodesignInstance:
    prof = get_profile(profile)
    return CodesignInstance(
        mdp=floor_mdp(floor),
        channel=floor_channel(floor),
        weight=floor.weight,
        alpha=floor.alpha,
        T=T,
        safety=prof.constants,
        norm=prof.norm,
        bound_level=prof.bound_level,
        r_safe=prof.r_safe,
        profile=profile,
    )


def calibrate(inst: CodesignInstance) -> Calibration:
    """The calibration numbers of an instance at its own ``T``.

    :param inst: a co-design instance.
    """
    k_min = least_kappa(inst)[0]
    pi_free, v_mdp = mdp_optimum(inst)
    u_cheap = np.zeros((inst.n_states, inst.n_levels))
    u_cheap[:, int(np.argmin(inst.channel.power_cost))] = 1.0
    k_free = inst.kappa(pi_free, u_cheap)
    cheap = v_mdp + inst.weight * float(inst.channel.power_cost.min())
    return Calibration(k_min, k_free, inst.threshold, inst.T, v_mdp, cheap)


def _round_sig(x: float, digits: int) -> float:
    return float(f"{x:.{digits - 1}e}")


def factory_instance(floor: FactoryFloor, profile: str = PROFILE) -> CodesignInstance:
    """The co-design instance of a floor, with ``T`` placing the threshold at ``floor.tightness``.

    ``T`` is the largest interval whose threshold admits ``k_min + tightness (k_free - k_min)``,
    rounded to :data:`T_DIGITS` significant digits.

    :param floor: the floor.
    :param profile: the certificate profile (:data:`PROFILE`: the emulation proof; ``"proven"``: the lifted
        proof, whose intervals are the shipped proofs').
    :raises ValueError: the constraint cannot bind (``k_free <= k_min``) or rounding ``T`` made it
        slack or infeasible (one line, naming ``tightness``).
    """
    probe = _instance_at(floor, get_profile(profile).T, profile)
    cal = calibrate(probe)
    if not cal.free_kappa > cal.least_kappa:
        raise ValueError(
            f"tightness: the constraint cannot bind on floor {floor.name!r}: "
            f"the unconstrained optimum's kappa {cal.free_kappa:.6g} <= least kappa {cal.least_kappa:.6g}"
        )
    target = cal.least_kappa + floor.tightness * (cal.free_kappa - cal.least_kappa)
    T_exact = probe.certificate.largest_T(target, probe.n_states)
    if T_exact <= 0.0:
        raise ValueError(f"tightness: no T > 0 admits kappa {target:.6g} on floor {floor.name!r} (the threshold is below it at every T)")
    inst = probe.with_T(_round_sig(T_exact, T_DIGITS))
    if not calibrate(inst).binding:
        raise ValueError(
            f"tightness: after rounding T to {inst.T!r} the constraint of floor {floor.name!r} no longer binds; move tightness"
        )
    return inst
