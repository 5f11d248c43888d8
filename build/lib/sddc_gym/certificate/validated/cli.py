"""``python -m sddc_gym.certificate.validated``: prove the constants, print or write the record."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import NoReturn

from .prove import COARSE_TOLERANCE, DEFAULT_TOLERANCE, prove_constants
from .record import summary, write_record


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sddc_gym.certificate.validated [--coarse] [--out FILE] [--json]``.

    :param argv: arguments (default ``sys.argv[1:]``).
    :return: exit status (2 on bad arguments).
    """
    ap = _Parser(prog="python -m sddc_gym.certificate.validated", description="Prove the certificate constants with python-flint arb.")
    ap.add_argument("--coarse", action="store_true", help=f"quick proof (tolerance {COARSE_TOLERANCE:g})")
    ap.add_argument("--tolerance", type=float, default=None, help=f"relative tolerance of the L1 proof (default {DEFAULT_TOLERANCE:g})")
    ap.add_argument("--max-boxes", type=int, default=2_000_000)
    ap.add_argument("--out", default=None, help="write the JSON record here (atomically)")
    ap.add_argument("--json", action="store_true", help="print the JSON record on stdout")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    tol = args.tolerance if args.tolerance is not None else (COARSE_TOLERANCE if args.coarse else DEFAULT_TOLERANCE)
    try:
        rec = prove_constants(tolerance=tol, max_boxes=args.max_boxes, progress=not args.no_progress)
    except ValueError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    if args.out:
        write_record(rec, args.out)
    if args.json:
        print(json.dumps(rec.to_dict(), indent=2))
    else:
        print(summary(rec))
    return 0
