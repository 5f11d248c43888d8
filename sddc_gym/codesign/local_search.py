"""Local search on the per-state outage: sequential linear programming with a trust region (``next_state``).

For fixed per-state outages ``t`` the co-design problem is an LP (:func:`.candidates.candidate_from_outage`), and
for a fixed forklift policy so is the power (the best response). Alternating the two
(:func:`.candidates.improve_by_outage`) stops at a point where neither LP alone can improve, which on the factory
rungs is well above the optimum (rung 64: 1.41849 against 1.41762). A step that moves the occupation ``delta``
and the outage ``t`` *together* leaves such points. In the variables ``(delta, t, z)`` the problem has two
bilinear parts: the certificate rows ``sum_a delta[s][a] (P[a][s] . t - threshold) <= 0`` and the power cost
``lambda d[s] g_s(t[s])`` (``g_s``: the cheapest power mix of outage ``t[s]``, convex and piecewise linear in
``t[s]``, with ``z[s] >= g_s(t[s])`` by its supporting lines). Linearised at the current pair ``(delta0, t0)``
(first order in ``delta t``; ``g_s`` itself stays exact through ``z``), each step is one sparse LP, solved by
HiGHS, within the trust region ``|t - t0| <= radius``.

**Why the result is certified.** The LP point is only a proposal: its ``t`` goes through the exact LP for fixed
outages and the exact power best response (:func:`.candidates.candidate_from_outage`, then
:func:`.candidates.improve_by_outage`), which re-certify it (``inst.kappa <= threshold``). A step is accepted
only when that certified pair is cheaper; then the radius doubles, otherwise it halves (the standard trust-region
rule), until it falls below :data:`MIN_RADIUS`, the step cap is reached or the budget is spent.

**Restarts** (:func:`restart_from_perturbations`, a multi-start local search). The trust-region steps stop at a local
optimum of the linearised problem; on rung 128 every node LP point of the first 600 B&B nodes led back to the
same one (1.4184371). A restart perturbs the start pair's outage by seeded Gaussian noise, takes the first
certified exact-LP pair towards the least outage (:func:`.candidates.candidate_towards_least_outage`), alternates
and steps from there; the cheapest pair of all restarts wins. Each restart has its own seed and their number is a
count, not a time, so the result does not depend on the machine's load or on how many workers share them.

**Why by hand.** SciPy's SLSQP (:func:`.candidates.polish`) is dense, cubic in the ``N (M + L)`` variables, and
is used only on small instances; an interior-point NLP solver would add a compiled dependency for a local
method whose points must be re-certified by these same LPs anyway. The step LP has the structure of the LPs
the oracle already solves (the flow rows, one certificate row per state) and reuses HiGHS.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy import sparse

from ..model import CodesignInstance
from ._highs import new_highs, solve_dense
from .budget import Budget
from .candidates import Candidate, candidate_from_outage, candidate_towards_least_outage, cheapest_power, improve_by_outage
from .exact import FEAS_MARGIN, LP_OPTIONS, flow_matrix, row_kind

__all__ = ["default_restarts", "improve_by_linearisation", "power_cost_lines", "restart", "restart_from_perturbations"]

#: The first step's trust-region radius on ``t`` (outage probabilities, so an absolute radius).
START_RADIUS = 0.05
#: The radius never grows past this.
MAX_RADIUS = 0.5
#: The search stops once the radius falls below this.
MIN_RADIUS = 1e-5
#: At most this many steps (step LPs) per call.
MAX_STEPS = 60
#: SLSQP polishing (dense, cubic in the variables) only up to this many policy entries ``N (M + L)``; beyond it the
#: steps here and the restarts do the local search.
POLISH_MAX_VARS = 200
#: Restarts of the start pair (:func:`restart_from_perturbations`) on instances beyond :data:`POLISH_MAX_VARS`.
RESTARTS = 8
#: The perturbations' standard deviations on the outage, used in turn (small moves and jumps to other basins).
RESTART_SCALES = (0.02, 0.05, 0.1, 0.2)
#: Where a perturbed outage admits no certified policy: the weights towards the least outage tried in turn.
RESTART_STEPS = (0.0, 0.25, 0.5, 1.0)


def power_cost_lines(inst: CodesignInstance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The supporting lines of each state's cheapest-power cost ``g_s(t)`` (its lower convex envelope).

    The line through levels ``i`` and ``j`` (``theta[s][i] > theta[s][j]``) supports the envelope iff no level
    lies below it; the maximum of the supporting lines is ``g_s`` on ``[min_l theta[s][l], max_l theta[s][l]]``.

    :param inst: the instance.
    :return: ``(state, intercept, slope)`` per line, so that ``g_s(t) = max over lines of state s``.
    """
    theta, cp = inst.theta, inst.channel.power_cost
    ti, tj = theta[:, :, None], theta[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(ti > tj, (cp[:, None] - cp[None, :])[None] / (ti - tj), 0.0)
    intercept = cp[None, :, None] - slope * ti
    # a line supports the envelope when every level is on or above it
    below = cp[None, None, None, :] < intercept[..., None] + slope[..., None] * theta[:, None, None, :] - 1e-12
    keep = (ti > tj) & ~below.any(axis=-1)
    s, i, j = np.nonzero(keep)
    return s, intercept[s, i, j], slope[s, i, j]


class _StepLP:
    """The linearised step's LP of one instance (its fixed rows built once)."""

    def __init__(self, inst: CodesignInstance) -> None:
        self.inst = inst
        n, m = inst.n_states, inst.n_actions
        self.nd = n * m
        A_flow, self.b_flow = flow_matrix(inst)
        self.flow = sparse.csr_matrix(A_flow)
        self.line_state, self.line_a, self.line_b = power_cost_lines(inst)
        k = self.line_state.size
        lines_t = sparse.csr_matrix((self.line_b, (np.arange(k), self.line_state)), shape=(k, n))
        lines_z = sparse.csr_matrix((-np.ones(k), (np.arange(k), self.line_state)), shape=(k, n))
        self.lines = sparse.hstack([sparse.csr_matrix((k, self.nd)), lines_t, lines_z])
        self.row_index = np.repeat(np.arange(n), m)
        self.t_lo, self.t_hi = inst.theta.min(axis=1), inst.theta.max(axis=1)
        cp = inst.channel.power_cost
        self.z_lo, self.z_hi = np.full(n, float(cp.min())), np.full(n, float(cp.max()))
        self.highs = new_highs()
        for key, value in LP_OPTIONS.items():
            self.highs.setOptionValue(key, value)

    def propose(self, delta0: np.ndarray, t0: np.ndarray, g0: np.ndarray, radius: float, budget: Budget) -> np.ndarray | None:
        """The step LP's ``t`` (``None`` if it is not solved to optimality in the budget).

        :param delta0: the current occupation, shape ``(N, M)``.
        :param t0: the current per-state outage, shape ``(N,)``.
        :param g0: ``g_s(t0[s])``, shape ``(N,)``.
        :param radius: the trust region's half-width on ``t``.
        :param budget: the LP gets the remaining time.
        """
        inst = self.inst
        n, nd = inst.n_states, self.nd
        q0 = np.einsum("ast,t->sa", inst.P, t0)
        d0 = delta0.sum(axis=1)
        coupling = np.einsum("sa,ask->sk", delta0, inst.P)  # d(row s) / d t[k] at delta0
        cert_delta = sparse.csr_matrix(((q0 - (inst.threshold - FEAS_MARGIN)).reshape(-1), (self.row_index, np.arange(nd))), shape=(n, nd))
        A = sparse.vstack(
            [
                sparse.hstack([self.flow, sparse.csr_matrix((n, 2 * n))]),
                sparse.hstack([cert_delta, sparse.csr_matrix(coupling), sparse.csr_matrix((n, n))]),
                self.lines,
            ],
            format="csc",
        )
        k = self.line_a.size
        c = np.concatenate([(inst.mdp.cost + inst.weight * g0[:, None]).reshape(-1), np.zeros(n), inst.weight * d0])
        top = float(np.max(np.abs(c)))
        res = solve_dense(
            self.highs,
            c / top if top > 0 else c,
            A,
            np.concatenate([self.b_flow, np.full(n + k, -np.inf)]),
            np.concatenate([self.b_flow, coupling @ t0, -self.line_a]),
            np.concatenate([np.zeros(nd), np.maximum(self.t_lo, t0 - radius), self.z_lo]),
            np.concatenate([np.ones(nd), np.minimum(self.t_hi, t0 + radius), self.z_hi]),
            budget.remaining(),
            (A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data),
        )
        if res.status != "optimal" or res.x is None:
            return None
        return np.clip(res.x[nd : nd + n], self.t_lo, self.t_hi)


def improve_by_linearisation(
    inst: CodesignInstance,
    cand: Candidate,
    budget: Budget,
    radius: float = START_RADIUS,
    max_steps: int = MAX_STEPS,
) -> Candidate:
    """Trust-region steps of the linearised problem from ``cand``, each re-certified exactly (module docstring).

    :param inst: the instance (``next_state`` norm).
    :param cand: a certified candidate.
    :param budget: the solve's budget (phase ``"local_search"``), checked before each step.
    :param radius: the first step's trust-region radius on the outage, ``> 0``.
    :param max_steps: at most this many step LPs, ``>= 0``.
    :return: the cheapest certified pair found (``cand`` if no step improved it).
    :raises ValueError: ``radius`` or ``max_steps`` out of range (one line naming it).
    """
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not radius > 0 or not np.isfinite(radius):
        raise ValueError(f"radius: must be a finite number > 0, got {radius!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 0:
        raise ValueError(f"max_steps: must be an integer >= 0, got {max_steps!r}")
    step = _StepLP(inst)
    best, steps, point = cand, 0, None
    while radius >= MIN_RADIUS and steps < max_steps and not budget.expired("local_search"):
        steps += 1
        if point is None:  # the linearisation point moves only with an accepted step
            t0 = np.clip((best.u * inst.theta).sum(axis=1), step.t_lo, step.t_hi)
            point = (inst.occupation(best.pi)[:, None] * best.pi, t0, cheapest_power(inst, t0)[1])
        t = step.propose(*point, radius, budget)
        new = candidate_from_outage(inst, t, budget) if t is not None else None
        if new is not None and new.cost < best.cost * (1.0 - 1e-12):
            best, point = improve_by_outage(inst, new, budget), None
            radius = min(2.0 * radius, MAX_RADIUS)
        else:
            radius *= 0.5
    return best


def default_restarts(inst: CodesignInstance) -> int:
    """Restarts of the start pair by default: :data:`RESTARTS` where SLSQP does not polish (next-state rows and
    ``N (M + L) > POLISH_MAX_VARS``), else 0 (SLSQP's polish already searches there).

    :param inst: the instance.
    """
    large = inst.n_states * (inst.n_actions + inst.n_levels) > POLISH_MAX_VARS
    return RESTARTS if large and row_kind(inst) == "next" else 0


def restart(inst: CodesignInstance, cand: Candidate, index: int, budget: Budget, seed: int = 0) -> Candidate | None:
    """Restart ``index``: ``cand``'s outage perturbed (seed ``(seed, index)``), re-certified, alternated and stepped.

    :param inst: the instance (``next_state`` norm).
    :param cand: the pair whose outage is perturbed.
    :param index: the restart's number, ``>= 0`` (its noise and its scale, :data:`RESTART_SCALES` in turn).
    :param budget: the solve's budget (phase ``"local_search"``).
    :param seed: the restarts' seed.
    :return: the certified pair it ends at (``None``: no certified pair near the perturbed outage, or no time).
    """
    if budget.expired("local_search"):
        return None
    rng = np.random.default_rng([seed, index])
    low, high = inst.theta.min(axis=1), inst.theta.max(axis=1)
    t = (cand.u * inst.theta).sum(axis=1)
    t = np.clip(t + RESTART_SCALES[index % len(RESTART_SCALES)] * rng.normal(size=t.size), low, high)
    new = candidate_towards_least_outage(inst, t, RESTART_STEPS, budget, phase="local_search")
    return None if new is None else improve_by_linearisation(inst, improve_by_outage(inst, new, budget), budget)


def restart_from_perturbations(
    inst: CodesignInstance,
    cand: Candidate,
    budget: Budget,
    restarts: int = RESTARTS,
    seed: int = 0,
    run: Callable[[Sequence[int]], Sequence[Candidate | None]] | None = None,
) -> Candidate:
    """Multi-start local search: :func:`restart` ``0 .. restarts - 1`` from ``cand``; the cheapest certified pair.

    The restarts are independent of each other (each perturbs ``cand``, with its own seed), so ``run`` may spread
    them over workers (:meth:`.pools.ProcessPool.restarts`) and the answer is the same for any number of workers:
    the cheapest, the lowest index among equals.

    :param inst: the instance (``next_state`` norm).
    :param cand: a certified candidate (the best pair so far).
    :param budget: the solve's budget (phase ``"local_search"``).
    :param restarts: how many, ``>= 0``.
    :param seed: the restarts' seed (the same seed, the same search).
    :param run: ``indices -> their pairs`` (``None``: :func:`restart` here, one after the other).
    :return: the cheapest certified pair found (``cand`` if none was cheaper).
    :raises ValueError: ``restarts`` or ``seed`` out of range (one line naming it).
    """
    for name, value in (("restarts", restarts), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"{name}: must be an integer >= 0, got {value!r}")
    indices = list(range(int(restarts)))
    if not indices:  # nothing to hand out: no wait for the workers
        return cand
    found = [restart(inst, cand, i, budget, int(seed)) for i in indices] if run is None else list(run(indices))
    best = cand
    for new in found:
        if new is not None and new.cost < best.cost * (1.0 - 1e-12):
            best = new
    return best
