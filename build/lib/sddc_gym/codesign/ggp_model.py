"""The GGP relaxed/restricted node problems (cvxpy, DPP) and their bound tightening (:mod:`.ggp`)."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ..model import CodesignInstance
from .exact import row_kind

if TYPE_CHECKING:
    import cvxpy as cp

# cvxpy is imported where a model is built or solved, not here: its import takes seconds on a cold, loaded
# machine, and ``solve(method="ggp", time_limit=t)`` imports this module after starting its clock, so an
# import here would overrun ``t``; inside ``ggp_branch_and_bound`` the deadline covers it.


def secant_coefficients(zl: np.ndarray, zh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope and intercept of the chord of ``exp`` over ``[zl, zh]`` (tangent at ``zl`` if degenerate).

    :param zl: lower ends, any shape.
    :param zh: upper ends, same shape, ``>= zl``.
    :return: ``(A, B)``; where ``zh > zl``, ``A z + B >= exp(z)`` on ``[zl, zh]`` with equality at both ends.
    """
    w = zh - zl
    el = np.exp(zl)
    small = w < 1e-12
    A = np.where(small, el, el * np.expm1(np.where(small, 1.0, w)) / np.where(small, 1.0, w))
    B = el - A * zl
    return A, B


def certificate_row_constraints(
    inst: CodesignInstance,
    log_pi: Callable[[int, int], cp.Expression],
    zu: cp.Variable,
    slack: np.ndarray,
    rho_on: cp.Parameter,
) -> list[cp.Constraint]:
    """The certificate rows of either norm mode as posynomial constraints in ``Z`` (exact in log space).

    aggregated / aggregated_factor, row ``s'``: ``sum_{s,a,l} P[a][s][s'] theta[s][l] pi[s][a] u[s][l] <= threshold``;
    next_state, row ``s``: ``sum_{a,s',l} P[a][s][s'] theta[s'][l] pi[s][a] u[s'][l] <= threshold``;
    paper, row ``(s', l')``: ``sum_{s,a} P[a][s][s'] (sum_l theta[s][l]) pi[s][a] u[s'][l'] <= threshold``.
    Each row is loosened by ``rho_on * sum_k c_k slack[s_k]`` (the eps-floor correction).

    :param inst: instance.
    :param log_pi: ``(s, a) -> log pi[s][a]`` in the formulation's variables.
    :param zu: ``log u``, shape ``(N, L)``.
    :param slack: loosening per unit coefficient, per source state ``s``.
    :param rho_on: 1 for the relaxed (loosened) problem, 0 for the restricted one.
    """
    import cvxpy as cp

    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    P, th = inst.P, inst.theta
    kind = row_kind(inst)
    if kind == "source":
        rows = [[(P[a, s, sp] * th[s, l], s, a, (s, l)) for s in range(n) for a in range(m) for l in range(lv)] for sp in range(n)]
    elif kind == "next":
        rows = [[(P[a, s, sp] * th[sp, l], s, a, (sp, l)) for a in range(m) for sp in range(n) for l in range(lv)] for s in range(n)]
    else:
        tot = th.sum(axis=1)
        rows = [[(P[a, s, sp] * tot[s], s, a, (sp, lp)) for s in range(n) for a in range(m)] for sp in range(n) for lp in range(lv)]
    cons = []
    for row in rows:
        row = [t for t in row if t[0] > 0]
        if row:
            lhs = cp.sum(cp.hstack([k * cp.exp(log_pi(s, a) + zu[iu]) for k, s, a, iu in row]))
            cons.append(lhs <= inst.threshold + rho_on * float(sum(k * slack[s] for k, s, _, _ in row)))
    return cons


def _cost_posynomial(inst: CodesignInstance, z_delta: Any, z_power: Any, z_d: Any) -> Any:
    """The cost ``J`` in log variables: ``sum c[s][a] exp(z_delta) + lambda sum c_p[l] exp(z_power + z_d)`` (zero terms dropped).

    :param inst: the instance.
    :param z_delta: ``log delta[s][a]`` (or the policy formulation's ``log pi + log d``), shape ``(N, M)``.
    :param z_power: ``log u[s][l]``, shape ``(N, L)``.
    :param z_d: ``log d[s]``, shape ``(N,)``.
    """
    import cvxpy as cp

    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    terms = [inst.mdp.cost[s, a] * cp.exp(z_delta[s, a]) for s in range(n) for a in range(m) if inst.mdp.cost[s, a] > 0]
    terms += [
        inst.weight * inst.channel.power_cost[l] * cp.exp(z_power[s, l] + z_d[s])
        for s in range(n)
        for l in range(lv)
        if inst.weight * inst.channel.power_cost[l] > 0
    ]
    return cp.sum(cp.hstack(terms)) if terms else cp.Constant(0.0)


