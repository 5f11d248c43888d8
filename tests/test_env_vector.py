"""Native vector env and SB3 adapter: agreement with the scalar env, Monte Carlo against exact J."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from sddc_gym.channel import paper_channel
from sddc_gym.envs import ArmForkliftEnv, ArmForkliftVectorEnv, make_sb3_vec_env
from sddc_gym.forklift import discounted_cost, paper_two_state, stay_policy
from sddc_gym.policies import fixed_policy, random_policy


def test_vector_follows_scalar_arm_given_same_deliveries_and_actions() -> None:
    B, K = 6, 160
    rng = np.random.default_rng(0)
    venv = ArmForkliftVectorEnv(B, T=0.05, n_sub=10)
    venv.reset(seed=1)
    q0, qd0 = venv.q.copy(), venv.qd.copy()
    s0 = venv.state.copy()
    actions = rng.integers(0, 2, size=(K, B, 2))
    flags = rng.random((K, B)) < 0.4
    v_err, v_rew = [], []
    for k in range(K):
        _, r, te, tr, info = venv.step(actions[k], delivered=flags[k])
        v_err.append(info["tracking_error"])
        v_rew.append(r)
    v_err, v_rew = np.array(v_err), np.array(v_rew)
    for b in range(B):
        env = ArmForkliftEnv(T=0.05, n_sub=10)
        env.reset(seed=100 + b, options={"q": q0[b], "qd": qd0[b], "forklift_state": int(s0[b])})
        for k in range(K):
            _, r, te, tr, info = env.step(actions[k, b], delivered=bool(flags[k, b]))
            np.testing.assert_allclose(info["tracking_error"], v_err[k, b], rtol=0, atol=1e-9)
            assert r == v_rew[k, b]  # forklift deterministic in the paper instance
        q, qd, _, _ = env.arm_state
        np.testing.assert_allclose(q, venv.q[b], rtol=0, atol=1e-9)
        np.testing.assert_allclose(qd, venv.qd[b], rtol=0, atol=1e-9)


def test_vector_same_seed_same_trajectory() -> None:
    acts = np.random.default_rng(1).integers(0, 2, size=(50, 16, 2))
    out = []
    for _ in range(2):
        venv = ArmForkliftVectorEnv(16)
        obs, _ = venv.reset(seed=7)
        traj = [obs]
        for a in acts:
            traj.append(venv.step(a)[0])
        out.append(np.array(traj))
    np.testing.assert_array_equal(out[0], out[1])


def test_next_step_autoreset() -> None:
    venv = ArmForkliftVectorEnv(3, obs_mode="forklift", max_episode_steps=16)
    venv.reset(seed=0)
    a = np.ones((3, 2), dtype=int)
    for _k in range(16):
        _, r, te, tr, info = venv.step(a)
    assert tr.all() and not te.any() and not info["reset"].any()
    obs, r, te, tr, info = venv.step(a)
    assert info["reset"].all() and np.all(r == 0.0) and not (te | tr).any()
    assert np.all(venv.steps == 0)
    _, r, _, _, info = venv.step(a)
    assert not info["reset"].any() and np.all(r < 0)


def test_monte_carlo_matches_exact_discounted_cost() -> None:
    """Mean of (1 - alpha) sum_k alpha^k (-r_k) over episodes vs forklift.discounted_cost, 95% interval."""
    alpha = 0.8
    pi = stay_policy(0.3, 0.6)
    u = np.array([[0.5, 0.5], [0.2, 0.8]])
    J = discounted_cost(paper_two_state(), paper_channel(), pi, u, alpha, weight=1.0)
    B = 4000
    venv = ArmForkliftVectorEnv(B, obs_mode="forklift", profile="paper")  # T = 0.05: 160 steps
    pol = fixed_policy(pi, u, seed=1)
    obs, _ = venv.reset(seed=2)
    ret = np.zeros(B)
    delivered = np.zeros((2, 2))
    sent = np.zeros((2, 2))
    for k in range(venv.max_episode_steps):
        acts = pol.predict(obs)[0]
        obs, r, te, tr, info = venv.step(acts)
        assert not te.any()
        ret += (1 - alpha) * alpha**k * (-r)
        np.add.at(sent, (info["forklift_state"], info["power_level"]), 1)
        np.add.at(delivered, (info["forklift_state"], info["power_level"]), info["delivered"])
    assert tr.all()
    half = 1.96 * ret.std(ddof=1) / math.sqrt(B)
    assert abs(ret.mean() - J) <= half, (ret.mean(), J, half)
    # delivery rates: 1 - theta within a 4-sigma binomial bound per (s, l)
    p = 1 - paper_channel().outage
    rate = delivered / sent
    assert np.all(np.abs(rate - p) <= 4 * np.sqrt(p * (1 - p) / sent))


def test_delivery_rates_scalar_env() -> None:
    env = ArmForkliftEnv(obs_mode="forklift", T=0.05, n_sub=1)
    pol = random_policy(2, 2, 2, seed=0)
    sent, got = np.zeros((2, 2)), np.zeros((2, 2))
    obs, _ = env.reset(seed=0)
    for _ in range(3000):
        obs, _, te, tr, info = env.step(pol(obs))
        sent[info["forklift_state"], info["power_level"]] += 1
        got[info["forklift_state"], info["power_level"]] += info["delivered"]
        if te or tr:
            obs, _ = env.reset()
    p = 1 - paper_channel().outage
    assert np.all(np.abs(got / sent - p) <= 4 * np.sqrt(p * (1 - p) / sent))


def test_vector_divergence_reported_cleanly() -> None:
    venv = ArmForkliftVectorEnv(64, T=0.1)
    pol = fixed_policy([[0, 1], [1, 0]], [[1, 0], [1, 0]], seed=0)
    obs, _ = venv.reset(seed=0)
    seen = False
    for _ in range(venv.max_episode_steps + 2):
        obs, r, te, tr, info = venv.step(pol.predict(obs)[0])
        assert np.all(np.isfinite(obs)) and venv.observation_space.contains(obs)
        if te.any():
            seen = True
            assert np.all(info["diverged"][te]) and np.all(info["cost"][te] == 1.0) and np.all(np.isfinite(r))
    assert seen


def test_sb3_adapter_semantics() -> None:
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor

    ad = make_sb3_vec_env(4, seed=3, info_keys=("cost",), max_episode_steps=16)
    assert isinstance(ad, VecEnv)
    obs = ad.reset()
    assert obs.shape == (4, 8) and obs.dtype == np.float32
    a = np.ones((4, 2), dtype=np.int64)
    for _k in range(16):
        obs, r, done, infos = ad.step(a)
        assert all("cost" in i for i in infos)
    assert done.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == (8,) for i in infos)
    assert np.all(ad.venv.steps == 0)  # same-step reset: obs is already the next episode's first
    np.testing.assert_array_equal(obs[:, 6:], np.tile([0.0, 1.0], (4, 1)))
    mon = VecMonitor(ad)
    mon.reset()
    for _ in range(16):
        _, _, done, infos = mon.step(a)
    assert "episode" in infos[0] and infos[0]["episode"]["l"] == 16


def test_ppo_trains_through_adapter() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    ad = make_sb3_vec_env(8, seed=0)
    model = PPO("MlpPolicy", ad, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.set_logger(Logger(folder=None, output_formats=[]))  # no empty /tmp/SB3-<time> folder
    model.learn(total_timesteps=512)
    acts, _ = model.predict(ad.reset(), deterministic=True)
    assert acts.shape == (8, 2)


def test_make_vec_kwargs() -> None:
    venv = gym.make_vec("SDDC-ArmForklift-v0", num_envs=5, obs_mode="forklift")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (5, 2)
    with pytest.raises(ValueError, match="num_envs"):
        ArmForkliftVectorEnv(0)
