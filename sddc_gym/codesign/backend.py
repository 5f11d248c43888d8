"""The typed seam between :func:`sddc_gym.codesign.solve` and its backends (McCormick B&B, GGP, SCIP).

:func:`~sddc_gym.codesign.solve` does the shared preprocessing (infeasibility by the least kappa, the slack
check, the start pair), then hands one :class:`BackendInput` to the chosen :class:`Backend`'s ``run``, which
returns one :class:`BackendResult`; the best-first driver (:func:`.bnb.best_first`) returns the same type.
A new backend is a class with ``name``, ``options`` and ``run``, registered in :data:`.solver.BACKENDS`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..model import CodesignInstance
from .budget import Budget
from .candidates import Candidate
from .checkpoint import Checkpoint, ProgressCallback, SavedSearch

__all__ = ["NOT_STARTED", "Backend", "BackendInput", "BackendResult", "gap_tolerance"]

#: The status of an external solver (SCIP) that the budget stopped before its solve started.
NOT_STARTED = "not started (time limit reached while building the model)"


def gap_tolerance(ub: float, abs_gap: float, rel_gap: float) -> float:
    """``max(abs_gap, rel_gap |ub|)`` (0 without a finite incumbent): prune a node whose bound is within it of ``ub``.

    :param ub: the incumbent's cost.
    :param abs_gap: absolute gap.
    :param rel_gap: relative gap.
    """
    return max(abs_gap, rel_gap * abs(ub)) if np.isfinite(ub) else 0.0


@dataclass(frozen=True)
class BackendInput:
    """What a backend receives from :func:`~sddc_gym.codesign.solve`.

    :param instance: the instance (known feasible: least kappa ``<= threshold``; constraint not slack).
    :param start: a feasible start pair (the backend returns it or a cheaper one).
    :param root_lb: a valid lower bound known before branching (``V_mdp + lambda min c_p``).
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap (times ``|UB|``).
    :param max_nodes: node limit.
    :param budget: the solve's time budget (every phase checks it; HiGHS and SCIP get its remaining time).
    :param progress: show a tqdm bar.
    :param polish: ``Candidate -> Candidate`` local improvement of new incumbents (``None``: none).
    :param options: the backend's own keywords (``solve(**method_options)``).
    :param on_progress: progress callback of the B&B (:class:`.checkpoint.Progress`; ``None``: none).
    :param checkpoint: where the B&B saves its state (McCormick only; ``None``: no saves).
    :param resume: a loaded checkpoint to continue from (McCormick only; ``None``: a fresh search).
    """

    instance: CodesignInstance
    start: Candidate | None
    root_lb: float
    abs_gap: float
    rel_gap: float
    max_nodes: int
    budget: Budget
    progress: bool = False
    polish: Callable[[Candidate], Candidate] | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    on_progress: ProgressCallback | None = None
    checkpoint: Checkpoint | None = None
    resume: SavedSearch | None = None


@dataclass(frozen=True)
class BackendResult:
    """What a backend (and the best-first driver) returns.

    :param best: the incumbent (``None`` if none was found or given).
    :param lower_bound: a valid lower bound on the optimum (at most ``best.cost``).
    :param nodes: relaxations (nodes) solved.
    :param history_lb: the global lower bound as it moved.
    :param history_ub: the incumbent's cost alongside.
    :param closed: the gap rule ``UB - LB <= max(abs_gap, rel_gap |UB|)`` holds at the end.
    :param info: backend diagnostics (merged into :attr:`~sddc_gym.codesign.CodesignResult.info`).
    :param eps: the variable floor the backend used (GGP; 0 otherwise).
    """

    best: Candidate | None
    lower_bound: float
    nodes: int
    history_lb: list[float]
    history_ub: list[float]
    closed: bool
    info: dict[str, Any] = field(default_factory=dict)
    eps: float = 0.0

    @classmethod
    def unstarted(cls, job: BackendInput, info: dict[str, Any], eps: float = 0.0) -> BackendResult:
        """No search ran (budget spent, or refused): the start pair and the root bound, closed if the gap rule holds.

        :param job: the backend's input.
        :param info: why (``{"stopped": ...}`` or the backend's own keys).
        :param eps: the backend's floor.
        """
        ub = job.start.cost if job.start is not None else np.inf
        lb = float(min(job.root_lb, ub))
        closed = bool(ub - lb <= gap_tolerance(ub, job.abs_gap, job.rel_gap))
        return cls(job.start, lb, 0, [job.root_lb], [float(ub)], closed, info, eps)


class Backend(Protocol):
    """One method of :func:`~sddc_gym.codesign.solve` (see the module docstring)."""

    #: the method name (``solve(method=...)``)
    name: str
    #: the ``method_options`` it accepts (``None``: any, checked by the backend itself)
    options: tuple[str, ...] | None

    def run(self, job: BackendInput) -> BackendResult:
        """Search from ``job.start`` until the gap rule holds or a limit (nodes, ``job.budget``) is hit.

        :param job: the input.
        """
        ...
