"""Command-line helpers of ``train.py`` and ``evaluate.py``: bad input is one line and exit 2.

The parser and the ``type=`` functions are the library's (:mod:`sddc_gym.cli_support`, shared with the
library's own CLIs, which cannot import the application); :func:`check_writable` checks an output
folder before any work.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import NoReturn

from sddc_gym.cli_support import OneLineParser, int_at_least, nonnegative_int, positive_float, positive_int

__all__ = ["OneLineParser", "check_writable", "die", "int_at_least", "nonnegative_int", "one_line", "positive_float", "positive_int"]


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
