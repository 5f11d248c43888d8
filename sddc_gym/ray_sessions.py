"""The session folders of a local Ray: made with their owner's name inside, and removed after a killed owner.

A local Ray (:func:`sddc_gym.ray_cluster.start_ray`) keeps its logs, sockets and object-store spill in a fresh
folder ``$TMPDIR/sddc-ray-XXXXXXXX`` that its shutdown removes. A process killed with SIGKILL cannot remove it, so
each folder holds a small owner record (:data:`OWNER_FILE`: host, pid and the pid's start time) and every later
start removes the folders whose owner is gone (:func:`remove_stale_sessions`). The pid's start time tells a dead
owner from a new process that reuses its pid; the host name keeps a folder written on another machine that shares
``$TMPDIR`` (whose pids mean nothing here) out of reach, and so a container with a host name of its own. Containers
that share both the host name and ``$TMPDIR`` but not the pid namespace are outside what this can tell apart. A
folder without a readable record (another program's, an older release's) is never touched.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import tempfile
from pathlib import Path

__all__ = ["OWNER_FILE", "SESSION_PREFIX", "new_session_folder", "owner_record", "remove_stale_sessions"]

#: Prefix of a local Ray's session folder under the temporary folder.
SESSION_PREFIX = "sddc-ray-"
#: The owner record inside a session folder.
OWNER_FILE = "sddc-owner.json"
_log = logging.getLogger(__name__)


def _start_time(pid: int) -> str | None:
    """The start time of ``pid`` in clock ticks since boot (field 22 of ``/proc/<pid>/stat``; ``None`` without ``/proc``)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # the name in brackets may hold spaces; fields from the state on


def owner_record(pid: int | None = None) -> dict[str, object]:
    """The record that names a session folder's owner: ``host``, ``pid`` and ``start`` (the pid's start time).

    :param pid: the owner (``None``: this process).
    """
    pid = os.getpid() if pid is None else int(pid)
    return {"host": socket.gethostname(), "pid": pid, "start": _start_time(pid)}


def new_session_folder() -> str:
    """A fresh session folder for a local Ray of this process, with its owner record (an absolute path)."""
    folder = tempfile.mkdtemp(prefix=SESSION_PREFIX)
    (Path(folder) / OWNER_FILE).write_text(json.dumps(owner_record()))
    return folder


def _owner_gone(record: dict[str, object]) -> bool:
    """Whether the process a record names has exited (a record of another host is never gone, for this process)."""
    pid = record.get("pid")
    if record.get("host") != socket.gethostname() or not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    start = record.get("start")
    return start is not None and _start_time(pid) not in (None, start)  # alive, but a later process with the pid


def remove_stale_sessions(root: str | os.PathLike[str] | None = None) -> list[str]:
    """Remove the session folders under ``root`` whose owner (on this host) has exited; the folders removed.

    Only folders named ``sddc-ray-*`` with a readable owner record are considered, and only this user's.

    :param root: where to look (``None``: the temporary folder, where :func:`new_session_folder` makes them).
    """
    base = Path(tempfile.gettempdir() if root is None else root)
    removed: list[str] = []
    try:
        entries = list(os.scandir(base))
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(SESSION_PREFIX):
            continue
        try:
            if not entry.is_dir(follow_symlinks=False) or entry.stat(follow_symlinks=False).st_uid != os.getuid():
                continue
            record = json.loads((Path(entry.path) / OWNER_FILE).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(record, dict) and _owner_gone(record):
            shutil.rmtree(entry.path, ignore_errors=True)
            removed.append(entry.path)
    if removed:
        _log.info("removed %d session folder(s) of local Rays whose process was killed: %s", len(removed), ", ".join(removed))
    return removed
