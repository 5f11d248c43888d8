"""The model-based certified learner: its confidence sets cover the true tables, its pessimistic solve, its certificate.

Independent references: the instance's true ``P`` and ``theta`` (the learner never reads them), a
numpy sampler of those tables, and a brute-force grid with its own worst case of a two-state box row.
"""

from __future__ import annotations

import sys
from itertools import product
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from baselines.config.envs import make_instance, make_train_env  # noqa: E402
from baselines.config.schema import load_config  # noqa: E402
from baselines.learners.certificate_torch import policy_tables  # noqa: E402
from baselines.learners.model_based import Design, ModelBasedCertified, pessimistic_design  # noqa: E402
from baselines.learners.model_estimate import ConfidenceModel, ModelCounts, confidence_model  # noqa: E402
from baselines.learners.registry import build_learner  # noqa: E402
from sddc_gym.certificate import CERT_TOL  # noqa: E402


def _rhs(inst):
    return dict(T=inst.T, safety=inst.safety, norm=inst.norm, bound_level=inst.bound_level, r_safe=inst.r_safe)


def _covered(conf: ConfidenceModel, P: np.ndarray, theta: np.ndarray) -> bool:
    """Every true entry inside its interval (the event the certificate's confidence is about)."""
    return bool(np.all(conf.P_lo <= P + 1e-12) and np.all(conf.P_hi + 1e-12 >= P) and np.all(theta <= conf.theta_hi + 1e-12))


def test_learner_through_the_env_covers_the_true_tables_and_is_truly_certified() -> None:
    # the paper instance at the emulation threshold 0.382: 512 steps certify there; the lifted default's
    # 0.184 needs more data than a suite test affords (docs/baselines.md, the model-based learner)
    inst = make_instance(profile="proven-emulation")
    cfg = load_config("model-based").replace(n_envs=4).with_hyperparams(n_steps=128)
    env = make_train_env(inst, 4, "forklift", seed=3)
    model = build_learner("model-based", env, cfg, inst, "forklift", seed=3)
    assert isinstance(model, ModelBasedCertified)
    model.learn(512)
    env.close()
    counts = model.model_counts
    assert counts.tries.sum() == 512 and counts.trans.sum() == 512
    assert _covered(model.confidence(), inst.P, inst.theta)
    d = model.design
    assert isinstance(d, Design) and d.certified
    pi, u = policy_tables(model.policy, inst.n_states)  # what evaluate.py reads: the written table
    assert np.allclose(pi, d.forklift_policy, atol=1e-6) and np.allclose(u, d.power_policy, atol=1e-6)
    assert inst.kappa(pi, u) <= inst.threshold + CERT_TOL  # the TRUE kappa_next
    assert inst.kappa(pi, u) <= d.kappa_bound + 1e-9  # the pessimistic bound is above the true value


def test_confidence_sets_hold_with_the_configured_probability() -> None:
    """Counts sampled from a 3-state instance's true tables: all intervals at once miss in at most ``delta`` of trials."""
    rng = np.random.default_rng(0)
    n, m, lv = 3, 2, 2
    P = rng.dirichlet(np.ones(n), size=(m, n))
    theta = np.sort(rng.uniform(0.05, 0.9, size=(n, lv)), axis=1)[:, ::-1]
    delta, trials, steps = 0.5, 200, 300
    cdf = np.cumsum(P, axis=2)
    misses = 0
    for _ in range(trials):
        counts = ModelCounts(n, m, lv)
        s = rng.integers(0, n, steps)
        a = rng.integers(0, m, steps)
        level = rng.integers(0, lv, steps)
        s_next = np.minimum((rng.random(steps)[:, None] >= cdf[a, s]).sum(axis=1), n - 1)  # inverse CDF
        outage = rng.random(steps) < theta[s, level]
        counts.update(s, a, level, s_next, outage, np.zeros(steps))
        misses += not _covered(confidence_model(counts, delta), P, theta)
    # the union bound is conservative, so the miss rate is far below delta; 3 sigma of a Bernoulli(delta) count
    assert misses / trials <= delta + 3 * np.sqrt(delta * (1 - delta) / trials)
    assert misses / trials <= 0.1  # and in fact much lower: the split over N L + 2 M N^2 tails


