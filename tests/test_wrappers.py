"""Episode-cost wrappers (through SB3's Monitor and Gymnasium's vector envs) and the Safety-Gymnasium adapter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sddc_gym  # noqa: F401  (registers the envs)
from sddc_gym.envs import ArmForkliftEnv
from sddc_gym.policies import fixed_policy
from sddc_gym.wrappers import EpisodeCostWrapper, SafetyGymnasiumAdapter, VectorEpisodeCostWrapper

# Park in the shadow at low power with T = 0.1: many unsafe steps per episode (and some divergences).
SHADOW = fixed_policy([[0, 1], [1, 0]], [[1, 0], [1, 0]], seed=0)
KW = {"profile": "paper", "T": 0.1, "max_episode_steps": 30}


def _hand_rolled_costs(seed: int, episodes: int) -> list[float]:
    env = ArmForkliftEnv(**KW)
    out = []
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        total = 0.0
        while True:
            obs, _, te, tr, info = env.step(SHADOW(obs))
            total += float(info["cost"])
            if te or tr:
                break
        out.append(total)
        obs, _ = env.reset()
    return out


def test_episode_cost_wrapper_sums_the_cost() -> None:
    want = _hand_rolled_costs(5, 4)
    env = EpisodeCostWrapper(ArmForkliftEnv(**KW))
    obs, info = env.reset(seed=5)
    assert info["episode_cost"] == 0.0
    got = []
    for _ in range(4):
        running = 0.0
        while True:
            obs, _, te, tr, info = env.step(SHADOW(obs))
            running += float(info["cost"])
            assert info["episode_cost"] == running and info["episode_cost"].dtype == np.float64
            if te or tr:
                break
        got.append(float(info["episode"]["c"]))
        obs, _ = env.reset()
    assert got == want and max(want) > 1.0  # a sum, not a 0/1 flag


def test_sb3_monitor_logs_the_summed_episode_cost(tmp_path) -> None:
    """SB3 ``Monitor(env, info_keywords=("cost",))`` logs only the last step's 0/1; the wrapper's key logs the sum."""
    from stable_baselines3.common.monitor import Monitor, load_results

    want = _hand_rolled_costs(7, 3)
    env = Monitor(EpisodeCostWrapper(ArmForkliftEnv(**KW)), str(tmp_path / "run"), info_keywords=("episode_cost", "cost"))
    obs, _ = env.reset(seed=7)
    logged, last_step = [], []
    for _ in range(3):
        while True:
            obs, _, te, tr, info = env.step(SHADOW(obs))
            if te or tr:
                break
        logged.append(float(info["episode"]["episode_cost"]))
        last_step.append(float(info["episode"]["cost"]))
        obs, _ = env.reset()
    env.close()
    assert logged == want
    assert set(last_step) <= {0.0, 1.0} and last_step != want  # what info_keywords=("cost",) gives
    df = load_results(str(tmp_path))
    np.testing.assert_allclose(df["episode_cost"].to_numpy(), want)
    assert env.get_episode_lengths() == [int(n) for n in df["l"]]


def test_episode_cost_wrapper_merges_into_record_episode_statistics() -> None:
    env = EpisodeCostWrapper(gym.wrappers.RecordEpisodeStatistics(ArmForkliftEnv(**KW)))
    obs, _ = env.reset(seed=1)
    while True:
        obs, _, te, tr, info = env.step(SHADOW(obs))
        if te or tr:
            break
    assert {"r", "l", "t", "c"} <= set(info["episode"])


@pytest.mark.parametrize("mode", ["vector_entry_point", "sync", "async"])
def test_vector_episode_cost_wrapper_matches_a_hand_rolled_sum(mode: str) -> None:
    n = 3
    venv = VectorEpisodeCostWrapper(
        gym.make_vec("SDDC-ArmForklift-Paper-v0", num_envs=n, vectorization_mode=mode, T=0.1, max_episode_steps=30)
    )
    try:
        obs, info = venv.reset(seed=11)
        np.testing.assert_array_equal(info["episode_cost"], 0.0)
        costs = [[] for _ in range(n)]
        running = np.zeros(n)
        prev_done = np.zeros(n, dtype=bool)
        for _ in range(95):  # 3 episodes and a bit per sub-env (30 steps + 1 autoreset step each)
            obs, _, te, tr, info = venv.step(SHADOW.predict(obs)[0])
            running = np.where(prev_done, 0.0, running + info["cost"])
            np.testing.assert_array_equal(info["episode_cost"], running)
            done = te | tr
            if done.any():
                assert np.array_equal(info["_episode"], done) and np.array_equal(info["episode"]["_c"], done)
                for i in np.flatnonzero(done):
                    costs[i].append(info["episode"]["c"][i])
            prev_done = done
        assert all(len(c) >= 3 for c in costs) and max(max(c) for c in costs) > 1.0
        assert np.all(np.isfinite(np.concatenate(costs)))
    finally:
        venv.close()


def test_vector_episode_cost_wrapper_refuses_same_step_autoreset() -> None:
    venv = gym.make_vec(
        "SDDC-ArmForklift-Paper-v0",
        num_envs=2,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
    )
    with pytest.raises(ValueError, match="autoreset"):
        VectorEpisodeCostWrapper(venv)


def test_safety_gymnasium_adapter_against_a_hand_rolled_loop() -> None:
    ref = ArmForkliftEnv(**KW)
    env = SafetyGymnasiumAdapter(ArmForkliftEnv(**KW))
    o_ref, _ = ref.reset(seed=3)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, o_ref)
    for _ in range(60):
        a = SHADOW(obs)
        out = env.step(a)
        assert len(out) == 6
        obs, r, c, te, tr, info = out
        o_ref, r_ref, te_ref, tr_ref, info_ref = ref.step(a)
        np.testing.assert_array_equal(obs, o_ref)
        assert (r, te, tr) == (r_ref, te_ref, tr_ref)
        assert c == info_ref["cost"] and isinstance(c, np.float64)
        if te or tr:
            obs, _ = env.reset()
            o_ref, _ = ref.reset()


def test_wrapper_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="cost_key"):
        EpisodeCostWrapper(ArmForkliftEnv(**KW), cost_key="")
    with pytest.raises(ValueError, match="key"):
        SafetyGymnasiumAdapter(ArmForkliftEnv(**KW), cost_key=3)  # type: ignore[arg-type]
