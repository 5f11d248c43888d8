"""A factory floor and the co-design instance it induces (docs/factory.md).

Geometry: the floor is a ``width x height`` grid; cell ``(x, y)`` is the closed unit square
``[x, x+1] x [y, y+1]``. The access point (AP) and the arm are points on the floor; the line of
sight (LOS) is the segment between them. Forklift ``k`` drives round a cyclic route of distinct,
4-adjacent cells; routes of different forklifts are disjoint, so the joint occupancy is the product
of the per-forklift positions (no collisions to model).

Shadowing: a forklift whose cell meets the LOS segment attenuates the link by ``shadow_db``; one whose
cell is within ``near_radius`` of the segment (but does not meet it) by ``near_db``. Losses add in dB,
so ``psi(s) = 10 ** (-loss_db(s) / 20)`` is the amplitude factor of the corrected Rayleigh outage
(:func:`sddc_gym.channel.rayleigh_outage`): ``theta(s, p) = 1 - exp(-gamma0 N0 / (2 sigma^2 p psi(s)^2))``.

Dynamics: each forklift chooses ``stay`` (0) or ``advance`` (1, to the next cell of its route); with
probability ``slip`` the other action's effect happens. Forklifts move independently, so the joint
``P[a] = kron_k P_k[a_k]`` (first forklift most significant, in states and in actions).
Cost: per forklift and step, ``idle_cost`` when it stays and ``move_cost`` when it advances (summed).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce
from itertools import product

import numpy as np

from .._validation import check_nonnegative_scalar, check_open_unit, check_positive

Cell = tuple[int, int]
Point = tuple[float, float]
STAY, ADVANCE = 0, 1


@dataclass(frozen=True)
class FactoryFloor:
    """A factory floor: grid, forklift routes, AP, arm, channel and cost parameters.

    :param name: a label (instance metadata).
    :param width: number of grid columns ``>= 1``.
    :param height: number of grid rows ``>= 1``.
    :param routes: one cyclic route per forklift: distinct cells inside the grid, consecutive cells
        (and last-to-first, for routes longer than 2) 4-adjacent; routes pairwise disjoint.
    :param ap: access point ``(x, y)`` inside ``[0, width] x [0, height]``.
    :param arm: the arm (receiver) ``(x, y)``, likewise, distinct from ``ap``.
    :param power_levels: transmit powers ``p_l > 0``, strictly increasing.
    :param power_cost: ``c_p[l] >= 0``, one per power level.
    :param shadow_db: loss (dB, ``> 0``) of a forklift standing on the line of sight.
    :param near_db: loss (dB, ``>= 0``) of a forklift within ``near_radius`` of it (not on it).
    :param near_radius: distance (cells, ``>= 0``) from the segment that counts as near.
    :param snr_threshold: ``gamma0 > 0`` of the Rayleigh outage.
    :param noise_power: ``N0 > 0``.
    :param sigma: Rayleigh scale ``> 0``.
    :param slip: probability in ``[0, 1)`` that a forklift's action has the other action's effect.
    :param idle_cost: cost ``>= 0`` of a forklift staying one step.
    :param move_cost: cost ``>= 0`` of a forklift advancing one step.
    :param weight: ``lambda >= 0``, weight of the power cost.
    :param alpha: discount factor in (0, 1).
    :param tightness: where the threshold sits between the least kappa (0) and the kappa of the
        unconstrained MDP optimum at the cheapest power (1); in (0, 1), so the instance is
        feasible and its safety constraint binds. ``T`` is chosen to put it there.
    """

    name: str
    width: int
    height: int
    routes: tuple[tuple[Cell, ...], ...]
    ap: Point
    arm: Point
    power_levels: tuple[float, ...] = (1.0, 2.0, 4.0)
    power_cost: tuple[float, ...] = (0.2, 0.5, 1.2)
    shadow_db: float = 4.0
    near_db: float = 1.0
    near_radius: float = 0.5
    snr_threshold: float = 0.3
    noise_power: float = 1.0
    sigma: float = 1.0
    slip: float = 0.1
    idle_cost: float = 0.5
    move_cost: float = 0.4
    weight: float = 1.0
    alpha: float = 0.8
    tightness: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        for fld in ("width", "height"):
            v = getattr(self, fld)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < 1:
                raise ValueError(f"{fld}: must be an integer >= 1, got {v!r}")
            object.__setattr__(self, fld, int(v))
        object.__setattr__(self, "routes", _check_routes(self.routes, self.width, self.height))
        object.__setattr__(self, "ap", _check_point(self.ap, "ap", self.width, self.height))
        object.__setattr__(self, "arm", _check_point(self.arm, "arm", self.width, self.height))
        if self.ap == self.arm:
            raise ValueError(f"arm: must differ from ap, both are {self.ap}")
        levels = _float_tuple(self.power_levels, "power_levels")
        if any(p <= 0.0 for p in levels) or any(b <= a for a, b in zip(levels, levels[1:])):
            raise ValueError(f"power_levels: must be > 0 and strictly increasing, got {levels}")
        costs = _float_tuple(self.power_cost, "power_cost")
        if len(costs) != len(levels):
            raise ValueError(f"power_cost: needs one entry per power level ({len(levels)}), got {len(costs)}")
        if any(c < 0.0 for c in costs):
            raise ValueError(f"power_cost: must be >= 0, got {costs}")
        object.__setattr__(self, "power_levels", levels)
        object.__setattr__(self, "power_cost", costs)
        for fld in ("shadow_db", "snr_threshold", "noise_power", "sigma"):
            object.__setattr__(self, fld, check_positive(getattr(self, fld), fld))
        for fld in ("near_db", "near_radius", "idle_cost", "move_cost", "weight", "slip"):
            object.__setattr__(self, fld, check_nonnegative_scalar(getattr(self, fld), fld))
        if self.slip >= 1.0:
            raise ValueError(f"slip: must lie in [0, 1), got {self.slip!r}")
        object.__setattr__(self, "alpha", check_open_unit(self.alpha, "alpha"))
        object.__setattr__(self, "tightness", check_open_unit(self.tightness, "tightness"))

    @property
    def n_forklifts(self) -> int:
        """``K``."""
        return len(self.routes)

    @property
    def route_lengths(self) -> tuple[int, ...]:
        """Cells per route ``n_k``; ``N = prod_k n_k``."""
        return tuple(len(r) for r in self.routes)

    @property
    def n_states(self) -> int:
        """``N``: joint states."""
        return int(np.prod(self.route_lengths))

    @property
    def n_actions(self) -> int:
        """``M = 2^K``: joint actions."""
        return 2**self.n_forklifts


def _float_tuple(value: object, fld: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ValueError(f"{fld}: must be a sequence of numbers, got {value!r}") from None
    if not out or not all(np.isfinite(out)):
        raise ValueError(f"{fld}: must be a non-empty sequence of finite numbers, got {value!r}")
    return out


def _check_point(value: object, fld: str, width: int, height: int) -> Point:
    pt = _float_tuple(value, fld)
    if len(pt) != 2:
        raise ValueError(f"{fld}: must be a point (x, y), got {value!r}")
    if not (0.0 <= pt[0] <= width and 0.0 <= pt[1] <= height):
        raise ValueError(f"{fld}: must lie on the floor [0, {width}] x [0, {height}], got {pt}")
    return (pt[0], pt[1])


def _check_routes(routes: object, width: int, height: int) -> tuple[tuple[Cell, ...], ...]:
    """Validate the routes (see :class:`FactoryFloor`); returns them as tuples of int pairs."""
    if not isinstance(routes, (tuple, list)) or not routes:
        raise ValueError(f"routes: must be a non-empty sequence of routes, got {routes!r}")
    out: list[tuple[Cell, ...]] = []
    seen: set[Cell] = set()
    for k, route in enumerate(routes):
        if not isinstance(route, (tuple, list)) or len(route) < 2:
            raise ValueError(f"routes[{k}]: must list at least 2 cells, got {route!r}")
        cells: list[Cell] = []
        for c in route:
            if (
                not isinstance(c, (tuple, list))
                or len(c) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in c)
            ):
                raise ValueError(f"routes[{k}]: cells must be integer pairs (x, y), got {c!r}")
            x, y = int(c[0]), int(c[1])
            if not (0 <= x < width and 0 <= y < height):
                raise ValueError(f"routes[{k}]: cell {(x, y)} lies outside the {width} x {height} grid")
            cells.append((x, y))
        if len(set(cells)) != len(cells):
            raise ValueError(f"routes[{k}]: cells must be distinct, got {cells}")
        steps = list(zip(cells, cells[1:] + cells[:1]))[: len(cells) if len(cells) > 2 else 1]
        for a, b in steps:
            if abs(a[0] - b[0]) + abs(a[1] - b[1]) != 1:
                raise ValueError(f"routes[{k}]: consecutive cells {a} and {b} are not 4-adjacent (the route is a cycle)")
        if seen & set(cells):
            raise ValueError(f"routes[{k}]: shares cell(s) {sorted(seen & set(cells))} with another route; routes must be disjoint")
        seen |= set(cells)
        out.append(tuple(cells))
    return tuple(out)


# ---- geometry ----------------------------------------------------------------------------
def segment_meets_cell(p: Point, q: Point, cell: Cell) -> bool:
    """Whether the segment ``pq`` meets the closed unit square of ``cell`` (Liang-Barsky clipping).

    :param p: segment start.
    :param q: segment end.
    :param cell: ``(x, y)``, the square ``[x, x+1] x [y, y+1]``.
    """
    t0, t1 = 0.0, 1.0
    d = (q[0] - p[0], q[1] - p[1])
    for axis in (0, 1):
        lo, hi = float(cell[axis]), float(cell[axis] + 1)
        if d[axis] == 0.0:
            if not (lo <= p[axis] <= hi):
                return False
            continue
        ta, tb = (lo - p[axis]) / d[axis], (hi - p[axis]) / d[axis]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 > t1:
            return False
    return True


def _point_segment_distance(x: np.ndarray, p: Point, q: Point) -> float:
    """Distance from point ``x`` to the segment ``pq``."""
    a, b = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    t = float(np.clip(np.dot(x - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0))
    return float(np.linalg.norm(x - (a + t * (b - a))))


def segment_cell_distance(p: Point, q: Point, cell: Cell) -> float:
    """Euclidean distance between the segment ``pq`` and the closed square of ``cell`` (0 if they meet).

    For disjoint convex sets in the plane the closest pair has a vertex of one of them in it, so the
    distance is the least of: the square's corners to the segment, the segment's ends to the square.

    :param p: segment start.
    :param q: segment end.
    :param cell: ``(x, y)``.
    """
    if segment_meets_cell(p, q, cell):
        return 0.0
    x, y = cell
    corners = np.array([[x, y], [x + 1, y], [x, y + 1], [x + 1, y + 1]], dtype=float)
    to_seg = min(_point_segment_distance(c, p, q) for c in corners)
    ends = np.array([p, q], dtype=float)
    nearest = np.clip(ends, [x, y], [x + 1, y + 1])
    to_box = float(np.min(np.linalg.norm(ends - nearest, axis=1)))
    return min(to_seg, to_box)


def cell_loss_db(floor: FactoryFloor, cell: Cell) -> float:
    """Link loss (dB) from a forklift standing in ``cell``: ``shadow_db`` on the LOS, ``near_db`` near it, else 0.

    :param floor: the floor.
    :param cell: ``(x, y)``.
    """
    dist = segment_cell_distance(floor.ap, floor.arm, cell)
    if dist == 0.0:
        return floor.shadow_db
    return floor.near_db if dist <= floor.near_radius else 0.0


def route_losses(floor: FactoryFloor) -> list[np.ndarray]:
    """Per forklift, the loss (dB) at each cell of its route.

    :param floor: the floor.
    """
    return [np.array([cell_loss_db(floor, c) for c in route]) for route in floor.routes]


def joint_positions(floor: FactoryFloor) -> np.ndarray:
    """``pos[s][k]``: route index of forklift ``k`` in joint state ``s`` (first forklift most significant).

    :param floor: the floor.
    """
    return np.array(list(product(*(range(n) for n in floor.route_lengths))), dtype=int).reshape(floor.n_states, floor.n_forklifts)


def joint_loss_db(floor: FactoryFloor) -> np.ndarray:
    """``loss_db[s] = sum_k loss_k(pos_k(s))``, shape ``(N,)``.

    :param floor: the floor.
    """
    losses = route_losses(floor)
    pos = joint_positions(floor)
    return np.sum([losses[k][pos[:, k]] for k in range(floor.n_forklifts)], axis=0)


def shadow_factor(floor: FactoryFloor) -> np.ndarray:
    """``psi(s) = 10 ** (-loss_db(s) / 20)`` in (0, 1], shape ``(N,)`` (the Rayleigh construction squares it).

    :param floor: the floor.
    """
    return 10.0 ** (-joint_loss_db(floor) / 20.0)


# ---- dynamics and cost ---------------------------------------------------------------------
def forklift_chain(n_cells: int, slip: float) -> np.ndarray:
    """One forklift on a cyclic route of ``n_cells``: ``P_k[a][i][j]``, shape ``(2, n, n)``.

    ``stay`` keeps the cell, ``advance`` goes to the next; with probability ``slip`` the other happens.

    :param n_cells: route length ``>= 2``.
    :param slip: in ``[0, 1)``.
    """
    keep = np.eye(n_cells)
    step = np.roll(keep, 1, axis=1)  # step[i][i+1 mod n] = 1
    return np.stack([(1.0 - slip) * keep + slip * step, (1.0 - slip) * step + slip * keep])


def joint_transitions(floor: FactoryFloor) -> np.ndarray:
    """``P[a][s][s'] = kron_k P_k[a_k]`` over joint actions ``a = (a_0, ..., a_{K-1})`` in base 2.

    :param floor: the floor.
    """
    chains = [forklift_chain(n, floor.slip) for n in floor.route_lengths]
    acts = product((STAY, ADVANCE), repeat=floor.n_forklifts)
    return np.stack([reduce(np.kron, [chains[k][a_k] for k, a_k in enumerate(a)]) for a in acts])


def joint_cost(floor: FactoryFloor) -> np.ndarray:
    """``c[s][a] = sum_k (idle_cost if a_k = stay else move_cost)``, shape ``(N, M)``.

    :param floor: the floor.
    """
    acts = np.array(list(product((STAY, ADVANCE), repeat=floor.n_forklifts)), dtype=int).reshape(floor.n_actions, floor.n_forklifts)
    per_action = np.where(acts == ADVANCE, floor.move_cost, floor.idle_cost).sum(axis=1)
    return np.tile(per_action, (floor.n_states, 1))
