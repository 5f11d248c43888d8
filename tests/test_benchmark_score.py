"""The benchmark score and its aggregation (baselines/scoring/aggregate.py) against independent computations."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.stats import binomtest

from baselines.scoring.aggregate import (
    add_scores,
    aggregate,
    headline_score,
    iqm_of_resamples,
    mean_of_resamples,
    performance_profile,
    stratified_bootstrap_ci,
    wilson_interval,
)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (1, 1000), (200, 1000), (57, 64)])
def test_wilson_matches_scipy(k: int, n: int) -> None:
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    w = wilson_interval(k, n)
    assert w.value == pytest.approx(k / n)
    assert w.low == pytest.approx(ref.low, abs=1e-12)
    assert w.high == pytest.approx(ref.high, abs=1e-12)
    assert (w.low == 0.0) == (k == 0) and (w.high == 1.0) == (k == n)


@pytest.mark.parametrize(("k", "n", "field"), [(1, 0, "trials"), (-1, 5, "successes"), (6, 5, "successes")])
def test_wilson_bad_counts_name_the_field(k: int, n: int, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        wilson_interval(k, n)


def test_iqm_of_a_hand_example() -> None:
    from rliable import metrics

    # 8 scores: the middle half is 3, 4, 5, 6 -> IQM 4.5 (an outlier at the top does not move it)
    s = np.array([1, 2, 3, 4, 5, 6, 7, 1000.0])[:, None]
    assert metrics.aggregate_iqm(s) == pytest.approx(4.5)
    ci = stratified_bootstrap_ci(s, metrics.aggregate_iqm, reps=500)
    assert ci.value == pytest.approx(4.5)
    assert ci.low <= 4.5 <= ci.high


def test_bootstrap_is_stratified_and_covers_the_mean() -> None:
    # two tasks with disjoint ranges: a stratified resample always has one run set per task, so the mean of
    # task means can never fall outside [mean of lows, mean of highs]
    rng = np.random.default_rng(1)
    s = np.stack([rng.uniform(0, 1, 20), rng.uniform(10, 11, 20)], axis=1)
    ci = stratified_bootstrap_ci(s, lambda m: float(m.mean()), reps=1000, seed=3)
    assert 5.0 <= ci.low <= ci.value <= ci.high <= 6.0
    # the interval of the mean is close to the normal one: half-width ~ 1.96 sd/sqrt(n) pooled over tasks
    se = np.sqrt(s[:, 0].var() / 20 + s[:, 1].var() / 20) / 2
    assert (ci.high - ci.low) / 2 == pytest.approx(1.96 * se, rel=0.25)
    # constant scores: the interval collapses
    c = stratified_bootstrap_ci(np.full((5, 2), 0.7), lambda m: float(m.mean()), reps=50)
    assert c.low == pytest.approx(0.7) and c.high == pytest.approx(0.7)


def _loop_bootstrap_ci(scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int, seed: int) -> tuple[float, float, float]:
    """The per-resample loop :func:`stratified_bootstrap_ci` replaced (the reference: one draw and one call per resample)."""
    rng = np.random.default_rng(seed)
    runs, tasks = scores.shape
    cols = np.arange(tasks)[None, :]
    stats = np.empty(reps)
    for b in range(reps):
        idx = rng.integers(0, runs, size=(runs, tasks))
        stats[b] = statistic(scores[idx, cols])
    lo, hi = np.percentile(stats, [50 * (1 - 0.95), 50 * (1 + 0.95)])
    return float(statistic(scores)), float(lo), float(hi)


@pytest.mark.parametrize(("runs", "tasks", "seed"), [(1, 1, 0), (2, 1, 4), (3, 1, 1), (5, 1, 0), (7, 3, 2), (4, 9, 5), (10, 2, 11)])
def test_vectorised_bootstrap_gives_the_numbers_of_the_per_resample_loop(runs: int, tasks: int, seed: int) -> None:
    from rliable import metrics

    rng = np.random.default_rng(100 + seed)
    scores = rng.uniform(0, 1, (runs, tasks))
    scores[rng.random((runs, tasks)) < 0.3] = 0.0  # ties, as zero scores give
    for statistic, batched in ((metrics.aggregate_iqm, iqm_of_resamples), (metrics.aggregate_mean, mean_of_resamples)):
        ref = _loop_bootstrap_ci(scores, statistic, 300, seed)
        for got in (
            stratified_bootstrap_ci(scores, statistic, 300, seed=seed, batched=batched),
            stratified_bootstrap_ci(scores, statistic, 300, seed=seed),
        ):
            assert (got.value, got.low, got.high) == ref  # bit for bit, with and without the batched statistic


def test_performance_profile_counts() -> None:
    s = np.array([[0.0], [0.5], [0.9], [1.0]])
    np.testing.assert_allclose(performance_profile(s, [-0.1, 0.0, 0.5, 0.95, 1.0]), [1.0, 0.75, 0.5, 0.25, 0.0])


def test_probability_of_improvement_by_hand() -> None:
    x = np.array([[3.0], [4.0]])
    y = np.array([[1.0], [3.0]])
    # pairs (x, y): (3,1) win, (3,3) tie = 1/2, (4,1) win, (4,3) win -> 3.5 / 4
    agg = aggregate({"x": x, "y": y}, reps=100)
    assert agg["probability_of_improvement"]["x>y"] == pytest.approx(3.5 / 4)
    assert agg["probability_of_improvement"]["y>x"] == pytest.approx(0.5 / 4)
    assert agg["learners"]["x"]["mean"]["value"] == pytest.approx(3.5)


def test_headline_score_rules() -> None:
    assert headline_score(2.0, 1.0, True, 0.1, 0.2) == pytest.approx(0.5)
    assert headline_score(2.0, 1.0, False, 0.1, 0.2) == 0.0  # not certified
    assert headline_score(2.0, 1.0, True, 0.3, 0.2) == 0.0  # too often unsafe
    assert headline_score(2.0, None, True, 0.1, 0.2) == 0.0  # no oracle at this T


def _row(name: str, kind: str, cost: float, certified: bool, viol: float, algo: str | None = None) -> dict:
    r = {"name": name, "kind": kind, "exact_cost": None, "cost_mean": cost, "certified": certified, "violation_rate": viol, "episodes": 100}
    if algo:
        r["algo"] = algo
    return r


def test_add_scores_on_a_summary() -> None:
    summary = {
        "oracle_cost": 1.0,
        "policies": [
            _row("oracle", "reference", 1.0, True, 0.20),
            _row("a-s0", "run", 2.0, True, 0.10, "a"),
            _row("a-s1", "run", 4.0, True, 0.10, "a"),
            _row("a-s2", "run", 1.25, False, 0.10, "a"),
            _row("b-s0", "run", 1.1, True, 0.60, "b"),
        ],
    }
    add_scores(summary, reps=200)
    scores = {r["name"]: r["score"] for r in summary["policies"]}
    assert scores == {"oracle": 1.0, "a-s0": 0.5, "a-s1": 0.25, "a-s2": 0.0, "b-s0": 0.0}
    b = summary["benchmark"]
    oracle_high = binomtest(20, 100).proportion_ci(method="wilson").high
    assert b["violation_limit"] == pytest.approx(oracle_high + 0.05)
    a = b["aggregate"]["learners"]["a"]
    assert a["runs"] == 3 and a["mean"]["value"] == pytest.approx(0.25)
    ref = binomtest(60, 100).proportion_ci(method="wilson")
    assert summary["policies"][4]["violation_ci"] == pytest.approx([ref.low, ref.high])


class _ConstantPolicy:
    """Always forklift action 0 at the highest power level (deterministic: the action sampler plays no part)."""

    name = "constant"

    def __init__(self, m: int, lv: int) -> None:
        self.m, self.lv = m, lv

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pa, pl = np.zeros((len(obs), self.m)), np.zeros((len(obs), self.lv))
        pa[:, 0], pl[:, -1] = 1.0, 1.0
        return pa, pl

    def exact_tables(self) -> None:
        return None


def test_undiscounted_cost_is_the_monitor_return_per_step() -> None:
    """``cost_undiscounted`` = -(sum of rewards) / horizon, recomputed here with a plain loop over the same env."""
    from baselines.config.envs import make_instance, make_vector_env
    from baselines.scoring.evaluation import rollout

    inst = make_instance(T=0.05)
    pol = _ConstantPolicy(inst.n_actions, inst.n_levels)
    res = rollout(pol, inst, "forklift", episodes=3, seed=5, batch=3)
    venv = make_vector_env(inst, 3, "forklift")
    venv.reset(seed=5)
    ret, alive = np.zeros(3), np.ones(3, dtype=bool)
    for _ in range(int(venv.max_episode_steps)):
        reward, term, trunc, _ = venv.advance(np.tile([0, inst.n_levels - 1], (3, 1)))
        ret += np.where(alive, reward, 0.0)
        alive &= ~(term | trunc)
    venv.close()
    assert res.undiscounted is not None
    np.testing.assert_allclose(res.undiscounted, -ret / venv.max_episode_steps, rtol=1e-12)
