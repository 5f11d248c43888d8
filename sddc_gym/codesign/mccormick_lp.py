"""The McCormick LP of :mod:`.mccormick`: variable layout, static rows and bounds (the formulation is described there)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

from ..model import CodesignInstance
from .exact import flow_matrix, row_kind
from .flow_bounds import occupation_bounds


@dataclass
class Relaxation:
    """Static LP data plus the bilinear triples ``x[kp] = x[kx] * x[ky]``."""

    c: np.ndarray
    A_eq: sparse.csr_matrix  # sparse: the floor's P has 2^K successors per (s, a), the LP O(N M 2^K) entries
    b_eq: np.ndarray
    A_ub: sparse.csr_matrix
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
    delta_index: np.ndarray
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
    flow: bool = False  # next_state: with the flow rows (:func:`_flow_rows`)
    obbt_index: np.ndarray | None = None  # variables of root OBBT (``None``: the branching variables)
    f_index: np.ndarray | None = None  # flow rows: F[pair] = d[s] P_pi[s][s'] for the support pairs (s, s')
    f_pairs: tuple[np.ndarray, ...] | None = None
    pairs: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))  # support (s, s') of P
    pair_P: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))  # P[a][s][s'] of each support pair, (pairs, M)


_VARIABLE_BLOCKS = ("pi", "t", "d", "delta", "y", "aux", "prod", "q", "flow", "xprod")


class _LPBuilder:
    """Rows and variable bounds of the static McCormick LP, accumulated in order as sparse triplets.

    The rows are kept in coordinate form (row, column, value), never as dense ``(rows, nv)`` blocks: on the
    factory floors ``P`` has ``2^K`` successors per state and action, so the LP has ``O(N M 2^K)`` entries
    where the dense blocks had ``O(N^2 M)`` (rung 256: 3.4e5 nonzeros against 4.5e8 dense entries).

    :param nv: number of variables.
    """

    def __init__(self, nv: int) -> None:
        self.nv = nv
        self.parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {"eq": [], "ub": []}
        self.rhs: dict[str, list[np.ndarray]] = {"eq": [], "ub": []}
        self.count = {"eq": 0, "ub": 0}
        self.lo, self.hi = np.zeros(nv), np.ones(nv)

    def add(self, kind: str, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, rhs: np.ndarray) -> None:
        """Append ``len(rhs)`` rows ``sum_j A[i][j] x[j]`` (``= rhs`` for ``"eq"``, ``<= rhs`` for ``"ub"``).

        :param kind: ``"eq"`` or ``"ub"``.
        :param rows: row of each entry, counted from the first appended row (repeated entries add up).
        :param cols: variable index of each entry.
        :param vals: coefficient of each entry (zeros are dropped).
        :param rhs: right-hand sides, one per appended row.
        """
        rhs = np.atleast_1d(np.asarray(rhs, dtype=float))
        r, c, v = (np.asarray(a).reshape(-1) for a in (rows, cols, vals))
        self.parts[kind].append((r.astype(np.int64) + self.count[kind], c.astype(np.int64), v.astype(float)))
        self.rhs[kind].append(rhs)
        self.count[kind] += rhs.size

    def add_eq(self, coefs: dict, rhs: float) -> None:
        """Append one equality ``sum coefs[i] x[i] = rhs``.

        :param coefs: ``{variable index: coefficient}``.
        :param rhs: right-hand side.
        """
        cols = np.fromiter(coefs.keys(), dtype=np.int64, count=len(coefs))
        vals = np.fromiter(coefs.values(), dtype=float, count=len(coefs))
        self.add("eq", np.zeros(cols.size, dtype=np.int64), cols, vals, np.array([rhs]))

    def add_dense(self, kind: str, rows: np.ndarray, rhs: np.ndarray) -> None:
        """Append rows given densely (only their nonzeros are kept).

        :param kind: ``"eq"`` or ``"ub"``.
        :param rows: shape ``(k, nv)``.
        :param rhs: shape ``(k,)``.
        """
        r, c = np.nonzero(rows)
        self.add(kind, r, c, rows[r, c], rhs)

    def add_block(self, kind: str, block: np.ndarray, cols: np.ndarray, rhs: np.ndarray) -> None:
        """Append rows whose only nonzero columns are ``cols``, given densely on them.

        :param kind: ``"eq"`` or ``"ub"``.
        :param block: shape ``(k, cols.size)``: ``A[i][cols[j]] = block[i][j]``.
        :param cols: the variable index of each column of ``block``.
        :param rhs: shape ``(k,)``.
        """
        r, c = np.nonzero(block)
        self.add(kind, r, cols[c], block[r, c], rhs)

    def matrix(self, kind: str) -> tuple[sparse.csr_matrix, np.ndarray]:
        """The accumulated rows of ``kind`` as a CSR matrix (duplicates summed, zeros dropped, indices sorted) and their rhs.

        :param kind: ``"eq"`` or ``"ub"``.
        """
        parts = self.parts[kind]
        r, c, v = (np.concatenate([p[i] for p in parts]) if parts else np.zeros(0) for i in range(3))
        A = sparse.csr_matrix((v, (r.astype(np.int64), c.astype(np.int64))), shape=(self.count[kind], self.nv))
        A.sum_duplicates()
        A.eliminate_zeros()
        A.sort_indices()
        rhs = np.concatenate(self.rhs[kind]) if self.rhs[kind] else np.zeros(0)
        return A, rhs


def _variable_layout(
    inst: CodesignInstance, kind: str, support: np.ndarray | None, flow: bool = False
) -> tuple[dict[str, np.ndarray], int]:
    """Index ranges of the LP's variable blocks (:data:`_VARIABLE_BLOCKS`) and their total count.

    aggregated/next_state: ``t`` = t, ``aux`` = z, ``prod`` = w; paper: ``t`` = u, ``aux`` = r,
    ``prod`` = m; next_state only: ``q``; the flow rows: ``flow`` = F and ``xprod`` = X.

    :param inst: the instance.
    :param kind: :func:`.exact.row_kind` of the instance.
    :param support: next_state with the full products: :func:`product_support` (``None``: compact ``q``).
    :param flow: next_state: with the flow rows (:func:`_flow_rows`), one ``F`` and one ``X`` per nonzero pair of ``P``.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    agg = kind != "pair"
    full = support is not None
    n_flow = int(np.any(inst.P > 0, axis=0).sum()) if flow else 0
    sizes = {
        "pi": n * m,
        "t": n if agg else n * lv,
        "d": n,
        "delta": n * m,
        "y": n * lv,
        "aux": n,
        "prod": m * int(support.sum()) if support is not None else (n * m if agg else n * lv),
        "q": n * m if kind == "next" and not full else 0,
        "flow": n_flow,
        "xprod": n_flow,
    }
    offs, pos = {}, 0
    for key in _VARIABLE_BLOCKS:
        offs[key] = np.arange(pos, pos + sizes[key])
        pos += sizes[key]
    return offs, pos


