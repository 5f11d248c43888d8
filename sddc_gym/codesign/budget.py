"""One time budget per :func:`sddc_gym.codesign.solve`: a deadline, an injectable clock, the phase it stopped in.

A :class:`Budget` is created once per solve and handed to every phase (docs/oracle.md, "The time budget").
Each phase asks :meth:`Budget.expired` with its name (one of :data:`PHASES`) before each unit of work it
can skip (an LP, an SLSQP iteration, a node), and hands :meth:`Budget.remaining` to HiGHS and SCIP as their
own limit. The first phase that finds the budget spent is recorded in :attr:`Budget.stopped_in`, which the
result reports (:attr:`sddc_gym.codesign.CodesignResult.stopped_in`).

The clock is any ``() -> float`` in seconds (default :func:`time.perf_counter`); a test injects a fake one
(e.g. one that advances by a fixed step per call) to interrupt a phase deterministically, whatever the load.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

__all__ = ["PHASES", "Budget"]

#: The phases that check the budget, in the order a solve meets them.
PHASES: tuple[str, ...] = (
    "presolve",  # after the least kappa, the unconstrained bound and the slack check (always computed)
    "start",  # the power best response of the least-kappa forklift policy (the first start pair)
    "line_search",  # next_state: the exact LP at outages towards the least one (between LPs)
    "improve_by_outage",  # next_state: alternating the two exact LPs (between LPs)
    "local_search",  # next_state: the linearised trust-region steps (between steps)
    "polish",  # SLSQP on (pi, u) (between iterations)
    "occupation_bounds",  # the 2N LPs bounding d[s] (between LPs)
    "relaxation",  # mccormick: building the relaxation and its LP
    "obbt",  # mccormick: root bound tightening (between LPs)
    "bnb",  # the best-first node loop (between nodes; a node's LP gets the remaining time)
    "strong_branching",  # mccormick: strong branching candidates (between child LPs)
    "ggp",  # ggp: before building the formulation (cvxpy's import and compilation)
    "scip_build",  # scip: building the model (between constraints)
    "scip_solve",  # scip: before SCIP's solve (SCIP gets the remaining time as limits/time)
    "scip_repair",  # scip: repairing SCIP's solutions (between repairs)
)


class Budget:
    """A deadline on an injectable clock, shared by every phase of one solve.

    :param seconds: the time allowed from now (``math.inf``: unlimited), finite or infinite ``>= 0``.
    :param clock: ``() -> float`` seconds (default :func:`time.perf_counter`).
    """

    def __init__(self, seconds: float = math.inf, clock: Callable[[], float] = time.perf_counter) -> None:
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or math.isnan(seconds) or seconds < 0:
            raise ValueError(f"seconds: must be a number >= 0 (math.inf: unlimited), got {seconds!r}")
        self.clock = clock
        self.started = float(clock())
        self.deadline = self.started + float(seconds)
        #: the first phase that found the budget spent (``None``: none did)
        self.stopped_in: str | None = None
        #: the clock's reading at each phase's first check (diagnostics: with a fake clock that advances by a fixed
        #: step per reading, a second run with the deadline just below a phase's reading stops at its first check)
        self.first_checks: dict[str, float] = {}

    @classmethod
    def unlimited(cls) -> Budget:
        """A budget that never expires (for direct calls of a phase outside :func:`solve`)."""
        return cls(math.inf)

    def remaining(self) -> float:
        """Seconds left (``>= 0``; ``inf`` when unlimited): the limit to hand to HiGHS or SCIP."""
        if math.isinf(self.deadline):
            return math.inf
        return max(self.deadline - float(self.clock()), 0.0)

    def elapsed(self) -> float:
        """Seconds since the budget was created, on its clock."""
        return float(self.clock()) - self.started

    def expired(self, phase: str) -> bool:
        """Whether the time is up; the first phase to see it is recorded in :attr:`stopped_in`.

        :param phase: the asking phase, one of :data:`PHASES`.
        """
        if phase not in PHASES:
            raise ValueError(f"phase: must be one of {PHASES}, got {phase!r}")
        if math.isinf(self.deadline):
            return False
        now = float(self.clock())
        self.first_checks.setdefault(phase, now)
        if now <= self.deadline:
            return False
        if self.stopped_in is None:
            self.stopped_in = phase
        return True