class GGPModel:
    """The parametrised relaxed/restricted convex problem (built once, DPP)."""

    def __init__(self, inst: CodesignInstance, eps: float, d_lo: np.ndarray, d_hi: np.ndarray) -> None:
        """:param inst: instance. :param eps: floor. :param d_lo: lower bounds of ``d``. :param d_hi: upper bounds of ``d``."""
        import cvxpy as cp

        n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
        P, _th, al, D0 = inst.P, inst.theta, inst.alpha, inst.mdp.initial
        self.n, self.m, self.lv = n, m, lv
        zd = cp.Variable((n, m), name="z_delta")
        zu = cp.Variable((n, lv), name="z_u")
        zdd = cp.Variable(n, name="z_d")
        self.zd, self.zu, self.zdd = zd, zu, zdd
        self.lo_d = cp.Parameter((n, m))
        self.hi_d = cp.Parameter((n, m))
        self.lo_u = cp.Parameter((n, lv))
        self.hi_u = cp.Parameter((n, lv))
        self.A_d = cp.Parameter((n, m))
        self.B_d = cp.Parameter((n, m))
        self.A_u = cp.Parameter((n, lv))
        self.B_u = cp.Parameter((n, lv))
        self.rho_on = cp.Parameter(nonneg=True)  # 1: loosened (relaxed problem), 0: exact (restricted problem)
        dl = np.maximum(d_lo, eps)
        self.d_lo = dl
        # loosening amounts (see module docstring); all scale with eps
        inv = 1.0 / dl
        term = eps * (inv + 1.0) + eps**2 * inv  # bound on (delta' u' - delta u) / d, per source s
        cons = [zd >= self.lo_d, zd <= self.hi_d, zu >= self.lo_u, zu <= self.hi_u, zdd >= np.log(dl), zdd <= np.log(np.maximum(d_hi, dl))]
        # certificate rows, with pi[s][a] = delta[s][a] / d[s]
        cons += certificate_row_constraints(inst, lambda s, a: zd[s, a] - zdd[s], zu, term, self.rho_on)
        sec_d = cp.multiply(self.A_d, zd) + self.B_d  # >= exp(zd) (secant) or <= (tangent)
        sec_u = cp.multiply(self.A_u, zu) + self.B_u
        for s in range(n):
            cons.append(cp.sum(cp.exp(zd[s, :] - zdd[s])) <= 1.0 + self.rho_on * (m * eps * inv[s]))  # D1
            cons.append(cp.exp(zdd[s]) <= cp.sum(sec_d[s, :]))  # D2 (negative part linearised)
            cons.append(cp.sum(cp.exp(zu[s, :])) <= 1.0 + self.rho_on * (lv * eps))  # U1
            cons.append(cp.sum(sec_u[s, :]) >= 1.0)  # U2
        for sp in range(n):
            ks = [(s, a, al * P[a, s, sp]) for s in range(n) for a in range(m) if P[a, s, sp] > 0]
            f1 = [k * cp.exp(zd[s, a] - zdd[sp]) for s, a, k in ks]
            if D0[sp] > 0:
                f1.append((1 - al) * D0[sp] * cp.exp(-zdd[sp]))
            rho_f = al * eps * sum(P[a, s, sp] for s in range(n) for a in range(m)) * inv[sp]
            if f1:
                cons.append(cp.sum(cp.hstack(f1)) <= 1.0 + self.rho_on * rho_f)  # F1
            rhs = (1 - al) * D0[sp] + (cp.sum(cp.hstack([k * sec_d[s, a] for s, a, k in ks])) if ks else 0.0)
            cons.append(cp.exp(zdd[sp]) <= rhs)  # F2
        self.problem = cp.Problem(cp.Minimize(_cost_posynomial(inst, zd, zu, zdd)), cons)
        assert self.problem.is_dcp(dpp=True)  # type: ignore[call-arg]  # documented keyword; cvxpy's annotation omits it
        self.rho_cost = eps * (float(inst.mdp.cost.sum()) + inst.weight * float(inst.channel.power_cost.sum()))

    def solve(self, lo_d, hi_d, lo_u, hi_u, restricted: bool = False) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """Solve the relaxed (secant, loosened) or restricted (tangent, exact) problem on a box.

        :return: ``(value, delta, u)``; value ``inf`` if infeasible.
        """
        import cvxpy as cp

        A_d, B_d = secant_coefficients(lo_d, hi_d)
        A_u, B_u = secant_coefficients(lo_u, hi_u)
        if restricted:  # parallel tangent: same slope, intercept A (1 - log A)
            B_d, B_u = A_d * (1.0 - np.log(A_d)), A_u * (1.0 - np.log(A_u))
        for p, v in (
            (self.lo_d, lo_d),
            (self.hi_d, hi_d),
            (self.lo_u, lo_u),
            (self.hi_u, hi_u),
            (self.A_d, A_d),
            (self.B_d, B_d),
            (self.A_u, A_u),
            (self.B_u, B_u),
        ):
            p.value = v
        self.rho_on.value = 0.0 if restricted else 1.0
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "inaccurate" statuses are handled below
                self.problem.solve(solver=cp.CLARABEL, warm_start=True)
        except cp.error.SolverError:
            return (np.inf, None, None) if restricted else (-np.inf, None, None)
        st = self.problem.status
        if st in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return np.inf, None, None
        if st not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.zd.value is None or self.zu.value is None:
            # unknown outcome: a relaxed node keeps its parent's bound (valid), a restricted one is ignored
            return (np.inf, None, None) if restricted else (-np.inf, None, None)
        return float(self.problem.value), np.exp(self.zd.value), np.exp(self.zu.value)