def _common_rows(inst: CodesignInstance, lp: _LPBuilder, ix: dict[str, np.ndarray]) -> None:
    """Simplices, ``sum_a delta = d``, ``sum_l y = d`` and the flow equalities (every norm mode).

    :param inst: the instance.
    :param lp: the builder.
    :param ix: variable layout.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    I_pi, I_d, I_del, I_y = ix["pi"], ix["d"], ix["delta"], ix["y"]
    A_flow, b_flow = flow_matrix(inst)
    for s in range(n):
        lp.add_eq({I_pi[s * m + a]: 1.0 for a in range(m)}, 1.0)  # sum_a pi = 1
        row = {I_del[s * m + a]: 1.0 for a in range(m)}
        row[I_d[s]] = -1.0
        lp.add_eq(row, 0.0)  # sum_a delta = d
        row = {I_y[s * lv + l]: 1.0 for l in range(lv)}
        row[I_d[s]] = -1.0
        lp.add_eq(row, 0.0)  # sum_l y = d
    lp.add_block("eq", A_flow, I_del, b_flow)  # the flow equalities, one per s'


def _aggregated_rows(
    inst: CodesignInstance, lp: _LPBuilder, ix: dict[str, np.ndarray], kind: str, support: np.ndarray | None, flow: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Certificate rows of the aggregated and next_state modes (products ``w``, RLT equalities).

    :param inst: the instance.
    :param lp: the builder.
    :param ix: variable layout.
    :param kind: ``"source"`` or ``"next"``.
    :param support: next_state with the full products: :func:`product_support` (``None``: compact ``q``).
    :param flow: next_state: add the flow rows (:func:`_flow_rows`).
    :return: ``(kp, kx, ky, branch, q_map)``: product/factor indices, branching variables, ``q = q_map t``.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    P, theta = inst.P, inst.theta
    I_pi, I_t, I_d, I_del, I_y, I_aux, I_prod, I_q = (ix[k] for k in _VARIABLE_BLOCKS[:8])
    q_map = None
    kx_prod = I_pi
    lp.lo[I_t], lp.hi[I_t] = theta.min(axis=1), theta.max(axis=1)
    for s in range(n):
        row = {I_y[s * lv + l]: theta[s, l] for l in range(lv)}
        row[I_aux[s]] = -1.0
        lp.add_eq(row, 0.0)  # z = sum_l theta y
    if kind == "source":
        for s in range(n):
            row = {I_prod[s * m + a]: 1.0 for a in range(m)}
            row[I_t[s]] = -1.0
            lp.add_eq(row, 0.0)  # RLT: sum_a w = t
        coef = np.transpose(P, (2, 1, 0)).reshape(n, n * m)  # [s'][(s, a)]
        r, c = np.nonzero(coef)
        ub_rows = (r, I_prod[c], coef[r, c])
        ky_prod = np.repeat(I_t, m)
    elif support is not None:
        # w[s][a][s'] = pi[s][a] t[s'] for the (s, s') of the support, every a (order s, a, s'), with the
        # RLT equalities sum_a w[s][a][s'] = t[s'] (exact: sum_a pi[s] = 1 and all M products exist)
        srow, scol, w_of = _support_layout(support, m)
        k = np.arange(srow.size)
        lp.add(
            "eq",
            np.concatenate([np.repeat(k, m), k]),
            np.concatenate([I_prod[w_of].reshape(-1), I_t[scol]]),
            np.concatenate([np.ones(k.size * m), -np.ones(k.size)]),
            np.zeros(srow.size),
        )
        # row s: sum_{a,s'} P[a][s][s'] w[s][a][s'] (absent w have P = 0)
        ub_rows = (np.repeat(srow, m), I_prod[w_of].reshape(-1), P[:, srow, scol].T.reshape(-1))
        kx_prod = np.empty(I_prod.size, dtype=I_pi.dtype)
        kx_prod[w_of] = I_pi[srow[:, None] * m + np.arange(m)[None, :]]
        ky_prod = np.empty(I_prod.size, dtype=I_t.dtype)
        ky_prod[w_of] = I_t[scol][:, None]
    else:
        q_map = np.transpose(P, (1, 0, 2)).reshape(n * m, n)  # q[(s, a)] = sum_s' P[a][s][s'] t[s']
        r, c = np.nonzero(q_map)
        k = np.arange(n * m)
        lp.add(
            "eq", np.concatenate([k, r]), np.concatenate([I_q, I_t[c]]), np.concatenate([np.ones(k.size), -q_map[r, c]]), np.zeros(k.size)
        )
        lp.lo[I_q], lp.hi[I_q] = q_map @ lp.lo[I_t], q_map @ lp.hi[I_t]
        ub_rows = (np.repeat(np.arange(n), m), I_prod, np.ones(n * m))  # row s: sum_a w[s][a]
        ky_prod = I_q
    lp.add("ub", *ub_rows, np.full(n, inst.threshold))
    kp = np.concatenate([I_del, I_aux, I_prod])
    kx = np.concatenate([np.repeat(I_d, m), I_d, kx_prod if support is not None else I_pi])
    ky = np.concatenate([I_pi, I_t, ky_prod])
    if flow:
        kp, kx, ky = (np.concatenate([a, b]) for a, b in zip((kp, kx, ky), _flow_rows(inst, lp, ix), strict=True))
    branch = np.concatenate([I_pi, I_t, I_d])
    return kp, kx, ky, branch, q_map


def _support_layout(support: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Product offsets of the support pairs: ``(srow, scol, w_of)``, ``w_of[pair][a]`` (order ``s, a, s'``).

    :param support: ``[s][s']`` pairs that get products.
    :param m: number of actions.
    """
    srow, scol = np.nonzero(support)  # row-major: pairs grouped by s, s' increasing
    deg = support.sum(axis=1)
    start = np.concatenate([[0], np.cumsum(m * deg)])  # products of state s: I_prod[start[s]:start[s + 1]]
    pos = start[srow] + (np.arange(srow.size) - np.concatenate([[0], np.cumsum(deg)])[srow])  # a = 0
    return srow, scol, pos[:, None] + deg[srow][:, None] * np.arange(m)[None, :]


