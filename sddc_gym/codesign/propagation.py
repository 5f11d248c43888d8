"""Bound propagation of the McCormick relaxation (FBBT on the flow fixed point and the products), split out of
:mod:`.mccormick` so that the B&B driver stays under the file-size limit; pure functions of the relaxation.
"""

from __future__ import annotations

import numpy as np

from .mccormick_lp import Relaxation


def simplex_range(coef: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def propagate(rel: Relaxation, lo: np.ndarray, hi: np.ndarray) -> bool:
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
    # P_pi[s][s'] = sum_a pi[s][a] P[a][s][s'] ranges over the box of pi[s]; only the support pairs of P can be
    # nonzero (the floors: 2^K of N successors), so the ranges are computed there and scattered (identical values)
    src, dst = rel.pairs
    vmin, vmax = simplex_range(rel.pair_P, plo[src], phi[src])
    pmin, pmax = np.zeros((n, n)), np.zeros((n, n))
    pmin[src, dst], pmax[src, dst] = vmin, vmax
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
    if rel.f_index is not None and rel.f_pairs is not None:  # flow rows: F = d[s] P_pi[s][s']
        src, dst = rel.f_pairs
        fi = rel.f_index
        lo[fi] = np.maximum(lo[fi], lo[rel.d_index][src] * pmin[src, dst] - 1e-12)
        hi[fi] = np.minimum(hi[fi], hi[rel.d_index][src] * pmax[src, dst] + 1e-12)
        if np.any(lo[fi] > hi[fi] + 1e-12):
            return False
    if rel.r_index is not None:
        assert rel.r_coef is not None  # built together with r_index (mode paper)
        plo, phi = lo[rel.pi_index].reshape(n, m), hi[rel.pi_index].reshape(n, m)
        rmin, rmax = simplex_range(rel.r_coef, plo[None, :, :], phi[None, :, :])  # [s'][s]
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