def propagate_box(inst: CodesignInstance, d_lo: np.ndarray, d_hi: np.ndarray, eps: float, box):
    """Valid X-space bound tightening of a node box (FBBT on the linear equalities); ``None`` if empty.

    Bounds never go below ``eps`` (the floor stands for 0), so a feasible point's clamp
    ``max(X, eps)`` stays inside the tightened box.
    """
    lo_d, hi_d, lo_u, hi_u = (np.exp(b) for b in box)
    lo_d = np.where(box[0] <= np.log(eps) + 1e-12, 0.0, lo_d)
    lo_u = np.where(box[2] <= np.log(eps) + 1e-12, 0.0, lo_u)
    P, al, D0 = inst.P, inst.alpha, inst.mdp.initial
    dl, dh = d_lo.copy(), d_hi.copy()
    for _ in range(5):
        # u rows sum to one
        su_l, su_h = lo_u.sum(1, keepdims=True), hi_u.sum(1, keepdims=True)
        hi_u = np.minimum(hi_u, 1.0 - (su_l - lo_u))
        lo_u = np.maximum(lo_u, 1.0 - (su_h - hi_u))
        # d = sum_a delta and the flow d[s'] = (1-alpha) D0 + alpha sum P delta
        dl = np.maximum(dl, lo_d.sum(1))
        dh = np.minimum(dh, hi_d.sum(1))
        dl = np.maximum(dl, (1 - al) * D0 + al * np.einsum("ast,sa->t", P, lo_d))
        dh = np.minimum(dh, (1 - al) * D0 + al * np.einsum("ast,sa->t", P, hi_d))
        sd_l, sd_h = lo_d.sum(1, keepdims=True), hi_d.sum(1, keepdims=True)
        hi_d = np.minimum(hi_d, dh[:, None] - (sd_l - lo_d))
        lo_d = np.maximum(lo_d, dl[:, None] - (sd_h - hi_d))
        if np.any(lo_u > hi_u + 1e-12) or np.any(lo_d > hi_d + 1e-12) or np.any(dl > dh + 1e-12):
            return None

    def f(x):
        return np.log(np.maximum(x, eps))

    return (f(lo_d), np.maximum(f(hi_d), f(lo_d)), f(lo_u), np.maximum(f(hi_u), f(lo_u)))


