r"""Validated-numerics proof of the certificate constants ``L1, L2, L3, gamma1, c0`` (python-flint ``arb``).

Everything uses the infinity norm. Tracking error ``x = [q - q_d; qd - qd_d]``, network-induced
error ``e = [q - qh; qd - vh]`` (plant now minus held measurement, :mod:`.estimate`). Between
transmissions ``e_dot = g(t, x, e) = [qd; qdd]`` and ``x_dot = A x + [0; Delta(t, x, e)]`` with
``A = [[0, I], [-Kp, -Kd]]`` and ``Delta = qdd(t, x, e) - (qdd_d - Kp x_q - Kd x_v)``, which
vanishes at ``e = 0`` (feedback linearisation is exact). The constants:

* ``L1 = sup |Delta(t, x, e)|_inf / |e|_inf`` over the region (sector constant; it bounds the
  perturbation of ``x_dot`` and the growth of ``e_dot`` alike, since ``g(t,x,e) - g(t,x,0) = [0; Delta]``);
* ``L2 = ||A||_inf = 10``: ``g(t, x, 0) - g(t, 0, 0) = A x``;
* ``c0 = sup_t |[qd_d; qdd_d]|_inf = max_i max(A_i w, A_i w^2)``;
* ``Gamma = int_0^inf max_i |k_i(t)|_1 dt`` with ``k_i`` the rows of ``e^{A t} [0; I]``, and
  ``gamma1 = L1 * Gamma``;
* ``L3 = sup_q ||M(q)^{-1}||_inf`` (``w`` enters ``e_dot`` as ``M(q)^{-1} w``).

Region
------
The plant state is in the safe set at time ``t`` (``|x|_inf <= r``) and the held measurement is
the plant state at an earlier time ``t_h`` that was in the safe set too:
``(qh, vh) = (q_d(t_h), qd_d(t_h)) + x_h``, ``|x_h|_inf <= r``. With ``q_d = A_i sin(w t)``,
every such position (plant or held) lies in ``[-(A_i + r), A_i + r]`` and every velocity in
``[-(A_i w + r), A_i w + r]``. The proof box is the product (6-D)::

    q2  in [-(A_2 + r), A_2 + r]            plant elbow angle (M(q)^{-1} depends on q2 only)
    qh1 in [-(A_1 + r), A_1 + r]            held (segment) positions
    qh2 in [-(A_2 + r), A_2 + r]
    vh1 in [-(A_1 w + r), A_1 w + r]        held (segment) velocities
    vh2 in [-(A_2 w + r), A_2 w + r]
    phase in [0, 2 pi]                      reference phase w t (q_d, qd_d, qdd_d at time t)

(endpoints rounded outwards). It is a product of intervals containing both the plant state
``(q, qd)`` and the held state ``(qh, vh)``, hence the whole segment between them.

Jacobian (mean-value form for L1)
---------------------------------
The plant's own ``V(q, qd), G(q)`` do not depend on the held measurement, so with ``p = (qh, vh)``
``Delta(e) = F(z - e) - F(z)``, ``F(p) = M(q)^{-1} (tau(p) - V(q, qd) - G(q))``, ``z = (q, qd)``, and
``|Delta|_inf <= sup_{s in [0,1]} ||J(z - s e)||_inf |e|_inf`` with ``J = dF/dp = M(q)^{-1} D``,
``D = d tau / d(qh1, qh2, vh1, vh2)`` (2x4). Writing ``c = cos qh2, s = sin qh2``,
``s12 = sin(qh1 + qh2)``, ``k = m2 a1 a2``,
``u = qdd_d - Kp (qh - q_d) - Kd (vh - qd_d)`` (the commanded acceleration; since
``q_d, qd_d, qdd_d`` are sinusoids of one phase ``phi``, ``u_i = R_i sin(phi + delta_i) - (Kp qh)_i - (Kd vh)_i``
with ``R_i sin(phi + delta_i) = (qdd_d + Kp q_d + Kd qd_d)_i``):

* ``D[:, qh1] = -(M(qh) Kp)[:, 0] + [-(m1 + m2) g a1 sin qh1 - m2 g a2 s12,  -m2 g a2 s12]``
* ``D[:, qh2] = -(M(qh) Kp)[:, 1] + [-k s (2 u1 + u2), -k s u1] + [-k c (2 vh1 vh2 + vh2^2), k c vh1^2] + [-m2 g a2 s12, -m2 g a2 s12]``
* ``D[:, vh1] = -(M(qh) Kd)[:, 0] + [-2 k s vh2,  2 k s vh1]``
* ``D[:, vh2] = -(M(qh) Kd)[:, 1] + [-2 k s (vh1 + vh2),  0]``

with ``M11 = (m1 + m2) a1^2 + m2 a2 (a2 + 2 a1 c)``, ``M12 = m2 a2 (a2 + a1 c)``, ``M22 = m2 a2^2``,
and ``M(q)^{-1} = [[M22, -M12], [-M12, M11]](q2) / det``, ``det = m2 a1^2 a2^2 (m1 + m2 sin^2 q2)``.
``L1 <= sup_box max_i sum_j |J_ij|``.

Branch and bound
----------------
``J`` is evaluated in ``arb`` ball arithmetic over a box (every input an interval); the upper
end of ``max_i sum_j |J_ij|`` is a rigorous bound over the box. Best-first: pop the box with the
largest bound, bisect its relatively widest coordinate, bound both halves; boxes whose bound is
already within the tolerance are set aside (their bound is kept). Stop when the largest bound is
``<= (1 + tolerance) x`` the best point value (numpy, box centres and a prior local search). The
proven value is the largest bound over all live and set-aside boxes, whose union is the box.

``Gamma``: per joint (``Kp = kp I, Kd = kd I``) the impulse response ``y`` of
``1 / (s^2 + kd s + kp)`` is ``(e^{r1 t} - e^{r2 t}) / (r1 - r2)``; ``max(|y|, |y'|)`` equals ``y'`` on
``[0, t_a]``, ``y`` on ``[t_a, t_b]`` and ``-y'`` on ``[t_b, inf)`` with the closed-form crossings
``t_a = ln((1 - r2)/(1 - r1)) / (r1 - r2)`` (``y = y'``) and ``t_b = ln((1 + r2)/(1 + r1)) / (r1 - r2)``
(``y = -y'``), and the zero ``t* = ln(r2 / r1) / (r1 - r2)`` of ``y'`` with ``t_a < t* < t_b``
(checked in ``arb``). Hence ``Gamma = y(t_a) + y(t_b) + Y(t_b) - Y(t_a)``, ``Y`` the antiderivative.

``python -m sddc_gym.certificate.validated --out sddc_gym/data/proven_constants.json`` regenerates
the shipped record; ``--coarse`` runs the quick proof.
"""

