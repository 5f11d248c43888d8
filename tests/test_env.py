"""The scalar env: API checkers, determinism, semantics against independent computations."""

from __future__ import annotations

import math
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest

import sddc_gym  # noqa: F401  (registers the env)
from sddc_gym.arm import ArmParameters, LoopConfig, NetworkedArm, reference
from sddc_gym.channel import paper_channel
from sddc_gym.codesign import CodesignInstance
from sddc_gym.envs import ArmForkliftEnv, ArmForkliftVectorEnv
from sddc_gym.forklift import paper_two_state
from sddc_gym.policies import fixed_policy

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # render_mode="human" without a display


def _has_pygame() -> bool:
    try:
        import pygame  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("obs_mode", ["full", "forklift"])
def test_gymnasium_check_env(obs_mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from gymnasium.utils.env_checker import check_env

    if not _has_pygame():  # the checker renders every mode; "human" needs the optional extra
        monkeypatch.setattr(ArmForkliftEnv, "metadata", {**ArmForkliftEnv.metadata, "render_modes": ["rgb_array"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("SDDC-ArmForklift-v0", obs_mode=obs_mode, render_mode="rgb_array").unwrapped
        check_env(env, skip_render_check=False)


@pytest.mark.parametrize("obs_mode", ["full", "forklift"])
def test_sb3_check_env(obs_mode: str) -> None:
    from stable_baselines3.common.env_checker import check_env

    check_env(ArmForkliftEnv(obs_mode=obs_mode), warn=True)


def test_registration_and_make() -> None:
    env = gym.make("SDDC-ArmForklift-v0")
    assert isinstance(env.unwrapped, ArmForkliftEnv)
    assert env.unwrapped.cfg.T == 0.015 and env.unwrapped.profile == "proven"
    assert env.spec.max_episode_steps == math.ceil(8 / 0.015) == 534
    venv = gym.make_vec("SDDC-ArmForklift-v0", num_envs=3)
    assert isinstance(venv, ArmForkliftVectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert venv.max_episode_steps == 534
    paper = gym.make("SDDC-ArmForklift-Paper-v0")
    assert paper.unwrapped.cfg.T == 0.05 and paper.spec.max_episode_steps == 160


def _rollout(env: ArmForkliftEnv, seed: int, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
    obs, _ = env.reset(seed=seed)
    obs_list, rewards, infos = [obs], [], []
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        obs_list.append(obs)
        rewards.append(r)
        infos.append(info)
        if te or tr:
            break
    return np.array(obs_list), np.array(rewards), infos


def test_same_seed_same_trajectory() -> None:
    actions = np.random.default_rng(5).integers(0, 2, size=(60, 2))
    o1, r1, i1 = _rollout(ArmForkliftEnv(), 11, actions)
    o2, r2, i2 = _rollout(ArmForkliftEnv(), 11, actions)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert [i["delivered"] for i in i1] == [i["delivered"] for i in i2]
    o3, _, _ = _rollout(ArmForkliftEnv(), 12, actions)
    assert not np.array_equal(o1, o3)


def test_step_semantics_against_independent_simulation() -> None:
    """Rewards, cost, forklift moves, observation and arm state, recomputed from the model."""
    env = ArmForkliftEnv(T=0.05, n_sub=10)
    mdp, ch = paper_two_state(), paper_channel()
    ref_arm = NetworkedArm(ArmParameters(), LoopConfig(T=0.05, n_sub=10))
    obs, info = env.reset(seed=3)
    s = int(np.argmax(obs[:2]))
    q, qd, qh, vh = env.unwrapped.arm_state
    assert np.all(np.abs(q - reference(0.0, ArmParameters())[0]) <= 0.05)
    assert np.all(np.abs(qd - reference(0.0, ArmParameters())[1]) <= 0.05)
    rng = np.random.default_rng(0)
    age = 0
    for k in range(40):
        a = rng.integers(0, 2, size=2)
        obs, r, te, tr, info = env.step(a)
        assert info["forklift_state"] == s and info["power_level"] == a[1]
        assert r == pytest.approx(-(mdp.cost[s, a[0]] + 1.0 * ch.power_cost[a[1]]), abs=1e-15)
        # deterministic forklift: stay keeps, go switches
        s_next = s if a[0] == 0 else 1 - s
        assert info["next_forklift_state"] == s_next and obs[s_next] == 1.0
        q, qd, qh, vh = ref_arm.step(k * 0.05, q, qd, qh, vh, info["delivered"])
        q_ref, qd_ref, _ = reference((k + 1) * 0.05, ArmParameters())
        x = np.concatenate([q - q_ref, qd - qd_ref])
        np.testing.assert_allclose(info["tracking_error"], x, atol=1e-12)
        assert info["cost"] == (1.0 if np.max(np.abs(x)) > 0.5 else 0.0)
        age = 1 if info["delivered"] else age + 1
        np.testing.assert_allclose(obs[2:6], np.clip(x / 0.5, -10, 10), atol=1e-6)
        assert obs[6] == pytest.approx(min(age, 50) / 50) and obs[7] == float(info["delivered"])
        assert info["outage"] == (not info["delivered"])
        s = s_next


def test_truncation_at_ceil_8_over_T() -> None:
    for T in (0.05, 0.3):
        env = ArmForkliftEnv(T=T, obs_mode="forklift")
        env.reset(seed=0)
        n = 0
        while True:
            _, _, te, tr, _ = env.step(np.array([1, 1]))
            n += 1
            if te or tr:
                break
        assert tr and not te and n == math.ceil(8 / T)


def test_low_power_shadow_parking_diverges_cleanly() -> None:
    """Park in the shadow (go in s1, stay in s2) at low power with a long interval: the arm diverges."""
    env = ArmForkliftEnv(T=0.1)
    pol = fixed_policy([[0, 1], [1, 0]], [[1, 0], [1, 0]], seed=0)
    found = False
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        while True:
            obs, r, te, tr, info = env.step(pol(obs))
            assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
            if te or tr:
                break
        if te:
            found = True
            assert bool(info["diverged"]) is True and info["cost"] == 1.0
            x = info["tracking_error"]
            assert not (np.max(np.abs(x)) <= 1e3)
            assert np.isfinite(r) and r < -info["step_cost"]  # the divergence penalty is charged
            break
    assert found, "no divergence in 6 episodes (probability ~1e-7 under the model)"


def test_render_rgb_array() -> None:
    env = ArmForkliftEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0, 1]))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"obs_mode": "pixels"}, "obs_mode"),
        ({"T": 0.0}, "T"),
        ({"T": -1.0}, "T"),
        ({"n_sub": 0}, "n_sub"),
        ({"n_sub": 2.5}, "n_sub"),
        ({"r_safe": 0.0}, "r_safe"),
        ({"divergence_bound": 0.1}, "divergence_bound"),
        ({"init_q_noise": -1.0}, "init_q_noise"),
        ({"render_mode": "pixels"}, "render_mode"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"instance": object()}, "instance"),
    ],
)
def test_bad_arguments_raise_value_error_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ArmForkliftEnv(**kwargs)
    with pytest.raises(ValueError, match=field):
        ArmForkliftVectorEnv(2, **kwargs)


