"""One best-first branch-and-bound driver for the oracle's spatial B&B methods (McCormick, GGP).

Layering as in SCIP (the tree search owns nodes, the relaxation owns the LP/cone problem) and cvxpy
(a solver sees a problem only through a narrow interface): the driver knows nothing of McCormick or
GGP. A :class:`NodeModel` supplies

* ``bound(node, budget) -> (lb, solution) | None``: a valid lower bound of the node's subproblem and
  the relaxation's solution (``None``: the node is infeasible and pruned);
* ``branch(node, solution, ub) -> children | None``: the children boxes, already tightened (an empty list
  when every child is empty; ``None`` when the node cannot be split further, so its bound is final);
  ``ub`` is the incumbent's cost, which the model may use for reduced-cost bound tightening;
* ``candidate(solution, ub) -> Candidate | None``: a feasible point repaired from the relaxation's solution
  (the model may skip the repair when it can tell the point would not cost less than the incumbent ``ub``).

The driver owns the heap, fathoming with the gap rule ``UB - LB <= max(abs_gap, rel_gap |UB|)``, the
incumbent (new incumbents go through the ``polish`` callback a few times), the bound history, the node
and time limits (the solve's :class:`.budget.Budget`, phase ``"bnb"``, checked between nodes and handed to
``bound`` so a node's solve can be cut short) and a tqdm bar showing LB, UB and gap. The lower bound it returns is the least bound over
open nodes and nodes closed without proof (fathomed within the tolerance or not splittable), at least
the caller's ``root_lb`` and at most the incumbent: valid whenever each ``bound`` is.

Budget and progress (docs/oracle.md, "Budget, progress and resuming"): an ``on_progress`` callback gets a
:class:`.checkpoint.Progress` between nodes; a :class:`.checkpoint.Checkpoint` saves the whole search state
(the heap, the incumbent, the counters) between nodes and at the end, through the model's ``encode`` and
``decode`` (:class:`SavableModel`), and ``resume`` continues a saved search where it stopped: the nodes
already bounded are not bounded again and the search goes on as it would have without the interruption.
Without these arguments the driver reads no extra clock and behaves exactly as before.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

import numpy as np

from .backend import BackendResult, gap_tolerance
from .budget import Budget
from .candidates import Candidate
from .checkpoint import Checkpoint, Progress, ProgressCallback, SavedSearch

if TYPE_CHECKING:
    from .parallel import NodePool

__all__ = ["NodeModel", "SavableModel", "best_first", "bisect", "gap_tolerance"]

NodeT = TypeVar("NodeT")
SolT = TypeVar("SolT")


class NodeModel(Protocol[NodeT, SolT]):
    """What a relaxation must supply to :func:`best_first` (see the module docstring)."""

    def bound(self, node: NodeT, budget: Budget) -> tuple[float, SolT] | None:
        """Lower bound and relaxed solution of ``node``; ``None`` if infeasible.

        :param node: the node.
        :param budget: the solve's budget; once spent the solve may stop early (the bound must stay valid).
        """
        ...

    def branch(self, node: NodeT, solution: SolT, ub: float) -> Sequence[NodeT] | None:
        """Children of ``node`` (tightened); ``None`` if it cannot be split.

        :param node: the node.
        :param solution: its relaxed solution.
        :param ub: the incumbent's cost (``inf`` if none).
        """
        ...

    def candidate(self, solution: SolT, ub: float) -> Candidate | None:
        """A feasible point repaired from a relaxed solution, if any.

        :param solution: a relaxed solution.
        :param ub: the incumbent's cost (``inf`` if none).
        """
        ...


class SavableModel(Protocol[NodeT, SolT]):
    """What a node model adds to be checkpointed: its open nodes as plain arrays and back, and a key of its relaxation."""

    def encode(self, entries: Sequence[tuple[NodeT, SolT]]) -> dict[str, np.ndarray]:
        """The open nodes and their relaxed solutions as numeric arrays (no object dtype).

        :param entries: ``(node, solution)`` pairs in heap order.
        """
        ...

    def decode(self, arrays: dict[str, np.ndarray], count: int) -> list[tuple[NodeT, SolT]]:
        """Inverse of :meth:`encode`.

        :param arrays: the arrays :meth:`encode` returned.
        :param count: how many entries.
        """
        ...

    def state_key(self) -> str:
        """A hash of what the nodes refer to (the relaxation): a checkpoint of another relaxation is refused."""
        ...


class _Search(Generic[NodeT, SolT]):
    """State of one run: incumbent, heap of open nodes, closed-node bound, counters, history."""

    def __init__(
        self,
        model: NodeModel[NodeT, SolT],
        incumbent: Candidate | None,
        abs_gap: float,
        rel_gap: float,
        polish: Callable[[Candidate], Candidate] | None,
        max_polish: int,
        bar: Any,
    ) -> None:
        self.model, self.abs_gap, self.rel_gap = model, abs_gap, rel_gap
        self.polish, self.max_polish, self.bar = polish, max_polish, bar
        self.best = incumbent
        self.ub = incumbent.cost if incumbent is not None else np.inf
        self.heap: list[tuple[float, int, NodeT, SolT]] = []
        self.tie = itertools.count()
        self.closed_lb = np.inf  # least bound of nodes closed without proof (within tolerance, or unsplittable)
        self.nodes = self.n_polish = 0
        self.hist_lb: list[float] = []
        self.hist_ub: list[float] = []
        self.on_progress: ProgressCallback | None = None
        self.checkpoint: Checkpoint | None = None
        self.resumed_nodes = 0  # nodes bounded before the checkpoint this search resumed from
        self.pool: NodePool | None = None  # None: the sequential loop; else rounds of nodes on the pool

    def progress(self, glb: float, budget: Budget) -> None:
        if self.on_progress is not None:
            gap = self.ub - glb if np.isfinite(self.ub) else np.inf
            self.on_progress(Progress(self.nodes, len(self.heap), float(self.ub), float(glb), float(gap), budget.elapsed()))

    def save(self, budget: Budget, pending_record: bool = False) -> None:
        """Write the state to the checkpoint (``pending_record``: drop the history entry the loop will record again)."""
        assert self.checkpoint is not None
        model: Any = self.model
        cut = len(self.hist_lb) - 1 if pending_record else len(self.hist_lb)
        tie = next(self.tie)
        self.tie = itertools.count(tie)  # the tie counter is read, not consumed
        arrays: dict[str, np.ndarray] = {
            "heap_lb": np.array([e[0] for e in self.heap], dtype=float),
            "heap_tie": np.array([e[1] for e in self.heap], dtype=np.int64),
            "hist_lb": np.array(self.hist_lb[:cut], dtype=float),
            "hist_ub": np.array(self.hist_ub[:cut], dtype=float),
            **{f"node_{k}": v for k, v in model.encode([(e[2], e[3]) for e in self.heap]).items()},
        }
        if self.best is not None:
            arrays.update(best_pi=np.asarray(self.best.pi, dtype=float), best_u=np.asarray(self.best.u, dtype=float))
        meta = {
            "model_key": model.state_key(),
            "nodes": self.nodes,
            "n_polish": self.n_polish,
            "tie": tie,
            "open_nodes": len(self.heap),
            "closed_lb": float(self.closed_lb) if np.isfinite(self.closed_lb) else None,
            "best": None if self.best is None else {"cost": float(self.best.cost), "kappa": float(self.best.kappa)},
        }
        self.checkpoint.save(meta, arrays, self.nodes, budget.elapsed())

    def restore(self, saved: SavedSearch) -> None:
        """Continue from a checkpoint (the model must be the one it was saved from)."""
        model: Any = self.model
        meta, arrays = saved.meta, saved.arrays
        if meta.get("model_key") != model.state_key():
            raise ValueError(
                f"--resume {saved.path}: the checkpoint's relaxation differs from this solve's (e.g. the time limit cut the "
                "bounds before branching differently); resume with a time limit that lets the preprocessing finish"
            )
        count = int(meta["open_nodes"])
        entries = model.decode({k[5:]: v for k, v in arrays.items() if k.startswith("node_")}, count)
        self.heap = [(float(lb), int(t), n, s) for lb, t, (n, s) in zip(arrays["heap_lb"], arrays["heap_tie"], entries, strict=True)]
        self.tie = itertools.count(int(meta["tie"]))
        self.closed_lb = np.inf if meta["closed_lb"] is None else float(meta["closed_lb"])
        self.nodes = self.resumed_nodes = int(meta["nodes"])
        self.n_polish = int(meta["n_polish"])
        self.hist_lb, self.hist_ub = list(map(float, arrays["hist_lb"])), list(map(float, arrays["hist_ub"]))
        if meta["best"] is not None:
            b = meta["best"]
            saved_best = Candidate(float(b["cost"]), arrays["best_pi"], arrays["best_u"], float(b["kappa"]))
            if self.best is None or saved_best.cost <= self.best.cost:
                self.best, self.ub = saved_best, saved_best.cost

    def tol(self) -> float:
        return gap_tolerance(self.ub, self.abs_gap, self.rel_gap)

    def consider(self, solution: SolT) -> None:
        cand = self.model.candidate(solution, self.ub)
        if cand is not None and cand.cost < self.ub - 1e-15:
            self.accept(cand)

    def accept(self, cand: Candidate) -> None:
        """A cheaper pair becomes the incumbent (polished first, for the first few)."""
        # polishing (SLSQP) is the expensive part of a node: only the first few improvements
        if self.polish is not None and self.n_polish < self.max_polish:
            cand = self.polish(cand)
            self.n_polish += 1
        self.best, self.ub = cand, cand.cost

    def evaluate(self, node: NodeT, parent_lb: float, budget: Budget) -> None:
        """Bound ``node``, try its repaired point, and open it unless it is fathomed."""
        out = self.model.bound(node, budget)
        self.nodes += 1
        if self.bar is not None:
            self.bar.update(1)
        if out is None:
            return
        lb, sol = max(out[0], parent_lb), out[1]
        if lb < self.ub - self.tol():
            self.consider(sol)
        if lb < self.ub - self.tol():
            heapq.heappush(self.heap, (lb, next(self.tie), node, sol))
        else:
            self.closed_lb = min(self.closed_lb, lb)

    def global_lb(self) -> float:
        return min(self.heap[0][0] if self.heap else np.inf, self.closed_lb)

    def record(self) -> float:
        glb = self.global_lb()
        self.hist_lb.append(float(glb))
        self.hist_ub.append(float(self.ub))
        if self.bar is not None:
            gap = self.ub - glb if np.isfinite(self.ub) and np.isfinite(glb) else np.inf
            self.bar.set_postfix(LB=f"{glb:.6g}", UB=f"{self.ub:.6g}", gap=f"{gap:.2e}", refresh=False)
        return glb

    def run(self, max_nodes: int, budget: Budget) -> bool:
        """The node loop; returns whether it stopped with the last history entry recorded for a state still open."""
        while self.heap:
            if self.checkpoint is not None and self.checkpoint.due(self.nodes, budget.elapsed()):
                self.save(budget)
            glb = self.record()
            self.progress(glb, budget)
            if self.ub - glb <= self.tol() or self.nodes >= max_nodes or budget.expired("bnb"):
                return True
            if self.pool is not None:
                self.round(self.pool, budget)
                continue
            lb, _, node, sol = heapq.heappop(self.heap)
            if lb >= self.ub - self.tol():
                self.closed_lb = min(self.closed_lb, lb)  # fathomed within tolerance: its bound still limits the certificate
                continue
            children = self.model.branch(node, sol, self.ub)
            if children is None:
                self.closed_lb = min(self.closed_lb, lb)
                continue
            for child in children:
                self.evaluate(child, lb, budget)
        return False

    def round(self, pool: NodePool, budget: Budget) -> None:
        """Pop up to ``pool.batch`` open nodes, expand them on the pool, apply the answers in the order sent."""
        batch: list[tuple[NodeT, SolT, float]] = []
        while self.heap and len(batch) < pool.batch:
            lb, _, node, sol = heapq.heappop(self.heap)
            if lb >= self.ub - self.tol():
                self.closed_lb = min(self.closed_lb, lb)
            else:
                batch.append((node, sol, lb))
        if not batch:
            return
        for (_, _, lb), res in zip(batch, pool.expand(batch, self.ub, self.abs_gap, self.rel_gap, budget), strict=True):
            if res is None:  # cannot be split: its bound is final
                self.closed_lb = min(self.closed_lb, lb)
                continue
            self.nodes += res.bounded
            if self.bar is not None:
                self.bar.update(res.bounded)
            for child, clb, sol, cand in res.children:
                if clb < self.ub - self.tol() and cand is not None and cand.cost < self.ub - 1e-15:
                    self.accept(cand)
                if clb < self.ub - self.tol():
                    heapq.heappush(self.heap, (clb, next(self.tie), child, sol))
                else:
                    self.closed_lb = min(self.closed_lb, clb)


def bisect(
    lo: np.ndarray, hi: np.ndarray, index: int | tuple[int, ...], at: float
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The two halves of the box ``[lo, hi]`` split at ``at`` in coordinate ``index`` (lower half first; new arrays).

    :param lo: the box's lower corner.
    :param hi: its upper corner.
    :param index: the coordinate split (an entry of a multi-dimensional box: a tuple).
    :param at: where, in ``[lo[index], hi[index]]``.
    """
    lower_hi, upper_lo = hi.copy(), lo.copy()
    lower_hi[index] = at
    upper_lo[index] = at
    return (lo.copy(), lower_hi), (upper_lo, hi.copy())


