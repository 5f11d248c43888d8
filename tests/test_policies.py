"""Reference policies: sampling frequencies, both observation modes, factories, optimal forklift policy."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from sddc_gym.channel import paper_channel
from sddc_gym.codesign import CodesignInstance
from sddc_gym.envs import ArmForkliftEnv
from sddc_gym.forklift import discounted_cost, paper_two_state
from sddc_gym.policies import (
    StationaryPolicy,
    always_high_power_policy,
    fixed_policy,
    optimal_forklift_policy,
    oracle_policy,
    random_policy,
    separation_policy,
)

PI = np.array([[0.25, 0.75], [0.9, 0.1]])
U = np.array([[0.6, 0.4], [0.0, 1.0]])


def _obs(states: np.ndarray, mode: str) -> np.ndarray:
    onehot = np.eye(2, dtype=np.float32)[states]
    if mode == "forklift":
        return onehot
    extra = np.random.default_rng(0).uniform(0, 1, (len(states), 6)).astype(np.float32)
    return np.concatenate([onehot, extra], axis=1)


@pytest.mark.parametrize("mode", ["full", "forklift"])
def test_sampling_frequencies_match_the_policy(mode: str) -> None:
    pol = StationaryPolicy(PI, U, seed=0)
    n = 20000
    for s in (0, 1):
        acts, state = pol.predict(_obs(np.full(n, s), mode))
        assert state is None and acts.shape == (n, 2) and acts.dtype == np.int64
        for col, table in ((0, PI), (1, U)):
            freq = np.bincount(acts[:, col], minlength=2) / n
            p = table[s]
            assert np.all(np.abs(freq - p) <= 4 * np.sqrt(p * (1 - p) / n) + 1e-12)


@pytest.mark.parametrize("mode", ["full", "forklift"])
def test_single_and_batched_observations(mode: str) -> None:
    obs = _obs(np.array([1, 0, 1]), mode)
    a1, _ = StationaryPolicy(PI, U, seed=3).predict(obs[0])
    assert a1.shape == (2,)
    det, _ = StationaryPolicy(PI, U, seed=3).predict(obs, deterministic=True)
    np.testing.assert_array_equal(det, [[0, 1], [1, 0], [0, 1]])


def test_seeded_generator_is_reproducible_and_private() -> None:
    obs = _obs(np.zeros(100, dtype=int), "full")
    a = StationaryPolicy(PI, U, seed=5).predict(obs)[0]
    np.random.seed(0)  # global state must not matter
    b = StationaryPolicy(PI, U, seed=5).predict(obs)[0]
    np.testing.assert_array_equal(a, b)
    pol = StationaryPolicy(PI, U, seed=5)
    pol.predict(obs)
    pol.reset(5)
    np.testing.assert_array_equal(pol.predict(obs)[0], a)


def test_policies_drive_the_env_in_both_modes() -> None:
    for mode in ("full", "forklift"):
        env = ArmForkliftEnv(obs_mode=mode)
        obs, _ = env.reset(seed=0)
        pol = fixed_policy(np.array([[0.0, 1.0], [1.0, 0.0]]), U, seed=0)
        for _ in range(5):
            a, _ = pol.predict(obs)
            assert env.action_space.contains(a)
            obs, *_ = env.step(a)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="forklift_policy"):
        StationaryPolicy([[0.5, 0.6], [1, 0]], U)
    with pytest.raises(ValueError, match="power_policy"):
        StationaryPolicy(PI, [[1.0, 0.0]])
    pol = StationaryPolicy(PI, U)
    with pytest.raises(ValueError, match="obs"):
        pol.predict(np.array([0.5, 0.5, 0.0]))
    with pytest.raises(ValueError, match="obs"):
        pol.predict(np.array([1.0]))
    with pytest.raises(ValueError, match="n_states"):
        random_policy(0, 2, 2)


def test_oracle_and_separation_factories() -> None:
    res = SimpleNamespace(forklift_policy=PI, power_policy=U, status="optimal")
    np.testing.assert_array_equal(oracle_policy(res).forklift_policy, PI)
    np.testing.assert_array_equal(oracle_policy({"forklift_policy": PI.tolist(), "power_policy": U.tolist()}).power_policy, U)
    with pytest.raises(ValueError, match="infeasible"):
        oracle_policy({"status": "infeasible", "forklift_policy": None, "power_policy": None})
    seq = {"forklift_policy": np.eye(2).tolist(), "power_policy": U.tolist()}
    sep = {"forklift_policy": PI.tolist(), "power_policy": U.tolist(), "sequential": seq}
    assert separation_policy(sep).name == "separation_worst_case"
    np.testing.assert_array_equal(separation_policy(sep, "sequential").forklift_policy, np.eye(2))
    with pytest.raises(ValueError, match="variant"):
        separation_policy(sep, "joint")
    with pytest.raises(ValueError, match="sequential"):
        separation_policy(
            {"forklift_policy": PI, "power_policy": U, "sequential": {"status": "infeasible", "forklift_policy": None}}, "sequential"
        )


def test_optimal_forklift_policy_beats_every_deterministic_policy() -> None:
    """Brute force over all M^N deterministic policies with the exact J at zero power weight."""
    for slip in (0.0, 0.2):
        mdp, ch = paper_two_state(slip), paper_channel()
        u = np.array([[1.0, 0.0], [1.0, 0.0]])
        best = min(discounted_cost(mdp, ch, np.eye(2)[list(acts)], u, 0.8, weight=0.0) for acts in itertools.product(range(2), repeat=2))
        pi = optimal_forklift_policy(mdp, 0.8)
        assert discounted_cost(mdp, ch, pi, u, 0.8, weight=0.0) == pytest.approx(best, abs=1e-12)
    # paper instance: go in both states (cost 0.5, 1.0 alternating)
    np.testing.assert_array_equal(optimal_forklift_policy(paper_two_state(), 0.8), [[0, 1], [0, 1]])


def test_always_high_power_and_random() -> None:
    pol = always_high_power_policy(CodesignInstance(mdp=paper_two_state(), channel=paper_channel()), seed=0)
    acts, _ = pol.predict(_obs(np.array([0, 1, 0, 1]), "full"))
    np.testing.assert_array_equal(acts, [[1, 1]] * 4)
    r = random_policy(2, 2, 2, seed=0)
    acts, _ = r.predict(_obs(np.zeros(4000, dtype=int), "forklift"))
    assert abs(acts.mean() - 0.5) < 0.03
