"""Run independent tasks (training runs, per-run evaluations) on local processes or on Ray.

:func:`run_tasks` maps a picklable function over a list of items and returns one
:class:`TaskOutcome` per item, in the items' order, whatever the backend:

* ``"process"``: ``workers`` spawned processes (``ProcessPoolExecutor``), or this process when
  ``workers <= 1``;
* ``"ray"``: a LOCAL Ray started here, or the cluster at ``address`` (the connection, its loopback
  settings and the address probe are :mod:`sddc_gym.ray_cluster`'s); one CPU per task, no retries (a
  retried training run would find its own half-written folder).

Every task runs with one torch/OpenMP thread (:func:`limit_threads`), so a task computes the same
numbers on either backend. A task that raises does not stop the others: its outcome carries the
error (``"ValueError: ..."``, one line) and the others' results are kept. A tqdm bar counts the
finished tasks. Ray needs the ``ray`` extra (``pip install -e ".[ray]"``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from tqdm.auto import tqdm

from sddc_gym.ray_cluster import (
    CONNECT_TIMEOUT,
    LOOPBACK_ENV,
    WORKER_ENV,
    address_endpoint,
    local_ray_kwargs,
    probe_address,
    ray_available,
    start_ray,
    stop_ray,
)

# re-exported: the CLIs and tests reach the connection helpers through this module
__all__ = [
    "CONNECT_TIMEOUT",
    "JOB_BACKENDS",
    "LOOPBACK_ENV",
    "WORKER_ENV",
    "TaskOutcome",
    "TasksInterrupted",
    "address_endpoint",
    "check_backend",
    "limit_threads",
    "local_ray_kwargs",
    "probe_address",
    "ray_available",
    "run_tasks",
    "start_ray",
    "stop_ray",
]

JOB_BACKENDS: tuple[str, ...] = ("process", "ray")


def limit_threads() -> None:
    """One torch/OpenMP thread in this process (SB3 PPO runs 25-50x slower with two busy-waiting threads on a shared core)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    torch.set_num_threads(1)


@dataclass
class TaskOutcome:
    """What one task gave.

    :param label: the task's name (``algo/seed``, a run name).
    :param result: the function's return value (``None`` if it failed).
    :param error: ``"ExceptionType: first line"`` if it failed, else ``None``.
    """

    label: str
    result: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        """The task returned."""
        return self.error is None


class TasksInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_tasks`; ``outcomes`` holds what the tasks gave (interrupted runs saved their checkpoint).

    :param outcomes: one per task (a task never started: error ``"cancelled"``).
    """

    def __init__(self, outcomes: list[TaskOutcome]) -> None:
        super().__init__("interrupted")
        self.outcomes = outcomes


def check_backend(backend: str, address: str | None = None) -> None:
    """Refuse a bad backend choice before any work (one-line ``ValueError`` naming the flag).

    :param backend: ``"process"`` or ``"ray"``.
    :param address: a Ray cluster address (only with ``"ray"``).
    """
    if backend not in JOB_BACKENDS:
        raise ValueError(f"--backend: must be one of {', '.join(JOB_BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError("--address: only with --backend ray")
    if address is not None and not address.strip():
        raise ValueError("--address: must be a Ray address (host:port, ray://host:port or auto), got an empty string")
    if address is not None:
        address_endpoint(address)
    if backend == "ray" and not ray_available():
        raise ValueError('--backend ray: Ray is not installed; install the ray extra: pip install -e ".[ray]"')


def _error_summary(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    limit_threads()
    return fn(item)


def run_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    labels: Sequence[str],
    backend: str = "process",
    workers: int = 1,
    address: str | None = None,
    desc: str = "tasks",
    progress: bool = True,
    on_done: Callable[[int, TaskOutcome], None] | None = None,
) -> list[TaskOutcome]:
    """``fn(item)`` for every item on ``backend``; one outcome per item, in order (see module docstring).

    ``KeyboardInterrupt`` (Ctrl-C) reaches the running tasks (processes: the same signal; Ray:
    ``ray.cancel``, which raises ``KeyboardInterrupt`` inside them, so a training run saves its
    checkpoint), tasks not started are cancelled, the outcomes are collected, then
    :class:`TasksInterrupted` (a ``KeyboardInterrupt``) is raised with them.

    :param fn: a module-level (picklable) function of one item.
    :param items: the tasks' arguments.
    :param labels: one name per item (reports).
    :param backend: ``"process"`` or ``"ray"``.
    :param workers: tasks at a time (``"process"``) or CPUs of the local Ray (ignored with ``address``).
    :param address: Ray cluster address (``None``: start a local Ray).
    :param desc: progress-bar label.
    :param progress: show the bar over tasks.
    :param on_done: called in this process as ``on_done(index, outcome)`` when a task finishes (in completion order).
    """
    check_backend(backend, address)
    if len(labels) != len(items):
        raise ValueError(f"labels: {len(labels)} for {len(items)} items")
    outcomes = [TaskOutcome(str(label)) for label in labels]
    if not items:
        return outcomes
    bar = tqdm(total=len(items), desc=desc, unit="task", disable=not progress, dynamic_ncols=True)

    def finished(i: int) -> None:
        bar.update(1)
        if on_done is not None:
            on_done(i, outcomes[i])

    try:
        if backend == "ray":
            _run_ray(fn, items, outcomes, max(int(workers), 1), address, finished)
        elif workers <= 1 or len(items) == 1:
            for i, (item, out) in enumerate(zip(items, outcomes, strict=True)):
                try:
                    out.result = _call(fn, item)
                except Exception as exc:  # noqa: BLE001 - reported per task, the others go on
                    out.error = _error_summary(exc)
                finished(i)
        else:
            _run_processes(fn, items, outcomes, int(workers), finished)
    except KeyboardInterrupt:
        for out in outcomes:
            if out.result is None and out.error is None:
                out.error = "cancelled"
        raise TasksInterrupted(outcomes) from None
    finally:
        bar.close()
    return outcomes


def _run_processes(
    fn: Callable[[Any], Any], items: Sequence[Any], outcomes: list[TaskOutcome], workers: int, finished: Callable[[int], None]
) -> None:
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=mp.get_context("spawn"), initializer=limit_threads) as pool:
        futures: dict[Future[Any], int] = {pool.submit(_call, fn, item): i for i, item in enumerate(items)}
        pending = set(futures)

        def collect(done: set[Future[Any]]) -> None:
            for f in done:
                i = futures[f]
                if f.cancelled():
                    outcomes[i].error = "cancelled"
                    continue
                try:
                    outcomes[i].result = f.result()
                except Exception as exc:  # noqa: BLE001 - includes BrokenProcessPool: that task's error
                    outcomes[i].error = _error_summary(exc)
                finished(i)

        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                collect(done)
        except KeyboardInterrupt:  # the children got the same SIGINT: running runs save a checkpoint and return
            for f in pending:
                f.cancel()
            done, _ = wait(pending)
            collect(done)
            raise


def _run_ray(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    outcomes: list[TaskOutcome],
    workers: int,
    address: str | None,
    finished: Callable[[int], None],
) -> None:
    import ray
    from ray.exceptions import RayTaskError

    started = start_ray(workers, address)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        fn_ref = ray.put(fn)
        refs = {remote.remote(fn_ref, item): i for i, item in enumerate(items)}
        pending = list(refs)

        def collect(ready: list[Any]) -> None:
            for ref in ready:
                i = refs[ref]
                try:
                    outcomes[i].result = ray.get(ref)
                except RayTaskError as exc:  # the task raised: report its own exception
                    cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc
                    outcomes[i].error = _error_summary(cause)
                except Exception as exc:  # noqa: BLE001 - worker died, task cancelled, ...
                    outcomes[i].error = _error_summary(exc)
                finished(i)

        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                collect(ready)
        except KeyboardInterrupt:
            for ref in pending:
                ray.cancel(ref, force=False)  # KeyboardInterrupt inside the task: a run saves its checkpoint
            ready, pending = ray.wait(pending, num_returns=len(pending), timeout=120)
            collect(ready)
            raise
    finally:
        if started:
            stop_ray()
