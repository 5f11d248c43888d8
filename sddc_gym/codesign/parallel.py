"""The oracle's branch and bound on several workers: rounds of open nodes expanded at once, on Ray.

**The search** (synchronous parallel best-first). Each round the driver (:func:`.bnb.best_first`) pops the
``batch`` best open nodes (fathoming as always), sends each to a worker (the driver's own process is worker 0,
Ray actors the others), and the worker does all of that node's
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
the loopback address, or a cluster at ``address``); an *actor* per worker beyond the driver keeps its HiGHS model and its copy of
the relaxation between rounds, so a round ships only the nodes (their boxes, relaxed points and warm-start bases,
as the checkpoint encodes them: :meth:`.bnb.SavableModel.encode`), not the LP. A process pool would rebuild the
model per task or need hand-written worker state.

:class:`SerialPool` runs the same rounds in this process: the reference the Ray pool is tested against.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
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
    "RayPool",
    "SerialPool",
    "check_workers",
    "expand",
    "make_pool",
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
    """Where :func:`.bnb.best_first` expands its rounds of open nodes (:class:`SerialPool`, :class:`RayPool`)."""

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


def make_pool(workers: int, address: str | None) -> NodePool | None:
    """The pool of ``workers`` (``None`` for one worker: the sequential driver), starting at once.

    Ray and the actors start in the background as soon as the pool exists, so the caller creates it before its own
    presolve and hands the node model over with :meth:`NodePool.attach` once it has one.

    :param workers: ``>= 1``.
    :param address: a Ray cluster, or ``None`` (a local Ray).
    """
    if workers <= 1:
        return None
    if address is None:
        from ..ray_cluster import ray_available

        if not ray_available():
            raise ValueError('method_options: workers >= 2 needs Ray; install the ray extra: pip install -e ".[ray]"')
    return RayPool(int(workers), address, per_worker=PER_WORKER)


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

    :param model: the node model (``None``: given later by :meth:`attach`, as :func:`make_pool`'s pools are).
    :param batch: nodes per round, ``>= 1``.
    :param chunks: chunks of each OBBT pass, ``>= 1`` (``None``: ``batch``; :class:`RayPool` uses its workers).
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


class _Worker:
    """A Ray actor: one copy of the node model (its HiGHS LP kept between rounds), built by :meth:`load`."""

    def __init__(self) -> None:
        self.model: Any = None

    def load(self, make_model: Callable[[], Any]) -> None:
        self.model = make_model()

    def obbt_pass(
        self, lo: np.ndarray, hi: np.ndarray, chunk: np.ndarray, cut: float, work: int, seconds: float
    ) -> tuple[np.ndarray, np.ndarray, int | None]:
        lo, hi = lo.copy(), hi.copy()  # Ray hands over read-only arrays
        return lo, hi, self.model.obbt_pass(lo, hi, chunk, cut, work, Budget(seconds))

    def restarts(self, cand: Candidate, indices: list[int], seconds: float) -> list[Candidate | None]:
        budget = Budget(seconds)
        return [restart(self.model.inst, cand, i, budget) for i in indices]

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
    """Rounds of ``workers x per_worker`` nodes on ``workers`` workers: this process and ``workers - 1`` Ray actors.

    This process is worker 0: it runs its own share of a round (the tasks ``i`` with ``i mod workers == 0``, OBBT
    chunk 0) while the actors run theirs, so no core waits on the others idle. Ray starts in a background thread
    (``ray.init`` and the actors' imports, 5 s on 2 idle cores) as soon as the pool exists, before there is a node
    model, so the caller's presolve runs beside it; :meth:`attach` then hands the model over (the actors build
    their copies in the background) and every other call needs it. A round's
    and an OBBT pass's shares are fixed by the task's index, not by who is free first, so the search does not depend
    on timing; the start pair's restarts go to whoever is free (:meth:`restarts`), since each one's pair depends only
    on its index.

    :param workers: workers, ``>= 2`` (this process and ``workers - 1`` actors of one CPU each).
    :param address: a Ray cluster (``None``: a local Ray with ``workers - 1`` CPUs, loopback only).
    :param per_worker: nodes each worker expands per round, ``>= 1``.
    """

    def __init__(self, workers: int, address: str | None = None, per_worker: int = 1) -> None:
        self.model: Any = None
        self.workers, self.batch = int(workers), int(workers) * int(per_worker)
        self._started = False
        # one thread: calls submitted to it run after the start, in order, while this process works on its share
        self._thread = ThreadPoolExecutor(1, thread_name_prefix="sddc-ray-start")
        self._actors = self._thread.submit(self._start, address)

    def _start(self, address: str | None) -> list[Any]:
        """Connect to Ray (start a local one) and create the actors (no model yet: :meth:`attach`)."""
        from ..ray_cluster import start_ray

        self._started = start_ray(self.workers - 1, address)
        import ray

        actor = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        return [actor.remote() for _ in range(self.workers - 1)]

    def attach(self, model: Any, make_model: Callable[[], Any]) -> None:
        """Hand the node model over: this process's ``model``, and ``make_model`` for the actors to build theirs.

        The actors run their calls in the order the start thread submits them, so each builds its model before the
        first node, OBBT chunk or restart it is sent; nothing here waits for them.

        :param model: the driver's node model (encodes the nodes it sends and decodes the children).
        :param make_model: a picklable ``() -> model`` building the same model in a worker.
        """
        import ray

        self.model = model

        def load(actors: list[Any]) -> list[Any]:
            factory = ray.put(make_model)
            return [a.load.remote(factory) for a in actors]

        self._on_actors(load)

    def _on_actors(self, call: Callable[[list[Any]], list[Any]]) -> Future[list[Any]]:
        """Run ``call(actors)`` (it submits tasks) once the actors exist, in the start thread; its object refs.

        Submitting from the start thread lets this process run its own share at once, Ray ready or not; the
        results are awaited only after that share.
        """
        return self._thread.submit(lambda: call(self._actors.result()))

    def expand(
        self, tasks: Sequence[tuple[Any, Any, float]], ub: float, abs_gap: float, rel_gap: float, budget: Budget
    ) -> list[Expansion | None]:
        """See :meth:`NodePool.expand`: task ``i`` goes to worker ``i mod workers`` (worker 0: this process)."""
        import ray

        seconds, k = budget.remaining(), self.workers
        groups = [list(tasks[i::k]) for i in range(k)]
        sent = [(self.model.encode([(n, s) for n, s, _ in g]), [lb for _, _, lb in g]) for g in groups[1:]]
        pending = self._on_actors(
            lambda actors: [
                a.expand.remote(arrays, bounds, ub, abs_gap, rel_gap, seconds) for a, (arrays, bounds) in zip(actors, sent, strict=True)
            ]
        )
        mine = [expand(self.model, node, sol, lb, ub, abs_gap, rel_gap, budget) for node, sol, lb in groups[0]]
        answers = [mine, *([self._decode(res) for res in group] for group in ray.get(pending.result()))]
        return [answers[i % k][i // k] for i in range(len(tasks))]

    def _decode(self, res: Any) -> Expansion | None:
        """An actor's answer for one node as an :class:`Expansion`."""
        if res is None:
            return None
        bounded, arrays, bounds, cands = res
        kids = self.model.decode(arrays, len(bounds))
        return Expansion(bounded, [(child, lb, sol, c) for (child, sol), lb, c in zip(kids, bounds, cands, strict=True)])

    def tighten(
        self, lo: np.ndarray, hi: np.ndarray, variables: np.ndarray, cut: float, work: int, budget: Budget
    ) -> tuple[np.ndarray, np.ndarray, int | None] | None:
        """See :meth:`NodePool.tighten`: chunk ``i`` on worker ``i`` (:func:`split_pass`'s chunks; chunk 0 here)."""
        import ray

        seconds, k = budget.remaining(), self.workers
        chunks = [variables[i::k] for i in range(k)]
        pending = self._on_actors(
            lambda actors: [a.obbt_pass.remote(lo, hi, c, cut, work // k, seconds) for a, c in zip(actors, chunks[1:], strict=True)]
        )
        a, b = lo.copy(), hi.copy()
        mine = (a, b, self.model.obbt_pass(a, b, chunks[0], cut, work // k, budget))
        return merge_boxes([mine, *ray.get(pending.result())])

    def restarts(self, cand: Candidate, indices: Sequence[int], budget: Budget) -> list[Candidate | None]:
        """See :meth:`NodePool.restarts`: this process takes indices from the front, the actors from the back.

        Restarts vary much in length (rung 128: 1.6-40 s) and the actors may still be starting, so they are handed
        out one at a time to whoever is free; each restart's pair depends only on its index, so the answer does not
        depend on who ran which.
        """
        import ray

        todo, lock = list(indices), threading.Lock()
        found: dict[int, Candidate | None] = {}

        def take(front: bool) -> int | None:
            with lock:
                return (todo.pop(0) if front else todo.pop()) if todo else None

        def feed(actors: list[Any]) -> list[Any]:  # in the start thread: one restart in flight per actor
            running: dict[Any, tuple[Any, int]] = {}

            def submit(actor: Any) -> None:
                i = take(False)
                if i is not None:
                    running[actor.restarts.remote(cand, [i], budget.remaining())] = (actor, i)

            for actor in actors:
                submit(actor)
            while running:
                done, _ = ray.wait(list(running), num_returns=1)
                actor, i = running.pop(done[0])
                found[i] = ray.get(done[0])[0]
                submit(actor)
            return []

        pending = self._on_actors(feed)
        while (i := take(True)) is not None:
            found[i] = restart(self.model.inst, cand, i, budget)
        pending.result()
        return [found[i] for i in indices]

    def close(self) -> None:
        """Stop the actors and let the local Ray this pool started shut down in the background; waits for a start
        still under way.

        The shutdown (1.4 s on 2 cores) runs in the thread that started Ray (:func:`.ray_cluster.stop_ray_in`): the
        solve returns its answer meanwhile, and the next start of Ray, or the process's exit, waits for it.
        """
        if self._actors.exception() is None:
            import ray

            for a in self._actors.result():
                ray.kill(a)
        if self._started:
            from ..ray_cluster import stop_ray_in

            stop_ray_in(self._thread)
        self._thread.shutdown(wait=False)
