"""torchrl wraps SDDC-ArmForklift-v0 (torchrl.envs.GymEnv) and its specs check, the step info's cost included."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl", reason="torchrl is in the dev extra")

from torchrl.data import Unbounded  # noqa: E402
from torchrl.envs import GymEnv  # noqa: E402
from torchrl.envs.libs.gym import default_info_dict_reader  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import sddc_gym  # noqa: E402,F401 - registers the env ids


def test_gymenv_check_env_specs_with_the_cost_info_key() -> None:
    env = GymEnv("SDDC-ArmForklift-v0")
    # info["cost"] is np.float64; a reader given only the key declares float32 and check_env_specs fails on the dtype.
    env.set_info_dict_reader(default_info_dict_reader(["cost"], spec=[Unbounded((), dtype=torch.float64)]))
    check_env_specs(env, seed=0)
    td = env.rollout(20)
    assert td["next", "cost"].shape == (20,) and td["next", "cost"].dtype == torch.float64
    assert td["observation"].shape == (20, 8)  # obs_mode full
    env.close()


def test_gymenv_lazy_info_reader_takes_every_info_key() -> None:
    env = GymEnv("SDDC-ArmForklift-Paper-v0", obs_mode="forklift", categorical_action_encoding=True)
    env.set_info_dict_reader(default_info_dict_reader())
    check_env_specs(env, seed=0)
    keys = set(env.observation_spec.keys())
    assert {"cost", "step_cost", "forklift_state", "tracking_error", "delivered"} <= keys
    assert env.action_spec.shape == (2,)  # MultiDiscrete([M, L]) as two categorical indices
    env.close()
