"""RL Baselines3 Zoo path: baselines/configs/zoo/ppo.yml trains through rl_zoo3.train and logs the summed episode cost."""

from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "baselines/configs/zoo/ppo.yml"

# Not imported here: importing rl_zoo3 patches gymnasium.wrappers.TimeLimit for the whole process
# (rl_zoo3.gym_patches), which would leak "TimeLimit.truncated" into other tests' infos.
if importlib.util.find_spec("rl_zoo3") is None:
    pytest.skip("rl_zoo3 is in the dev extra", allow_module_level=True)


def _rows(folder: Path) -> list[dict[str, str]]:
    rows = []
    for f in sorted(folder.rglob("*.monitor.csv")):
        lines = f.read_text().splitlines()
        assert lines[0].startswith("#{") and lines[1].split(",") == ["r", "l", "t", "episode_cost"], f"{f}: {lines[:2]}"
        rows += list(csv.DictReader(lines[1:]))
    return rows


def test_zoo_config_has_both_observation_modes() -> None:
    conf = yaml.safe_load(CONF.read_text())
    full, paper = conf["SDDC-ArmForklift-v0"], conf["SDDC-ArmForklift-Paper-v0"]
    assert "env_kwargs" not in full  # the env's default obs_mode: full
    assert paper["env_kwargs"] == {"obs_mode": "forklift"} and paper["gamma"] == full["gamma"] == 0.8
    for entry in (full, paper):
        assert entry["env_wrapper"] == "baselines.config.zoo.episode_cost_monitor" and "episode_cost" in entry["monitor_kwargs"]


def test_episode_cost_monitor_puts_the_monitor_outside_the_cost_wrapper(tmp_path) -> None:
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    import sddc_gym  # noqa: F401 - registers the ids
    from baselines.config.zoo import episode_cost_monitor
    from sddc_gym.wrappers import EpisodeCostWrapper

    env = episode_cost_monitor(
        Monitor(gym.make("SDDC-ArmForklift-Paper-v0", r_safe=1e-3), filename=str(tmp_path / "0"), info_keywords=("episode_cost",))
    )
    assert isinstance(env, Monitor) and isinstance(env.env, EpisodeCostWrapper) and env.info_keywords == ("episode_cost",)
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        _, _, term, trunc, info = env.step(env.action_space.sample())
        total += float(info["cost"])
        done = term or trunc
    env.close()
    (row,) = _rows(tmp_path)
    assert float(row["episode_cost"]) == pytest.approx(total) and total > 1  # the sum over the episode, not the last step


@pytest.mark.slow
def test_rl_zoo_train_smoke_logs_the_summed_episode_cost(tmp_path) -> None:
    """Slow: a `python -m rl_zoo3.train` process, 4096 steps (about 25 s idle). `make test` keeps its properties with
    cheaper tests: test_episode_cost_monitor_puts_the_monitor_outside_the_cost_wrapper (the monitor the zoo config
    names logs the summed episode cost) and test_zoo_file_is_a_valid_config_and_its_paper_entry_is_train_py_s_ppo (the
    zoo file loads and trains what train.py's ppo trains)."""
    # r_safe = 0.001: nearly every step violates, so an episode's summed cost is well above 1.
    cmd = [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        "ppo",
        "--env",
        "SDDC-ArmForklift-v0",
        "--gym-packages",
        "sddc_gym",
        "-conf",
        str(CONF),
        "-n",
        "4096",
        "-f",
        str(tmp_path),
        "--eval-freq",
        "-1",
        "--seed",
        "0",
        "--device",
        "cpu",
        "--env-kwargs",
        "r_safe:0.001",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TMPDIR": str(tmp_path)}  # the zoo's SB3 logger folder lands here
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = tmp_path / "ppo" / "SDDC-ArmForklift-v0_1"
    assert (run / "SDDC-ArmForklift-v0.zip").is_file()
    rows = _rows(run)
    import gymnasium as gym

    import sddc_gym  # noqa: F401  (registers the id)

    horizon = getattr(gym.make("SDDC-ArmForklift-v0").unwrapped, "max_episode_steps", None)  # 8 s at the default T
    assert isinstance(horizon, int) and horizon <= 2048
    assert len(rows) == 2 * (2048 // horizon)  # 2 envs x 2048 steps: every finished episode, one row each
    for row in rows:
        cost, length = float(row["episode_cost"]), int(row["l"])
        assert length == horizon and 1 < cost <= length and cost == int(cost)


def test_zoo_file_is_a_valid_config_and_its_paper_entry_is_train_py_s_ppo() -> None:
    from baselines.config.schema import load_config
    from baselines.config.zoo import zoo_configs

    entries = zoo_configs(CONF)
    # every registered id has an entry (tests/test_ecosystem.py checks the set against gymnasium.registry)
    assert {"SDDC-ArmForklift-v0", "SDDC-ArmForklift-Paper-v0"} <= set(entries)
    shipped, paper = load_config("ppo"), entries["SDDC-ArmForklift-Paper-v0"]
    # the zoo's paper-profile entry trains what `train.py --algo ppo --profile paper` trains
    assert (paper.n_envs, paper.n_timesteps, dict(paper.hyperparams)) == (shipped.n_envs, shipped.n_timesteps, dict(shipped.hyperparams))


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"n_step": 8}, "[SDDC-ArmForklift-v0]: hyperparams.n_step: not a keyword argument of stable_baselines3 PPO"),
        ({"gamma": 0.99}, "[SDDC-ArmForklift-v0]: gamma: must be the instance's alpha 0.8"),
        ({"n_envs": 0}, "[SDDC-ArmForklift-v0]: n_envs: must be a positive integer"),
    ],
)
def test_zoo_file_bad_keys_are_one_line_errors(change, needle, tmp_path) -> None:
    from baselines.config.zoo import zoo_configs

    conf = yaml.safe_load(CONF.read_text())
    conf["SDDC-ArmForklift-v0"].update(change)
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump(conf))
    with pytest.raises(ValueError) as exc:
        zoo_configs(path)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
