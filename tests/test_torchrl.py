"""torchrl wraps SDDC-ArmForklift-v0 (torchrl.envs.GymEnv) and its specs check, the step info's cost included."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

import sddc_gym  # noqa: F401 - registers the env ids

#: torchrl (with tensordict) is the costliest import of the suite's collection (about 6 s of CPU under load) and only
#: this module needs it: it is imported in the fixture, on one xdist worker (`--dist loadgroup`), not in every worker.
pytestmark = pytest.mark.xdist_group("torchrl")


@pytest.fixture(scope="module")
def trl() -> SimpleNamespace:
    """The torchrl names the tests use (``torch``, ``Unbounded``, ``GymEnv``, ``default_info_dict_reader``, ``check_env_specs``)."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl", reason="torchrl is in the dev extra")
    from torchrl.data import Unbounded
    from torchrl.envs import GymEnv
    from torchrl.envs.libs.gym import default_info_dict_reader
    from torchrl.envs.utils import check_env_specs

    return SimpleNamespace(
        torch=torch, Unbounded=Unbounded, GymEnv=GymEnv, default_info_dict_reader=default_info_dict_reader, check_env_specs=check_env_specs
    )


def test_gymenv_check_env_specs_with_the_cost_info_key(trl: SimpleNamespace) -> None:
    torch = trl.torch
    env = trl.GymEnv("SDDC-ArmForklift-v0")
    # info["cost"] is np.float64; a reader given only the key declares float32 and check_env_specs fails on the dtype.
    env.set_info_dict_reader(trl.default_info_dict_reader(["cost"], spec=[trl.Unbounded((), dtype=torch.float64)]))
    trl.check_env_specs(env, seed=0)
    td = env.rollout(20)
    assert td["next", "cost"].shape == (20,) and td["next", "cost"].dtype == torch.float64
    assert td["observation"].shape == (20, 8)  # obs_mode full
    env.close()


def test_gymenv_lazy_info_reader_takes_every_info_key(trl: SimpleNamespace) -> None:
    env = trl.GymEnv("SDDC-ArmForklift-Paper-v0", obs_mode="forklift", categorical_action_encoding=True)
    env.set_info_dict_reader(trl.default_info_dict_reader())
    trl.check_env_specs(env, seed=0)
    keys = set(env.observation_spec.keys())
    assert {"cost", "step_cost", "forklift_state", "tracking_error", "delivered"} <= keys
    assert env.action_spec.shape == (2,)  # MultiDiscrete([M, L]) as two categorical indices
    env.close()