def _flow_rows(inst: CodesignInstance, lp: _LPBuilder, ix: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """next_state: the certificate rows in occupation form and the flow equalities times ``t`` (RLT).

    Row ``s`` times ``d[s] > 0`` reads ``sum_s' X[s][s'] <= threshold d[s]`` with ``X[s][s'] = F[s][s'] t[s']`` and
    ``F[s][s'] = sum_a P[a][s][s'] delta[s][a]``, the flow from ``s`` to ``s'`` (linear in ``delta``). The flow
    equality of ``s'`` times ``t[s']`` is, with ``z[s'] = d[s'] t[s']``,
    ``alpha sum_s X[s][s'] = z[s'] - (1 - alpha) D0[s'] t[s']``. Both are exact; the second ties the rows'
    products to ``z``, hence to the power mix ``y`` the cost pays for (summed over ``s'`` the rows give
    ``sum z - (1 - alpha) D0 . t <= alpha threshold``: the occupation-weighted outage is bounded). One
    product per nonzero pair ``(s, s')`` of ``P``; its envelope becomes exact as the ``t`` box shrinks.

    :param inst: the instance.
    :param lp: the builder (``z`` rows already added).
    :param ix: variable layout.
    :return: ``(kp, kx, ky)`` of the products ``X = F t``.
    """
    n, m = inst.n_states, inst.n_actions
    P = inst.P
    I_t, I_d, I_del, I_aux, I_f, I_x = ix["t"], ix["d"], ix["delta"], ix["aux"], ix["flow"], ix["xprod"]
    srow, scol = np.nonzero(np.any(P > 0, axis=0))
    k, ar = srow.size, np.arange(n)
    # F[pair] = sum_a P[a][s][s'] delta[s][a]
    rows, cols = np.repeat(np.arange(k), m), I_del[srow[:, None] * m + np.arange(m)[None, :]].reshape(-1)
    lp.add(
        "eq",
        np.concatenate([np.arange(k), rows]),
        np.concatenate([I_f, cols]),
        np.concatenate([-np.ones(k), P[:, srow, scol].T.reshape(-1)]),
        np.zeros(k),
    )
    # row s: sum_s' X[s][s'] - threshold d[s] <= 0
    lp.add(
        "ub", np.concatenate([srow, ar]), np.concatenate([I_x, I_d]), np.concatenate([np.ones(k), np.full(n, -inst.threshold)]), np.zeros(n)
    )
    # flow-RLT of s': alpha sum_s X[s][s'] - z[s'] + (1 - alpha) D0[s'] t[s'] = 0
    lp.add(
        "eq",
        np.concatenate([scol, ar, ar]),
        np.concatenate([I_x, I_aux, I_t]),
        np.concatenate([np.full(k, inst.alpha), -np.ones(n), (1.0 - inst.alpha) * inst.mdp.initial]),
        np.zeros(n),
    )
    return I_x, I_f, I_t[scol]


def _paper_rows(
    inst: CodesignInstance, lp: _LPBuilder, ix: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Certificate rows of the paper mode (``r = sum coef pi``, products ``m = u r``, ``m <= xi`` as bounds).

    :param inst: the instance.
    :param lp: the builder.
    :param ix: variable layout.
    :return: ``(kp, kx, ky, branch, r_coef)``.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    I_pi, I_t, I_d, I_del, I_y, I_aux, I_prod = (ix[k] for k in _VARIABLE_BLOCKS[:7])
    r_coef = np.transpose(inst.P, (2, 1, 0)) * inst.theta.sum(axis=1)[None, :, None]  # [s'][s][a]
    for sp in range(n):
        lp.add_block("eq", np.append(-r_coef[sp].reshape(-1), 1.0)[None], np.append(I_pi, I_aux[sp]), np.zeros(1))  # r = sum coef pi
        row = {I_prod[sp * lv + l]: 1.0 for l in range(lv)}
        row[I_aux[sp]] = -1.0
        lp.add_eq(row, 0.0)  # RLT: sum_l m = r
        lp.add_eq({I_t[sp * lv + l]: 1.0 for l in range(lv)}, 1.0)  # sum_l u = 1
    lp.hi[I_aux] = r_coef.reshape(n, -1).sum(axis=1)
    # placeholder keeps shapes uniform; m <= xi goes into the bounds
    lp.add("ub", np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(1))
    kp = np.concatenate([I_del, I_y, I_prod])
    kx = np.concatenate([np.repeat(I_d, m), np.repeat(I_d, lv), I_t])
    ky = np.concatenate([I_pi, I_t, np.repeat(I_aux, lv)])
    branch = np.concatenate([I_pi, I_t, I_d, I_aux])
    lp.hi[I_prod] = max(inst.threshold, 0.0)
    return kp, kx, ky, branch, r_coef


def product_support(inst: CodesignInstance, products: str = "auto") -> np.ndarray | None:
    """The ``(s, s')`` pairs that get the full products ``pi[s][a] t[s']`` (for every ``a``), or ``None`` (compact ``q``).

    A pair is in the support when ``P[a][s][s'] > 0`` for some ``a``: the other pairs never enter a
    certificate row. Its products exist for every action, so the RLT equality ``sum_a w = t[s']`` stays
    exact; on a sparse ``P`` this is ``M`` times the number of nonzero pairs instead of ``N M N``.

    :param inst: the instance.
    :param products: ``"auto"`` (full while ``N M N <= FULL_PRODUCTS_MAX``, docs/oracle.md), ``"full"``, ``"compact"``
        or ``"dense"`` (every pair, the form before sparsity was exploited; for comparisons).
    """
    if products not in PRODUCT_FORMS:
        raise ValueError(f"products must be one of {PRODUCT_FORMS}, got {products!r}")
    if row_kind(inst) != "next" or products == "compact":
        return None
    if products == "dense":
        return np.ones((inst.n_states, inst.n_states), dtype=bool)
    support = np.any(inst.P > 0, axis=0)  # [s][s']
    # the choice stays by the dense count: on the factory rungs the sparse full form takes fewer nodes than
    # the compact one but more time (N = 16: 738 vs 1129 nodes, 12.5 vs 10.5 s; docs/oracle.md)
    n = inst.n_states
    if products == "auto" and n * inst.n_actions * n > FULL_PRODUCTS_MAX:
        return None
    return support


def build_relaxation(
    inst: CodesignInstance, d_bounds: tuple[np.ndarray, np.ndarray] | None = None, products: str = "auto", flow_rows: bool | None = None
) -> Relaxation:
    """Assemble the static part of the McCormick LP for ``inst``.

    :param inst: the instance.
    :param d_bounds: valid bounds on ``d`` (default: :func:`.flow_bounds.occupation_bounds`).
    :param products: next_state product form of the policy rows, see :func:`product_support`.
    :param flow_rows: next_state: add the rows in occupation form and the flow-RLT equalities (:func:`_flow_rows`);
        ``None``: :func:`use_flow_rows`.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    kind = row_kind(inst)
    agg = kind != "pair"
    support = product_support(inst, products)
    flow = kind == "next" and (use_flow_rows(inst) if flow_rows is None else bool(flow_rows))
    ix, nv = _variable_layout(inst, kind, support, flow)
    I_pi, I_t, I_d, I_del, I_y, I_aux = ix["pi"], ix["t"], ix["d"], ix["delta"], ix["y"], ix["aux"]
    c = np.zeros(nv)
    c[I_del] = inst.mdp.cost.reshape(-1)
    c[I_y] = inst.weight * np.tile(inst.channel.power_cost, n)
    lp = _LPBuilder(nv)
    _common_rows(inst, lp, ix)
    d_lo, d_hi = occupation_bounds(inst) if d_bounds is None else d_bounds
    lp.lo[I_d], lp.hi[I_d] = d_lo, d_hi
    groups = [I_pi[s * m : (s + 1) * m] for s in range(n)]
    r_coef = None
    q_map = None
    if agg:
        kp, kx, ky, branch, q_map = _aggregated_rows(inst, lp, ix, kind, support, flow)
    else:
        groups += [I_t[s * lv : (s + 1) * lv] for s in range(n)]
        kp, kx, ky, branch, r_coef = _paper_rows(inst, lp, ix)
    A_eq, b_eq = lp.matrix("eq")
    A_ub, b_ub = lp.matrix("ub")
    top = float(np.max(np.abs(c))) if c.size else 0.0
    c_scale = top if top > 0 else 1.0  # a huge lambda would otherwise read as an infinite cost in HiGHS
    src, dst = np.nonzero(np.any(inst.P > 0, axis=0))
    return Relaxation(
        pairs=(src, dst),
        pair_P=np.ascontiguousarray(inst.P[:, src, dst].T),
        flow=flow,
        f_index=ix["flow"] if flow else None,
        f_pairs=np.nonzero(np.any(inst.P > 0, axis=0)) if flow else None,
        # with the flow rows, OBBT on d is what pays most (rung 32, 120 s: gap 3.2e-4 with d only, 1.4e-3 with pi
        # only, 3.6e-4 with every branching variable): d first, then the others while the budget lasts
        obbt_index=np.concatenate([I_d, I_pi, I_t]) if flow else None,
        c_scale=c_scale,
        c=c / c_scale,
        A_eq=A_eq,
        b_eq=b_eq,
        A_ub=A_ub,
        b_ub=b_ub,
        lo=lp.lo,
        hi=lp.hi,
        kp=kp,
        kx=kx,
        ky=ky,
        branch=branch,
        simplex_groups=groups,
        r_index=None if agg else I_aux,
        r_coef=r_coef,
        q_index=ix["q"] if q_map is not None else None,
        q_map=q_map,
        pi_index=I_pi,
        d_index=I_d,
        delta_index=I_del,
        P=inst.P,
        base_flow=(1 - inst.alpha) * inst.mdp.initial,
        alpha=inst.alpha,
        xi=inst.threshold,
        t_index=I_t,
        u_index=I_t,
        n_levels=lv,
        n_states=n,
        n_actions=m,
    )


#: Values of ``products`` (:func:`product_support`, :func:`build_relaxation`).
PRODUCT_FORMS = ("auto", "full", "compact", "dense")
#: next_state: the full products ``pi[s][a] t[s']`` (on the support of ``P``; tighter, with RLT) while ``N M N``
#: is at most this (:func:`product_support`), else the aggregated ``q``.
FULL_PRODUCTS_MAX = 600
#: Above this many dense entries (variables x rows) the McCormick LP is not built (memory).
MAX_DENSE_ENTRIES = 30_000_000


def use_flow_rows(inst: CodesignInstance) -> bool:
    """Whether :func:`build_relaxation` adds the flow rows by default: next_state, unless ``P`` is dense and small.

    Measured (docs/oracle.md, "The flow rows"): they win on every factory rung (rung 16: 39 nodes and 1.6 s
    against 741 nodes and 5.1 s; rungs 32 and 64 close only with them) and on the random dense instances in the
    compact regime (``N M N > FULL_PRODUCTS_MAX``); on random dense instances with the full products the
    evidence is mixed (N = 9: 5.5 s against 14.2 s, N = 8: 13 s against 3.4 s), so those keep the LP they had.

    :param inst: the instance.
    """
    if row_kind(inst) != "next":
        return False
    n, m = inst.n_states, inst.n_actions
    density = float(np.any(inst.P > 0, axis=0).mean())
    return density <= FLOW_ROWS_MAX_DENSITY or n * m * n > FULL_PRODUCTS_MAX


#: The flow rows are the default when at most this fraction of the pairs ``(s, s')`` is in the support of ``P``
#: (factory rungs: 0.125 to 0.25; random Dirichlet instances: 1).
FLOW_ROWS_MAX_DENSITY = 0.5


def relaxation_size(inst: CodesignInstance) -> tuple[int, int]:
    """``(variables, rows)`` of the dense McCormick LP of ``inst`` (without building it).

    :param inst: the instance.
    """
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    kind = row_kind(inst)
    if kind == "pair":
        nv = 2 * n * m + 3 * n * lv + 2 * n
        k = n * m + 2 * n * lv
        neq = 6 * n
    else:
        support = product_support(inst)
        nq = n * m if kind == "next" and support is None else 0
        n_pairs = int(support.sum()) if support is not None else 0
        n_prod = m * n_pairs if support is not None else n * m
        nv = 2 * n * m + n_prod + n * lv + 3 * n + nq
        k = n * m + n_prod + n
        neq = 6 * n + nq + n_pairs
        if use_flow_rows(inst):  # F and X per nonzero pair, the F rows, n flow-RLT rows and n more rows
            n_flow = int(np.any(inst.P > 0, axis=0).sum())
            nv += 2 * n_flow
            k += n_flow
            neq += n_flow + n
            return nv, neq + 2 * n + 4 * k
    return nv, neq + n + 4 * k


def relaxation_too_large(inst: CodesignInstance) -> bool:
    """Whether the McCormick LP of ``inst`` is refused as too large (then ``method="auto"`` takes SCIP).

    The LP is assembled sparse, so its rows cost memory by their nonzeros; the open nodes cost ``O(columns)``
    each. A dense ``P`` keeps the old rule (more than :data:`MAX_DENSE_ENTRIES` dense entries: the random dense
    instances behave as before); a sparse one (at most :data:`FLOW_ROWS_MAX_DENSITY` of the pairs ``(s, s')`` in
    its support, the factory floors) is refused only beyond :data:`MAX_SPARSE_COLUMNS` columns.

    :param inst: the instance.
    """
    nv, rows = relaxation_size(inst)
    if nv * rows <= MAX_DENSE_ENTRIES:
        return False
    sparse_p = float(np.any(inst.P > 0, axis=0).mean()) <= FLOW_ROWS_MAX_DENSITY
    return not (sparse_p and nv <= MAX_SPARSE_COLUMNS)


#: A McCormick LP on a sparse ``P`` is built up to this many columns (rung 256: 13 824; an open node stores
#: four column vectors and two bases).
MAX_SPARSE_COLUMNS = 40_000
