"""``prove_constants``: every constant, with its witness, in one :class:`.ProofRecord`."""

from __future__ import annotations

import time

import numpy as np
from flint import arb

from ..._validation import check_positive, check_positive_int
from ...arm import ArmParameters
from .bnb import _BnBResult, _branch_and_bound
from .box import BOX_VARIABLES, _check_params, _float_upper, proof_box, region_description
from .gain import _L2, _c0, _gamma_quad, prove_gamma, prove_L3
from .record import ConstantProof, ProofRecord
from .witness import jacobian_witness, ratio_witness

#: Relative tolerance of the full proof (upper bound vs. best Jacobian norm at a point).
DEFAULT_TOLERANCE = 0.01
#: Relative tolerance of the quick proof used by the test suite.
COARSE_TOLERANCE = 0.25


def _check_prove_args(
    params: object, r_safe: float, tolerance: float, max_boxes: int, progress: object, seed: object, witness_samples: int
) -> tuple[ArmParameters, float, float, int, int]:
    """Validate the arguments of :func:`prove_constants` (one ``ValueError`` naming the first bad one).

    :param params: arm parameters.
    :param r_safe: safe-set radius.
    :param tolerance: relative tolerance of the L1 branch and bound.
    :param max_boxes: box budget.
    :param progress: progress-bar flag (a bool).
    :param seed: witness seed (an integer ``>= 0``).
    :param witness_samples: random points of each witness search.
    :return: ``(params, r_safe, tolerance, max_boxes, witness_samples)`` normalised.
    """
    params = _check_params(params)
    r_safe = check_positive(r_safe, "r_safe")
    tolerance = check_positive(tolerance, "tolerance")
    max_boxes = check_positive_int(max_boxes, "max_boxes")
    if not isinstance(progress, bool):
        raise ValueError(f"progress: must be a bool, got {progress!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    witness_samples = check_positive_int(witness_samples, "witness_samples")
    if witness_samples < 1000:
        raise ValueError(f"witness_samples: must be an integer >= 1000, got {witness_samples}")
    return params, r_safe, tolerance, max_boxes, witness_samples


def _prove_gamma_constant(params: ArmParameters) -> ConstantProof:
    """``Gamma`` in closed form (``arb``), witnessed by quadrature.

    :param params: arm parameters with ``Kp = kp I``, ``Kd = kd I``.
    """
    t0 = time.perf_counter()
    gamma_ball, pts = prove_gamma(params)
    gamma_num = _gamma_quad(params)
    return ConstantProof(
        "Gamma",
        gamma_num,
        _float_upper(gamma_ball),
        0,
        time.perf_counter() - t0,
        "closed form int_0^inf max(|y|,|y'|) dt, piecewise at the crossings t_a, t_b (arb); witness: numpy trapezoid",
        {"ball": str(gamma_ball), **{k: float(v.mid()) for k, v in pts.items()}},
    )


def _prove_L1(
    params: ArmParameters, r_safe: float, tolerance: float, max_boxes: int, progress: bool, seed: int, witness_samples: int
) -> tuple[ConstantProof, _BnBResult]:
    """``L1``: witnesses (sector ratio, Jacobian norm), then the branch and bound over the proof box.

    :param params: arm parameters.
    :param r_safe: safe-set radius.
    :param tolerance: relative tolerance of the branch and bound.
    :param max_boxes: its box budget.
    :param progress: show a progress bar.
    :param seed: seed of the witness searches.
    :param witness_samples: random points of each witness search.
    :return: the constant and the raw branch-and-bound result.
    """
    t0 = time.perf_counter()
    rw, rpoint = ratio_witness(params, r_safe, n_samples=witness_samples, seed=seed)
    jw, jpoint = jacobian_witness(params, r_safe, n_samples=witness_samples, seed=seed)
    lo, hi = proof_box(params, r_safe)
    bnb = _branch_and_bound(params, lo, hi, tolerance, max_boxes, jw, jpoint, progress)
    L1 = ConstantProof(
        "L1",
        rw,
        bnb.proven,
        bnb.boxes,
        time.perf_counter() - t0,
        "mean-value bound: sup over the 6-D proof box of ||d qdd/d(qh, vh)||_inf, best-first branch and bound in arb",
        {
            "jacobian_witness": bnb.best,
            "jacobian_witness_point": dict(zip(BOX_VARIABLES, (float(v) for v in bnb.best_point))),
            "ratio_to_jacobian_witness": bnb.proven / bnb.best,
            "witness_point": rpoint,
            "witness_kind": "largest sector ratio |Delta(t,x,e)|_inf/|e|_inf found at a point of the region",
            "converged": bnb.converged,
        },
    )
    return L1, bnb


def _prove_simple_constants(params: ArmParameters, r_safe: float) -> tuple[ConstantProof, ConstantProof, ConstantProof]:
    """``L3`` (1-D bisection), ``L2`` and ``c0`` (exact).

    :param params: arm parameters.
    :param r_safe: safe-set radius.
    :return: ``(L3, L2, c0)``.
    """
    t0 = time.perf_counter()
    l3w, l3p, l3b = prove_L3(params, r_safe)
    L3 = ConstantProof(
        "L3", l3w, l3p, l3b, time.perf_counter() - t0, "sup over |q2| <= A_2 + r of ||M(q)^{-1}||_inf, 1-D bisection in arb; witness: grid"
    )
    l2w, l2p = _L2(params, r_safe)
    L2 = ConstantProof("L2", l2w, l2p, 0, 0.0, "||A||_inf exactly (g(t,x,0) - g(t,0,0) = A x); witness |A x|/|x| at x = (r, r, r, r)")
    c0w, c0p = _c0(params)
    c0 = ConstantProof("c0", c0w, c0p, 0, 0.0, "sup_t |[qd_d; qdd_d]|_inf = max_i max(A_i w, A_i w^2) (arb)")
    return L3, L2, c0


def _gamma1(L1: ConstantProof, Gamma: ConstantProof, jacobian_witness: float) -> ConstantProof:
    """``gamma1 = L1 * Gamma`` (proven bound rounded up).

    :param L1: the proven ``L1``.
    :param Gamma: the proven ``Gamma``.
    :param jacobian_witness: the best Jacobian norm found at a point of the proof box.
    """
    return ConstantProof(
        "gamma1",
        L1.witness * Gamma.witness,
        _float_upper(arb(L1.proven) * arb(Gamma.proven)),
        0,
        0.0,
        "L1 * Gamma: proven = L1.proven * Gamma.proven (rounded up); witness = L1.witness * Gamma (numerical)",
        {"jacobian_witness": jacobian_witness * Gamma.witness},
    )


def prove_constants(
    params: ArmParameters = ArmParameters(),
    r_safe: float = 0.5,
    tolerance: float = DEFAULT_TOLERANCE,
    max_boxes: int = 2_000_000,
    progress: bool = False,
    seed: int = 0,
    witness_samples: int = 100_000,
) -> ProofRecord:
    """Prove upper bounds of ``L1, L2, L3, Gamma, gamma1, c0`` for the arm over the region.

    :param params: arm parameters (reference frequency ``> 0``; ``Kp = kp I, Kd = kd I`` for Gamma).
    :param r_safe: safe-set radius, ``> 0``.
    :param tolerance: relative tolerance ``> 0`` of the L1 branch and bound (upper bound vs. the
        best Jacobian norm at a point); :data:`COARSE_TOLERANCE` for a quick proof.
    :param max_boxes: box budget, an integer ``>= 1`` (if exhausted the bound is still rigorous,
        only looser; ``converged`` is then ``False``).
    :param progress: show a tqdm progress bar on stderr.
    :param seed: seed of the witness searches, an integer ``>= 0``.
    :param witness_samples: random points of each witness search, an integer ``>= 1000``.
    """
    params, r_safe, tolerance, max_boxes, witness_samples = _check_prove_args(
        params, r_safe, tolerance, max_boxes, progress, seed, witness_samples
    )
    t_start = time.perf_counter()
    # Gamma (closed form) first: cheap, and it checks the gains.
    Gamma = _prove_gamma_constant(params)
    L1, bnb = _prove_L1(params, r_safe, tolerance, max_boxes, progress, int(seed), witness_samples)
    L3, L2, c0 = _prove_simple_constants(params, r_safe)
    return ProofRecord(
        L1=L1,
        L2=L2,
        L3=L3,
        gamma1=_gamma1(L1, Gamma, bnb.best),
        c0=c0,
        Gamma=Gamma,
        region=region_description(params, r_safe),
        tolerance=tolerance,
        max_boxes=max_boxes,
        converged=bnb.converged,
        seconds=time.perf_counter() - t_start,
    )
