"""Estimated certificate constants (Assumptions 1 and 2) for the arm and its controller.

The certificate of Theorem 3.1 (:mod:`sddc_gym.certificate`) needs ``L1, L2, gamma1, w_bar``.
The defaults (``L1 = L2 = 5, gamma1 = w_bar = 1``) were chosen so that the paper's Monte Carlo
interval ``T = 0.05`` is certified; they are not derived from the arm. This module *estimates*
them from the arm's closed forms over the safe set, so that they can be reported beside the
defaults (never as a silent replacement). Method and caveats: ``docs/safety-constants.md``.

Conventions (all norms are the infinity norm ``|.|_inf``, the norm of the safe set):

* tracking state ``x = [q - q_d; qd - qd_d]`` (docs/model.md, section 3);
* network-induced error, the paper's convention ``e = y(t) - y_hat(t_k)``:
  ``e = [q - qh; qd - vh]`` (plant now minus held measurement), so ``qh = q - e_q``, ``vh = qd - e_v``;
* ``W(e) = |e|_inf``, hence ``w_lower = w_bar = 1``; along ``e_dot = g`` the upper Dini derivative
  of ``W`` is at most ``|g|_inf``, which is the quantity bounded below.

Assumption 2 is fitted in the form ``|g(t, x, e, w)|_inf <= L1 |e| + L2 |x| + L3 |w| + offset``:
``g(t, 0, 0, 0) = [qd_d(t); qdd_d(t)]`` is not zero (the held value does not move, the plant
follows the moving reference), so a purely linear bound is impossible near the origin; the
offset is ``sup_t |[qd_d; qdd_d]|_inf`` exactly, and ``L1, L2`` bound the increment
``g(t, x, e, 0) - g(t, 0, 0, 0)``, which does vanish at the origin.

Assumption 1 (``gamma1``): the peak-to-peak (``L_inf -> L_inf``, inf-induced) gain from ``e`` to
``x`` of the closed loop linearised about the reference. The ``x``-part of the linearisation is
exact and constant (feedback linearisation: ``A = [[0, I], [-Kp, -Kd]]``); the ``e`` input
matrix ``B(t)`` varies with the reference. Three linear numbers and one nonlinear one are
reported (:class:`Gamma1Breakdown`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import check_nonnegative_scalar, check_open_unit, check_positive, check_positive_int
from ..arm import ArmParameters, mass_matrix, reference
from .closed_loop import closed_loop_field, inf_norm, reference_offset, reference_period
from .core import kappa as certificate_kappa
from .iss import Gamma1Breakdown, impulse_l1_norm, iss_gain, linearisation  # noqa: F401  (re-exported)
from .theorem import SafetyConstants, mati, xi

NORM = "inf"
ERROR_CONVENTION = "e = [q - qh; qd - vh] (plant state now minus held measurement; paper: e = y(t) - y_hat(t_k))"
#: The paper's Monte Carlo policy: Pr(stay|s1)=0.6, Pr(stay|s2)=0.4, high power everywhere.
MONTE_CARLO_STAY = (0.6, 0.4)
TABLE_INTERVALS = (0.01, 0.02, 0.05)


def error_box(params: ArmParameters, r_safe: float) -> np.ndarray:
    """Componentwise bound on ``|e|`` when plant and held state both lie in the safe set.

    ``e = z(t) - z(t_h)`` with ``z = reference + x``, ``|x|_inf <= r_safe`` at both times and
    ``t - t_h`` arbitrary (any number of consecutive drops): ``|e_q,i| <= 2 r + 2 A_i``,
    ``|e_v,i| <= 2 r + 2 A_i w``. Shape ``(4,)``.
    """
    om = 2.0 * np.pi * params.frequency
    amp = np.abs(params.amplitude)
    return np.concatenate([2.0 * r_safe + 2.0 * amp, 2.0 * r_safe + 2.0 * amp * om])


@dataclass(frozen=True, eq=False)
class Samples:
    """Sampled points ``(t, x, e)`` of the region of Assumption 2 and the sampled quantities.

    ``lhs = |g(t, x, e, 0) - g(t, 0, 0, 0)|_inf``, ``ex = |e|_inf``, ``xx = |x|_inf``,
    ``g_norm = |g(t, x, e, 0)|_inf``.
    """

    t: np.ndarray
    x: np.ndarray
    e: np.ndarray
    lhs: np.ndarray
    ex: np.ndarray
    xx: np.ndarray
    g_norm: np.ndarray


#: Parameterisation of a sampled point: ``(t, t_h, x (4), x_h (4), log10 s_x, log10 s_e)``.
_N_THETA = 12


def _theta_bounds(params: ArmParameters, r_safe: float) -> tuple[np.ndarray, np.ndarray]:
    period = reference_period(params)
    lo = np.concatenate([[0.0, 0.0], -r_safe * np.ones(8), [-4.0, -4.0]])
    hi = np.concatenate([[period, period], r_safe * np.ones(8), [0.0, 0.0]])
    return lo, hi


def theta_to_points(theta: np.ndarray, params: ArmParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map parameters to ``(t, x, e)``: ``x = s_x x0``, ``e = s_e ((ref(t) + x0) - (ref(t_h) + x_h))``."""
    t, t_h = theta[..., 0], theta[..., 1]
    x0, x_h = theta[..., 2:6], theta[..., 6:10]
    s_x, s_e = 10.0 ** theta[..., 10:11], 10.0 ** theta[..., 11:12]
    q_ref, v_ref, _ = reference(t, params)
    qh_ref, vh_ref, _ = reference(t_h, params)
    e = (np.concatenate([q_ref, v_ref], axis=-1) + x0) - (np.concatenate([qh_ref, vh_ref], axis=-1) + x_h)
    return t, s_x * x0, s_e * e


