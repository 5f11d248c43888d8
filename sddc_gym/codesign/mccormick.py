"""Fast exact method: spatial branch-and-bound on McCormick LP relaxations.

Formulation (occupation-measure space; see docs/oracle.md for the derivation).
All flow and cost terms are linear in ``delta[s][a] = d[s] pi[s][a]`` and
``y[s][l] = d[s] u[s][l]``; the policy variables ``pi`` and the per-state outage
(``t`` or ``u``) are kept next to them, and only these products are bilinear:

``aggregated`` (branch on ``pi`` and ``t[s] = theta_eff[s]``)::

    delta[s][a] = d[s] pi[s][a]       (links occupation to policy)
    z[s]        = d[s] t[s]           (z[s] = sum_l theta[s][l] y[s][l]: the power mix that realises t)
    w[s][a]     = pi[s][a] t[s]       (certificate row s': sum_{s,a} P[a][s][s'] w[s][a] <= xi, linear in w)

``next_state`` (branch on ``pi`` and ``t``; row ``s`` couples ``pi[s]`` with the successors' ``t[s']``)::

    delta[s][a] = d[s] pi[s][a],   z[s] = d[s] t[s]     (as above)
    q[s][a]     = sum_s' P[a][s][s'] t[s']              (linear in t; its box follows the t box)
    w[s][a]     = pi[s][a] q[s][a]  (certificate row s: sum_a w[s][a] <= threshold)

``aggregated_factor`` is ``aggregated`` with another right-hand side. Every row uses the
instance's ``threshold`` (``xi_F(T)`` tightened by the bound level) as its right-hand side.

``paper`` (branch on ``pi`` and ``u``; ``r[s'] = sum_{s,a} P[a][s][s'] pi[s][a] sum_l theta[s][l]`` is linear in ``pi``)::

    delta[s][a] = d[s] pi[s][a],   y[s][l] = d[s] u[s][l],   m[s'][l'] = u[s'][l'] r[s'] <= xi

Every bilinear term has a branching variable as one factor, so the McCormick
envelopes become exact as the branching boxes shrink. Valid RLT equalities
(``sum_a w[s][a] = t[s]``, ``sum_l m[s'][l] = r[s']``) tighten the relaxation.

Node lower bounds are *safe*: they are recomputed from the LP duals by weak
duality over the (finite) variable box, so they are valid whatever the LP
solver's tolerances (Neumaier-Shcherbina style).
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass

import numpy as np

from ._highs import new_highs, solve_dense
from .exact import Candidate, candidate_from_pi, flow_matrix, row_kind
from .problem import CodesignInstance


@dataclass
class _Relaxation:
    """Static LP data plus the bilinear triples ``x[kp] = x[kx] * x[ky]``."""

    c: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    A_ub: np.ndarray
    b_ub: np.ndarray
    lo: np.ndarray  # root bounds of every variable
    hi: np.ndarray
    kp: np.ndarray
    kx: np.ndarray
    ky: np.ndarray
    branch: np.ndarray  # indices of branching variables
    simplex_groups: list[np.ndarray]  # index groups that sum to 1 (bound propagation)
    r_index: np.ndarray | None  # paper mode: r variables and their linear map from pi
    r_coef: np.ndarray | None  # [s'][s][a]
    q_index: np.ndarray | None  # next_state: q[s][a] = sum_s' P[a][s][s'] t[s'] (flattened s * M + a)
    q_map: np.ndarray | None  # (N*M, N): q = q_map @ t
    pi_index: np.ndarray
    d_index: np.ndarray
    P: np.ndarray
    base_flow: np.ndarray
    alpha: float
    xi: float  # the constraint's right-hand side (the instance's threshold)
    t_index: np.ndarray
    u_index: np.ndarray
    n_levels: int
    n_states: int
    n_actions: int
    c_scale: float = 1.0  # the LP minimises c / c_scale; node bounds are scaled back


def _d_bounds(inst: CodesignInstance, deadline: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Range of each ``d[s]`` over the flow polytope (2N small LPs), valid even when cut short.

    Every ``d[s]`` lies in ``[(1-alpha) D0[s], 1]`` (the flow equation with ``P >= 0``, and ``sum d = 1``);
    the LPs only tighten that box, so when ``deadline`` (a ``time.perf_counter()`` value) passes, the
    remaining states keep the trivial bounds.

    :param inst: the instance.
    :param deadline: stop tightening at this time (``None``: never).
    """
    n, m = inst.n_states, inst.n_actions
    A, b = flow_matrix(inst)
    lo, hi = b.copy(), np.ones(n)
    h = new_highs()
    h.setOptionValue("primal_feasibility_tolerance", 1e-10)
    h.setOptionValue("dual_feasibility_tolerance", 1e-10)
    col_lo, col_hi = np.zeros(n * m), np.ones(n * m)
    for s in range(n):
        for sign in (1.0, -1.0):
            if deadline is not None and time.perf_counter() > deadline:
                return np.clip(lo - 1e-9, 0.0, 1.0), np.clip(hi + 1e-9, 0.0, 1.0)
            c = np.zeros(n * m)
            c[s * m : (s + 1) * m] = sign
            res = solve_dense(h, c, A, b, b, col_lo, col_hi)
            if res.status != "optimal":  # pragma: no cover - keep the trivial bound
                continue
            # the safe (dual-recomputed) bound never cuts off a feasible point
            if sign > 0:
                lo[s] = max(lo[s], res.safe_bound)
            else:
                hi[s] = min(hi[s], -res.safe_bound)
    # widen by a hair so rounding in the LP never cuts off a feasible point
    return np.clip(lo - 1e-9, 0.0, 1.0), np.clip(hi + 1e-9, 0.0, 1.0)


