"""Discover trained runs (``<runs>/<algo>/<seed>/``: ``config.yaml`` and ``model.zip`` or, for an
interrupted run, its newest checkpoint) and their checkpoints; report the folders that are not runs.
Also the run folder's ``manifest.json`` and its writer's ``.lock`` (shared by ``train.py`` and ``evaluate.py``).

The lock holds ``{"pid", "host", "started", "proc_start"}`` of the writing process. It is *live*
when the host is another machine (its processes cannot be checked from here, so it is assumed
alive), or on this host when ``os.kill(pid, 0)`` finds the process and, where ``/proc`` tells the
process start time, that time is the recorded one (a recycled pid is not the writer). Otherwise it
is *stale*: the writer died (SIGKILL, power loss) without removing it.
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sddc_gym.files import atomic_write_text

from ..config.envs import OBS_MODES
from ..config.schema import ALGOS

_CKPT = re.compile(r"model_(\d+)_steps\.zip$")
MANIFEST = "manifest.json"
LOCK = ".lock"
STATUSES: tuple[str, ...] = ("running", "done", "interrupted")
STALE = "interrupted (stale lock)"


def read_manifest(run_dir: str | Path) -> dict[str, Any] | None:
    """The run's ``manifest.json`` (``None``: missing, unreadable or not a mapping).

    :param run_dir: the run folder.
    """
    try:
        m = json.loads((Path(run_dir) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) else None


def manifest_problem(run_dir: str | Path) -> str | None:
    """Why the run's ``manifest.json`` cannot be read (``None``: readable, or absent as in runs from before manifests).

    :param run_dir: the run folder.
    """
    path = Path(run_dir) / MANIFEST
    if not path.exists():
        return None
    try:
        m = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return f"{MANIFEST} unreadable ({type(exc).__name__})"
    return None if isinstance(m, dict) else f"{MANIFEST} is not a mapping"


def vouch(manifest: dict[str, Any], run_dir: Path, *paths: Path) -> None:
    """Record the SHA-256 of files just written in ``manifest["files"]`` (keyed by their path in the run folder).

    :param manifest: the manifest (written by the caller).
    :param run_dir: the run folder.
    :param paths: the files.
    """
    from .codefree import sha256_file

    files = manifest.setdefault("files", {})
    for path in paths:
        files[Path(path).relative_to(run_dir).as_posix()] = sha256_file(path)


def unvouch(manifest: dict[str, Any], run_dir: Path, *paths: Path) -> None:
    """Drop files about to be deleted from ``manifest["files"]``.

    :param manifest: the manifest.
    :param run_dir: the run folder.
    :param paths: the files.
    """
    files = manifest.get("files")
    if isinstance(files, dict):
        for path in paths:
            files.pop(Path(path).relative_to(run_dir).as_posix(), None)


def vouched(run_dir: Path, manifest: dict[str, Any] | None, path: Path) -> bool:
    """Whether the manifest vouches for ``path`` (a manifest without checksums, from older runs, vouches for every file).

    :param run_dir: the run folder.
    :param manifest: its manifest.
    :param path: a file in it.
    """
    files = (manifest or {}).get("files")
    return not isinstance(files, dict) or Path(path).relative_to(run_dir).as_posix() in files


def damage(run_dir: str | Path, manifest: dict[str, Any] | None = None) -> str | None:
    """Why the run folder is damaged (one line; ``None``: intact): an unreadable manifest, or a file whose
    SHA-256 differs from the one the manifest recorded. Files the manifest lists but that are gone are not damage
    (a kill between a deletion and the manifest's update leaves that).

    :param run_dir: the run folder.
    :param manifest: its manifest (``None``: read it).
    """
    from .codefree import sha256_file

    run_dir = Path(run_dir)
    problem = manifest_problem(run_dir)
    if problem is not None:
        return problem
    if manifest is None:
        manifest = read_manifest(run_dir)
    files = (manifest or {}).get("files")
    if files is None:
        return None
    if not isinstance(files, dict):
        return f"{MANIFEST}: files is not a mapping"
    root = run_dir.resolve()
    for rel, digest in sorted(files.items()):
        path = (run_dir / str(rel)).resolve()
        if root not in path.parents:
            return f"{MANIFEST}: files names {rel!r}, outside the run folder"
        if not path.is_file():
            continue
        if not isinstance(digest, str) or sha256_file(path) != digest:
            return f"{rel} does not match its SHA-256 in {MANIFEST}"
    return None


def write_manifest(run_dir: Path, manifest: dict[str, Any]) -> None:
    """Write ``manifest.json`` atomically.

    :param run_dir: the run folder.
    :param manifest: config, seed, steps done, package version, status, resume points.
    """
    atomic_write_text(run_dir / MANIFEST, json.dumps(manifest, indent=2) + "\n")


def _proc_start(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot (Linux ``/proc``; ``None`` elsewhere or if gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def lock_text() -> str:
    """What this process writes into a lock it takes (JSON: pid, host, start time)."""
    pid = os.getpid()
    info = {
        "pid": pid,
        "host": socket.gethostname(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "proc_start": _proc_start(pid),
    }
    return json.dumps(info)


def read_lock(run_dir: Path) -> dict[str, Any] | None:
    """The lock's holder (``None``: no lock; a bare pid, as older runs wrote, is a holder on this host).

    :param run_dir: the run folder.
    """
    try:
        text = (run_dir / LOCK).read_text().strip()
    except OSError:
        return None
    try:
        info = json.loads(text) if text else {}
    except ValueError:
        info = {}
    if isinstance(info, int):
        info = {"pid": info}
    if not isinstance(info, dict):
        info = {}
    pid = info.get("pid")
    info["pid"] = pid if isinstance(pid, int) and not isinstance(pid, bool) else 0
    info.setdefault("host", socket.gethostname())
    return info


def lock_holder_alive(info: dict[str, Any]) -> bool:
    """Whether the lock's holder may still be writing (see the module docstring).

    :param info: from :func:`read_lock`.
    """
    if info.get("host") != socket.gethostname():
        return True  # another machine's process cannot be checked: assume it lives
    pid = int(info.get("pid") or 0)
    if pid <= 0 or not _pid_alive(pid):
        return False
    recorded, now = info.get("proc_start"), _proc_start(pid)
    return recorded is None or now is None or recorded == now


def locked_by_other(run_dir: Path) -> dict[str, Any] | None:
    """The live holder of the run's lock if it is another process (``None``: free, stale or ours).

    :param run_dir: the run folder.
    """
    info = read_lock(run_dir)
    if info is None or (info["pid"] == os.getpid() and info["host"] == socket.gethostname()):
        return None
    return info if lock_holder_alive(info) else None


def lock_message(run_dir: Path, info: dict[str, Any]) -> str:
    """One line: who holds the lock.

    :param run_dir: the run folder.
    :param info: the live holder.
    """
    where = "" if info.get("host") == socket.gethostname() else f" on host {info.get('host')} (treated as live)"
    return f"{run_dir}: locked by running process {info['pid']}{where} (another train.py writes this run)"


def acquire_lock(run_dir: Path) -> None:
    """Create ``run_dir/.lock`` for this process; a stale lock is taken over.

    :param run_dir: the run folder.
    :raises ValueError: another live process holds the lock (one line).
    """
    path = run_dir / LOCK
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            holder = locked_by_other(run_dir)
            if holder is not None:
                raise ValueError(lock_message(run_dir, holder)) from None
            path.unlink(missing_ok=True)  # stale (or ours)
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(lock_text())
        return
    raise ValueError(f"{run_dir}: cannot take the lock {path}")


def release_lock(run_dir: Path) -> None:
    """Remove the lock if this process holds it.

    :param run_dir: the run folder.
    """
    info = read_lock(run_dir)
    if info is not None and info["pid"] == os.getpid() and info["host"] == socket.gethostname():
        (run_dir / LOCK).unlink(missing_ok=True)


def run_status(run_dir: Path, manifest: dict[str, Any] | None) -> str:
    """The manifest's status, with ``running`` of a writer that is gone shown as :data:`STALE`.

    :param run_dir: the run folder.
    :param manifest: its manifest (``None``: a run from before manifests, ``done`` if it has ``model.zip``).
    """
    if not manifest:
        return "done" if (run_dir / "model.zip").is_file() else "unknown"
    status = str(manifest.get("status", "done"))
    if status == "running" and locked_by_other(run_dir) is None:
        info = read_lock(run_dir)
        if info is None or not (info["pid"] == os.getpid() and info["host"] == socket.gethostname()):
            return STALE
    return status


@dataclass(frozen=True)
class Run:
    """One trained run.

    :param algo: baseline name.
    :param seed: training seed.
    :param path: the run folder.
    :param config: its resolved ``config.yaml``.
    """

    algo: str
    seed: int
    path: Path
    config: dict[str, Any]
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """``algo/seed``."""
        return f"{self.algo}/{self.seed}"

    @property
    def status(self) -> str:
        """``done``, ``interrupted``, ``running`` (the manifest's; ``done`` for runs from before manifests), or
        ``interrupted (stale lock)`` for a ``running`` run whose writer is gone (killed)."""
        if not self.manifest:
            return "done"
        return run_status(self.path, self.manifest)

    @property
    def model_path(self) -> Path:
        """``model.zip``, or the newest checkpoint of a run without one (interrupted); only files the manifest vouches for."""
        final = self.path / "model.zip"
        if final.is_file() and vouched(self.path, self.manifest, final):
            return final
        ckpts = self.checkpoints()
        return ckpts[-1][1] if ckpts else final

    @property
    def obs_mode(self) -> str:
        return str(self.config.get("obs_mode", "forklift"))

    def checkpoints(self) -> list[tuple[int, Path]]:
        """``(timesteps, path)`` of the saved checkpoints, sorted by timesteps."""
        out = []
        for p in (self.path / "checkpoints").glob("model_*_steps.zip"):
            m = _CKPT.search(p.name)
            if m and vouched(self.path, self.manifest, p):
                out.append((int(m.group(1)), p))
        return sorted(out)


def config_problem(config: Any) -> str | None:
    """What is wrong with a run's ``config.yaml`` for scoring it (``None``: nothing).

    Checks the keys :func:`baselines.jobs.pipeline.evaluate_all` reads: a mapping, ``obs_mode`` one of
    the observation modes, ``T`` a positive finite number, ``profile`` and ``norm`` strings.

    :param config: the parsed YAML.
    """
    if not isinstance(config, dict):
        return f"a mapping expected, got {type(config).__name__}"
    if config.get("obs_mode", "forklift") not in OBS_MODES:
        return f"obs_mode must be one of {', '.join(OBS_MODES)}, got {config.get('obs_mode')!r}"
    T = config.get("T", 1.0)
    if isinstance(T, bool) or not isinstance(T, (int, float)) or not (math.isfinite(T) and T > 0):
        return f"T must be a positive number, got {T!r}"
    for key in ("profile", "norm"):
        if key in config and not isinstance(config[key], str):
            return f"{key} must be a string, got {config[key]!r}"
    return None


def find_runs(root: str | Path | None, problems: list[str] | None = None) -> list[Run]:
    """All scorable runs under ``root`` (missing or empty folder: none), ordered by algo then seed.

    A run is scorable with a readable ``config.yaml`` and ``model.zip`` or at least one checkpoint
    (an interrupted run is scored from its newest). Seed folders that are not (temporary folders of
    a run being created are skipped silently) are reported in ``problems``, one line each.

    :param root: the ``--out`` folder of ``train.py``.
    :param problems: a list that receives one line per folder that cannot be scored.
    """
    if root is None:
        return []
    root = Path(root)
    if not root.is_dir():
        return []
    runs = []
    for algo in ALGOS:
        d = root / algo
        if not d.is_dir():
            continue
        for sd in sorted(d.iterdir()):
            if not sd.is_dir() or sd.name.startswith(".") or not sd.name.lstrip("-").isdigit():
                continue
            name = f"{algo}/{sd.name}"
            try:
                config = yaml.safe_load((sd / "config.yaml").read_text()) or {}
            except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
                if problems is not None:
                    problems.append(f"{name}: skipped, config.yaml unreadable ({type(exc).__name__})")
                continue
            bad = config_problem(config)
            if bad is not None:
                if problems is not None:
                    problems.append(f"{name}: skipped, config.yaml malformed ({bad})")
                continue
            broken = damage(sd)
            if broken is not None:
                if problems is not None:
                    problems.append(f"{name}: damaged, {broken}; not scored (train.py --overwrite replaces the run)")
                continue
            manifest = read_manifest(sd) or {}
            run = Run(algo=algo, seed=int(sd.name), path=sd, config=config, manifest=manifest)
            if not run.model_path.is_file():
                if problems is not None:
                    problems.append(f"{name}: skipped, no model.zip and no checkpoint (status {run.status})")
                continue
            runs.append(run)
    return sorted(runs, key=lambda r: (ALGOS.index(r.algo), r.seed))
