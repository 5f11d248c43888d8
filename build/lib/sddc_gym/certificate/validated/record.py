"""The proof record: :class:`ConstantProof`, :class:`ProofRecord`, :func:`write_record`, :func:`summary`."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from typing import Any

import flint

COMMAND = "python -m sddc_gym.certificate.validated --out sddc_gym/data/proven_constants.json"


@dataclass(frozen=True)
class ConstantProof:
    """One proven constant.

    :param name: constant name.
    :param witness: a value attained (or, for ``Gamma``, numerically computed) - a lower estimate.
    :param proven: the rigorous upper bound.
    :param boxes: boxes evaluated in ``arb`` (0 for closed forms).
    :param seconds: wall time.
    :param method: one line.
    :param extra: further JSON-ready details.
    """

    name: str
    witness: float
    proven: float
    boxes: int
    seconds: float
    method: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ratio(self) -> float:
        """``proven / witness``."""
        return self.proven / self.witness if self.witness > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``witness, proven, ratio, boxes, seconds, method`` and the extras."""
        out = {
            "witness": self.witness,
            "proven": self.proven,
            "ratio": self.ratio,
            "boxes": self.boxes,
            "seconds": round(self.seconds, 3),
            "method": self.method,
        }
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class ProofRecord:
    """The result of :func:`prove_constants`.

    :param L1, L2, L3, gamma1, c0, Gamma: the constants.
    :param region: :func:`region_description`.
    :param tolerance: relative tolerance of the L1 branch and bound.
    :param max_boxes: its box budget.
    :param converged: whether it met the tolerance within the budget.
    :param seconds: total wall time.
    :param w_bar, w_lower: ``W(e) = |e|_inf``, so both are 1.
    """

    L1: ConstantProof
    L2: ConstantProof
    L3: ConstantProof
    gamma1: ConstantProof
    c0: ConstantProof
    Gamma: ConstantProof
    region: dict[str, Any]
    tolerance: float
    max_boxes: int
    converged: bool
    seconds: float
    w_bar: float = 1.0
    w_lower: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """The JSON structure of ``sddc_gym/data/proven_constants.json``."""
        constants = {name: getattr(self, name).to_dict() for name in ("L1", "L2", "L3", "gamma1", "c0")}
        constants["w_bar"] = self.w_bar
        constants["w_lower"] = self.w_lower
        return {
            "constants": constants,
            "Gamma": self.Gamma.to_dict(),
            "region": self.region,
            "tolerance": self.tolerance,
            "max_boxes": self.max_boxes,
            "converged": self.converged,
            "boxes": self.L1.boxes + self.L3.boxes,
            "seconds": round(self.seconds, 3),
            "library": f"python-flint {flint.__version__}",
            "command": COMMAND,
            "note": (
                "proven = rigorous upper bounds (arb ball arithmetic); witness = values attained at points "
                "(L1: sector ratio |Delta|/|e|; L1.jacobian_witness: largest ||J||_inf at a point of the proof box)"
            ),
        }


def write_record(record: ProofRecord | dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Write the record as JSON atomically (temporary file in the same directory, then ``os.replace``).

    :param record: a :class:`ProofRecord` or its dict.
    :param path: destination file.
    """
    if isinstance(record, ProofRecord):
        data = record.to_dict()
    elif isinstance(record, dict):
        data = record
    else:
        raise ValueError(f"record: must be a ProofRecord or dict, got {type(record).__name__}")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".proven_constants.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def summary(record: ProofRecord) -> str:
    """Human-readable table of a record.

    :param record: the proof record.
    """
    lines = [f"{'constant':8s} {'witness':>12s} {'proven':>12s} {'ratio':>8s} {'boxes':>9s} {'seconds':>8s}"]
    for name in ("L1", "L2", "L3", "Gamma", "gamma1", "c0"):
        p: ConstantProof = getattr(record, name)
        lines.append(f"{name:8s} {p.witness:12.6f} {p.proven:12.6f} {p.ratio:8.4f} {p.boxes:9d} {p.seconds:8.2f}")
    jw = record.L1.extra["jacobian_witness"]
    lines.append(f"L1 Jacobian witness {jw:.6f}; proven / Jacobian witness = {record.L1.proven / jw:.4f}; converged: {record.converged}")
    lines.append(f"total {record.seconds:.1f} s, tolerance {record.tolerance:g}, python-flint {flint.__version__}")
    return "\n".join(lines)
