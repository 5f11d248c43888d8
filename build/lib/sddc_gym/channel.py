"""State-Dependent Dropout Channel (SDDC), docs/model.md, section 2.

Packet ``k`` is delivered with probability ``1 - theta[s_k][l_k]``, independently
given the forklift state ``s_k`` and the power level ``l_k``: a Markov-modulated
Bernoulli process. ``theta`` (the paper's outage probability :math:`\\theta(s, p)`)
is a table over forklift states and power levels, non-increasing in power.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validation import as_float_array, check_nonnegative, check_positive


@dataclass(frozen=True)
class SDDCChannel:
    """Outage table and power costs of an SDDC.

    :param outage: ``theta[s][l]``, shape ``(N, L)``, every entry in the open
        interval (0, 1) and non-increasing along ``l`` (more power, fewer drops).
    :param power_cost: ``c_p[l] >= 0``, shape ``(L,)``.
    :param power_levels: transmit powers ``p_0 < ... < p_{L-1}`` (informational;
        defaults to ``0, 1, ..., L-1``).
    """

    outage: np.ndarray
    power_cost: np.ndarray
    power_levels: np.ndarray = field(default=None)  # type: ignore[arg-type]  # None until __post_init__ fills in 0..L-1

    def __post_init__(self) -> None:
        outage = as_float_array(self.outage, "outage", ndim=2)
        if np.any(outage <= 0.0) or np.any(outage >= 1.0):
            raise ValueError("outage: every theta[s][l] must lie in the open interval (0, 1)")
        if np.any(np.diff(outage, axis=1) > 0.0):
            raise ValueError("outage: theta[s][l] must be non-increasing in the power level l")
        n_levels = outage.shape[1]
        power_cost = as_float_array(self.power_cost, "power_cost", shape=(n_levels,))
        check_nonnegative(power_cost, "power_cost")
        levels = np.arange(n_levels, dtype=float) if self.power_levels is None else self.power_levels
        levels = as_float_array(levels, "power_levels", shape=(n_levels,))
        if np.any(np.diff(levels) <= 0.0):
            raise ValueError("power_levels: must be strictly increasing")
        object.__setattr__(self, "outage", outage)
        object.__setattr__(self, "power_cost", power_cost)
        object.__setattr__(self, "power_levels", levels)

    @property
    def n_states(self) -> int:
        """Number of forklift states ``N``."""
        return self.outage.shape[0]

    @property
    def n_levels(self) -> int:
        """Number of power levels ``L``."""
        return self.outage.shape[1]

    def effective_outage(self, power_policy: np.ndarray) -> np.ndarray:
        """``theta_eff[s] = sum_l u[s][l] theta[s][l]`` for a power policy ``u`` of shape ``(N, L)``."""
        return np.einsum("sl,sl->s", np.asarray(power_policy, dtype=float), self.outage)

    def sample_deliveries(self, states: np.ndarray, levels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draw delivery flags, ``True`` with probability ``1 - theta[s][l]``, element-wise.

        :param states: forklift states, any shape.
        :param levels: power levels, broadcastable with ``states``.
        :param rng: the only source of randomness.
        :return: boolean array of the broadcast shape.
        """
        theta = self.outage[np.asarray(states), np.asarray(levels)]
        return rng.random(theta.shape) >= theta

    @classmethod
    def from_rayleigh(
        cls,
        shadow: np.ndarray,
        power_levels: np.ndarray,
        power_cost: np.ndarray,
        noise_power: float = 1.0,
        snr_threshold: float = 1.0,
        sigma: float = 1.0,
    ) -> SDDCChannel:
        """Build the channel from physics (paper Example 1, corrected); see :func:`rayleigh_outage`."""
        theta = rayleigh_outage(shadow, power_levels, noise_power, snr_threshold, sigma)
        return cls(outage=theta, power_cost=power_cost, power_levels=power_levels)


def rayleigh_outage(
    shadow: np.ndarray,
    power_levels: np.ndarray,
    noise_power: float = 1.0,
    snr_threshold: float = 1.0,
    sigma: float = 1.0,
) -> np.ndarray:
    """Outage ``theta(s, p)`` under shadowing ``psi(s)`` times Rayleigh(``sigma``) small-scale fading.

    ``SNR = p psi(s)^2 h^2 / N0`` with ``h^2 ~ Exponential(mean 2 sigma^2)``, so

    ``theta(s, p) = Pr{SNR < gamma0} = 1 - exp(-gamma0 N0 / (2 sigma^2 p psi(s)^2))``.

    The paper's printed form puts ``psi`` in the numerator, which would make deeper
    shadow *reduce* outage; docs/model.md, section 2 corrects it.

    :param shadow: ``psi(s)`` in (0, 1], shape ``(N,)``.
    :param power_levels: ``p_l > 0``, strictly increasing, shape ``(L,)``.
    :param noise_power: ``N0 > 0``.
    :param snr_threshold: ``gamma0 > 0``.
    :param sigma: Rayleigh scale ``> 0``.
    :return: ``theta``, shape ``(N, L)``.
    """
    psi = as_float_array(shadow, "shadow", ndim=1)
    if np.any(psi <= 0.0) or np.any(psi > 1.0):
        raise ValueError("shadow: psi(s) must lie in (0, 1]")
    p = as_float_array(power_levels, "power_levels", ndim=1)
    if np.any(p <= 0.0):
        raise ValueError("power_levels: must be > 0 for the Rayleigh construction")
    if np.any(np.diff(p) <= 0.0):
        raise ValueError("power_levels: must be strictly increasing")
    n0 = check_positive(noise_power, "noise_power")
    g0 = check_positive(snr_threshold, "snr_threshold")
    sig = check_positive(sigma, "sigma")
    return -np.expm1(-g0 * n0 / (2.0 * sig**2 * p[None, :] * psi[:, None] ** 2))


def paper_channel() -> SDDCChannel:
    """The paper's table: ``theta[s1] = (0.4, 0.1)``, ``theta[s2] = (0.9, 0.4)``, ``c_p = (0.5, 2.0)`` for (pL, pH)."""
    return SDDCChannel(outage=np.array([[0.4, 0.1], [0.9, 0.4]]), power_cost=np.array([0.5, 2.0]), power_levels=np.array([0.0, 1.0]))
