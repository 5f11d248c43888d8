"""The oracle's branch and bound on several workers: rounds of open nodes expanded at once, on Ray.

**The search** (synchronous parallel best-first). Each round the driver (:func:`.bnb.best_first`) pops the
``batch`` best open nodes (fathoming as always), sends each to a worker, and the worker does all of that node's
work but polishing: it branches the node (reduced-cost and FBBT tightening, strong branching), bounds every child
(the node LPs) and repairs each child's relaxed point into a certified pair (:func:`expand`). The driver then
applies the answers **in the order it sent the nodes**: it counts the children as nodes, polishes a child's pair
when it beats the incumbent, and opens or fathoms each child by the same gap rule as the sequential loop. So the
result does not depend on which worker answers first: the same instance, options and number of workers give the
same search, node for node (barring the time limit). A round bounds up to ``2 batch`` nodes, so ``max_nodes`` may
be passed by fewer than ``2 batch``.

**Why the certificate is unchanged.** A worker computes exactly what the sequential driver computes for a node
(``branch``, ``bound`` and ``candidate`` of the same :class:`.bnb.NodeModel`, on a copy of the same relaxation),
only against the incumbent of the round's start: an older, larger incumbent only prunes less and skips fewer
repairs, so every bound stays valid and every returned pair is re-certified by :func:`sddc_gym.codesign.solve` as
before. What differs from the sequential search is the order of the nodes, hence the node count and, within the
gap, the incumbent.

**Why Ray** (no home-made scheduler): the project already ships it (:mod:`sddc_gym.ray_cluster`: a local Ray on
the loopback address, or a cluster at ``address``); an *actor* per worker keeps its HiGHS model and its copy of
the relaxation between rounds, so a round ships only the nodes (their boxes, relaxed points and warm-start bases,
as the checkpoint encodes them: :meth:`.bnb.SavableModel.encode`), not the LP. A process pool would rebuild the
model per task or need hand-written worker state.

:class:`SerialPool` runs the same rounds in this process: the reference the Ray pool is tested against.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .backend import gap_tolerance
from .budget import Budget
from .candidates import Candidate

__all__ = [
    "PER_WORKER",
    "Expansion",
    "NodePool",
    "RayPool",
    "SerialPool",
    "check_workers",
    "expand",
    "make_pool",
    "merge_boxes",
    "split_pass",
]


#: Nodes each Ray actor expands per round: two balance the actors better than one (rung 64 to 1e-3 on 2 idle cores,
#: 2 workers: 69.7 s wall against 74.7 and 77.8 s with one, the same 127 nodes; with the local search's start pair
#: 2, 4 and 8 expand the same 91 nodes in 70.1, 71.8 and 67.3 s; docs/oracle.md, "A local search ...").
PER_WORKER = 2


@dataclass(frozen=True)
class Expansion:
    """What expanding one open node gave.

    :param bounded: how many children were bounded (each is a node of the count, infeasible ones included).
    :param children: ``(child, lower bound, relaxed solution, repaired pair or None)`` of the feasible children,
        in the order :meth:`.bnb.NodeModel.branch` returned them; the pair only when it beat the incumbent it saw.
    """

    bounded: int
    children: list[tuple[Any, float, Any, Candidate | None]]


class NodePool(Protocol):
    """Where :func:`.bnb.best_first` expands its rounds of open nodes (:class:`SerialPool`, :class:`RayPool`)."""

    #: nodes per round
    batch: int

    def expand(
        self, tasks: Sequence[tuple[Any, Any, float]], ub: float, abs_gap: float, rel_gap: float, budget: Budget
    ) -> list[Expansion | None]:
        """One :class:`Expansion` per task (``None``: the node cannot be split), in the tasks' order.

        :param tasks: ``(node, its relaxed solution, its bound)``.
        :param ub: the incumbent's cost at the round's start.
        :param abs_gap: absolute gap of the fathoming rule.
        :param rel_gap: relative gap of the fathoming rule.
        :param budget: the solve's budget (each worker gets its remaining time).
        """
        ...

    def tighten(
        self, lo: np.ndarray, hi: np.ndarray, variables: np.ndarray, cut: float, work: int, budget: Budget
    ) -> tuple[np.ndarray, np.ndarray, int | None] | None:
        """One root OBBT pass split over the workers: the intersected box and the iterations left (``None``: empty).

        :param lo: the box's lower corner.
        :param hi: its upper corner.
        :param variables: the columns to bound.
        :param cut: the objective cutoff (the LP's scale).
        :param work: simplex iterations allowed in all.
        :param budget: the solve's budget.
        """
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


def check_workers(workers: Any, address: Any) -> None:
    """Refuse bad ``workers`` / ``address`` options in one line naming the option (before any Ray start).

    :param workers: an integer ``>= 1`` (``1``: the sequential driver, no Ray).
    :param address: ``None``, or a Ray address (``host:port``, ``ray://host:port``, ``auto``) with ``workers >= 2``.
    """
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"method_options: workers must be an integer >= 1, got {workers!r}")
    if address is None:
        return
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"method_options: address must be a Ray address (host:port, ray://host:port or auto), got {address!r}")
    if workers < 2:
        raise ValueError("method_options: address needs workers >= 2 (one worker runs the sequential driver, without Ray)")
    from ..ray_cluster import address_endpoint, ray_available

    try:
        address_endpoint(address)
    except ValueError as exc:
        raise ValueError(f"method_options: address {str(exc).split(': ', 1)[1]}") from None
    if not ray_available():
        raise ValueError('method_options: workers >= 2 needs Ray; install the ray extra: pip install -e ".[ray]"')


def make_pool(model: Any, make_model: Callable[[], Any], workers: int, address: str | None) -> NodePool | None:
    """The pool of ``workers`` (``None`` for one worker: the sequential driver).

    :param model: the driver's node model.
    :param make_model: a picklable ``() -> model`` for the workers.
    :param workers: ``>= 1``.
    :param address: a Ray cluster, or ``None`` (a local Ray).
    """
    if workers <= 1:
        return None
    if address is None:
        from ..ray_cluster import ray_available

        if not ray_available():
            raise ValueError('method_options: workers >= 2 needs Ray; install the ray extra: pip install -e ".[ray]"')
    return RayPool(model, make_model, int(workers), address, per_worker=PER_WORKER)


def split_pass(
    run_pass: Callable[[int, np.ndarray, int], tuple[np.ndarray, np.ndarray, int | None]], variables: np.ndarray, work: int, workers: int
) -> tuple[np.ndarray, np.ndarray, int | None] | None:
    """One OBBT pass split round-robin into ``workers`` chunks of ``work // workers`` iterations, boxes intersected.

    Each chunk's box contains every point of the root box costing at most the cutoff (the sequential argument, on the
    chunk's variables), so their intersection does too; the chunks see each other's tightenings only at the next pass.

    :param run_pass: ``(chunk index, its variables, its iterations) -> (lo, hi, iterations left or None)``.
    :param variables: the columns to bound.
    :param work: iterations in all.
    :param workers: chunks.
    """
    return merge_boxes([run_pass(i, variables[i::workers], work // workers) for i in range(workers)])


def merge_boxes(outs: Sequence[tuple[np.ndarray, np.ndarray, int | None]]) -> tuple[np.ndarray, np.ndarray, int | None] | None:
    """Intersect the chunks' boxes and add up their iterations left (``None``: a chunk proved the box empty).

    :param outs: ``(lo, hi, iterations left or None)`` per chunk.
    """
    lefts = [o[2] for o in outs]
    if any(left is None for left in lefts):
        return None
    lo = np.max([o[0] for o in outs], axis=0)
    hi = np.min([o[1] for o in outs], axis=0)
    return lo, hi, sum(int(left) for left in lefts if left is not None)


def expand(
    model: Any, node: Any, solution: Any, parent_lb: float, ub: float, abs_gap: float, rel_gap: float, budget: Budget
) -> Expansion | None:
    """Branch ``node``, bound its children and repair their relaxed points (what a worker does for one node).

    :param model: the node model (:class:`.bnb.NodeModel`).
    :param node: the open node.
    :param solution: its relaxed solution.
    :param parent_lb: its bound (a child's bound is at least this).
    :param ub: the incumbent's cost (lowered here by the pairs this expansion finds).
    :param abs_gap: absolute gap of the fathoming rule.
    :param rel_gap: relative gap.
    :param budget: bounds the node LPs.
    """
    children = model.branch(node, solution, ub)
    if children is None:
        return None
    out: list[tuple[Any, float, Any, Candidate | None]] = []
    for child in children:
        res = model.bound(child, budget)
        if res is None:
            continue
        lb, sol = max(res[0], parent_lb), res[1]
        cand = None
        if lb < ub - gap_tolerance(ub, abs_gap, rel_gap):
            cand = model.candidate(sol, ub)
            if cand is not None and cand.cost < ub - 1e-15:
                ub = cand.cost
            else:
                cand = None
        out.append((child, lb, sol, cand))
    return Expansion(len(children), out)


class SerialPool:
    """The rounds of :class:`RayPool` run in this process, one node after the other (tests, and ``batch`` studies).

    :param model: the node model.
    :param batch: nodes per round, ``>= 1``.
    """

    def __init__(self, model: Any, batch: int) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise ValueError(f"batch: must be an integer >= 1, got {batch!r}")
        self.model, self.batch = model, batch

    def expand(
        self, tasks: Sequence[tuple[Any, Any, float]], ub: float, abs_gap: float, rel_gap: float, budget: Budget
    ) -> list[Expansion | None]:
        """See :meth:`NodePool.expand` (each task sees the round's ``ub``, as on Ray)."""
        return [expand(self.model, node, sol, lb, ub, abs_gap, rel_gap, budget) for node, sol, lb in tasks]

    def tighten(
        self, lo: np.ndarray, hi: np.ndarray, variables: np.ndarray, cut: float, work: int, budget: Budget
    ) -> tuple[np.ndarray, np.ndarray, int | None] | None:
        """See :meth:`NodePool.tighten` (the chunks one after the other, each from the pass's box)."""

        def run_pass(i: int, chunk: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray, int | None]:
            a, b = lo.copy(), hi.copy()
            return a, b, self.model.obbt_pass(a, b, chunk, cut, iterations, budget)

        return split_pass(run_pass, variables, work, self.batch)

    def close(self) -> None:
        """Nothing to release."""


class _Worker:
    """A Ray actor: one copy of the node model (its HiGHS LP kept between rounds)."""

    def __init__(self, make_model: Callable[[], Any]) -> None:
        self.model = make_model()

    def obbt_pass(
        self, lo: np.ndarray, hi: np.ndarray, chunk: np.ndarray, cut: float, work: int, seconds: float
    ) -> tuple[np.ndarray, np.ndarray, int | None]:
        lo, hi = lo.copy(), hi.copy()  # Ray hands over read-only arrays
        return lo, hi, self.model.obbt_pass(lo, hi, chunk, cut, work, Budget(seconds))

    def expand(
        self, arrays: dict[str, np.ndarray], bounds: list[float], ub: float, abs_gap: float, rel_gap: float, seconds: float
    ) -> list[Any]:
        budget = Budget(seconds)
        self.model.budget = budget  # strong branching and the repair check the budget too
        entries = self.model.decode(arrays, len(bounds))
        answers: list[Any] = []
        for (node, sol), lb in zip(entries, bounds, strict=True):
            res = expand(self.model, node, sol, lb, ub, abs_gap, rel_gap, budget)
            if res is None:
                answers.append(None)
                continue
            kids = [(child, s) for child, _, s, _ in res.children]
            answers.append((res.bounded, self.model.encode(kids), [c[1] for c in res.children], [c[3] for c in res.children]))
        return answers


class RayPool:
    """Rounds of ``workers x per_worker`` nodes on ``workers`` Ray actors (see the module docstring).

    :param model: the driver's node model (encodes the nodes it sends and decodes the children).
    :param make_model: a picklable ``() -> model`` building the same model in a worker.
    :param workers: actors, ``>= 1`` (one CPU each).
    :param address: a Ray cluster (``None``: a local Ray with ``workers`` CPUs, loopback only).
    :param per_worker: nodes each actor expands per round, ``>= 1``.
    """

    def __init__(self, model: Any, make_model: Callable[[], Any], workers: int, address: str | None = None, per_worker: int = 1) -> None:
        from ..ray_cluster import start_ray

        self.model, self.batch = model, int(workers) * int(per_worker)
        self._started = start_ray(int(workers), address)
        import ray

        actor = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        factory = ray.put(make_model)
        self.actors = [actor.remote(factory) for _ in range(int(workers))]

    def expand(
        self, tasks: Sequence[tuple[Any, Any, float]], ub: float, abs_gap: float, rel_gap: float, budget: Budget
    ) -> list[Expansion | None]:
        """See :meth:`NodePool.expand`: task ``i`` goes to actor ``i mod workers``."""
        import ray

        seconds, k = budget.remaining(), len(self.actors)
        groups = [list(tasks[i::k]) for i in range(k)]
        refs = [
            a.expand.remote(self.model.encode([(n, s) for n, s, _ in g]), [lb for _, _, lb in g], ub, abs_gap, rel_gap, seconds)
            for a, g in zip(self.actors, groups, strict=True)
            if g
        ]
        answers = ray.get(refs)
        out: list[Expansion | None] = []
        for i in range(len(tasks)):
            res = answers[i % k][i // k]
            if res is None:
                out.append(None)
                continue
            bounded, arrays, bounds, cands = res
            kids = self.model.decode(arrays, len(bounds))
            out.append(Expansion(bounded, [(child, lb, sol, c) for (child, sol), lb, c in zip(kids, bounds, cands, strict=True)]))
        return out

    def tighten(
        self, lo: np.ndarray, hi: np.ndarray, variables: np.ndarray, cut: float, work: int, budget: Budget
    ) -> tuple[np.ndarray, np.ndarray, int | None] | None:
        """See :meth:`NodePool.tighten`: chunk ``i`` on actor ``i``, all at once (:func:`split_pass`'s chunks)."""
        import ray

        seconds, k = budget.remaining(), len(self.actors)
        refs = [a.obbt_pass.remote(lo, hi, variables[i::k], cut, work // k, seconds) for i, a in enumerate(self.actors)]
        return merge_boxes(ray.get(refs))

    def close(self) -> None:
        """Stop the actors (and the local Ray this pool started)."""
        import ray

        for a in self.actors:
            ray.kill(a)
        self.actors = []
        if self._started:
            from ..ray_cluster import stop_ray

            stop_ray()