class GGPPolicyModel:
    """GGP in ``X = (pi[s][a], u[s][l], d[s])`` (default formulation, ``formulation="policy"``).

    * objective ``sum_{s,a} c pi d + lambda sum_{s,l} c_p u d``  (posynomial, exact in ``Z``),
    * certificate rows: aggregated ``sum P theta pi u <= xi``; paper ``sum P Theta pi u' <= xi``
      (posynomials, exact in ``Z``; ``d`` does not appear),
    * flow ``d[s'] = (1-alpha) D0 + alpha sum P pi d`` split into (F1) ``(...)/d <= 1`` (convex) and
      (F2) ``d - (1-alpha) D0 - alpha sum P pi d <= 0`` whose negative part has the *monomial* terms
      ``pi[s][a] d[s]`` (secant over ``[Y^L, Y^H]`` as in the paper, eq. (Y)),
    * simplices ``sum_a pi = 1``, ``sum_l u = 1`` split into (S1) ``sum <= 1`` and (S2) ``1 - sum <= 0``.

    Relaxed problem: S2/F2 negative parts by their secants (a lower bound). Restricted problem:
    S2 by the parallel tangent, S1 and F2 dropped (parameter ``off``): its solution, with ``pi``
    and ``u`` renormalised, is truly feasible (see the module docstring).
    """

    def __init__(self, inst: CodesignInstance, eps: float, d_lo: np.ndarray, d_hi: np.ndarray) -> None:
        """:param inst: instance. :param eps: floor. :param d_lo: lower bounds of ``d``. :param d_hi: upper bounds of ``d``."""
        import cvxpy as cp

        n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
        P, _th, al, D0 = inst.P, inst.theta, inst.alpha, inst.mdp.initial
        self.n, self.m, self.lv = n, m, lv
        zp = cp.Variable((n, m), name="z_pi")
        zu = cp.Variable((n, lv), name="z_u")
        zdd = cp.Variable(n, name="z_d")
        self.zp, self.zu, self.zdd = zp, zu, zdd
        self.par = {
            k: cp.Parameter(shape)
            for k, shape in (
                ("lo_p", (n, m)),
                ("hi_p", (n, m)),
                ("lo_u", (n, lv)),
                ("hi_u", (n, lv)),
                ("lo_dd", n),
                ("hi_dd", n),
                ("A_p", (n, m)),
                ("B_p", (n, m)),
                ("A_u", (n, lv)),
                ("B_u", (n, lv)),
                ("A_f", (n, m)),
                ("B_f", (n, m)),
            )
        }
        p = self.par
        self.rho_on = cp.Parameter(nonneg=True)  # 1: loosened (relaxed problem), 0: exact (restricted problem)
        self.off = cp.Parameter(nonneg=True)  # 1: S1, F2 made redundant (restricted problem)
        dl = np.maximum(d_lo, eps)
        dh = np.maximum(d_hi, dl)
        cons = [zp >= p["lo_p"], zp <= p["hi_p"], zu >= p["lo_u"], zu <= p["hi_u"], zdd >= p["lo_dd"], zdd <= p["hi_dd"]]
        t2 = 2.0 * eps + eps**2  # bound on pi' u' - pi u under the clamp (pi, u <= 1)
        cons += certificate_row_constraints(inst, lambda s, a: zp[s, a], zu, np.full(n, t2), self.rho_on)
        sec_p = cp.multiply(p["A_p"], zp) + p["B_p"]  # >= exp(zp) (secant) or <= (tangent)
        sec_u = cp.multiply(p["A_u"], zu) + p["B_u"]
        zpd = zp + cp.reshape(zdd, (n, 1), order="F") @ np.ones((1, m))  # log of the monomial pi[s][a] d[s]
        sec_f = cp.multiply(p["A_f"], zpd) + p["B_f"]
        for s in range(n):
            cons.append(cp.sum(cp.exp(zp[s, :])) <= 1.0 + self.rho_on * (m * eps) + self.off * m)  # S1 (pi)
            cons.append(cp.sum(sec_p[s, :]) >= 1.0)  # S2 (pi)
            cons.append(cp.sum(cp.exp(zu[s, :])) <= 1.0 + self.rho_on * (lv * eps) + self.off * lv)  # S1 (u)
            cons.append(cp.sum(sec_u[s, :]) >= 1.0)  # S2 (u)
        for sp in range(n):
            ks = [(s, a, al * P[a, s, sp]) for s in range(n) for a in range(m) if P[a, s, sp] > 0]
            f1 = [k * cp.exp(zpd[s, a] - zdd[sp]) for s, a, k in ks]
            if D0[sp] > 0:
                f1.append((1 - al) * D0[sp] * cp.exp(-zdd[sp]))
            rho_f = al * eps * sum(k / al * dh[s] for s, a, k in ks) / dl[sp]
            if f1:
                cons.append(cp.sum(cp.hstack(f1)) <= 1.0 + self.rho_on * rho_f)  # F1
            rhs = (1 - al) * D0[sp] + (cp.sum(cp.hstack([k * sec_f[s, a] for s, a, k in ks])) if ks else 0.0)
            cons.append(cp.exp(zdd[sp]) <= rhs + self.off * 1.0)  # F2 (d <= 1 anyway)
        self.problem = cp.Problem(cp.Minimize(_cost_posynomial(inst, zpd, zu, zdd)), cons)
        assert self.problem.is_dcp(dpp=True)  # type: ignore[call-arg]  # documented keyword; cvxpy's annotation omits it
        per_state = inst.mdp.cost.sum(axis=1) + inst.weight * float(inst.channel.power_cost.sum())
        self.rho_cost = eps * float(per_state.max())  # sum_s d[s] = 1

    def solve(self, box, restricted: bool = False):
        """Solve the relaxed (secant, loosened) or restricted (tangent) problem on a log-space box.

        :param box: ``(lo_p, hi_p, lo_u, hi_u, lo_dd, hi_dd)``.
        :return: ``(value, pi, u)``; value ``inf`` if infeasible, ``-inf`` (relaxed) if unknown.
        """
        import cvxpy as cp

        lo_p, hi_p, lo_u, hi_u, lo_dd, hi_dd = box
        A_p, B_p = secant_coefficients(lo_p, hi_p)
        A_u, B_u = secant_coefficients(lo_u, hi_u)
        A_f, B_f = secant_coefficients(lo_p + lo_dd[:, None], hi_p + hi_dd[:, None])
        if restricted:  # parallel tangent: same slope, intercept A (1 - log A)
            B_p, B_u = A_p * (1.0 - np.log(A_p)), A_u * (1.0 - np.log(A_u))
        vals = dict(
            lo_p=lo_p, hi_p=hi_p, lo_u=lo_u, hi_u=hi_u, lo_dd=lo_dd, hi_dd=hi_dd, A_p=A_p, B_p=B_p, A_u=A_u, B_u=B_u, A_f=A_f, B_f=B_f
        )
        for k, v in vals.items():
            self.par[k].value = v
        self.rho_on.value = 0.0 if restricted else 1.0
        self.off.value = 1.0 if restricted else 0.0
        fail = (np.inf, None, None) if restricted else (-np.inf, None, None)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                # cvxpy's documented three-step solve (Problem.get_problem_data): with DPP only the parameter
                # values are re-applied to the compiled cone program; the raw Clarabel result is kept for its
                # status and its dual objective, the variables come back through unpack_results
                # (solver_opts={}: Clarabel's inverse step reads the options; None would fail in cvxpy 1.9)
                data, chain, inv = self.problem.get_problem_data(cp.CLARABEL, solver_opts={})
                raw = chain.solve_via_data(self.problem, data, solver_opts={})
        except cp.error.SolverError:  # pragma: no cover - solver failure: unknown outcome
            return fail
        st = str(raw.status)
        if st == "PrimalInfeasible" or (st == "AlmostPrimalInfeasible" and restricted):
            return np.inf, None, None  # an inaccurate infeasibility verdict never prunes a relaxed node
        if st not in ("Solved", "AlmostSolved"):
            return fail
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "inaccurate" is handled below
            self.problem.unpack_results(raw, chain, inv)
        if self.zp.value is None or self.zu.value is None or self.problem.value is None:  # pragma: no cover
            return fail
        pi, u = np.exp(self.zp.value), np.exp(self.zu.value)
        if st == "AlmostSolved" and not restricted:
            return -np.inf, pi, u  # inaccurate: the node keeps its parent's bound
        # relaxed: the smaller of the primal and dual objectives (they agree to ~1e-8); the problem's value
        # is Clarabel's primal objective plus cvxpy's constant offset, which the dual objective shares
        value = float(self.problem.value)
        val = value if restricted else min(value, value - float(raw.obj_val) + float(raw.obj_val_dual))
        return val, pi, u


