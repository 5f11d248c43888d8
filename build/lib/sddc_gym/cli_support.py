"""Shared command-line validation of every CLI (the library's and ``train.py`` / ``evaluate.py``).

Bad input is one line and exit 2: :class:`OneLineParser` reports every argparse error as one
``prog: error: ...`` line (no usage block); the ``type=`` functions reject bad numbers while
parsing, naming the flag.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import NoReturn, TypeVar

T = TypeVar("T", int, float)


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


#: Largest seed: what ``numpy.random.seed`` (and so SB3's ``set_random_seed``) accepts, ``2**32 - 1``.
SEED_MAX = 2**32 - 1


def seed_int(text: str) -> int:
    """``argparse`` type: a seed, an integer in ``0..2**32 - 1`` (checked at parse time, before any folder exists)."""
    v = _int(text)
    if not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer in 0..{SEED_MAX} (2**32 - 1), got {v}")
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


def int_at_least(minimum: int) -> Callable[[str], int]:
    """``argparse`` type: an integer ``>= minimum``.

    :param minimum: the least accepted value.
    """

    def parse(text: str) -> int:
        v = _int(text)
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {v}")
        return v

    return parse


def checked(convert: Callable[[str], T], ok: Callable[[T], bool], rule: str) -> Callable[[str], T]:
    """``argparse`` type: ``convert(text)``, refused with ``must be RULE, got 'TEXT'`` if it fails or ``ok`` says no.

    :param convert: ``int`` or ``float``.
    :param ok: the rule as a test of the converted value.
    :param rule: the rule in words, e.g. ``"a finite number >= 0"``.
    """

    def parse(text: str) -> T:
        try:
            v = convert(text)
        except ValueError:
            v = None
        if v is None or not ok(v):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text!r}")
        return v

    return parse