def _sample_theta(params: ArmParameters, r_safe: float, n: int, rng: np.random.Generator) -> np.ndarray:
    lo, hi = _theta_bounds(params, r_safe)
    theta = rng.uniform(lo, hi, (n, _N_THETA))
    n1 = n // 3
    n2 = n // 3
    theta[: n1 + n2, 10:] = 0.0
    theta[n1 : n1 + n2, 2:10] = r_safe * rng.choice([-1.0, 1.0], (n2, 8))
    return theta


def sample_region(params: ArmParameters, r_safe: float, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draw ``n`` points ``(t, x, e)`` of the region: plant and held state in the safe set.

    The region is ``{(t, x, e): |x|_inf <= r, e = (ref(t) + x) - (ref(t_h) + x_h), |x_h|_inf <= r,
    t_h arbitrary}`` (``ref = [q_d; qd_d]``; the held state was in the safe set when it was sent,
    any number of intervals ago), plus its shrinkings towards ``(x, e) = (0, 0)``.
    Three equal parts: (i) ``t, t_h`` uniform over a period, ``x, x_h`` uniform in the box;
    (ii) as (i) with ``x, x_h`` at random vertices of the box (where Lipschitz-type sups tend to
    sit); (iii) as (i) with ``x`` and ``e`` each shrunk by an independent factor ``10^U(-4, 0)``
    (the regime near the origin).
    """
    return theta_to_points(_sample_theta(params, r_safe, n, rng), params)


def _climb(
    theta: np.ndarray, objective, params: ArmParameters, r_safe: float, rng: np.random.Generator, iters: int = 120, n_cand: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Batched (1+lambda) random local search maximising ``objective(t, x, e)`` within the region.

    One start per row of ``theta``; the per-start step grows by 1.3 on success and shrinks by 0.7
    on failure.
    """
    lo, hi = _theta_bounds(params, r_safe)
    width = hi - lo
    theta = theta.copy()
    val = objective(*theta_to_points(theta, params))
    step = np.full((theta.shape[0], 1, 1), 0.05)
    for _ in range(iters):
        cand = theta[:, None, :] + step * width * rng.normal(size=(theta.shape[0], n_cand, _N_THETA))
        cand = np.clip(cand, lo, hi)
        cv = objective(*theta_to_points(cand, params))
        best = np.argmax(cv, axis=1)
        bv = cv[np.arange(theta.shape[0]), best]
        ok = bv > val
        theta[ok] = cand[np.arange(theta.shape[0]), best][ok]
        val = np.where(ok, bv, val)
        step = np.clip(step * np.where(ok, 1.3, 0.7)[:, None, None], 1e-6, 0.5)
    return theta, val


def _evaluate(params: ArmParameters, t: np.ndarray, x: np.ndarray, e: np.ndarray) -> Samples:
    _, g = closed_loop_field(t, x, e, params)
    _, g0 = closed_loop_field(t, np.zeros_like(x), np.zeros_like(e), params)
    return Samples(t=t, x=x, e=e, lhs=inf_norm(g - g0), ex=inf_norm(e), xx=inf_norm(x), g_norm=inf_norm(g))


def disturbance_gain(params: ArmParameters, r_safe: float, n_grid: int = 2001) -> float:
    """``L3 = sup ||M(q)^{-1}||_inf`` over the safe set (``w`` enters ``e_dot`` as ``M(q)^{-1} w``).

    ``M`` depends on ``q2`` alone; ``q2`` ranges over ``[-(A_2 + r), A_2 + r]``. Dense grid.
    """
    lim = abs(float(params.amplitude[1])) + r_safe
    q = np.zeros((n_grid, 2))
    q[:, 1] = np.linspace(-lim, lim, n_grid)
    Minv = np.linalg.inv(mass_matrix(q, params))
    return float(np.max(np.abs(Minv).sum(axis=-1)))


# --- the estimate -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ConstantsEstimate:
    """Estimated certificate constants with their diagnostics.

    :param constants: ``SafetyConstants(L1, L2, gamma1, w_bar=1)``, margins included.
    :param L3: disturbance coupling of Assumption 2 (margin included).
    :param offset: ``sup_t |g(t, 0, 0, 0)|_inf``; the fitted bound is
        ``|g| <= L1 |e| + L2 |x| + L3 |w| + offset`` (see module docstring).
    :param raw: the values before the margin: ``L1, L2, L3, gamma1``.
    :param random_only: ``L1, L2`` and the sector slope from the random samples alone, before
        the local search (how much the search raised them measures how far random sampling is
        from the supremum).
    :param margin: relative safety margin applied to ``L1, L2, L3, gamma1``.
    :param sup_ratio: on the fitting samples, ``max lhs / (L1 |e| + L2 |x|)`` with the raw values
        (1 by construction) and with the margined ones (``1 / (1 + margin)``).
    :param sup_ratio_total: ``max |g| / (L1 |e| + L2 |x| + offset)`` with the margined values.
    :param pareto: ``(k, 2)`` array of ``(L2, min L1 given L2)`` on the samples (the fit's front).
    :param kappa_ref: the ``kappa`` whose MATI selected the point on the front.
    :param norm: ``"inf"``; ``error_convention``: the sign convention of ``e``.
    :param error_box: componentwise bound on ``|e|`` used for sampling.
    :param samples: the fitting samples (random ones first, then the points found by the local search).
    :param gamma1: the gain breakdown.
    """

    constants: SafetyConstants
    L3: float
    offset: float
    raw: dict
    random_only: dict
    margin: float
    sup_ratio: dict
    sup_ratio_total: float
    pareto: np.ndarray
    kappa_ref: float
    r_safe: float
    n_samples: int
    seed: int
    norm: str
    error_convention: str
    error_box: np.ndarray
    samples: Samples = field(repr=False)
    gamma1: Gamma1Breakdown = field(repr=False)

    def bound(self, x: np.ndarray, e: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Right-hand side ``L1 |e| + L2 |x| + L3 |w| + offset`` (inf norms) of the estimated Assumption 2."""
        c = self.constants
        out = c.L1 * inf_norm(np.asarray(e, dtype=float)) + c.L2 * inf_norm(np.asarray(x, dtype=float)) + self.offset
        if w is not None:
            out = out + self.L3 * inf_norm(np.asarray(w, dtype=float))
        return out


GAMMA1_METHODS = ("ltv", "frozen_time", "sector")


def _min_L1(s: Samples, L2: np.ndarray) -> np.ndarray:
    """For each ``L2``, the least ``L1 >= 0`` with ``lhs <= L1 |e| + L2 |x|`` on every sample (``inf`` if none)."""
    num = s.lhs[None, :] - L2[:, None] * s.xx[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(num > 0.0, num / s.ex[None, :], 0.0)  # e = 0 with num > 0 -> inf (infeasible L2)
    return need.max(axis=1)


def _pareto_front(s: Samples, n_grid: int = 1500) -> np.ndarray:
    """``(L2, min L1)`` pairs on a geometric ``L2`` grid spanning nine decades below ``max lhs / |x|``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        hi = float(np.max(np.where(s.lhs > 0.0, s.lhs / s.xx, 0.0)))  # with L2 >= hi, L1 = 0 suffices
    if not np.isfinite(hi):
        raise ValueError("samples: a sample with x = 0 has a nonzero error increment; no finite L2 exists")
    L2 = np.geomspace(hi * 1e-9, hi, n_grid)
    return np.column_stack([L2, _min_L1(s, L2)])


def _check_estimate_args(
    params: object,
    r_safe: float,
    n_samples: int,
    seed: object,
    margin: float,
    kappa_ref: float,
    gamma1_method: str,
    climb_rounds: object,
    n_climb: int,
) -> tuple[float, int, float, float, int]:
    """Validate the arguments of :func:`estimate_constants` (one ``ValueError`` naming the first bad one).

    :param params: arm parameters.
    :param r_safe: safe-set radius.
    :param n_samples: number of sampled points.
    :param seed: seed.
    :param margin: relative safety margin.
    :param kappa_ref: ``kappa`` selecting the front point.
    :param gamma1_method: one of :data:`GAMMA1_METHODS`.
    :param climb_rounds: rounds of local search.
    :param n_climb: starts per round.
    :return: ``(r_safe, n_samples, margin, kappa_ref, n_climb)`` normalised.
    """
    if not isinstance(params, ArmParameters):
        raise ValueError(f"params: must be an ArmParameters, got {type(params).__name__}")
    r_safe = check_positive(r_safe, "r_safe")
    n_samples = check_positive_int(n_samples, "n_samples")
    if n_samples < 300:
        raise ValueError(f"n_samples: must be an integer >= 300, got {n_samples}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    margin = check_nonnegative_scalar(margin, "margin")
    if isinstance(climb_rounds, bool) or not isinstance(climb_rounds, (int, np.integer)) or int(climb_rounds) < 0:
        raise ValueError(f"climb_rounds: must be an integer >= 0, got {climb_rounds!r}")
    n_climb = check_positive_int(n_climb, "n_climb")
    if n_climb > n_samples:
        raise ValueError(f"n_climb: must be <= n_samples ({n_samples}), got {n_climb}")
    kappa_ref = check_open_unit(kappa_ref, "kappa_ref")
    if gamma1_method not in GAMMA1_METHODS:
        raise ValueError(f"gamma1_method: must be one of {GAMMA1_METHODS}, got {gamma1_method!r}")
    return r_safe, n_samples, margin, kappa_ref, n_climb


def _sector_slope(
    params: ArmParameters, A: np.ndarray, s: Samples, theta: np.ndarray, r_safe: float, n_climb: int, rng: np.random.Generator
) -> tuple[float, float]:
    """Sector bound: ``x_dot = A x + [0; Delta]``, ``Delta(t, x, 0) = 0``; sup of ``|Delta| / |e|``, sampled then climbed.

    :param params: arm parameters.
    :param A: the closed loop's constant state matrix.
    :param s: the samples.
    :param theta: their parameters (:func:`theta_to_points`).
    :param r_safe: safe-set radius.
    :param n_climb: local-search starts.
    :param rng: random generator.
    :return: ``(slope on the random samples, slope after the local search)``.
    """

    def sector_ratio(t, x, e):
        f, _ = closed_loop_field(t, x, e, params)
        ex = inf_norm(e)
        # |e| below 1e-9: Delta is rounding noise there (Delta(t, x, 0) = 0 exactly); ignore such points.
        return np.where(ex > 1e-9, inf_norm(f - np.einsum("ij,...j->...i", A, x)) / np.maximum(ex, 1e-9), 0.0)

    sr = sector_ratio(s.t, s.x, s.e)
    slope_random = float(np.max(sr))
    top = np.argsort(sr)[-n_climb:]
    _, climbed = _climb(theta[top], sector_ratio, params, r_safe, rng)
    return slope_random, max(slope_random, float(np.max(climbed)))


def _choose_front_point(samples: Samples, kappa_ref: float, gamma1_raw: float) -> tuple[np.ndarray, float, float]:
    """The ``(L1, L2)`` Pareto front of the samples and its point with the largest MATI at ``kappa_ref``.

    :param samples: the samples.
    :param kappa_ref: ``kappa`` whose MATI selects the point.
    :param gamma1_raw: ``gamma1`` (without margin).
    :return: ``(front, L1, L2)``.
    """

    def best(front: np.ndarray) -> tuple[float, float]:
        taus = np.array(
            [mati(kappa_ref, SafetyConstants(max(l1, 1e-12), l2, gamma1_raw, 1.0)) if np.isfinite(l1) else -1.0 for l2, l1 in front]
        )
        l2, l1 = (float(v) for v in front[int(np.argmax(taus))])
        return l2, max(l1, 1e-12)

    front = _pareto_front(samples)
    l2, _ = best(front)
    # refine around the coarse choice (the coarse grid steps by ~1.4 %)
    fine = np.geomspace(l2 / 1.03, l2 * 1.03, 241)
    l2, l1 = best(np.column_stack([fine, _min_L1(samples, fine)]))
    return front, l1, l2


def _climb_round(
    params: ArmParameters, theta: np.ndarray, s: Samples, l1: float, l2: float, r_safe: float, n_climb: int, rng: np.random.Generator
) -> tuple[np.ndarray, Samples]:
    """One polishing round: climb the bound ratio from the worst samples and add the points found.

    :param params: arm parameters.
    :param theta: sample parameters.
    :param s: the samples.
    :param l1: current ``L1``.
    :param l2: current ``L2``.
    :param r_safe: safe-set radius.
    :param n_climb: local-search starts.
    :param rng: random generator.
    :return: the enlarged ``(theta, samples)``.
    """

    def ratio(t, x, e):
        _, g = closed_loop_field(t, x, e, params)
        _, g0 = closed_loop_field(t, np.zeros_like(x), np.zeros_like(e), params)
        den = l1 * inf_norm(e) + l2 * inf_norm(x)
        return np.where(den > 0.0, inf_norm(g - g0) / np.maximum(den, 1e-300), 0.0)

    with np.errstate(divide="ignore", invalid="ignore"):
        r_now = np.nan_to_num(s.lhs / (l1 * s.ex + l2 * s.xx), nan=0.0, posinf=np.inf)
    top = np.argsort(r_now)[-n_climb:]
    th_c, _ = _climb(theta[top], ratio, params, r_safe, rng)
    theta = np.concatenate([theta, th_c])
    return theta, _evaluate(params, *theta_to_points(theta, params))


def _sup_ratios(
    s: Samples, L1_raw: float, L2_raw: float, k: float, constants: SafetyConstants, offset: float
) -> tuple[float, float, float]:
    """Largest ratios of the sampled left-hand sides to the fitted bounds.

    :param s: the samples.
    :param L1_raw: fitted ``L1`` (no margin).
    :param L2_raw: fitted ``L2`` (no margin).
    :param k: ``1 + margin``.
    :param constants: the margined constants.
    :param offset: :func:`reference_offset`.
    :return: ``(raw, margined, total with offset)``.
    """
    lin_raw = L1_raw * s.ex + L2_raw * s.xx
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_raw = np.where(s.lhs > 0.0, s.lhs / lin_raw, 0.0)
    sup_raw = float(np.max(ratio_raw))
    total = float(np.max(s.g_norm / (constants.L1 * s.ex + constants.L2 * s.xx + offset)))
    return sup_raw, sup_raw / k, total


def _gamma1_breakdown(lin: dict[str, Any], sector: float, slope: float, used: str) -> Gamma1Breakdown:
    """Every ``gamma1`` candidate of :func:`estimate_constants` side by side, and which one it used.

    :param lin: :func:`iss_gain`'s output.
    :param sector: the sector bound ``semigroup_l1 * slope``.
    :param slope: the sector slope.
    :param used: the ``gamma1_method`` chosen.
    """
    return Gamma1Breakdown(
        frozen_time=lin["frozen_time"],
        frozen_time_argmax=lin["frozen_time_argmax"],
        ltv=lin["ltv"],
        product_bound=lin["product_bound"],
        sector=sector,
        sector_slope=slope,
        semigroup_l1=lin["semigroup_l1"],
        used=used,
        A=lin["A"],
        horizon=lin["horizon"],
        step=lin["step"],
        tail_bound=lin["tail_bound"],
    )


def estimate_constants(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    n_samples: int = 30000,
    seed: int = 0,
    margin: float = 0.1,
    kappa_ref: float = 0.3,
    gamma1_method: str = "ltv",
    climb_rounds: int = 2,
    n_climb: int = 64,
) -> ConstantsEstimate:
    """Estimate ``L1, L2, L3, gamma1`` (and ``w_bar = 1``) for the arm over the safe set.

    Assumption 2: sample ``(t, x, e)`` (:func:`sample_region`), bound
    ``|g(t, x, e, 0) - g(t, 0, 0, 0)|_inf <= L1 |e|_inf + L2 |x|_inf`` on every sample: for each
    ``L2`` the least ``L1`` (exact on the samples) gives a Pareto front, and the point chosen is the
    one with the largest MATI at ``kappa_ref`` given ``gamma1``. ``L3 = sup ||M(q)^{-1}||_inf``.
    Assumption 1: ``gamma1`` from :func:`iss_gain` (``gamma1_method``: ``"ltv"`` exact gain of the
    periodic linearisation, ``"frozen_time"`` max over frozen reference times, or ``"sector"`` the
    nonlinear sector bound over the safe set). The random samples are polished: ``climb_rounds``
    times, a batched local search (:func:`_climb`) started from the ``n_climb`` worst samples
    maximises the bound ratio within the region, the points found join the samples and the fit is
    redone (the sector slope gets one such search). All of ``L1, L2, L3, gamma1`` are multiplied by
    ``1 + margin``.

    :param r_safe: safe-set radius ``|x|_inf <= r_safe``, ``> 0``.
    :param n_samples: number of sampled points, an integer ``>= 300``.
    :param seed: seed of ``numpy.random.default_rng``, an integer ``>= 0``.
    :param margin: relative safety margin, ``>= 0``.
    :param kappa_ref: ``kappa`` in ``(0, 1)`` whose MATI selects the point on the ``(L1, L2)`` front.
    :param gamma1_method: one of :data:`GAMMA1_METHODS`.
    :param climb_rounds: rounds of local search, an integer ``>= 0`` (0: random samples only).
    :param n_climb: starts per round, an integer in ``[1, n_samples]``.
    """
    r_safe, n_samples, margin, kappa_ref, n_climb = _check_estimate_args(
        params, r_safe, n_samples, seed, margin, kappa_ref, gamma1_method, climb_rounds, n_climb
    )
    rng = np.random.default_rng(int(seed))
    theta = _sample_theta(params, r_safe, n_samples, rng)
    s = _evaluate(params, *theta_to_points(theta, params))

    lin = iss_gain(params)
    slope_random, slope = _sector_slope(params, lin["A"], s, theta, r_safe, n_climb, rng)
    sector = lin["semigroup_l1"] * slope
    gains = {"ltv": lin["ltv"], "frozen_time": lin["frozen_time"], "sector": sector}
    gamma1_raw = gains[gamma1_method]

    front, L1_random, L2_random = _choose_front_point(s, kappa_ref, gamma1_raw)
    L1_raw, L2_raw = L1_random, L2_random
    # Polish: climb the bound ratio from the worst samples, add the climbed points, refit.
    for _ in range(climb_rounds):
        theta, s = _climb_round(params, theta, s, L1_raw, L2_raw, r_safe, n_climb, rng)
        front, L1_raw, L2_raw = _choose_front_point(s, kappa_ref, gamma1_raw)
    L3_raw = disturbance_gain(params, r_safe)

    k = 1.0 + margin
    constants = SafetyConstants(L1=k * L1_raw, L2=k * L2_raw, gamma1=k * gamma1_raw, w_bar=1.0)
    offset = reference_offset(params)
    sup_raw, sup_margined, total = _sup_ratios(s, L1_raw, L2_raw, k, constants, offset)
    breakdown = _gamma1_breakdown(lin, sector, slope, gamma1_method)
    return ConstantsEstimate(
        constants=constants,
        L3=k * L3_raw,
        offset=offset,
        raw={"L1": L1_raw, "L2": L2_raw, "L3": L3_raw, "gamma1": gamma1_raw},
        random_only={"L1": L1_random, "L2": L2_random, "sector_slope": slope_random},
        margin=margin,
        sup_ratio={"raw": sup_raw, "margined": sup_margined},
        sup_ratio_total=total,
        pareto=front,
        kappa_ref=kappa_ref,
        r_safe=r_safe,
        n_samples=n_samples,
        seed=int(seed),
        norm=NORM,
        error_convention=ERROR_CONVENTION,
        error_box=error_box(params, r_safe),
        samples=s,
        gamma1=breakdown,
    )


# --- comparison with the defaults -------------------------------------------------------------


def monte_carlo_kappa() -> float:
    """Aggregated ``kappa`` of the paper's Monte Carlo policy (stay 0.6 / 0.4, high power everywhere): 0.3."""
    from ..channel import paper_channel
    from ..forklift import paper_two_state, stay_policy

    mdp, ch = paper_two_state(), paper_channel()
    high = np.zeros((mdp.n_states, ch.n_levels))
    high[:, -1] = 1.0
    return certificate_kappa(mdp.transitions, ch.outage, stay_policy(*MONTE_CARLO_STAY), high, "aggregated")


def comparison_table(
    estimated: ConstantsEstimate | SafetyConstants,
    default: SafetyConstants = SafetyConstants(),
    intervals: tuple[float, ...] = TABLE_INTERVALS,
    kappa_value: float | None = None,
) -> list[dict]:
    """Rows ``{"quantity", "default", "estimated"}``: the constants, ``xi(T)`` per ``T``, and the MATI at ``kappa``.

    ``kappa`` defaults to :func:`monte_carlo_kappa` (0.3). A pair is certified at ``T`` iff
    ``kappa <= xi(T)``; ``xi(T) < 0`` means no policy is certified at ``T``.
    """
    est = estimated.constants if isinstance(estimated, ConstantsEstimate) else estimated
    if not isinstance(est, SafetyConstants):
        raise ValueError(f"estimated: must be a ConstantsEstimate or SafetyConstants, got {type(estimated).__name__}")
    k = monte_carlo_kappa() if kappa_value is None else float(kappa_value)
    rows = [
        {"quantity": name, "default": getattr(default, name), "estimated": getattr(est, name)} for name in ("L1", "L2", "gamma1", "w_bar")
    ]
    for T in intervals:
        rows.append({"quantity": f"xi(T={T:g})", "default": xi(T, default), "estimated": xi(T, est)})
    rows.append({"quantity": f"MATI(kappa={k:g})", "default": mati(k, default), "estimated": mati(k, est)})
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown rendering of :func:`comparison_table`."""
    lines = ["| quantity | default | estimated |", "|---|---:|---:|"]
    lines += [f"| {r['quantity']} | {r['default']:.4g} | {r['estimated']:.4g} |" for r in rows]
    return "\n".join(lines)


def report(est: ConstantsEstimate) -> str:
    """Human-readable summary of an estimate and its comparison table."""
    c, g = est.constants, est.gamma1
    lines = [
        f"safe set |x|_inf <= {est.r_safe:g}; norm {est.norm}; {est.error_convention}",
        f"error box |e_i| <= {np.array2string(est.error_box, precision=4)}; n_samples {est.n_samples}, seed {est.seed}, margin {est.margin:g}",
        "Assumption 2 (W = |e|_inf, w_lower = w_bar = 1): |g| <= L1|e| + L2|x| + L3|w| + offset",
        f"  raw L1 {est.raw['L1']:.4f}  L2 {est.raw['L2']:.4f}  L3 {est.raw['L3']:.4f};  offset {est.offset:.4f}",
        f"  margined L1 {c.L1:.4f}  L2 {c.L2:.4f}  L3 {est.L3:.4f}",
        f"  random samples only (before the local search): L1 {est.random_only['L1']:.4f}  L2 {est.random_only['L2']:.4f}",
        f"  sup ratio on samples: raw {est.sup_ratio['raw']:.4f}, margined {est.sup_ratio['margined']:.4f}, total (with offset) {est.sup_ratio_total:.4f}",
        "Assumption 1 (gamma1, L_inf->L_inf, inf-induced):",
        f"  frozen-time max {g.frozen_time:.4f} (t0 = {g.frozen_time_argmax:.3f} s), LTV exact {g.ltv:.4f}, product bound {g.product_bound:.4f}",
        f"  sector (nonlinear, safe set) {g.sector:.4f} = {g.semigroup_l1:.4f} x slope {g.sector_slope:.4f}; used: {g.used} -> gamma1 {c.gamma1:.4f}",
        f"  quadrature step {g.step:g} s, horizon {g.horizon:g} s, relative tail bound {g.tail_bound:.1e}",
        "",
        format_table(comparison_table(est)),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(
        prog="python -m sddc_gym.certificate estimate",
        description="Estimate the certificate constants for the arm and compare them with the defaults.",
    )
    ap.add_argument("--r-safe", type=float, default=0.5)
    ap.add_argument("--n-samples", type=int, default=30000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--margin", type=float, default=0.1)
    ap.add_argument("--gamma1-method", default="ltv", choices=GAMMA1_METHODS)
    args = ap.parse_args(argv)
    try:
        est = estimate_constants(
            r_safe=args.r_safe, n_samples=args.n_samples, seed=args.seed, margin=args.margin, gamma1_method=args.gamma1_method
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(report(est))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
