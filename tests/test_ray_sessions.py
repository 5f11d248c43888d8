"""A local Ray's session folder left by a process killed with SIGKILL is removed by the next start, and nothing else is.

The fast tests build folders by hand (owners alive, exited, of another host, a reused pid, no record); the slow one
kills a real driver and starts Ray again in a fresh interpreter."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

from sddc_gym import ray_sessions  # noqa: E402
from sddc_gym.ray_sessions import OWNER_FILE, SESSION_PREFIX, owner_record, remove_stale_sessions  # noqa: E402


def _exited_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _folder(root: Path, name: str, record: object | None) -> Path:
    folder = root / name
    (folder / "session_latest" / "logs").mkdir(parents=True)
    (folder / "session_latest" / "logs" / "raylet.out").write_text("log\n")
    if record is not None:
        (folder / OWNER_FILE).write_text(record if isinstance(record, str) else json.dumps(record))
    return folder


def test_only_the_folders_of_exited_owners_on_this_host_are_removed(tmp_path: Path) -> None:
    dead = _exited_pid()
    gone = _folder(tmp_path, SESSION_PREFIX + "dead", owner_record(dead))
    alive = _folder(tmp_path, SESSION_PREFIX + "alive", owner_record())
    other_host = _folder(tmp_path, SESSION_PREFIX + "otherhost", {**owner_record(dead), "host": "not-this-host"})
    no_record = _folder(tmp_path, SESSION_PREFIX + "norecord", None)
    unreadable = _folder(tmp_path, SESSION_PREFIX + "garbled", "{not json")
    bad_pid = _folder(tmp_path, SESSION_PREFIX + "badpid", {**owner_record(), "pid": "1"})
    not_ours = _folder(tmp_path, "ray-something", owner_record(dead))
    assert remove_stale_sessions(tmp_path) == [str(gone)]
    assert not gone.exists()
    for kept in (alive, other_host, no_record, unreadable, bad_pid, not_ours):
        assert kept.is_dir(), kept


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc for the pids' start times")
def test_a_pid_reused_by_a_later_process_counts_as_gone(tmp_path: Path) -> None:
    """The owner's pid is alive (this process) but started at another time: the folder's owner has exited."""
    record = {**owner_record(), "start": "0"}  # this process did not start at boot tick 0
    reused = _folder(tmp_path, SESSION_PREFIX + "reused", record)
    assert remove_stale_sessions(tmp_path) == [str(reused)]


def test_a_new_folder_names_its_owner(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ray_sessions.tempfile, "tempdir", str(tmp_path))
    folder = Path(ray_sessions.new_session_folder())
    assert folder.parent == tmp_path and folder.name.startswith(SESSION_PREFIX)
    assert json.loads((folder / OWNER_FILE).read_text()) == owner_record()
    assert remove_stale_sessions(tmp_path) == [] and folder.is_dir()


def test_a_missing_root_is_nothing_to_remove(tmp_path: Path) -> None:
    assert remove_stale_sessions(tmp_path / "absent") == []


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A temporary folder with a short path: Ray's socket paths under it must fit AF_UNIX's 107 bytes."""
    folder = Path(tempfile.mkdtemp(prefix="sddc-t-", dir="/tmp" if Path("/tmp").is_dir() else None))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


#: A fresh interpreter that starts a local Ray, says its session folder, and waits to be killed.
_KILLED_CHILD = """
import sys, time
sys.path.insert(0, sys.argv[1])
from sddc_gym import ray_cluster
ray_cluster.start_ray(1, None)
print(ray_cluster.session_dirs()[-1], flush=True)
time.sleep(600)
"""
#: A fresh interpreter that starts (and stops) a local Ray: its start removes the killed one's folder.
_NEXT_CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])
from sddc_gym import ray_cluster
ray_cluster.start_ray(1, None)
mine = ray_cluster.session_dirs()[-1]
ray_cluster.stop_ray()
print(json.dumps({"mine": mine}), flush=True)
"""


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_folder_of_a_driver_killed_with_sigkill_is_removed_by_the_next_start(short_tmp: Path) -> None:
    pytest.importorskip("ray")
    env = {**os.environ, "TMPDIR": str(short_tmp)}
    killed = subprocess.Popen([sys.executable, "-c", _KILLED_CHILD, str(ROOT)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert killed.stdout is not None
        left = Path(killed.stdout.readline().strip())
        assert left.parent == short_tmp and left.is_dir()
    finally:
        os.kill(killed.pid, signal.SIGKILL)
        killed.wait()
    assert left.is_dir()  # what SIGKILL leaves behind
    deadline = time.monotonic() + 60  # Ray's own processes of the killed driver notice and exit (a few s when idle)
    while time.monotonic() < deadline and _users_of(left):
        time.sleep(1)
    proc = subprocess.run([sys.executable, "-c", _NEXT_CHILD, str(ROOT)], capture_output=True, text=True, timeout=150, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not left.exists()
    assert not Path(got["mine"]).exists()  # and the next driver removed its own at its stop
    assert list(short_tmp.glob(SESSION_PREFIX + "*")) == []


def _users_of(folder: Path) -> list[int]:
    """Pids whose command line names ``folder`` (Ray's processes take the session folder as an argument)."""
    pids = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if str(folder) in (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                pids.append(int(proc.name))
        except OSError:
            continue
    return pids
