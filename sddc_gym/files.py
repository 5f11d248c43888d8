"""Atomic file writes (a reader sees the old file or the new one, never a truncated mix) and JSON file reads (one-line errors)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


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


def read_json(path: str | Path, what: str, kind: str) -> Any:
    """Parse a JSON file; every way it can fail is one ``ValueError`` line starting with ``what:``.

    :param path: the file.
    :param what: the prefix of the messages, e.g. ``"instance"``.
    :param kind: what the file should be, for the messages, e.g. ``"an instance file"``.
    :raises ValueError: missing file, a folder, not UTF-8, unreadable, not JSON, nested too deeply.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{what}: file not found: {path}") from None
    except IsADirectoryError:
        raise ValueError(f"{what}: {path} is a directory, not {kind}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{what}: {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {path}: {exc.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what}: {path} is not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise ValueError(f"{what}: {path} is nested too deeply to be {kind}") from None
