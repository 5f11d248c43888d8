"""Sizes, grids and fixed choices of the paper reproduction (``full_settings()`` follows the paper)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..arm import ArmParameters
from ..certificate import NormMode

#: Every oracle instance of the reproduction is built from this certificate profile: the paper's
#: constants (L1 = L2 = 5, gamma1 = w_bar = 1), not the project's default ``proven`` profile.
PROFILE = "paper"
#: The two norm modes of the paper profile compared throughout (``aggregated`` is printed, ``paper`` is the rows of Eq. 12).
NORMS: tuple[NormMode, ...] = ("aggregated", "paper")
#: High power in every forklift state (items 1, 2, 2b).
HIGH_POWER = np.array([[0.0, 1.0], [0.0, 1.0]])
SINUSOID = ArmParameters()
CONSTANT = ArmParameters(frequency=0.0)
#: The paper's moving reference and a constant one, where convergence to zero is meaningful.
REFERENCES: tuple[tuple[str, ArmParameters], ...] = (("sinusoid", SINUSOID), ("constant", CONSTANT))
#: ``T`` of the fading sweep of item 5 per norm: the largest round T where separation stays feasible up to theta = 0.5.
DEFAULT_THETA_T: dict[str, float] = {"aggregated": 0.04, "paper": 0.004}
#: Where the violation rate of the certified oracle (item 4) is measured: the paper profile's T.
VIOLATION_T = 0.05


#: T grids of items 4 and 5 per norm (paper constants; see the report for why). ``aggregated``: 0.005 .. 0.1 step
#: 0.0025 (co-design turns infeasible at 0.094, separation at 0.058); ``paper``: 0.001 .. 0.01 step 0.001, then
#: 0.0125 .. 0.07 step 0.0025 (separation infeasible above 0.0103, co-design above 0.064).
DEFAULT_T_SWEEP: dict[str, tuple[float, ...]] = {
    "aggregated": tuple(np.round(np.arange(0.005, 0.1 + 1e-9, 0.0025), 6)),
    "paper": tuple(np.round(np.concatenate([np.arange(0.001, 0.01 + 1e-9, 0.001), np.arange(0.0125, 0.07 + 1e-9, 0.0025)]), 6)),
}
#: Coarse T grids of the quick run per norm.
QUICK_T_SWEEP: dict[str, tuple[float, ...]] = {
    "aggregated": (0.01, 0.03, 0.05, 0.07, 0.09, 0.1),
    "paper": (0.002, 0.006, 0.01, 0.02, 0.05, 0.07),
}


def _sweep(grids: dict[str, tuple[float, ...]], norm: str) -> tuple[float, ...]:
    """The grid of ``norm`` in ``grids`` (data per norm name, not a property of the norm).

    :param grids: :data:`DEFAULT_T_SWEEP` or :data:`QUICK_T_SWEEP`.
    :param norm: one of :data:`NORMS`.
    :raises ValueError: a norm the reproduction has no grid for.
    """
    if norm not in grids:
        raise ValueError(f"norm: the reproduction has T grids for {tuple(grids)} only, got {norm!r}")
    return grids[norm]


def default_T_sweep(norm: str) -> tuple[float, ...]:
    """T grid of items 4 and 5 (:data:`DEFAULT_T_SWEEP`).

    :param norm: ``"aggregated"`` or ``"paper"``.
    """
    return _sweep(DEFAULT_T_SWEEP, norm)


def quick_T_sweep(norm: str) -> tuple[float, ...]:
    """Coarse T grid of the quick run (:data:`QUICK_T_SWEEP`).

    :param norm: ``"aggregated"`` or ``"paper"``.
    """
    return _sweep(QUICK_T_SWEEP, norm)


@dataclass(frozen=True)
class Settings:
    """Sizes and grids of the reproduction (``full_settings()`` follows the paper; ``quick_settings()`` is for the tests).

    :param n_paths: Monte Carlo paths per run.
    :param seconds: horizon of every Monte Carlo run (s).
    :param window: window length of the settling / convergence tests (s).
    :param T_mc: interval of items 1 and 2b.
    :param mc_stay: ``(Pr(stay | s1), Pr(stay | s2))`` of items 1 and 2b.
    :param stay_grid: ``Pr(stay | s1)`` values of item 2 (``Pr(stay | s2) = 1 - Pr(stay | s1)``).
    :param T_start: first interval of the necessary-MATI search.
    :param T_step: coarse step of the search.
    :param T_refine: fine step of the search.
    :param T_max: largest interval searched.
    :param r_safe: safe-set radius ``|x|_inf <= r_safe``.
    :param growth: allowed growth factor of the window mean in :func:`~.montecarlo.settle_test`.
    :param converge_tol: tolerance of :func:`~.montecarlo.converge_test`.
    :param disturbances: ``M_w`` values of item 2b.
    :param bnb_T: interval of item 3.
    :param T_sweep: ``{norm: intervals}`` of items 4 and 5.
    :param theta_grid: ``theta(s2, pH)`` values of item 5.
    :param theta_T: ``{norm: interval}`` of the fading sweep of item 5.
    :param rel_gap: relative B&B gap of items 3-5.
    :param time_limit: B&B time limit per solve (s).
    :param ggp_time_limit: time limit of the paper's GGP B&B in item 3 (s).
    :param constants_samples: samples for :func:`sddc_gym.certificate.estimate.estimate_constants`.
    :param seed: seed of every Monte Carlo run.
    :param backend: arm integrator of the Monte Carlo paths (:data:`sddc_gym.simulation.INTEGRATORS`).
    :param quick: whether these are the quick settings (recorded in the report).
    """

    n_paths: int = 1000
    seconds: float = 8.0
    window: float = 2.0
    T_mc: float = 0.05
    mc_stay: tuple[float, float] = (0.6, 0.4)
    stay_grid: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)
    T_start: float = 0.005
    T_step: float = 0.005
    T_refine: float = 0.001
    T_max: float = 1.0
    r_safe: float = 0.5
    growth: float = 1.1
    converge_tol: float = 0.01
    disturbances: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0)
    bnb_T: float = 0.05
    T_sweep: dict[str, tuple[float, ...]] = field(default_factory=dict)
    theta_grid: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)
    theta_T: dict[str, float] = field(default_factory=dict)
    rel_gap: float = 1e-4
    time_limit: float = 120.0
    ggp_time_limit: float = 60.0
    constants_samples: int = 30000
    seed: int = 0
    backend: str = "compiled"
    quick: bool = False


def full_settings() -> Settings:
    """The paper's sizes (1000 paths, 0-8 s) and the default sweeps."""
    return Settings(T_sweep={n: default_T_sweep(n) for n in NORMS}, theta_T=dict(DEFAULT_THETA_T))


def quick_settings() -> Settings:
    """Reduced sizes for ``--quick`` (every item still runs end to end)."""
    return Settings(
        n_paths=100,
        seconds=4.0,
        window=1.0,
        stay_grid=(0.2, 0.6, 1.0),
        T_start=0.02,
        T_step=0.04,
        T_refine=0.02,
        T_max=0.6,
        disturbances=(2.0, 10.0),
        theta_grid=(0.1, 0.3, 0.5),
        rel_gap=1e-3,
        time_limit=20.0,
        ggp_time_limit=2.0,
        constants_samples=2000,
        T_sweep={n: quick_T_sweep(n) for n in NORMS},
        theta_T=dict(DEFAULT_THETA_T),
        quick=True,
    )
