"""Shared command-line validation of ``train.py`` and ``evaluate.py``: bad input is one line and exit 2.

:class:`OneLineParser` reports every argparse error as one ``prog: error: ...`` line (no usage
block); the ``type=`` functions below reject bad numbers while parsing, naming the flag;
:func:`check_writable` checks an output folder before any work.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one ``prog: error: message`` line on stderr (exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message.splitlines()[0] if message else 'bad arguments'}\n")

    def fail(self, message: str) -> NoReturn:
        """The same one line for a check made after parsing.

        :param message: the error, naming the flag.
        """
        self.error(message)


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """``argparse`` type: an integer ``>= 1``."""
    v = _int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v}")
    return v


def nonnegative_int(text: str) -> int:
    """``argparse`` type: an integer ``>= 0``."""
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {v}")
    return v


def positive_float(text: str) -> float:
    """``argparse`` type: a finite number ``> 0`` (rejects ``nan``, ``inf``, ``0``, negatives)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def check_writable(out: Path, flag: str = "--out") -> None:
    """Create ``out`` and check a file can be written there, before any work.

    :param out: the output folder.
    :param flag: the option named in the error.
    :raises ValueError: one line naming ``flag``.
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{flag}: {out} is not writable ({exc.strerror or type(exc).__name__})") from None


def one_line(exc: BaseException) -> str:
    """``str(exc)``'s first line (the exception's type if empty).

    :param exc: an exception.
    """
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def die(prog: str, message: str) -> NoReturn:
    """Print ``prog: error: message`` (one line) and exit 2.

    :param prog: ``train.py`` or ``evaluate.py``.
    :param message: the error, naming the flag.
    """
    print(f"{prog}: error: {message.splitlines()[0] if message else 'failed'}", file=sys.stderr)
    raise SystemExit(2)
