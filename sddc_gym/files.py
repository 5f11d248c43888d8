"""Atomic file writes: a reader sees the old file or the new one, never a truncated mix."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``.

    :param path: destination; its folder must exist.
    :param data: the bytes to write.
    :raises ValueError: the folder does not exist or is not writable (one line).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except FileNotFoundError:
        raise ValueError(f"{path}: folder {folder} does not exist") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot write in {folder} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text.

    :param path: destination.
    :param text: the text to write.
    """
    atomic_write_bytes(path, text.encode("utf-8"))
