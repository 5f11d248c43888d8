"""One info layout: scalar step/reset, native vector env, Gymnasium's sync/async vector envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sddc_gym  # noqa: F401  (registers the envs)
from sddc_gym.envs import INFO_FIELDS, ArmForkliftEnv, ArmForkliftVectorEnv

ID = "SDDC-ArmForklift-Paper-v0"
MODES = ["vector_entry_point", "sync", "async"]


def _check_scalar_info(info: dict) -> None:
    assert set(info) == set(INFO_FIELDS)
    for key, (dtype, shape) in INFO_FIELDS.items():
        value = info[key]
        assert hasattr(value, "dtype"), key  # torchrl reads .dtype
        assert value.dtype == np.dtype(dtype) and np.shape(value) == shape, (key, value)


def test_scalar_step_and_reset_info_have_the_same_typed_keys() -> None:
    env = ArmForkliftEnv(profile="paper")
    _, info = env.reset(seed=0)
    _check_scalar_info(info)
    assert info["reset"] and info["power_level"] == -1 and info["age"] == 0 and info["cost"] == 0.0
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([1, 0]))
        _check_scalar_info(info)
        assert not info["reset"] and info["power_level"] == 0 and info["forklift_action"] == 1
    assert isinstance(info["forklift_state"], np.integer) and isinstance(info["cost"], np.floating)


def _make(mode: str, n: int = 3, steps: int = 4) -> gym.vector.VectorEnv:
    return gym.make_vec(ID, num_envs=n, vectorization_mode=mode, max_episode_steps=steps)


@pytest.mark.parametrize("mode", MODES)
def test_every_vector_mode_keeps_every_key_through_autoreset(mode: str) -> None:
    """Old code: with sync/async the step after all sub-envs ended carried only reset info (KeyError on "cost")."""
    venv = _make(mode)
    try:
        _, info = venv.reset(seed=1)
        assert {k for k in info if not k.startswith("_")} == set(INFO_FIELDS)
        a = np.ones((3, 2), dtype=np.int64)
        for k in range(9):  # two autoresets of every sub-env
            obs, r, te, tr, info = venv.step(a)
            assert {k for k in info if not k.startswith("_")} == set(INFO_FIELDS), (k, sorted(info))
            for key, (dtype, shape) in INFO_FIELDS.items():
                assert info[key].dtype == np.dtype(dtype) and info[key].shape == (3, *shape), (mode, key)
                assert info["_" + key].all()
            assert info["reset"].all() == (k == 4)  # the 5th step autoresets every sub-env
    finally:
        venv.close()


@pytest.mark.parametrize("mode", MODES)
def test_autoreset_step_info_describes_the_new_episode(mode: str) -> None:
    """Old native env: on the reset step age / power_level / forklift_action described the discarded step."""
    venv = _make(mode)
    try:
        venv.reset(seed=2)
        a = np.ones((3, 2), dtype=np.int64)
        for _ in range(4):
            venv.step(a)
        obs, r, te, tr, info = venv.step(a)
        assert np.all(r == 0.0) and not np.any(te | tr)
        assert info["reset"].all()
        np.testing.assert_array_equal(info["age"], 0)
        np.testing.assert_array_equal(info["power_level"], -1)
        np.testing.assert_array_equal(info["forklift_action"], -1)
        np.testing.assert_array_equal(info["cost"], 0.0)
        np.testing.assert_array_equal(info["time"], 0.0)
        assert not info["delivered"].any() and not info["diverged"].any()
        s0 = np.argmax(obs[:, :2], axis=1)
        np.testing.assert_array_equal(info["forklift_state"], s0)
        np.testing.assert_array_equal(info["next_forklift_state"], s0)
        np.testing.assert_allclose(info["tracking_error"][:, :2] / 0.5, obs[:, 2:4], atol=1e-6)
        _, _, _, _, info = venv.step(a)
        assert not info["reset"].any() and np.all(info["age"] >= 1) and np.all(info["power_level"] == 1)
    finally:
        venv.close()


def test_native_and_sync_infos_have_the_same_layout() -> None:
    native, sync = _make("vector_entry_point"), _make("sync")
    a = np.ones((3, 2), dtype=np.int64)
    i1, i2 = native.reset(seed=0)[1], sync.reset(seed=0)[1]
    assert sorted(i1) == sorted(i2)
    for _ in range(6):
        i1, i2 = native.step(a)[4], sync.step(a)[4]
        assert sorted(i1) == sorted(i2)
        for key in i1:
            assert i1[key].dtype == i2[key].dtype and i1[key].shape == i2[key].shape, key


def test_native_vector_info_arrays_are_fresh() -> None:
    venv = ArmForkliftVectorEnv(2, profile="paper")
    venv.reset(seed=0)
    info = venv.step(np.ones((2, 2), dtype=np.int64))[4]
    err = info["tracking_error"].copy()
    venv.step(np.ones((2, 2), dtype=np.int64))
    np.testing.assert_array_equal(info["tracking_error"], err)  # not a view of the env's state
