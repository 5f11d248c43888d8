"""Saving and resuming a branch-and-bound search: progress reports and the node-queue checkpoint file.

A long solve can report its progress (:class:`Progress`, handed to a callback by :func:`.bnb.best_first`;
:class:`ProgressPrinter` is the CLI's throttled stderr line) and save its search state periodically
(:class:`Checkpoint`), so a killed solve continues from the last save (:func:`load_checkpoint`, then
``solve(resume=...)``) instead of starting over (docs/oracle.md, "Budget, progress and resuming").

The file is an ``.npz`` archive of plain numeric arrays (read with ``allow_pickle=False``: no code is
ever loaded) written atomically (:func:`sddc_gym.files.atomic_write_bytes`): a reader sees the previous
save or the new one, never a torn file. It holds every open node (box, warm-start basis, relaxed solution),
the incumbent, the least bound of closed nodes, the node and tie counters and the bound history, which is
all the search needs to continue exactly as it would have, plus a ``meta`` JSON string naming the instance
(sha256 of its canonical JSON), the method, the gaps and the options; a resume with any of them different
is refused with one line naming the field.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..files import atomic_write_bytes
from ..model import CodesignInstance

__all__ = ["FORMAT", "Checkpoint", "Progress", "ProgressPrinter", "SavedSearch", "load_checkpoint", "search_settings"]

#: The format tag of a checkpoint file (a new layout gets a new tag; an old file is then refused).
FORMAT = "sddc-gym-bnb-checkpoint-1"


@dataclass(frozen=True)
class Progress:
    """One progress report of the best-first search (between two nodes).

    :param nodes: nodes bounded so far (a resumed search counts those before the checkpoint too).
    :param open_nodes: nodes in the queue.
    :param incumbent: the incumbent's cost (``inf``: none yet).
    :param bound: the global lower bound.
    :param gap: ``incumbent - bound`` (``inf`` without an incumbent).
    :param elapsed: seconds since the solve started, on the budget's clock.
    """

    nodes: int
    open_nodes: int
    incumbent: float
    bound: float
    gap: float
    elapsed: float

    def line(self) -> str:
        """The one-line text form (what the CLI prints on stderr)."""
        rel = self.gap / abs(self.incumbent) if math.isfinite(self.gap) and self.incumbent != 0.0 else math.inf
        inc = f"{self.incumbent:.8g}" if math.isfinite(self.incumbent) else "none"
        return (
            f"bnb: nodes {self.nodes}  open {self.open_nodes}  incumbent {inc}  bound {self.bound:.8g}  "
            f"gap {self.gap:.3g} (rel {rel:.3g})  elapsed {self.elapsed:.1f} s"
        )


class ProgressPrinter:
    """A progress callback that writes :meth:`Progress.line` to ``stream`` at most once per ``every`` seconds.

    Time is read from :attr:`Progress.elapsed` (the solve's budget clock), so a test drives it with a fake clock.

    :param stream: where to write (the CLI: ``sys.stderr``).
    :param every: least seconds between two lines (> 0); the first line comes ``every`` seconds into the solve.
    """

    def __init__(self, stream: IO[str], every: float = 5.0) -> None:
        if not (isinstance(every, (int, float)) and math.isfinite(every) and every > 0):
            raise ValueError(f"every: must be a finite number of seconds > 0, got {every!r}")
        self.stream, self.every = stream, float(every)
        self.last = 0.0
        self.lines = 0

    def __call__(self, p: Progress) -> None:
        """Write the line if ``every`` seconds passed since the last one.

        :param p: the report.
        """
        if p.elapsed - self.last >= self.every:
            self.last = p.elapsed
            self.lines += 1
            self.stream.write(p.line() + "\n")
            self.stream.flush()


def search_settings(inst: CodesignInstance, method: str, abs_gap: float, rel_gap: float, options: Mapping[str, Any]) -> dict[str, Any]:
    """What a checkpoint must match to be resumed: the instance's sha256, the method, the gaps and the options.

    The node and time limits are not part of it: resuming with a larger limit is the point.

    :param inst: the instance.
    :param method: the backend (after ``"auto"`` was resolved).
    :param abs_gap: absolute gap.
    :param rel_gap: relative gap.
    :param options: the method's options.
    """
    canon = json.dumps(inst.to_dict(), sort_keys=True, separators=(",", ":"))
    return {
        "instance_sha256": hashlib.sha256(canon.encode("utf-8")).hexdigest(),
        "method": method,
        "abs_gap": float(abs_gap),
        "rel_gap": float(rel_gap),
        "options": json.dumps(dict(options), sort_keys=True, default=repr),
    }


@dataclass(frozen=True)
class SavedSearch:
    """A loaded checkpoint: its ``meta`` (format, settings, the model's key, counters) and its arrays.

    :param path: the file it came from (for messages).
    :param meta: the JSON metadata.
    :param arrays: the numeric arrays.
    """

    path: Path
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(repr=False)

    def check(self, settings: Mapping[str, Any]) -> None:
        """Refuse (one line) a checkpoint saved for other settings (:func:`search_settings`).

        :param settings: this solve's settings.
        :raises ValueError: naming the first field that differs.
        """
        saved = self.meta.get("settings", {})
        for key, value in settings.items():
            if saved.get(key) != value:
                raise ValueError(
                    f"--resume {self.path}: the checkpoint belongs to another {key.replace('_sha256', '')} "
                    f"(saved {saved.get(key)!r}, this solve {value!r}); resume with the instance, method, gaps and options it was saved with"
                )


class Checkpoint:
    """Writes the search state to ``path`` every ``every_seconds`` (budget clock) or ``every_nodes`` nodes, and at the end.

    :param path: the checkpoint file (its folder must exist).
    :param every_seconds: seconds between saves (``inf``: only by nodes and at the end).
    :param every_nodes: nodes between saves (``None``: only by time and at the end).
    """

    def __init__(self, path: str | Path, every_seconds: float = 30.0, every_nodes: int | None = None) -> None:
        if not (isinstance(every_seconds, (int, float)) and every_seconds > 0 and not math.isnan(every_seconds)):
            raise ValueError(f"every_seconds: must be a number of seconds > 0 (inf: only at the end), got {every_seconds!r}")
        if every_nodes is not None and (isinstance(every_nodes, bool) or not isinstance(every_nodes, int) or every_nodes < 1):
            raise ValueError(f"every_nodes: must be an integer >= 1 or None, got {every_nodes!r}")
        self.path = Path(path)
        folder = self.path.parent if str(self.path.parent) else Path(".")
        if not folder.is_dir():  # found now, not at the first save deep in the search
            raise ValueError(f"--checkpoint {self.path}: folder {folder} does not exist")
        if self.path.is_dir():
            raise ValueError(f"--checkpoint {self.path}: is a folder, not a file")
        self.every_seconds, self.every_nodes = float(every_seconds), every_nodes
        self.settings: dict[str, Any] = {}  # filled in by solve()
        self.last_time = 0.0
        self.last_nodes = 0
        self.saves = 0

    def due(self, nodes: int, elapsed: float) -> bool:
        """Whether a periodic save is due.

        :param nodes: nodes bounded so far.
        :param elapsed: seconds since the solve started (budget clock).
        """
        if self.every_nodes is not None and nodes - self.last_nodes >= self.every_nodes:
            return True
        return elapsed - self.last_time >= self.every_seconds

    def save(self, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray], nodes: int, elapsed: float) -> None:
        """Write one save atomically (the previous one stays intact until the new one is complete).

        :param meta: the search's metadata (counters, the model's key); the settings are added here.
        :param arrays: the numeric arrays (no object dtype).
        :param nodes: nodes bounded so far.
        :param elapsed: seconds since the solve started.
        """
        for name, a in arrays.items():
            if a.dtype == object:  # never pickle: the file must hold data only
                raise TypeError(f"checkpoint array {name!r} has dtype object")
        doc = {"format": FORMAT, "settings": self.settings, **meta}
        buf = io.BytesIO()
        payload = {"meta": np.frombuffer(json.dumps(doc).encode("utf-8"), dtype=np.uint8), **arrays}
        np.savez(buf, **payload)  # type: ignore[arg-type]  # numpy stubs type **kwds as allow_pickle
        atomic_write_bytes(self.path, buf.getvalue())
        self.last_time, self.last_nodes = elapsed, nodes
        self.saves += 1


def load_checkpoint(path: str | Path) -> SavedSearch:
    """Read a checkpoint file written by :class:`Checkpoint`.

    :param path: the file.
    :raises ValueError: one line: missing, not a checkpoint of this format, unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--resume {path}: file not found (or not a regular file)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode("utf-8"))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, UnicodeDecodeError, EOFError) as exc:
        raise ValueError(f"--resume {path}: not a readable checkpoint file ({type(exc).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"--resume {path}: not a checkpoint of format {FORMAT!r}")
    return SavedSearch(path, meta, arrays)


#: ``Progress -> None``: the type of a progress callback.
ProgressCallback = Callable[[Progress], None]
