"""Connecting to Ray: a local Ray on the loopback address, or a cluster the user names.

Shared by everything that spreads work over Ray (the training and scoring jobs of ``baselines``, the
oracle's parallel branch and bound, :mod:`sddc_gym.codesign.parallel`):

* a LOCAL Ray (:func:`start_ray` without an address, :func:`local_ray_kwargs`): no dashboard, every
  process on the loopback address 127.0.0.1, session files in a fresh temporary folder removed at
  shutdown (:func:`stop_ray`, and at exit; :func:`stop_ray_in` shuts down in the background, and the next
  start or stop waits for it); a folder left by a process killed with SIGKILL is removed by the next start
  (:mod:`sddc_gym.ray_sessions`);
* the cluster at ``address`` (an explicit opt-in to the network): reachability is probed first
  (:func:`probe_address`: a TCP connect, then a Ray handshake in a child process killed at the
  deadline), so a wrong address is one line, not a ``ray.init`` that hangs for minutes.

Loopback: Ray resolves a node address of 127.0.0.1 to the machine's network address unless its
clusters are switched off (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, Ray's own switch for
single-machine use, read from the environment at import and from ``ray_constants`` at
``ray.init``); a local Ray sets both, so its GCS, raylets, agents, driver and workers bind
127.0.0.1 only (docs/security.md). A local Ray's workers run at this process's priority (Ray's default puts
them at nice +15, behind any other work; ``RAY_worker_niceness`` set by the user wins). Ray is the ``ray`` extra (``pip install -e ".[ray]"``).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from concurrent.futures import Executor, Future
from typing import Any

__all__ = [
    "CONNECT_TIMEOUT",
    "LOOPBACK_ENV",
    "NICENESS_ENV",
    "WORKER_ENV",
    "address_endpoint",
    "local_ray_kwargs",
    "probe_address",
    "ray_available",
    "session_dirs",
    "start_ray",
    "stop_ray",
    "stop_ray_in",
    "worker_environ",
]


def ray_available() -> bool:
    """Whether ``import ray`` works."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


#: Seconds to wait for a TCP connection to ``--address`` before giving up (one line).
CONNECT_TIMEOUT = 30.0
#: Ray's switch for single-machine use: with ``0`` its node address stays the loopback one.
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
#: Ray's setting of its workers' niceness (an increment over the raylet's; Ray's default is 15).
NICENESS_ENV = "RAY_worker_niceness"
#: Workers inherit one thread; the driver's own env is not changed.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE", "MKL_NUM_THREADS": "1"}
_temp_dirs: list[str] = []
_stopping: list[Future[None]] = []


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


@contextlib.contextmanager
def worker_environ() -> Iterator[None]:
    """:data:`WORKER_ENV` in this process's environment while a local Ray (or a process pool) starts, then the caller's
    values back.

    A local Ray's raylet is this process's child and its workers inherit the raylet's environment, so the workers
    get :data:`WORKER_ENV` without a ``runtime_env``; with one, Ray starts a fresh worker for it instead of taking
    one it started with the raylet (measured: the first actor ready 2.2 s after ``ray.init`` against 0.06 s).
    """
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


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
        # Ray starts its workers at nice +15 by default, so under any other load they starve while this process
        # waits on them (measured: an oracle worker got 0.05 s of CPU in 0.7-1.4 s of wall time at load 5); at 0 they
        # run at this process's own priority, as the process backend's children do
        os.environ.setdefault(NICENESS_ENV, "0")
    _wait_stopping()
    import ray

    if ray.is_initialized():
        return False
    if address is None:
        from ray._private import ray_constants

        from .ray_sessions import new_session_folder, remove_stale_sessions

        ray_constants.ENABLE_RAY_CLUSTER = False  # Ray may have been imported before the variable was set
        remove_stale_sessions()  # the folders of local Rays whose process was killed before it could remove them
        temp_dir = new_session_folder()
        if not _temp_dirs:
            import atexit

            atexit.register(stop_ray)  # a caller that never shuts Ray down still leaves no session folder
        _temp_dirs.append(temp_dir)
        with worker_environ():
            ray.init(**local_ray_kwargs(workers, temp_dir))
    else:
        ray.init(address=address, log_to_driver=False, runtime_env={"env_vars": dict(WORKER_ENV)}, logging_level=logging.ERROR)
    return True


def session_dirs() -> tuple[str, ...]:
    """The session folders of the local Rays this process started and has not yet removed."""
    return tuple(_temp_dirs)


def stop_ray() -> None:
    """Shut Ray down and remove the session folders of the local Rays this process started."""
    _wait_stopping()
    _stop()


def stop_ray_in(executor: Executor) -> None:
    """:func:`stop_ray` in ``executor``'s thread, without waiting: the caller has its answer a shutdown sooner.

    The next :func:`start_ray` or :func:`stop_ray` waits for it, and an executor's thread is joined at exit, so no
    Ray outlives the process and no folder is left. The executor should be the thread that started Ray: from another
    thread ``ray.shutdown`` takes 5 s longer (measured: 5.1 s against 1.4 s).

    :param executor: the executor to shut down in.
    """
    _stopping.append(executor.submit(_stop))


def _wait_stopping() -> None:
    while _stopping:
        _stopping.pop().result()


def _stop() -> None:
    import shutil

    import ray

    ray.shutdown()
    while _temp_dirs:
        shutil.rmtree(_temp_dirs.pop(), ignore_errors=True)
