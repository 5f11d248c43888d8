"""The process pool of the parallel branch and bound (sddc_gym.codesign.pools): the default on one machine, its
workers die with the solving process, a lost worker and a script without a main guard are one clear line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool

import pytest
from _helpers import run_codesign

from sddc_gym.codesign import cli
from sddc_gym.codesign.pools import MAIN_GUARD, ProcessPool, WorkerLost, make_pool


def _gone(pid: int, seconds: float) -> bool:
    """Whether process ``pid`` has exited (or is a zombie) within ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split(") ", 1)[1].startswith("Z"):
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.1)
    return False


def test_one_machine_gets_processes_not_ray() -> None:
    """``address=None`` makes a :class:`ProcessPool`; its worker is a child process of this one, gone after close."""
    pool = make_pool(2, None)
    assert isinstance(pool, ProcessPool)
    try:
        (worker,) = pool._actors.result(timeout=60)
        pid = worker.submit(os.getpid).result(timeout=60)
        assert pid != os.getpid()
        with open(f"/proc/{pid}/stat") as f:
            assert int(f.read().split(") ", 1)[1].split()[1]) == os.getpid()  # its parent is this process
    finally:
        pool.close()
    assert _gone(pid, 30)
    assert make_pool(1, None) is None


def test_a_lost_worker_is_one_line() -> None:
    """A worker killed under the pool: the next answer awaited from it raises :class:`WorkerLost`, not the executor's
    BrokenProcessPool."""
    pool = ProcessPool(2)
    try:
        (worker,) = pool._actors.result(timeout=60)
        os.kill(worker.submit(os.getpid).result(timeout=60), signal.SIGKILL)
        with pytest.raises(WorkerLost, match="^workers: a worker ended during the solve") as exc:
            for _ in range(100):  # the executor notices the death on a call (its future fails) or before one (submit fails)
                sent = pool._on_actors(lambda actors: [pool._call(actors[0], "load", dict)])
                for answer in pool._result(sent):
                    pool._result(answer)
                time.sleep(0.1)
        assert len(str(exc.value).splitlines()) == 1
    finally:
        pool.close()


def test_only_the_transports_loss_is_translated() -> None:
    """Any other error of a worker's call is raised as it is (a bug there must not read as a killed worker)."""
    pool = ProcessPool(2)
    try:
        lost: Future[int] = Future()
        lost.set_exception(BrokenProcessPool("gone"))
        with pytest.raises(WorkerLost):
            pool._result(lost)
        other: Future[int] = Future()
        other.set_exception(ValueError("a bug"))
        with pytest.raises(ValueError, match="a bug"):
            pool._result(other)
    finally:
        pool.close()


def test_the_cli_reports_a_lost_worker_in_one_line(monkeypatch: pytest.MonkeyPatch, inst_file) -> None:
    def lose(*args: object, **kwargs: object) -> None:
        raise WorkerLost("workers: a worker ended during the solve (BrokenProcessPool); resume from a checkpoint with --resume")

    monkeypatch.setattr(cli, "solve", lose)
    r = run_codesign("solve", inst_file, "--workers", "2")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: workers: a worker ended during the solve (BrokenProcessPool); resume from a checkpoint with --resume"
    ]


#: A driver that starts a pool, prints its worker's pid and waits to be killed.
_DRIVER = """
import os, time
from sddc_gym.codesign.pools import ProcessPool
if __name__ == "__main__":
    pool = ProcessPool(2)
    (worker,) = pool._actors.result(timeout=60)
    print(worker.submit(os.getpid).result(timeout=60), flush=True)
    time.sleep(600)
"""


def test_workers_end_with_a_driver_killed_by_sigkill(tmp_path) -> None:
    """No orphan: SIGKILL gives the driver no chance to close its pool; its worker ends by itself."""
    script = tmp_path / "driver.py"
    script.write_text(_DRIVER)
    driver = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert driver.stdout is not None
        pid = int(driver.stdout.readline())
        assert not _gone(pid, 0.5)  # alive while its driver is
        driver.kill()
        driver.wait(timeout=30)
        assert _gone(pid, 30)
    finally:
        driver.kill()


def test_a_script_without_a_main_guard_is_told_why(tmp_path) -> None:
    """A spawned worker imports the caller's script: without ``if __name__ == "__main__":`` the script would solve
    again inside it. The worker refuses at once and the driver's error says what to change."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        textwrap.dedent(
            """
            from sddc_gym.codesign import solve
            from sddc_gym.factory.rungs import rung_instance
            solve(rung_instance(2), method="mccormick", rel_gap=1e-6, workers=2, restarts=2, time_limit=60)
            print("solved")
            """
        )
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=110)
    assert r.returncode != 0 and "solved" not in r.stdout
    assert r.stderr.strip().splitlines()[-1] == f"RuntimeError: {MAIN_GUARD}"