def build_relaxation(inst: CodesignInstance, d_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> _Relaxation:
    """Assemble the static part of the McCormick LP for ``inst``.

    :param inst: the instance.
    :param d_bounds: valid bounds on ``d`` (default: :func:`_d_bounds`).
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    P, theta = inst.P, inst.theta
    kind = row_kind(inst)
    agg = kind != "paper"
    thr = inst.threshold
    full = kind == "next" and n * m * n <= FULL_PRODUCTS_MAX
    n_prod = n * m * n if full else (n * m if agg else n * lv)
    sizes = {
        "pi": n * m,
        "t": n if agg else n * lv,
        "d": n,
        "delta": n * m,
        "y": n * lv,
        "aux": n,
        "prod": n_prod,
        "q": n * m if kind == "next" and not full else 0,
    }
    # aggregated/next_state: t=t, aux=z, prod=w ; paper: t=u, aux=r, prod=m ; next_state only: q
    offs, pos = {}, 0
    for key in ("pi", "t", "d", "delta", "y", "aux", "prod", "q"):
        offs[key] = np.arange(pos, pos + sizes[key])
        pos += sizes[key]
    nv = pos
    I_pi, I_t, I_d, I_del, I_y, I_aux, I_prod, I_q = (offs[k] for k in ("pi", "t", "d", "delta", "y", "aux", "prod", "q"))

    c = np.zeros(nv)
    c[I_del] = inst.mdp.cost.reshape(-1)
    c[I_y] = inst.weight * np.tile(inst.channel.power_cost, n)

    eq_rows, eq_rhs = [], []

    def add_eq(coefs: dict, rhs: float):
        row = np.zeros(nv)
        for idx, val in coefs.items():
            row[idx] += val
        eq_rows.append(row)
        eq_rhs.append(rhs)

    A_flow, b_flow = flow_matrix(inst)
    for s in range(n):
        add_eq({I_pi[s * m + a]: 1.0 for a in range(m)}, 1.0)  # sum_a pi = 1
        row = {I_del[s * m + a]: 1.0 for a in range(m)}
        row[I_d[s]] = -1.0
        add_eq(row, 0.0)  # sum_a delta = d
        row = {I_y[s * lv + l]: 1.0 for l in range(lv)}
        row[I_d[s]] = -1.0
        add_eq(row, 0.0)  # sum_l y = d
    for sp in range(n):
        dense = np.zeros(nv)
        dense[I_del] = A_flow[sp]
        eq_rows.append(dense)
        eq_rhs.append(b_flow[sp])
    ub_rows: list[np.ndarray] = []
    ub_rhs: list[float] = []
    lo, hi = np.zeros(nv), np.ones(nv)
    d_lo, d_hi = _d_bounds(inst) if d_bounds is None else d_bounds
    lo[I_d], hi[I_d] = d_lo, d_hi
    groups = [I_pi[s * m : (s + 1) * m] for s in range(n)]
    r_coef = None
    q_map = None
    if agg:
        lo[I_t], hi[I_t] = theta.min(axis=1), theta.max(axis=1)
        for s in range(n):
            row = {I_y[s * lv + l]: theta[s, l] for l in range(lv)}
            row[I_aux[s]] = -1.0
            add_eq(row, 0.0)  # z = sum_l theta y
        if kind == "source":
            for s in range(n):
                row = {I_prod[s * m + a]: 1.0 for a in range(m)}
                row[I_t[s]] = -1.0
                add_eq(row, 0.0)  # RLT: sum_a w = t
            coef = np.transpose(P, (2, 1, 0)).reshape(n, n * m)  # [s'][(s, a)]
            ky_prod = np.repeat(I_t, m)
        elif full:
            # w[s][a][s'] = pi[s][a] t[s'] with the RLT equalities sum_a w[s][a][s'] = t[s'] (sum_a pi[s] = 1)
            blk = np.zeros((n * n, nv))
            wi = I_prod.reshape(n, m, n)
            for s in range(n):
                for sp in range(n):
                    blk[s * n + sp, wi[s, :, sp]] = 1.0
                    blk[s * n + sp, I_t[sp]] = -1.0
            eq_rows.extend(blk)
            eq_rhs.extend(np.zeros(n * n))
            coef = np.zeros((n, n * m * n))  # row s: sum_{a,s'} P[a][s][s'] w[s][a][s']
            for s in range(n):
                coef[s, wi[s].reshape(-1) - I_prod[0]] = np.transpose(P[:, s, :], (0, 1)).reshape(-1)
            ky_prod = np.tile(I_t, n * m)
        else:
            q_map = np.transpose(P, (1, 0, 2)).reshape(n * m, n)  # q[(s, a)] = sum_s' P[a][s][s'] t[s']
            blk = np.zeros((n * m, nv))
            blk[:, I_q] = np.eye(n * m)
            blk[:, I_t] = -q_map
            eq_rows.extend(blk)
            eq_rhs.extend(np.zeros(n * m))
            lo[I_q], hi[I_q] = q_map @ lo[I_t], q_map @ hi[I_t]
            coef = np.kron(np.eye(n), np.ones((1, m)))  # row s: sum_a w[s][a]
            ky_prod = I_q
        blk = np.zeros((n, nv))
        blk[:, I_prod] = coef
        ub_rows.extend(blk)
        ub_rhs.extend(np.full(n, thr))
        kp = np.concatenate([I_del, I_aux, I_prod])
        kx = np.concatenate([np.repeat(I_d, m), I_d, np.repeat(I_pi, n) if full else I_pi])
        ky = np.concatenate([I_pi, I_t, ky_prod])
        branch = np.concatenate([I_pi, I_t, I_d])
    else:
        groups += [I_t[s * lv : (s + 1) * lv] for s in range(n)]
        r_coef = np.transpose(P, (2, 1, 0)) * theta.sum(axis=1)[None, :, None]  # [s'][s][a]
        for sp in range(n):
            dense = np.zeros(nv)
            dense[I_pi] = -r_coef[sp].reshape(-1)
            dense[I_aux[sp]] = 1.0
            eq_rows.append(dense)  # r = sum coef pi
            eq_rhs.append(0.0)
            row = {I_prod[sp * lv + l]: 1.0 for l in range(lv)}
            row[I_aux[sp]] = -1.0
            add_eq(row, 0.0)  # RLT: sum_l m = r
            add_eq({I_t[sp * lv + l]: 1.0 for l in range(lv)}, 1.0)  # sum_l u = 1
        hi[I_aux] = r_coef.reshape(n, -1).sum(axis=1)
        ub_rows.append(np.zeros(nv))  # placeholder keeps shapes uniform; m <= xi goes into the bounds
        ub_rhs.append(0.0)
        kp = np.concatenate([I_del, I_y, I_prod])
        kx = np.concatenate([np.repeat(I_d, m), np.repeat(I_d, lv), I_t])
        ky = np.concatenate([I_pi, I_t, np.repeat(I_aux, lv)])
        branch = np.concatenate([I_pi, I_t, I_d, I_aux])
        hi[I_prod] = max(thr, 0.0)
    top = float(np.max(np.abs(c))) if c.size else 0.0
    c_scale = top if top > 0 else 1.0  # a huge lambda would otherwise read as an infinite cost in HiGHS
    return _Relaxation(
        c_scale=c_scale,
        c=c / c_scale,
        A_eq=np.array(eq_rows),
        b_eq=np.array(eq_rhs),
        A_ub=np.array(ub_rows),
        b_ub=np.array(ub_rhs),
        lo=lo,
        hi=hi,
        kp=kp,
        kx=kx,
        ky=ky,
        branch=branch,
        simplex_groups=groups,
        r_index=None if agg else I_aux,
        r_coef=r_coef,
        q_index=I_q if q_map is not None else None,
        q_map=q_map,
        pi_index=I_pi,
        d_index=I_d,
        P=P,
        base_flow=(1 - inst.alpha) * inst.mdp.initial,
        alpha=inst.alpha,
        xi=thr,
        t_index=I_t,
        u_index=I_t,
        n_levels=lv,
        n_states=n,
        n_actions=m,
    )


#: next_state: the full products ``pi[s][a] t[s']`` (tighter, with RLT) up to this many, else the aggregated ``q``.
FULL_PRODUCTS_MAX = 600
#: Above this many dense entries (variables x rows) the McCormick LP is not built (memory).
MAX_DENSE_ENTRIES = 30_000_000


def relaxation_size(inst: CodesignInstance) -> tuple[int, int]:
    """``(variables, rows)`` of the dense McCormick LP of ``inst`` (without building it).

    :param inst: the instance.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    kind = row_kind(inst)
    if kind == "paper":
        nv = 2 * n * m + 3 * n * lv + 2 * n
        k = n * m + 2 * n * lv
        neq = 6 * n
    else:
        full = kind == "next" and n * m * n <= FULL_PRODUCTS_MAX
        nq = n * m if kind == "next" and not full else 0
        n_prod = n * m * n if full else n * m
        nv = 2 * n * m + n_prod + n * lv + 3 * n + nq
        k = n * m + n_prod + n
        neq = 6 * n + nq + (n * n if full else 0)
    return nv, neq + n + 4 * k


def relaxation_too_large(inst: CodesignInstance) -> bool:
    """Whether the dense McCormick LP would exceed :data:`MAX_DENSE_ENTRIES`.

    :param inst: the instance.
    """
    nv, rows = relaxation_size(inst)
    return nv * rows > MAX_DENSE_ENTRIES


def _simplex_range(coef: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """min and max of ``coef . p`` over ``{lo <= p <= hi, sum p = 1}`` (greedy fractional knapsack), vectorised.

    :param coef: shape ``(..., K)``.
    :param lo: shape broadcastable to ``coef``.
    :param hi: shape broadcastable to ``coef``.
    :return: ``(min, max)`` of shape ``coef.shape[:-1]``.
    """
    lo = np.broadcast_to(lo, coef.shape)
    hi = np.broadcast_to(hi, coef.shape)
    rest = np.maximum(1.0 - lo.sum(axis=-1, keepdims=True), 0.0)
    out = []
    for order in (np.argsort(coef, axis=-1), np.argsort(-coef, axis=-1)):
        cap = np.take_along_axis(hi - lo, order, axis=-1)
        before = np.cumsum(cap, axis=-1) - cap
        alloc = np.clip(rest - before, 0.0, cap)
        out.append((coef * lo).sum(axis=-1) + (np.take_along_axis(coef, order, axis=-1) * alloc).sum(axis=-1))
    return out[0], out[1]


def _propagate(rel: _Relaxation, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Tighten derived bounds in place; returns False if the box is empty."""
    for g in rel.simplex_groups:
        sl, sh = lo[g].sum(), hi[g].sum()
        if sl > 1.0 + 1e-12 or sh < 1.0 - 1e-12:
            return False
        hi[g] = np.minimum(hi[g], 1.0 - (sl - lo[g]))
        lo[g] = np.maximum(lo[g], 1.0 - (sh - hi[g]))
    n, m = rel.n_states, rel.n_actions
    plo, phi = lo[rel.pi_index].reshape(n, m), hi[rel.pi_index].reshape(n, m)
    # FBBT on the flow fixed point d = (1-alpha) D0 + alpha P_pi^T d: P_pi entries range over the pi box
    # P_pi[s][s'] = sum_a pi[s][a] P[a][s][s'] ranges over the box of pi[s]
    pmin, pmax = _simplex_range(np.transpose(rel.P, (1, 2, 0)), plo[:, None, :], phi[:, None, :])
    dl, dh = lo[rel.d_index], hi[rel.d_index]
    for _ in range(30):
        nl = np.maximum(dl, rel.base_flow + rel.alpha * pmin.T @ dl)
        nh = np.minimum(dh, rel.base_flow + rel.alpha * pmax.T @ dh)
        nh = np.minimum(nh, 1.0 - (nl.sum() - nl))
        nl = np.maximum(nl, 1.0 - (nh.sum() - nh))
        done = np.max(np.abs(nl - dl)) + np.max(np.abs(nh - dh)) < 1e-10
        dl, dh = nl, nh
        if done:
            break
    if np.any(dl > dh + 1e-12):
        return False
    # keep a hair of slack so rounding never cuts off a feasible point
    lo[rel.d_index], hi[rel.d_index] = np.maximum(dl - 1e-10, 0.0), np.minimum(dh + 1e-10, 1.0)
    if rel.r_index is not None:
        assert rel.r_coef is not None  # built together with r_index (mode paper)
        plo, phi = lo[rel.pi_index].reshape(n, m), hi[rel.pi_index].reshape(n, m)
        rmin, rmax = _simplex_range(rel.r_coef, plo[None, :, :], phi[None, :, :])  # [s'][s]
        ri = rel.r_index
        lo[ri], hi[ri] = np.maximum(lo[ri], rmin.sum(axis=1) - 1e-12), np.minimum(hi[ri], rmax.sum(axis=1) + 1e-12)
        # m = u r <= xi  =>  u <= xi / r_lo and r <= xi / u_lo (FBBT on the certificate rows)
        r_lo = np.repeat(lo[rel.r_index], rel.n_levels)
        with np.errstate(divide="ignore"):
            hi[rel.u_index] = np.minimum(hi[rel.u_index], np.where(r_lo > 0, rel.xi / np.maximum(r_lo, 1e-300), np.inf))
            u_lo = lo[rel.u_index].reshape(n, rel.n_levels).max(axis=1)
            hi[rel.r_index] = np.minimum(hi[rel.r_index], np.where(u_lo > 0, rel.xi / np.maximum(u_lo, 1e-300), np.inf))
        if np.any(lo[rel.u_index] > hi[rel.u_index] + 1e-12) or np.any(lo[rel.r_index] > hi[rel.r_index] + 1e-12):
            return False
        for g in rel.simplex_groups[n:]:
            sl, sh = lo[g].sum(), hi[g].sum()
            if sl > 1.0 + 1e-12 or sh < 1.0 - 1e-12:
                return False
    if rel.q_index is not None:
        qi, ti = rel.q_index, rel.t_index
        lo[qi] = np.maximum(lo[qi], rel.q_map @ lo[ti] - 1e-12)
        hi[qi] = np.minimum(hi[qi], rel.q_map @ hi[ti] + 1e-12)
        if np.any(lo[qi] > hi[qi] + 1e-12):
            return False
    # product bounds from the factor bounds (interval arithmetic)
    xl, xh, yl, yh = lo[rel.kx], hi[rel.kx], lo[rel.ky], hi[rel.ky]
    corners = np.stack([xl * yl, xl * yh, xh * yl, xh * yh])
    lo[rel.kp] = np.maximum(lo[rel.kp], corners.min(axis=0))
    hi[rel.kp] = np.minimum(hi[rel.kp], corners.max(axis=0))
    return bool(np.all(lo <= hi + 1e-12))


def _solve_node(rel: _Relaxation, lo: np.ndarray, hi: np.ndarray, h=None):
    """Solve one McCormick LP; returns ``(safe_lower_bound, x)`` or ``None`` if infeasible."""
    xl, xh, yl, yh = lo[rel.kx], hi[rel.kx], lo[rel.ky], hi[rel.ky]
    k = rel.kp.size
    nv = rel.c.size
    A = np.zeros((4 * k, nv))
    b = np.empty(4 * k)
    r = np.arange(k)
    # p >= xl y + yl x - xl yl ; p >= xh y + yh x - xh yh ; p <= xh y + yl x - xh yl ; p <= xl y + yh x - xl yh
    for j, (sp, ax, ay, rhs) in enumerate(
        ((-1.0, yl, xl, xl * yl), (-1.0, yh, xh, xh * yh), (1.0, -yl, -xh, -xh * yl), (1.0, -yh, -xl, -xl * yh))
    ):
        rows = j * k + r
        A[rows, rel.kp] += sp
        A[rows, rel.kx] += ax
        A[rows, rel.ky] += ay
        b[rows] = rhs
    lo_c, hi_c = np.minimum(lo, hi), np.maximum(lo, hi)
    full = np.vstack([rel.A_eq, rel.A_ub, A])
    row_lo = np.concatenate([rel.b_eq, np.full(rel.b_ub.size + 4 * k, -np.inf)])
    row_hi = np.concatenate([rel.b_eq, rel.b_ub, b])
    res = solve_dense(h if h is not None else new_highs(), rel.c, full, row_lo, row_hi, lo_c, hi_c)
    if res.status == "infeasible":
        return None
    return res.safe_bound * rel.c_scale, res.x


def _choose_branch(rel: _Relaxation, x: np.ndarray | None, lo: np.ndarray, hi: np.ndarray) -> tuple[int, float] | None:
    """Branching variable (largest total McCormick violation of its products) and branch point."""
    width = hi - lo
    cand = rel.branch[width[rel.branch] > 1e-9]
    if cand.size == 0:
        return None
    if x is None:
        v = int(cand[np.argmax(width[cand])])
        return v, 0.5 * (lo[v] + hi[v])
    viol = np.abs(x[rel.kp] - x[rel.kx] * x[rel.ky])
    score = np.zeros(rel.c.size)
    np.add.at(score, rel.kx, viol)
    np.add.at(score, rel.ky, viol)
    if rel.q_index is not None and rel.q_map is not None:  # q is a linear image of t: hand its violation to the t it is made of
        score[rel.t_index] += rel.q_map.T @ score[rel.q_index]
    s = score[cand]
    if s.max() <= 1e-12:
        v = int(cand[np.argmax(width[cand])])
        return v, 0.5 * (lo[v] + hi[v])
    v = int(cand[np.argmax(s * (1.0 + width[cand]))])
    val, l, h = x[v], lo[v], hi[v]
    w = h - l
    bp = val if l + 0.2 * w <= val <= h - 0.2 * w else 0.5 * (l + h)
    return v, float(bp)


@dataclass
class BnBOutput:
    """Raw output of a branch-and-bound run."""

    best: Candidate | None
    lower_bound: float
    nodes: int
    history_lb: list[float]
    history_ub: list[float]
    closed: bool


def branch_and_bound(
    inst: CodesignInstance,
    incumbent: Candidate | None,
    root_lb: float,
    abs_gap: float,
    rel_gap: float,
    max_nodes: int,
    time_limit: float,
    progress: bool = False,
    polish_fn=None,
    max_polish: int = 8,
) -> BnBOutput:
    """Best-first spatial B&B on the McCormick relaxation.

    :param inst: the instance (known feasible).
    :param incumbent: a feasible starting point, if any.
    :param root_lb: a valid lower bound known before branching.
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap (times ``|UB|``).
    :param max_nodes: node cap (each solved LP counts as a node).
    :param time_limit: wall-clock cap in seconds.
    :param progress: show a tqdm bar.
    :param polish_fn: ``Candidate -> Candidate`` local improvement applied to new incumbents.
    :param max_polish: at most this many polishing calls.
    """
    t0 = time.perf_counter()
    rel = build_relaxation(inst, _d_bounds(inst, deadline=t0 + time_limit))
    h = new_highs()
    n, m = inst.n_states, inst.n_actions
    best = incumbent
    ub = best.cost if best is not None else np.inf
    tie = itertools.count()
    heap: list = []
    hist_lb, hist_ub = [], []
    nodes = 0
    leaf_lb = np.inf  # least LB of boxes closed without proof of optimality (tolerance-fathomed or too small)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_nodes, desc=f"mccormick {inst.norm}", unit="node", leave=False)

    def tol(u: float) -> float:
        return max(abs_gap, rel_gap * abs(u)) if np.isfinite(u) else 0.0

    n_polish = 0

    def consider(x: np.ndarray | None) -> None:
        nonlocal best, ub, n_polish
        if x is None:
            return
        cand = candidate_from_pi(inst, x[rel.pi_index].reshape(n, m))
        if cand is not None and cand.cost < ub - 1e-15:
            # SLSQP is the expensive part of a node: polish only the first few improvements
            if polish_fn is not None and n_polish < max_polish:
                cand = polish_fn(cand)
                n_polish += 1
            best, ub = cand, cand.cost

    lo, hi = rel.lo.copy(), rel.hi.copy()
    if time.perf_counter() - t0 > time_limit:
        lb0 = min(root_lb, ub)
        return BnBOutput(
            best=best, lower_bound=float(lb0), nodes=0, history_lb=[float(lb0)], history_ub=[float(ub)], closed=ub - lb0 <= tol(ub)
        )
    if _propagate(rel, lo, hi):
        out = _solve_node(rel, lo, hi, h)
        nodes += 1
        if out is not None:
            lb, x = out
            consider(x)
            heapq.heappush(heap, (max(lb, root_lb), next(tie), lo, hi, x))
    while heap:
        glb = min(heap[0][0], leaf_lb)
        hist_lb.append(float(glb))
        hist_ub.append(float(ub))
        if bar is not None:
            bar.set_postfix(LB=f"{glb:.6g}", UB=f"{ub:.6g}", refresh=False)
        if ub - glb <= tol(ub):
            break
        if nodes >= max_nodes or time.perf_counter() - t0 > time_limit:
            break
        lb, _, lo, hi, x = heapq.heappop(heap)
        if lb >= ub - tol(ub):
            leaf_lb = min(leaf_lb, lb)  # fathomed within tolerance: its bound still limits the certificate
            continue
        choice = _choose_branch(rel, x, lo, hi)
        if choice is None:
            leaf_lb = min(leaf_lb, lb)
            continue
        v, bp = choice
        for side in (0, 1):
            clo, chi = lo.copy(), hi.copy()
            if side == 0:
                chi[v] = bp
            else:
                clo[v] = bp
            if not _propagate(rel, clo, chi):
                continue
            out = _solve_node(rel, clo, chi, h)
            nodes += 1
            if bar is not None:
                bar.update(1)
            if out is None:
                continue
            clb, cx = out
            clb = max(clb, lb)
            if clb < ub - tol(ub):
                consider(cx)
            if clb < ub - tol(ub):
                heapq.heappush(heap, (clb, next(tie), clo, chi, cx))
            else:
                leaf_lb = min(leaf_lb, clb)
    if bar is not None:
        bar.close()
    glb = min(heap[0][0] if heap else np.inf, leaf_lb, ub)
    glb = max(glb, root_lb) if np.isfinite(glb) else root_lb
    hist_lb.append(float(min(glb, ub)))
    hist_ub.append(float(ub))
    closed = ub - min(glb, ub) <= tol(ub)
    return BnBOutput(best=best, lower_bound=float(min(glb, ub)), nodes=nodes, history_lb=hist_lb, history_ub=hist_ub, closed=closed)
