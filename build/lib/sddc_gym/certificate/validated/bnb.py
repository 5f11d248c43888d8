"""Best-first branch and bound of ``||J||_inf`` over the L1 proof box."""

from __future__ import annotations

import heapq
import math
import sys
from dataclasses import dataclass

import numpy as np

from ...arm import ArmParameters
from .box import _arb_constants
from .jacobian import _bound_and_split, jacobian_norm_numpy


@dataclass(frozen=True)
class _BnBResult:
    proven: float
    best: float
    best_point: np.ndarray
    boxes: int
    converged: bool


def _branch_and_bound(
    params: ArmParameters,
    lo: np.ndarray,
    hi: np.ndarray,
    tolerance: float,
    max_boxes: int,
    best: float,
    best_point: np.ndarray,
    progress: bool,
) -> _BnBResult:
    """Best-first bisection of ``[lo, hi]`` until ``max upper <= (1 + tolerance) best`` (module docstring)."""
    c = _arb_constants(params)
    scale = hi - lo
    counter = 0
    ub0, d0 = _bound_and_split(lo.tolist(), hi.tolist(), params, c)
    heap: list[tuple[float, int, tuple[float, ...], tuple[float, ...], int | None]] = [(-ub0, counter, tuple(lo), tuple(hi), d0)]
    set_aside = -math.inf  # largest bound among boxes dropped as already within tolerance
    pending: list[np.ndarray] = []
    evaluated = 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_boxes, desc="L1 branch-and-bound", unit="box", mininterval=0.5, file=sys.stderr)
    converged = False
    try:
        while heap:
            top = -heap[0][0]
            if top <= (1.0 + tolerance) * best:
                converged = True
                break
            if evaluated >= max_boxes:
                break
            _, _, blo, bhi, d = heapq.heappop(heap)
            blo_a, bhi_a = np.array(blo), np.array(bhi)
            rel = (bhi_a - blo_a) / scale
            if d is None or rel[d] < 1e-3 * rel.max():  # no split hint, or keep boxes from becoming needles
                d = int(np.argmax(rel))
            mid = 0.5 * (blo_a[d] + bhi_a[d])
            pending.append(0.5 * (blo_a + bhi_a))
            for a, b in ((blo_a[d], mid), (mid, bhi_a[d])):
                clo, chi = blo_a.copy(), bhi_a.copy()
                clo[d], chi[d] = a, b
                ub, dn = _bound_and_split(clo.tolist(), chi.tolist(), params, c)
                evaluated += 1
                counter += 1
                if ub <= (1.0 + tolerance) * best:
                    set_aside = max(set_aside, ub)
                else:
                    heapq.heappush(heap, (-ub, counter, tuple(clo), tuple(chi), dn))
            if len(pending) >= 256 or not heap:
                pts = np.array(pending)
                vals = jacobian_norm_numpy(pts, params)
                i = int(np.argmax(vals))
                if vals[i] > best:
                    best, best_point = float(vals[i]), pts[i]
                pending = []
                if bar is not None:
                    bar.update(evaluated - bar.n)
                    bar.set_postfix(upper=f"{max(-heap[0][0] if heap else -math.inf, set_aside):.4f}", best=f"{best:.4f}", live=len(heap))
        if not heap:
            converged = True
    finally:
        if bar is not None:
            bar.update(evaluated - bar.n)
            bar.close()
    proven = max(-heap[0][0] if heap else -math.inf, set_aside)
    return _BnBResult(proven=proven, best=best, best_point=best_point, boxes=evaluated, converged=converged)
