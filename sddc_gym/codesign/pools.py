"""The remote workers of the parallel branch and bound (:mod:`.parallel`): spawned processes on one machine, Ray
actors on a cluster.

A worker beyond the driver keeps its HiGHS model and its copy of the relaxation between rounds (:class:`_Worker`),
so a round ships only the nodes. :class:`_RemotePool` holds what both transports share: the driver as worker 0,
the start in a background thread, the fixed share of each task, the restarts handed to whoever is free.
:class:`ProcessPool` (one-process :class:`concurrent.futures.ProcessPoolExecutor` per worker) is the default on one
machine; :class:`RayPool` runs on the Ray cluster at ``address`` (or on a local Ray, for tests and comparisons).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from .budget import Budget
from .candidates import Candidate
from .local_search import restart
from .parallel import PER_WORKER, Expansion, NodePool, expand, merge_boxes

__all__ = ["MAIN_GUARD", "ProcessPool", "RayPool", "WorkerLost", "make_pool"]


#: Why a spawned process may exit while starting (it imports the caller's script, which solves again).
MAIN_GUARD = (
    "workers: a worker process exited while starting; a script that solves on several workers must keep its work under "
    'if __name__ == "__main__": (the worker processes import the script)'
)


class WorkerLost(RuntimeError):
    """A worker process or actor ended during the solve (killed, out of memory); the last checkpoint is kept."""


class _Worker:
    """A remote worker's state: one copy of the node model (its HiGHS LP kept between rounds), built by :meth:`load`.

    A Ray actor of :class:`RayPool`, or the module-level instance of a :class:`ProcessPool` process.
    """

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


class _RemotePool:
    """Rounds of ``workers x per_worker`` nodes on this process (worker 0) and ``workers - 1`` remote workers.

    This process runs its own share of a round (the tasks ``i`` with ``i mod workers == 0``, OBBT chunk 0) while
    the remote workers run theirs, so no core waits on the others idle. The remote workers start in a background
    thread as soon as the pool exists, before there is a node model, so the caller's presolve runs beside their
    start; :meth:`attach` then hands the model over (each worker builds its copy) and every other call needs it.
    Every call to the workers goes through that one thread, and each worker runs its calls in the order they were
    sent, so a worker has its model before its first node. A round's and an OBBT pass's shares are fixed by the
    task's index, not by who is free first, so the search does not depend on timing; the start pair's restarts go
    to whoever is free (:meth:`restarts`), since each one's pair depends only on its index.

    Subclasses give the transport: :meth:`_start` (the workers), :meth:`_call` (a method call on one, as a
    :class:`concurrent.futures.Future`), :meth:`_share` and :meth:`_stop`.

    :param workers: workers, ``>= 2``.
    :param per_worker: nodes each worker expands per round, ``>= 1``.
    """

    def __init__(self, workers: int, per_worker: int = 1) -> None:
        self.model: Any = None
        self.workers, self.batch = int(workers), int(workers) * int(per_worker)
        # one thread: calls submitted to it run after the start, in order, while this process works on its share
        self._thread = ThreadPoolExecutor(1, thread_name_prefix="sddc-pool-start")
        self._actors = self._thread.submit(self._start)

    def _start(self) -> list[Any]:
        """Start the ``workers - 1`` remote workers (no model yet); their handles."""
        raise NotImplementedError

    def _call(self, actor: Any, method: str, *args: Any) -> Future[Any]:
        """``actor``'s :class:`_Worker` method ``method`` on ``args``, its answer as a future."""
        raise NotImplementedError

    def _share(self, obj: Any) -> Any:
        """``obj`` as it is best sent to every worker (Ray: once into its object store)."""
        return obj

    def _stop(self, actors: list[Any]) -> None:
        """Release the workers (called once, in :meth:`close`)."""
        raise NotImplementedError

    #: the transport's errors that mean a worker is gone
    _lost: tuple[type[BaseException], ...] = ()

    def _result(self, future: Future[Any]) -> Any:
        """``future``'s answer; a worker gone is one :class:`WorkerLost` line.

        Used on a call's answer and on the start thread's sending (where a broken process pool raises at once).
        """
        try:
            return future.result()
        except self._lost as exc:
            raise WorkerLost(
                f"workers: a worker ended during the solve ({type(exc).__name__}); resume from a checkpoint with --resume"
            ) from None

    def attach(self, model: Any, make_model: Callable[[], Any]) -> None:
        """Hand the node model over: this process's ``model``, and ``make_model`` for the workers to build theirs.

        Nothing here waits for the workers.

        :param model: the driver's node model (encodes the nodes it sends and decodes the children).
        :param make_model: a picklable ``() -> model`` building the same model in a worker.
        """
        self.model = model

        def load(actors: list[Any]) -> list[Any]:
            factory = self._share(make_model)
            return [self._call(a, "load", factory) for a in actors]

        self._on_actors(load)

    def _on_actors(self, call: Callable[[list[Any]], list[Future[Any]]]) -> Future[list[Future[Any]]]:
        """Run ``call(actors)`` (it sends calls) once the workers exist, in the start thread; its futures.

        Sending from the start thread lets this process run its own share at once, workers ready or not; the
        answers are awaited only after that share.
        """
        return self._thread.submit(lambda: call(self._actors.result()))

    def expand(
        self, tasks: Sequence[tuple[Any, Any, float]], ub: float, abs_gap: float, rel_gap: float, budget: Budget
    ) -> list[Expansion | None]:
        """See :meth:`NodePool.expand`: task ``i`` goes to worker ``i mod workers`` (worker 0: this process)."""
        seconds, k = budget.remaining(), self.workers
        groups = [list(tasks[i::k]) for i in range(k)]
        sent = [(self.model.encode([(n, s) for n, s, _ in g]), [lb for _, _, lb in g]) for g in groups[1:]]
        pending = self._on_actors(
            lambda actors: [
                self._call(a, "expand", arrays, bounds, ub, abs_gap, rel_gap, seconds)
                for a, (arrays, bounds) in zip(actors, sent, strict=True)
            ]
        )
        mine = [expand(self.model, node, sol, lb, ub, abs_gap, rel_gap, budget) for node, sol, lb in groups[0]]
        answers = [mine, *([self._decode(res) for res in self._result(f)] for f in self._result(pending))]
        return [answers[i % k][i // k] for i in range(len(tasks))]

    def _decode(self, res: Any) -> Expansion | None:
        """A worker's answer for one node as an :class:`Expansion`."""
        if res is None:
            return None
        bounded, arrays, bounds, cands = res
        kids = self.model.decode(arrays, len(bounds))
        return Expansion(bounded, [(child, lb, sol, c) for (child, sol), lb, c in zip(kids, bounds, cands, strict=True)])

    def tighten(
        self, lo: np.ndarray, hi: np.ndarray, variables: np.ndarray, cut: float, work: int, budget: Budget
    ) -> tuple[np.ndarray, np.ndarray, int | None] | None:
        """See :meth:`NodePool.tighten`: chunk ``i`` on worker ``i`` (:func:`split_pass`'s chunks; chunk 0 here)."""
        seconds, k = budget.remaining(), self.workers
        chunks = [variables[i::k] for i in range(k)]
        pending = self._on_actors(
            lambda actors: [self._call(a, "obbt_pass", lo, hi, c, cut, work // k, seconds) for a, c in zip(actors, chunks[1:], strict=True)]
        )
        a, b = lo.copy(), hi.copy()
        mine = (a, b, self.model.obbt_pass(a, b, chunks[0], cut, work // k, budget))
        return merge_boxes([mine, *(self._result(f) for f in self._result(pending))])

    def restarts(self, cand: Candidate, indices: Sequence[int], budget: Budget) -> list[Candidate | None]:
        """See :meth:`NodePool.restarts`: this process takes indices from the front, the workers from the back.

        Restarts vary much in length (rung 128: 1.6-40 s) and the workers may still be starting, so they are handed
        out one at a time to whoever is free; each restart's pair depends only on its index, so the answer does not
        depend on who ran which.
        """
        todo, lock = list(indices), threading.Lock()
        found: dict[int, Candidate | None] = {}

        def take(front: bool) -> int | None:
            with lock:
                return (todo.pop(0) if front else todo.pop()) if todo else None

        def feed(actors: list[Any]) -> list[Future[Any]]:  # in the start thread: one restart in flight per worker
            running: dict[Future[Any], tuple[Any, int]] = {}

            def submit(actor: Any) -> None:
                i = take(False)
                if i is not None:
                    running[self._call(actor, "restarts", cand, [i], budget.remaining())] = (actor, i)

            for actor in actors:
                submit(actor)
            while running:
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for f in done:
                    actor, i = running.pop(f)
                    found[i] = self._result(f)[0]
                    submit(actor)
            return []

        pending = self._on_actors(feed)
        while (i := take(True)) is not None:
            if pending.done():  # a worker lost: say so now, not after running the rest here
                self._result(pending)
            found[i] = restart(self.model.inst, cand, i, budget)
        self._result(pending)
        return [found[i] for i in indices]

    def close(self) -> None:
        """Release the workers (after a start still under way); the start thread ends once its calls have."""
        self._stop(self._actors.result() if self._actors.exception() is None else [])
        self._thread.shutdown(wait=False)


#: The remote worker of this process, when it is a :class:`ProcessPool` worker.
_PROCESS_WORKER = _Worker()


def _exit_with_parent() -> None:
    """Initializer of a :class:`ProcessPool` process: it ends as soon as the solving process does, even killed by
    SIGKILL (its pipes stay open in the worker itself, so it would otherwise wait forever)."""
    import multiprocessing as mp
    import multiprocessing.connection
    import os

    parent = mp.parent_process()
    if parent is None:  # pragma: no cover - always set in a spawned process
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="sddc-exit-with-parent", daemon=True).start()


def _in_process_worker(method: str, *args: Any) -> Any:
    """Run :class:`_Worker` ``method`` in a :class:`ProcessPool` worker process (its one worker)."""
    return getattr(_PROCESS_WORKER, method)(*args)


class ProcessPool(_RemotePool):
    """The rounds on this process and ``workers - 1`` spawned processes of this machine (the default local pool).

    Each remote worker is a one-process :class:`concurrent.futures.ProcessPoolExecutor`: one process, which runs its
    calls in the order they were sent and keeps its model between them (module state), so a worker is an actor
    without an actor framework. Why not a local Ray (docs/oracle.md, "Spawned processes, not a local Ray, on one
    machine"): getting one Ray actor ready costs the machine 5.3-6.8 s of CPU (GCS, raylet, agents, the worker's
    imports) against 0.7 s for one spawned process, and on 2 cores that CPU is taken from the search. The processes
    are spawned (not forked: the driver has threads and HiGHS state) with one BLAS/OpenMP thread each
    (:data:`.ray_cluster.WORKER_ENV`), and talk to this process through pipes only, no network. Spawned processes
    import the caller's script as ``__mp_main__``: a script that solves on several workers keeps its work under
    ``if __name__ == "__main__":`` (the ``python -m sddc_gym.codesign`` CLI does).

    :param workers: workers, ``>= 2`` (this process and ``workers - 1`` processes).
    :param per_worker: nodes each worker expands per round, ``>= 1``.
    """

    _lost = (BrokenProcessPool,)

    def _start(self) -> list[Any]:
        """Spawn the processes now, each with one thread, and wait until each answers."""
        import multiprocessing as mp
        import os

        from ..ray_cluster import worker_environ

        context = mp.get_context("spawn")
        actors = [ProcessPoolExecutor(1, mp_context=context, initializer=_exit_with_parent) for _ in range(self.workers - 1)]
        with worker_environ():  # the processes start at their first call and take this environment
            ready = [a.submit(os.getpid) for a in actors]
        try:
            for f in ready:
                f.result()
        except BrokenProcessPool:
            self._stop(actors)
            raise RuntimeError(MAIN_GUARD) from None
        return actors

    def _call(self, actor: Any, method: str, *args: Any) -> Future[Any]:
        return actor.submit(_in_process_worker, method, *args)

    def _stop(self, actors: list[Any]) -> None:
        for a in actors:
            a.shutdown(wait=False, cancel_futures=True)


class RayPool(_RemotePool):
    """The rounds on this process and ``workers - 1`` Ray actors: a Ray cluster (``address``), or a local Ray.

    :func:`make_pool` uses it for a cluster; on one machine :class:`ProcessPool` starts faster.

    :param workers: workers, ``>= 2`` (this process and ``workers - 1`` actors of one CPU each).
    :param address: a Ray cluster (``None``: a local Ray with ``workers - 1`` CPUs, loopback only).
    :param per_worker: nodes each worker expands per round, ``>= 1``.
    """

    def __init__(self, workers: int, address: str | None = None, per_worker: int = 1) -> None:
        self._address, self._started = address, False
        super().__init__(workers, per_worker)

    def _start(self) -> list[Any]:
        """Connect to Ray (start a local one) and create the actors (no model yet: :meth:`attach`)."""
        from ..ray_cluster import start_ray

        self._started = start_ray(self.workers - 1, self._address)
        import ray

        self._lost = (ray.exceptions.RayActorError,)
        actor = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        return [actor.remote() for _ in range(self.workers - 1)]

    def _call(self, actor: Any, method: str, *args: Any) -> Future[Any]:
        return getattr(actor, method).remote(*args).future()

    def _share(self, obj: Any) -> Any:
        import ray

        return ray.put(obj)

    def _stop(self, actors: list[Any]) -> None:
        """Kill the actors and let a local Ray this pool started shut down in the background.

        The shutdown (1.4 s on 2 cores) runs in the thread that started Ray (:func:`.ray_cluster.stop_ray_in`): the
        solve returns its answer meanwhile, and the next start of Ray, or the process's exit, waits for it.
        """
        import ray

        for a in actors:
            ray.kill(a)
        if self._started:  # also when the actors failed to start
            from ..ray_cluster import stop_ray_in

            stop_ray_in(self._thread)


def make_pool(workers: int, address: str | None) -> NodePool | None:
    """The pool of ``workers`` (``None`` for one worker: the sequential driver), starting at once.

    On one machine (``address=None``) the workers are spawned processes (:class:`ProcessPool`); with ``address``
    they are actors of that Ray cluster (:class:`RayPool`). The workers start in the background as soon as the
    pool exists, so the caller creates it before its own presolve and hands the node model over with
    :meth:`.parallel.NodePool.attach` once it has one.

    :param workers: ``>= 1``.
    :param address: a Ray cluster, or ``None`` (processes of this machine).
    """
    if workers <= 1:
        return None
    if address is None:
        import multiprocessing as mp

        if getattr(mp.current_process(), "_inheriting", False):  # multiprocessing's own test: importing the main script
            raise RuntimeError(MAIN_GUARD)
        return ProcessPool(int(workers), per_worker=PER_WORKER)
    return RayPool(int(workers), address, per_worker=PER_WORKER)