def test_pessimistic_solve_equals_brute_force_on_a_two_state_toy() -> None:
    inst = make_instance(profile="proven-emulation")  # only its right-hand side (threshold 0.3823) and alpha are used
    thr, alpha = inst.threshold, inst.alpha
    P_hat = np.array([[[0.95, 0.05], [0.05, 0.95]], [[0.05, 0.95], [0.95, 0.05]]])
    width = 0.03
    P_lo, P_hi = np.clip(P_hat - width, 0.0, 1.0), np.clip(P_hat + width, 0.0, 1.0)
    theta_hi = np.array([[0.42, 0.12], [0.9, 0.35]])
    cost = np.array([[1.5, 0.5], [1.0, 1.0]])[:, :, None] + np.array([0.5, 2.0])[None, None, :]
    init = np.array([0.5, 0.5])
    conf = ConfidenceModel(P_hat, P_hat, P_lo, P_hi, theta_hi, init, cost, 0.05)
    d = pessimistic_design(conf, thr, alpha, _rhs(inst))
    assert d.certified

    grid = np.linspace(0.0, 1.0, 51)
    u0, u1 = (g.ravel() for g in np.meshgrid(grid, grid, indexing="ij"))  # u[s][0] on the grid, all pairs
    V = np.stack([u0 * theta_hi[0, 0] + (1 - u0) * theta_hi[0, 1], u1 * theta_hi[1, 0] + (1 - u1) * theta_hi[1, 1]], axis=1)

    def worst(a: int, s: int, v: np.ndarray) -> np.ndarray:
        """Per row of ``v``: max q . v over {lo <= q <= hi, q0 + q1 = 1}, the better end of q0's segment."""
        lo, hi = P_lo[a, s], P_hi[a, s]
        ends = (max(lo[0], 1.0 - hi[1]), min(hi[0], 1.0 - lo[1]))
        return np.max([q0 * v[:, 0] + (1.0 - q0) * v[:, 1] for q0 in ends], axis=0)

    W = {(a, s): worst(a, s, V) for a in range(2) for s in range(2)}

    def occupation(pi: np.ndarray) -> np.ndarray:
        P_pi = np.einsum("sa,ast->st", pi, P_hat)
        return (1 - alpha) * np.linalg.solve((np.eye(2) - alpha * P_pi).T, init)

    def cost_of(pi: np.ndarray, U: np.ndarray) -> np.ndarray:
        """J for one pi and each row of U = (u[0][0], u[1][0])."""
        occ = occupation(pi)
        out = np.zeros(len(U))
        for s in range(2):
            per_level = pi[s] @ cost[s]  # (L,)
            out += occ[s] * (U[:, s] * per_level[0] + (1 - U[:, s]) * per_level[1])
        return out

    U = np.stack([u0, u1], axis=1)
    best = np.inf
    for p0, p1 in product(grid, repeat=2):
        pi = np.array([[p0, 1 - p0], [p1, 1 - p1]])
        kappa = np.maximum(*(pi[s, 0] * W[(0, s)] + pi[s, 1] * W[(1, s)] for s in range(2)))
        ok = kappa <= thr
        if ok.any():
            best = min(best, float(cost_of(pi, U[ok]).min()))

    def robust_kappa(pi: np.ndarray, u: np.ndarray) -> float:
        v = (u * theta_hi).sum(axis=1)[None, :]
        return max(float(sum(pi[s, a] * worst(a, s, v)[0] for a in range(2))) for s in range(2))

    assert robust_kappa(d.forklift_policy, d.power_policy) <= thr + 1e-9  # feasible by the independent worst case
    j = float(cost_of(d.forklift_policy, d.power_policy[:, :1].T)[0])
    assert j <= best + 1e-9  # no grid point beats it
    assert j >= best - 0.05  # and the grid comes close (step 0.02 per probability, J changes by <= 2.5 per unit)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"delta": 1.5}, "learner.delta: must be in (0, 1)"),
        ({"prior": 0.0}, "learner.prior: must be > 0"),
        ({"margin": -1.0}, "learner.margin: must be >= 0"),
        ({"oracle_time_limit": 0.0}, "learner.oracle_time_limit: must be > 0"),
    ],
)
def test_bad_options_are_one_line_errors(change: dict, message: str) -> None:
    inst = make_instance()
    cfg = load_config("model-based").with_learner(**change)
    env = make_train_env(inst, 1, "forklift", seed=0)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        build_learner("model-based", env, cfg, inst, "forklift", seed=0)
    env.close()


def test_obs_mode_full_is_refused() -> None:
    inst = make_instance()
    env = make_train_env(inst, 1, "full", seed=0)
    with pytest.raises(ValueError, match="obs_mode: model-based"):
        build_learner("model-based", env, load_config("model-based"), inst, "full", seed=0)
    env.close()


@pytest.mark.parametrize("profile", ["proven", "proven-emulation"])
def test_the_retry_instance_has_the_same_rows_held_to_the_target(profile: str) -> None:
    """The lifted threshold does not move with T, so the retry holds the same rows to ``target`` another way."""
    from baselines.learners.model_based import instance_at_threshold
    from sddc_gym.model import paper_instance

    inst = paper_instance(profile=profile)
    target = 0.5 * (inst.threshold + 0.1)  # between the least kappa (0.1) and the threshold
    retry = instance_at_threshold(inst, target)
    assert retry.threshold == pytest.approx(target, abs=1e-8)
    rng = np.random.default_rng(3)
    for _ in range(20):
        pi = rng.dirichlet(np.ones(inst.n_actions), size=inst.n_states)
        u = rng.dirichlet(np.ones(inst.n_levels), size=inst.n_states)
        assert retry.kappa(pi, u) == pytest.approx(inst.kappa(pi, u), abs=1e-15)
