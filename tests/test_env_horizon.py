"""Profiles, the 8 s horizon (one rule for every way of making the env) and a serialisable spec."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import sddc_gym  # noqa: F401  (registers the envs)
from sddc_gym.codesign import paper_instance
from sddc_gym.envs import ArmForkliftEnv, ArmForkliftVectorEnv

ID, PAPER_ID = "SDDC-ArmForklift-v0", "SDDC-ArmForklift-Paper-v0"


def _episode_length(env: gym.Env, limit: int = 5000) -> int:
    env.reset(seed=0)
    for n in range(1, limit + 1):
        _, _, te, tr, _ = env.step(np.array([0, 1]))  # stay, high power: no divergence
        if te or tr:
            assert tr and not te
            return n
    raise AssertionError("episode did not end")


def _vector_episode_length(venv: gym.vector.VectorEnv, limit: int = 5000) -> int:
    venv.reset(seed=0)
    a = np.tile([0, 1], (venv.num_envs, 1))
    for n in range(1, limit + 1):
        _, _, te, tr, _ = venv.step(a)
        if np.any(te | tr):
            assert np.all(tr) and not np.any(te)
            return n
    raise AssertionError("episode did not end")


# --- profiles ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("env_id", "profile", "T"),
    [(ID, "proven", 0.015), ("SDDC-ArmForklift-Emulation-v0", "proven-emulation", 0.005), (PAPER_ID, "paper", 0.05)],
)
def test_registered_ids_carry_their_profile(env_id: str, profile: str, T: float) -> None:
    env = gym.make(env_id)
    assert env.unwrapped.profile == profile and env.unwrapped.cfg.T == T
    assert env.unwrapped.cfg.instance.profile == profile
    venv = gym.make_vec(env_id, num_envs=2)
    assert venv.profile == profile and venv.cfg.T == T


def test_profile_argument() -> None:
    assert ArmForkliftEnv().cfg.T == 0.015 and ArmForkliftEnv().max_episode_steps == 534  # ceil(8 / 0.015)
    assert ArmForkliftEnv(profile="proven-emulation").cfg.T == 0.005
    assert ArmForkliftEnv(profile="paper").cfg.T == 0.05
    assert ArmForkliftVectorEnv(2, profile="paper").cfg.T == 0.05
    assert ArmForkliftEnv(profile="paper", T=0.01).max_episode_steps == 800
    with pytest.raises(ValueError, match="profile"):
        ArmForkliftEnv(profile="bogus")
    with pytest.raises(ValueError, match="profile"):
        ArmForkliftEnv(profile="paper", instance=paper_instance(profile="proven"))
    # an explicit instance of the same profile is fine
    assert ArmForkliftEnv(profile="paper", instance=paper_instance(profile="paper")).cfg.T == 0.05


def test_registration_is_lazy() -> None:
    spec = gym.spec(ID)
    assert isinstance(spec.entry_point, str) and isinstance(spec.vector_entry_point, str)
    assert spec.max_episode_steps is None  # the env truncates itself at ceil(8 / T)


# --- horizon -----------------------------------------------------------------------------------


def test_make_with_T_runs_8_seconds() -> None:
    """Old registration: TimeLimit(160) cut ``gym.make(id, T=0.02)`` at 160 instead of 400 steps."""
    env = gym.make(ID, T=0.02)
    assert env.spec.max_episode_steps == 400
    assert _episode_length(env) == 400
    assert _episode_length(gym.make(PAPER_ID)) == 160


def test_make_max_episode_steps_is_gymnasium_time_limit() -> None:
    """``gym.make(id, max_episode_steps=N)``: Gymnasium consumes ``N`` and adds ``TimeLimit(N)``; the env never sees it.

    So ``N`` shortens an episode (the wrapper's spec reports it) and cannot lengthen one: the env's
    own 8 s horizon still ends it. No stack frame is read to learn ``N``.
    """
    env = gym.make(ID, max_episode_steps=300)
    assert env.spec.max_episode_steps == 300 and _episode_length(env) == 300
    assert env.unwrapped.max_episode_steps == env.unwrapped.spec.max_episode_steps == 534  # ceil(8 / 0.015)
    longer = gym.make(PAPER_ID, max_episode_steps=300)  # ceil(8 / 0.05) = 160 < 300
    assert _episode_length(longer) == 160


@pytest.mark.parametrize(("env_id", "seconds", "steps"), [(ID, 10.0, 667), (PAPER_ID, 15.0, 300)])
def test_make_episode_seconds_sets_the_horizon(env_id: str, seconds: float, steps: int) -> None:
    """``episode_seconds`` reaches the env through ``gym.make`` (also beyond 8 s): horizon, spec and penalty agree."""
    env = gym.make(env_id, episode_seconds=seconds)
    T = env.unwrapped.cfg.T
    assert steps == math.ceil(seconds / T - 1e-9)
    assert env.unwrapped.max_episode_steps == steps and env.spec.max_episode_steps == steps
    assert env.unwrapped.spec.max_episode_steps == steps
    assert _episode_length(env) == steps
    # the divergence penalty counts the steps left to that horizon
    assert env.unwrapped.cfg.penalty(np.array(100)) == pytest.approx(env.unwrapped.cfg.max_step_cost * (steps - 100))
    again = gym.make(gym.envs.registration.EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.max_episode_steps == steps


def test_constructor_max_episode_steps_sets_the_horizon() -> None:
    """Direct construction: ``max_episode_steps`` is the horizon, shorter or longer than 8 s."""
    for n in (300, 2000):
        env = ArmForkliftEnv(max_episode_steps=n)
        assert env.max_episode_steps == n and _episode_length(env) == n
    assert ArmForkliftEnv(profile="paper", max_episode_steps=300).cfg.penalty(np.array(100)) == pytest.approx(
        ArmForkliftEnv(profile="paper").cfg.max_step_cost * 200
    )


def test_make_without_time_limit() -> None:
    env = gym.make(ID, T=0.05, max_episode_steps=-1)  # -1: no TimeLimit; the env's own horizon remains
    assert _episode_length(env) == 160


def test_direct_construction_is_not_affected_by_an_outer_make() -> None:
    assert ArmForkliftEnv(T=0.05).max_episode_steps == 160


@pytest.mark.parametrize("mode", [None, "sync", "async"])
def test_make_vec_horizon_follows_T(mode: str | None) -> None:
    kw = {} if mode is None else {"vectorization_mode": mode}
    venv = gym.make_vec(ID, num_envs=2, T=0.02, **kw)
    try:
        assert _vector_episode_length(venv) == 400
    finally:
        venv.close()


@pytest.mark.parametrize("mode", [None, "sync", "async"])
def test_make_vec_episode_seconds(mode: str | None) -> None:
    kw = {} if mode is None else {"vectorization_mode": mode}
    venv = gym.make_vec(PAPER_ID, num_envs=2, episode_seconds=10.0, **kw)  # 200 steps > ceil(8 / 0.05)
    try:
        assert _vector_episode_length(venv) == 200
        if mode == "sync":
            assert all(e.unwrapped.max_episode_steps == 200 for e in venv.envs)
    finally:
        venv.close()


@pytest.mark.parametrize(("mode", "steps"), [(None, 200), ("sync", 160), ("async", 160)])
def test_make_vec_max_episode_steps(mode: str | None, steps: int) -> None:
    """Native: ``max_episode_steps`` reaches the constructor (the horizon); sync/async pass it to ``gym.make`` (a TimeLimit)."""
    kw = {} if mode is None else {"vectorization_mode": mode}
    venv = gym.make_vec(PAPER_ID, num_envs=2, max_episode_steps=200, **kw)
    try:
        assert _vector_episode_length(venv) == steps
    finally:
        venv.close()
    short = gym.make_vec(PAPER_ID, num_envs=2, max_episode_steps=50, **kw)  # shorter than 8 s: the same in every mode
    try:
        assert _vector_episode_length(short) == 50
    finally:
        short.close()


def test_vector_spec_has_the_horizon() -> None:
    venv = gym.make_vec(ID, num_envs=2, T=0.02)
    assert venv.spec.max_episode_steps == 400


# --- serialisable spec -------------------------------------------------------------------------


def test_spec_to_json_with_an_instance_object() -> None:
    """Old code: ``env.spec.to_json()`` raised (a CodesignInstance is not JSON-able)."""
    inst = paper_instance(profile="paper", slip=0.1, weight=2.0)
    env = gym.make(ID, instance=inst)
    text = env.spec.to_json()
    data = json.loads(text)
    assert data["kwargs"]["instance"]["lambda"] == 2.0
    spec = gym.envs.registration.EnvSpec.from_json(text)
    again = gym.make(spec)
    cfg, cfg2 = env.unwrapped.cfg, again.unwrapped.cfg
    assert cfg2.T == cfg.T == 0.05 and cfg2.instance.weight == 2.0
    np.testing.assert_array_equal(cfg2.instance.mdp.transitions, cfg.instance.mdp.transitions)
    np.testing.assert_array_equal(cfg2.instance.channel.outage, cfg.instance.channel.outage)
    # same seed, same trajectory
    for e in (env, again):
        e.reset(seed=4)
    for _ in range(20):
        o1, r1, *_ = env.step(np.array([1, 0]))
        o2, r2, *_ = again.step(np.array([1, 0]))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_spec_to_json_with_arm_parameters_and_vector() -> None:
    from sddc_gym.arm import ArmParameters

    env = gym.make(ID, arm=ArmParameters(m2=0.2))
    data = json.loads(env.spec.to_json())
    assert data["kwargs"]["arm"]["m2"] == 0.2
    assert gym.make(gym.envs.registration.EnvSpec.from_json(env.spec.to_json())).unwrapped.cfg.arm.m2 == 0.2
    venv = gym.make_vec(ID, num_envs=2, instance=paper_instance())
    assert json.loads(venv.spec.to_json())["kwargs"]["instance"]["T"] == 0.015


def test_instance_as_dict() -> None:
    d = paper_instance(profile="paper").to_dict()
    env = ArmForkliftEnv(instance=d)
    assert env.cfg.T == 0.05 and math.isclose(env.cfg.instance.alpha, 0.8)
    with pytest.raises(ValueError, match="instance"):
        ArmForkliftEnv(instance={"theta": [[0.1]]})


def test_env_profiles_are_the_certificate_profiles() -> None:
    from sddc_gym.certificate.profiles import DEFAULT_PROFILE, PROFILE_NAMES, get_profile
    from sddc_gym.envs import DEFAULT_PROFILE as ENV_DEFAULT
    from sddc_gym.envs import PROFILES

    assert PROFILES == PROFILE_NAMES and ENV_DEFAULT == DEFAULT_PROFILE
    for name in PROFILES:
        assert ArmForkliftEnv(profile=name).max_episode_steps == math.ceil(8 / get_profile(name).T - 1e-9)


# --- one T: the env's instance carries the env's interval ---------------------------------------


@pytest.mark.parametrize(("env_id", "profile"), [(ID, "proven"), (PAPER_ID, "paper")])
def test_the_env_instance_carries_the_env_T(env_id: str, profile: str) -> None:
    """``gym.make(id, T=0.02)``: the oracle of the env's own instance certifies at 0.02, not at the profile's T."""
    from sddc_gym.codesign import least_kappa, solve

    env = gym.make(env_id, T=0.02)
    inst = env.unwrapped.cfg.instance
    assert env.unwrapped.cfg.T == inst.T == 0.02 and inst.profile == profile
    ref = paper_instance(T=0.02, profile=profile)  # built independently, at that T from the start
    assert ref.threshold != paper_instance(profile=profile).threshold  # the interval matters
    res = solve(inst, time_limit=60)
    assert (res.xi, res.threshold) == (ref.xi, ref.threshold)
    if least_kappa(ref)[0] > ref.threshold:  # proven at 0.02: no proof there, so nothing is certified (at 0.015 it is)
        assert res.status == "infeasible"
        assert least_kappa(paper_instance(profile=profile))[0] <= paper_instance(profile=profile).threshold
    else:
        assert res.status == "optimal"
        assert ref.is_certified(res.forklift_policy, res.power_policy, tol=1e-9)


def test_T_moves_an_explicit_instance_and_its_vector_twin() -> None:
    inst = paper_instance(profile="paper", slip=0.1, weight=2.0)
    for cfg in (ArmForkliftEnv(instance=inst, T=0.01).cfg, ArmForkliftVectorEnv(2, instance=inst, T=0.01).cfg):
        moved = cfg.instance
        assert cfg.T == moved.T == 0.01
        assert moved.to_dict() == paper_instance(T=0.01, profile="paper", slip=0.1, weight=2.0).to_dict()
    assert ArmForkliftEnv(instance=inst).cfg.instance is inst  # no T: the instance as given


def test_T_mismatch_without_with_T_is_one_error() -> None:
    """An instance that only satisfies the protocol (no ``with_T``) cannot be moved: one ValueError naming T."""
    from types import SimpleNamespace

    base = paper_instance(profile="paper")
    bare = SimpleNamespace(mdp=base.mdp, channel=base.channel, weight=base.weight, alpha=base.alpha, T=base.T)
    assert ArmForkliftEnv(instance=bare, T=0.05).cfg.T == 0.05  # its own T is fine
    with pytest.raises(ValueError, match=r"^T: 0\.02 differs from instance\.T = 0\.05"):
        ArmForkliftEnv(instance=bare, T=0.02)
