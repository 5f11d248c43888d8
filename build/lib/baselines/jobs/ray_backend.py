"""Run independent tasks (training runs, per-run evaluations) on local processes or on Ray.

:func:`run_tasks` maps a picklable function over a list of items and returns one
:class:`TaskOutcome` per item, in the items' order, whatever the backend:

* ``"process"``: ``workers`` spawned processes (``ProcessPoolExecutor``), or this process when
  ``workers <= 1``;
* ``"ray"``: a LOCAL Ray started here (:func:`local_ray_kwargs`: no dashboard, every process
  on the loopback address 127.0.0.1, session files in a fresh temporary folder removed at
  shutdown), or the cluster at ``address`` (an explicit opt-in to the network: reachability is
  probed with a :data:`CONNECT_TIMEOUT` s TCP connect first, failure is one line); one CPU per
  task, no retries (a retried training run would find its own half-written folder).

Loopback: Ray resolves a node address of 127.0.0.1 to the machine's network address unless its
clusters are switched off (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, Ray's own switch for
single-machine use, read from the environment at import and from ``ray_constants`` at
``ray.init``); a local Ray sets both, so its GCS, raylets, agents, driver and workers bind
127.0.0.1 only (docs/security.md, measured with ``ss -ltnp``).

Every task runs with one torch/OpenMP thread (:func:`limit_threads`), so a task computes the same
numbers on either backend. A task that raises does not stop the others: its outcome carries the
error (``"ValueError: ..."``, one line) and the others' results are kept. A tqdm bar counts the
finished tasks. Ray needs the ``ray`` extra (``pip install -e ".[ray]"``).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from tqdm.auto import tqdm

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


def ray_available() -> bool:
    """Whether ``import ray`` works."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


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


#: Seconds to wait for a TCP connection to ``--address`` before giving up (one line).
CONNECT_TIMEOUT = 30.0
#: Ray's switch for single-machine use: with ``0`` its node address stays the loopback one.
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
#: Workers inherit one thread; the driver's own env is not changed.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE", "MKL_NUM_THREADS": "1"}
_temp_dirs: list[str] = []


def local_ray_kwargs(workers: int, temp_dir: str) -> dict[str, Any]:
    """The ``ray.init`` arguments of a local Ray: loopback only, no dashboard, session files under ``temp_dir``.

    :param workers: CPUs.
    :param temp_dir: an absolute, fresh folder (removed at shutdown by :func:`stop_ray`).
    """
    return dict(
        num_cpus=int(workers),
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        _temp_dir=temp_dir,
        log_to_driver=False,
        runtime_env={"env_vars": dict(WORKER_ENV)},
        logging_level=logging.ERROR,
    )


def address_endpoint(address: str) -> tuple[str, int] | None:
    """``(host, port)`` to probe for a Ray address (``None``: ``auto``, a local address file, nothing to probe).

    :param address: ``host:port``, ``ray://host:port`` or ``auto``.
    :raises ValueError: neither (one line naming ``--address``).
    """
    if address == "auto":
        return None
    rest = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--address: must be host:port, ray://host:port or auto, got {address!r}")
    return host, int(port)


_PROBE = "import logging, sys, ray; ray.init(address=sys.argv[1], log_to_driver=False, logging_level=logging.ERROR); ray.shutdown()"


def probe_address(address: str, timeout: float = CONNECT_TIMEOUT, handshake: bool = True) -> None:
    """Refuse in one line a Ray address that does not answer within ``timeout`` seconds (``ray.init`` itself would
    hang for minutes): a TCP connect first, then (``handshake``) a ``ray.init`` in a child process that is killed
    at the deadline (a proxy or firewall may accept the TCP connection of an address no Ray serves).

    :param address: the ``--address`` value.
    :param timeout: seconds for the whole probe.
    :param handshake: also connect with Ray itself (costs a Ray import in the child, a few seconds).
    :raises ValueError: unreachable, refused, unresolvable, or no Ray there.
    """
    import socket
    import subprocess
    import sys
    import time

    endpoint = address_endpoint(address)
    if endpoint is None:
        return
    deadline = time.monotonic() + timeout
    try:
        socket.create_connection(endpoint, timeout=timeout).close()
    except TimeoutError:
        raise ValueError(f"--address: no answer from {address} within {timeout:g} s") from None
    except OSError as exc:
        raise ValueError(f"--address: cannot connect to {address} ({exc.strerror or type(exc).__name__})") from None
    if not handshake:
        return
    child = subprocess.Popen(
        [sys.executable, "-c", _PROBE, address], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        _, err = child.communicate(timeout=max(deadline - time.monotonic(), 1.0))
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, 9)
        child.wait()
        raise ValueError(f"--address: no Ray answered at {address} within {timeout:g} s") from None
    if child.returncode != 0:
        lines = [line for line in err.strip().splitlines() if line.strip()]
        raise ValueError(f"--address: Ray at {address} refused the connection ({lines[-1].strip() if lines else child.returncode})")


def start_ray(workers: int, address: str | None) -> bool:
    """Connect to Ray if not yet connected; returns whether this call started it (so it should shut it down).

    :param workers: CPUs of a local Ray.
    :param address: cluster address (``None``: a local Ray with ``workers`` CPUs, loopback only).
    :raises ValueError: ``address`` unreachable (one line).
    """
    if address is not None:
        probe_address(address, handshake=False)  # the CLIs ran the full probe before any work
    if address is None:
        os.environ[LOOPBACK_ENV] = "0"  # before Ray's import, for the processes it starts
    import ray

    if ray.is_initialized():
        return False
    if address is None:
        import tempfile

        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False  # Ray may have been imported before the variable was set
        temp_dir = tempfile.mkdtemp(prefix="sddc-ray-")
        if not _temp_dirs:
            import atexit

            atexit.register(stop_ray)  # a caller that never shuts Ray down still leaves no session folder
        _temp_dirs.append(temp_dir)
        ray.init(**local_ray_kwargs(workers, temp_dir))
    else:
        ray.init(address=address, log_to_driver=False, runtime_env={"env_vars": dict(WORKER_ENV)}, logging_level=logging.ERROR)
    return True


def stop_ray() -> None:
    """Shut Ray down and remove the session folders of the local Rays this process started."""
    import shutil

    import ray

    ray.shutdown()
    while _temp_dirs:
        shutil.rmtree(_temp_dirs.pop(), ignore_errors=True)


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
