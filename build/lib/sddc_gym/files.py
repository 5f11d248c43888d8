"""Atomic file writes (a reader sees the old file or the new one, never a truncated mix) and JSON file reads (one-line errors)."""

from __future__ import annotations

import json
import math
import os
import stat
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


def ensure_folder(path: str | Path, flag: str = "--out") -> Path:
    """Create an output folder and its missing parents (as every CLI of the project does), and check it is writable.

    :param path: the folder.
    :param flag: the option named in the error.
    :raises ValueError: one line naming ``flag``: a file is in the way, or the folder cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag}: {path} is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"{flag}: {path} is not writable ({exc.strerror or type(exc).__name__})") from None
    return path


#: Largest JSON file :func:`read_json` reads (bytes): an endless input (a FIFO, a device) is refused, a huge one is cut off.
MAX_JSON_BYTES = 16 * 2**20


class _DuplicateKey(ValueError):
    """A JSON object with the same key twice."""


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``object_pairs_hook``: a key given twice is an error (``json`` would keep the last silently)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _json_int(text: str) -> int | float:
    """``parse_int``: an integer no float can hold (``1e400`` written as digits) reads as an infinity, so the
    field's own finiteness check names it, instead of an ``OverflowError`` deep inside."""
    try:
        value = int(text)
        float(value)
    except (OverflowError, ValueError):  # ValueError: more digits than Python converts
        return -math.inf if text.startswith("-") else math.inf
    return value


def read_json(path: str | Path, what: str, kind: str) -> Any:
    """Parse a JSON file; every way it can fail is one ``ValueError`` line starting with ``what:``.

    Only regular files of at most :data:`MAX_JSON_BYTES` are read; a key given twice in an object
    is refused; a number too large for a float reads as an infinity (refused by the field's check).

    :param path: the file.
    :param what: the prefix of the messages, e.g. ``"instance"``.
    :param kind: what the file should be, for the messages, e.g. ``"an instance file"``.
    :raises ValueError: missing file, a folder or another non-regular file, too large, not UTF-8, unreadable,
        not JSON, a duplicate key, nested too deeply.
    """
    path = Path(path)
    try:
        st = path.stat()
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what}: {path} is not a regular file (a device, FIFO or socket), not {kind}")
        with path.open("rb") as fh:
            raw = fh.read(MAX_JSON_BYTES + 1)
        if len(raw) > MAX_JSON_BYTES:
            raise ValueError(f"{what}: {path} is larger than {MAX_JSON_BYTES} bytes, the limit for {kind}")
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ValueError(f"{what}: file not found: {path}") from None
    except IsADirectoryError:
        raise ValueError(f"{what}: {path} is a directory, not {kind}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{what}: {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {path}: {exc.strerror}") from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicates, parse_int=_json_int)
    except _DuplicateKey as exc:
        raise ValueError(f"{what}: {exc.args[0]}: key given twice in {path}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what}: {path} is not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise ValueError(f"{what}: {path} is nested too deeply to be {kind}") from None
