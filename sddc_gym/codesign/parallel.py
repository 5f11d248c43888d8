"""The oracle's branch and bound on several workers: rounds of open nodes expanded at once.

**The search** (synchronous parallel best-first). Each round the driver (:func:`.bnb.best_first`) pops the
``batch`` best open nodes (fathoming as always), sends each to a worker (the driver's own process is worker 0,
spawned processes or Ray actors the others), and the worker does all of that node's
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

**Where the workers run** (no home-made scheduler). A worker beyond the driver keeps its HiGHS model and its copy
of the relaxation between rounds, so a round ships only the nodes (their boxes, relaxed points and warm-start
bases, as the checkpoint encodes them: :meth:`.bnb.SavableModel.encode`), not the LP. On one machine each such
worker is a one-process :class:`concurrent.futures.ProcessPoolExecutor` (:class:`.pools.ProcessPool`: the standard
library's executor does the queueing; the worker's model is module state of its process); on a cluster it is a
Ray actor (:class:`.pools.RayPool`, through :mod:`sddc_gym.ray_cluster`, the project's Ray connection). A local Ray
would work too but costs the machine 5-7 s of CPU to start (docs/oracle.md).

:class:`SerialPool` runs the same rounds in this process: the reference both pools are tested against.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .backend import gap_tolerance
from .budget import Budget
from .candidates import Candidate
from .local_search import restart

__all__ = [
    "PER_WORKER",
    "Expansion",
    "NodePool",
    "SerialPool",
    "check_workers",
    "expand",
    "merge_boxes",
    "split_pass",
]


#: Nodes each worker expands per round: two balance the actors better than one (rung 64 to 1e-3 on 2 idle cores,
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
    """Where :func:`.bnb.best_first` expands its rounds of open nodes (:class:`SerialPool`, :class:`.pools.ProcessPool`, :class:`.pools.RayPool`)."""

    #: nodes per round
    batch: int

    def attach(self, model: Any, make_model: Callable[[], Any]) -> None:
        """Hand the node model over, before any other call (the pool may be created before there is one).

        :param model: the driver's node model.
        :param make_model: a picklable ``() -> model`` for workers in other processes.
        """
        ...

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

    def restarts(self, cand: Candidate, indices: Sequence[int], budget: Budget) -> list[Candidate | None]:
        """:func:`.local_search.restart` of ``cand`` for each index, spread over the workers, in the indices' order.

        :param cand: the start pair.
        :param indices: the restarts to run.
        :param budget: the solve's budget (each worker gets its remaining time).
        """
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


def check_workers(workers: Any, address: Any) -> None:
    """Refuse bad ``workers`` / ``address`` options in one line naming the option (before any worker starts).

    :param workers: an integer ``>= 1`` (``1``: the sequential driver, no other process).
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
        raise ValueError('method_options: address needs Ray; install the ray extra: pip install -e ".[ray]"')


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
    """The rounds of the remote pools (:mod:`.pools`) run in this process, one node after the other (tests, and ``batch`` studies).

    :param model: the node model (``None``: given later by :meth:`attach`, as :func:`.pools.make_pool`'s pools are).
    :param batch: nodes per round, ``>= 1``.
    :param chunks: chunks of each OBBT pass, ``>= 1`` (``None``: ``batch``; the remote pools use their workers).
    """

    def __init__(self, model: Any, batch: int, chunks: int | None = None) -> None:
        for name, value in (("batch", batch), ("chunks", batch if chunks is None else chunks)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
        self.model, self.batch = model, batch
        self.chunks = batch if chunks is None else chunks

    def attach(self, model: Any, make_model: Callable[[], Any]) -> None:
        """See :meth:`NodePool.attach` (this process's model serves every round)."""
        self.model = model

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

        return split_pass(run_pass, variables, work, self.chunks)

    def restarts(self, cand: Candidate, indices: Sequence[int], budget: Budget) -> list[Candidate | None]:
        """See :meth:`NodePool.restarts` (one after the other)."""
        return [restart(self.model.inst, cand, i, budget) for i in indices]

    def close(self) -> None:
        """Nothing to release."""
