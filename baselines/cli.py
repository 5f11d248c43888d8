"""Command-line helpers of ``train.py`` and ``evaluate.py``: bad input is one line and exit 2.

The parser and the ``type=`` functions are the library's (:mod:`sddc_gym.cli_support`, shared with the
library's own CLIs, which cannot import the application); :func:`check_writable` checks an output
folder before any work.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, NoReturn

from sddc_gym.certificate import DEFAULT_PROFILE, NORM_MODES, PROFILE_NAMES
from sddc_gym.cli_support import OneLineParser, int_at_least, nonnegative_int, positive_float, positive_int, seed_int

from .config.envs import OBS_MODES

__all__ = [
    "OneLineParser",
    "add_certificate_options",
    "certificate_choice",
    "check_writable",
    "die",
    "int_at_least",
    "nonnegative_int",
    "one_line",
    "positive_float",
    "positive_int",
    "seed_int",
]


def add_certificate_options(p: argparse.ArgumentParser, norm_help: str, obs_mode_help: str) -> None:
    """``--profile``, ``--T``, ``--norm``, ``--obs-mode`` and ``--constants``, the same in ``train.py`` and ``evaluate.py``.

    :param p: the parser.
    :param norm_help: ``--norm``'s help (what another norm means differs between training and scoring).
    :param obs_mode_help: ``--obs-mode``'s help (evaluate.py's applies to the reference policies only).
    """
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=DEFAULT_PROFILE,
        help="certificate profile (default proven: the lifted proof; proven-emulation: the emulation proof; paper: the paper's constants and printed norm)",
    )
    p.add_argument(
        "--T",
        type=positive_float,
        default=None,
        help="transmission interval in seconds (default: the profile's, proven 0.015, proven-emulation 0.005, paper 0.05)",
    )
    p.add_argument("--norm", choices=NORM_MODES, default=None, help=norm_help)
    p.add_argument("--obs-mode", choices=OBS_MODES, default="forklift", help=obs_mode_help)
    p.add_argument(
        "--constants",
        choices=("default", "estimated"),
        default="default",
        help="certificate constants: the profile's (default), or estimated on the arm (sampling, not a proof)",
    )


def certificate_choice(args: argparse.Namespace) -> dict[str, Any]:
    """The values of :func:`add_certificate_options`'s options, as the keywords ``RunSpec`` and ``evaluate_all`` take.

    :param args: the parsed command line.
    :return: ``T``, ``obs_mode``, ``constants``, ``profile`` and ``norm``.
    """
    return dict(T=args.T, obs_mode=args.obs_mode, constants=args.constants, profile=args.profile, norm=args.norm)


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