def best_first(
    model: NodeModel[NodeT, SolT],
    root: NodeT | None,
    incumbent: Candidate | None,
    root_lb: float,
    abs_gap: float,
    rel_gap: float,
    max_nodes: int,
    budget: Budget,
    polish: Callable[[Candidate], Candidate] | None = None,
    max_polish: int = 8,
    progress: str | None = None,
    on_progress: ProgressCallback | None = None,
    checkpoint: Checkpoint | None = None,
    resume: SavedSearch | None = None,
    pool: NodePool | None = None,
) -> BackendResult:
    """Best-first branch and bound of ``model`` from ``root`` until the gap rule holds or a limit is hit.

    :param model: the node model.
    :param root: the root node (``None``: the root is empty, e.g. cut off by tightening).
    :param incumbent: a feasible starting point, if any.
    :param root_lb: a valid lower bound known before branching.
    :param abs_gap: absolute stopping gap.
    :param rel_gap: relative stopping gap (times ``|UB|``).
    :param max_nodes: cap on bounded nodes (each ``bound`` call counts).
    :param budget: the solve's budget (phase ``"bnb"``); checked before the root and between nodes, handed to ``bound``.
    :param polish: ``Candidate -> Candidate`` local improvement applied to new incumbents.
    :param max_polish: at most this many polishing calls.
    :param progress: tqdm bar description (``None``: no bar).
    :param on_progress: called with a :class:`.checkpoint.Progress` between nodes (``None``: no reports).
    :param checkpoint: saves the search state between nodes and at the end (the model must be a :class:`SavableModel`).
    :param resume: a loaded checkpoint to continue from instead of bounding ``root`` (its incumbent replaces
        ``incumbent`` unless that one is cheaper); ``info["resumed_nodes"]`` counts the nodes it had bounded.
    :param pool: expand rounds of ``pool.batch`` open nodes on it (:mod:`.parallel`; the root is bounded here);
        ``None``: the sequential loop.
    """
    bar = None
    if progress is not None:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_nodes, desc=progress, unit="node", leave=False)
    search = _Search(model, incumbent, abs_gap, rel_gap, polish, max_polish, bar)
    search.on_progress, search.checkpoint, search.pool = on_progress, checkpoint, pool
    pending = False
    if resume is not None:
        search.restore(resume)
        if bar is not None:
            bar.update(search.nodes)
        started = True  # the saved search ran: its heap and closed bound cover the domain
        pending = search.run(max_nodes, budget)
    else:
        started = max_nodes > 0 and not budget.expired("bnb")
        if started and root is not None:
            search.evaluate(root, root_lb, budget)
            pending = search.run(max_nodes, budget)
    if checkpoint is not None and started:
        search.save(budget, pending_record=pending)
    if bar is not None:
        bar.close()
    ub = search.ub
    # once the search ran, every part of the domain is open, closed with a bound, or proven empty
    glb = max(min(search.global_lb(), ub), root_lb) if started else root_lb
    glb = float(min(glb, ub))
    search.hist_lb.append(glb)
    search.hist_ub.append(float(ub))
    return BackendResult(
        best=search.best,
        lower_bound=glb,
        nodes=search.nodes,
        history_lb=search.hist_lb,
        history_ub=search.hist_ub,
        closed=ub - glb <= search.tol(),
        info={"resumed_nodes": search.resumed_nodes} if resume is not None else {},
    )