from __future__ import annotations

from .box import BOX_VARIABLES, proof_box, region_description
from .cli import main
from .gain import gamma_integral, prove_gamma, prove_L3
from .jacobian import jacobian_arb, jacobian_norm_numpy, jacobian_norm_upper, jacobian_numpy
from .prove import COARSE_TOLERANCE, DEFAULT_TOLERANCE, prove_constants
from .record import COMMAND, ConstantProof, ProofRecord, summary, write_record
from .witness import jacobian_witness, ratio_witness, sector_ratio

# isort: split
# The private helpers stay reachable as ``validated._name`` (the tests use ``_L2`` and ``_c0``).
from .bnb import _BnBResult, _branch_and_bound  # noqa: F401
from .box import _arb_constants, _ArbConstants, _check_params, _float_lower, _float_upper, _interval  # noqa: F401
from .gain import _L2, _c0, _gain_scalars, _gamma_quad, _minv_rownorm_arb  # noqa: F401
from .jacobian import _bound_and_split, _Dual, _dual_box  # noqa: F401
from .witness import _local_search, _region_points, _small_error_witness  # noqa: F401

__all__ = [
    "BOX_VARIABLES",
    "COARSE_TOLERANCE",
    "COMMAND",
    "DEFAULT_TOLERANCE",
    "ConstantProof",
    "ProofRecord",
    "gamma_integral",
    "jacobian_arb",
    "jacobian_norm_numpy",
    "jacobian_norm_upper",
    "jacobian_numpy",
    "jacobian_witness",
    "main",
    "prove_constants",
    "prove_gamma",
    "prove_L3",
    "proof_box",
    "ratio_witness",
    "region_description",
    "sector_ratio",
    "summary",
    "write_record",
]