def test_custom_instance_protocol() -> None:
    inst = CodesignInstance(mdp=paper_two_state(slip=0.1), channel=paper_channel(), weight=2.0, alpha=0.9, T=0.1)
    env = ArmForkliftEnv(instance=inst)
    assert env.max_episode_steps == 80
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([0, 1]))
    s = info["forklift_state"]
    assert r == pytest.approx(-(inst.mdp.cost[s, 0] + 2.0 * 2.0))


def test_codesign_instance_plugs_in() -> None:
    instances = pytest.importorskip("sddc_gym.model")
    inst = instances.paper_instance()
    env = ArmForkliftEnv(instance=inst)
    obs, _ = env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([1, 0]))
    s = info["forklift_state"]
    assert r == pytest.approx(-(inst.mdp.cost[s, 1] + inst.weight * inst.channel.power_cost[0]))


def test_compiled_dynamics_follow_the_pinocchio_dynamics():
    """``dynamics="compiled"`` (the vector env's kernel) reproduces the Pinocchio scalar env to 1e-9."""
    envs = [ArmForkliftEnv(dynamics=d) for d in ("pinocchio", "compiled")]
    for env in envs:
        env.reset(seed=11)
    actions = np.random.default_rng(4).integers(0, 2, size=(160, 2))
    for a in actions:
        outs = [env.step(a) for env in envs]
        np.testing.assert_allclose(outs[1][4]["tracking_error"], outs[0][4]["tracking_error"], atol=1e-9, rtol=0)
        assert outs[0][1] == outs[1][1] and outs[0][4]["delivered"] == outs[1][4]["delivered"]
        if outs[0][2] or outs[0][3]:
            break


def test_unknown_dynamics_is_rejected():
    with pytest.raises(ValueError, match="dynamics"):
        ArmForkliftEnv(dynamics="mujoco")