def propagate_policy_box(inst: CodesignInstance, eps: float, box):
    """Valid X-space bound tightening (FBBT) of a policy-formulation box; ``None`` if empty.

    Uses ``sum_a pi = 1``, ``sum_l u = 1``, the flow fixed point ``d = (1-alpha) D0 + alpha P_pi^T d``
    over the ``pi`` box (interval iteration), ``sum_s d = 1`` and the certificate rows (an upper
    bound on each ``pi``, ``u`` from the others' lower bounds). Lower bounds at the floor stand for 0
    and bounds never go below ``eps``, so a feasible point's clamp ``max(X, eps)`` stays in the box.
    """
    lo_p, hi_p, lo_u, hi_u, lo_dd, hi_dd = box
    fl = np.log(eps) + 1e-12
    lp = np.where(lo_p <= fl, 0.0, np.exp(lo_p))
    lu = np.where(lo_u <= fl, 0.0, np.exp(lo_u))
    hp, hu, dl, dh = np.exp(hi_p), np.exp(hi_u), np.exp(lo_dd), np.exp(hi_dd)
    P, al, D0, th, xi = inst.P, inst.alpha, inst.mdp.initial, inst.theta, inst.threshold
    b = (1 - al) * D0
    kind = row_kind(inst)
    agg = kind != "pair"
    tot = th.sum(axis=1)
    for _ in range(4):
        for lo, hi in ((lp, hp), (lu, hu)):
            sl, sh = lo.sum(1, keepdims=True), hi.sum(1, keepdims=True)
            hi[:] = np.minimum(hi, 1.0 - (sl - lo))
            lo[:] = np.maximum(lo, 1.0 - (sh - hi))
        dl = np.maximum(dl, b + al * np.einsum("ast,sa,s->t", P, lp, dl))
        dh = np.minimum(dh, b + al * np.einsum("ast,sa,s->t", P, hp, dh))
        sdl, sdh = dl.sum(), dh.sum()
        dh = np.minimum(dh, 1.0 - (sdl - dl))
        dl = np.maximum(dl, 1.0 - (sdh - dh))
        # certificate rows: every term is <= xi minus the others' least values
        if agg:
            # least theta_eff[s]: the u lower bounds, the remaining mass on the least outage
            tl = np.einsum("sl,sl->s", th, lu) + np.clip(1.0 - lu.sum(1), 0.0, None) * th.min(axis=1)
            if kind == "source":
                W = np.einsum("ast,s->tsa", P, tl)  # [row s'][s][a] least coefficient of pi[s][a]
            else:  # next_state: row s holds pi[s][a] with coefficient (P[a] theta_eff)[s]
                W = np.zeros((P.shape[1], P.shape[1], P.shape[0]))
                W[np.arange(P.shape[1]), np.arange(P.shape[1]), :] = (P @ tl).T
            row_lo = np.einsum("tsa,sa->t", W, lp)
            with np.errstate(divide="ignore", invalid="ignore"):
                cap = (xi - (row_lo[:, None, None] - W * lp[None])) / W
            cap = np.where(W > 0, cap, np.inf).min(axis=0)
            hp = np.minimum(hp, np.maximum(cap, 0.0))
        else:
            R = np.einsum("ast,s->tsa", P, tot)
            r_lo = np.einsum("tsa,sa->t", R, lp)  # least r[s']
            with np.errstate(divide="ignore"):
                hu = np.minimum(hu, np.where(r_lo[:, None] > 0, xi / np.maximum(r_lo, 1e-300)[:, None], np.inf))
            ul = np.maximum(lu.max(axis=1), 1.0 / lu.shape[1])  # max_l' u[s'][l'] >= 1/L on the simplex
            with np.errstate(divide="ignore", invalid="ignore"):
                cap = (xi / ul[:, None, None] - (r_lo[:, None, None] - R * lp[None])) / R
            cap = np.where((R > 0) & np.isfinite(cap), cap, np.inf).min(axis=0)
            hp = np.minimum(hp, np.maximum(cap, 0.0))
        if np.any(lp > hp + 1e-12) or np.any(lu > hu + 1e-12) or np.any(dl > dh + 1e-12):
            return None

    def f(x):
        return np.log(np.maximum(x, eps))

    return (f(lp), np.maximum(f(hp), f(lp)), f(lu), np.maximum(f(hu), f(lu)), f(dl), np.maximum(f(dh), f(dl)))
