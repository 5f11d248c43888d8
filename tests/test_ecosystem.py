"""Clients of the wider ecosystem: SB3's make_vec_env with EpisodeCostWrapper, the vector Safety-Gymnasium adapter."""

from __future__ import annotations

import numpy as np
import pytest

import sddc_gym  # registers the ids (and its __version__ is checked below)
from sddc_gym.wrappers import EpisodeCostWrapper

HORIZON = 12  # a short episode (gym.make's max_episode_steps) so the test crosses several episode ends


@pytest.mark.parametrize("vec", ["dummy", "subproc"])
def test_make_vec_env_logs_episode_cost(vec: str) -> None:
    """The issue's snippet: Monitor inside wrapper_class still finds episode_cost, past several episode ends."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = DummyVecEnv if vec == "dummy" else SubprocVecEnv
    # fork, not SB3's default forkserver: the infos still cross a process boundary (what this case checks), and the
    # two workers start from this process instead of importing the stack again (6.6 s -> about 1 s of the suite)
    kwargs = None if vec == "dummy" else {"start_method": "fork"}
    venv = make_vec_env(
        "SDDC-ArmForklift-v0",
        n_envs=2,
        seed=0,
        wrapper_class=EpisodeCostWrapper,
        monitor_kwargs={"info_keywords": ("episode_cost",)},
        env_kwargs={"max_episode_steps": HORIZON, "r_safe": 1e-6},  # r_safe tiny: nearly every step costs 1
        vec_env_cls=cls,
        vec_env_kwargs=kwargs,
    )
    try:
        venv.reset()
        ends = 0
        running = np.zeros(2)
        for _ in range(2 * HORIZON + 1):
            _, _, dones, infos = venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
            for i, (d, info) in enumerate(zip(dones, infos)):
                running[i] += float(info["cost"])
                if d:
                    ends += 1
                    # independent sum of the per-step costs == what the Monitor logged
                    assert info["episode"]["episode_cost"] == pytest.approx(running[i])
                    assert info["episode"]["l"] == HORIZON
                    running[i] = 0.0
        assert ends == 4
        assert running.sum() > 0  # the costs were not all zero (the check above was not vacuous)
    finally:
        venv.close()


@pytest.mark.parametrize("mode", ["vector_entry_point", "sync"])
def test_vector_safety_gymnasium_adapter(mode: str) -> None:
    """Six-tuple step with a float64 (num_envs,) cost array equal to the safe-set test on the tracking error."""
    import gymnasium as gym

    from sddc_gym.wrappers import SafetyGymnasiumVectorAdapter

    r_safe = 0.045  # between the sub-envs' errors in the first steps (0.03-0.05 at seed 0)
    env = SafetyGymnasiumVectorAdapter(gym.make_vec("SDDC-ArmForklift-v0", num_envs=3, vectorization_mode=mode, r_safe=r_safe))
    try:
        env.reset(seed=0)
        seen = 0.0
        for _ in range(30):
            out = env.step(env.action_space.sample())
            assert len(out) == 6
            obs, reward, cost, terminated, truncated, info = out
            assert cost.dtype == np.float64 and cost.shape == (3,)
            err = np.abs(info["tracking_error"]).max(axis=1)
            expected = ((err > r_safe) | info["diverged"]).astype(float)
            np.testing.assert_array_equal(cost, expected)
            seen += cost.sum()
        assert 0 < seen < 90  # both outcomes occurred: the comparison was not vacuous
    finally:
        env.close()


def test_vector_adapter_without_cost_key_is_one_clear_error() -> None:
    import gymnasium as gym

    from sddc_gym.wrappers import SafetyGymnasiumVectorAdapter

    env = SafetyGymnasiumVectorAdapter(gym.make_vec("SDDC-ArmForklift-v0", num_envs=2), cost_key="nope")
    env.reset(seed=0)
    with pytest.raises(KeyError, match="no 'nope' key"):
        env.step(env.action_space.sample())
    env.close()


ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_console_scripts_resolve_and_run_help(capsys: pytest.CaptureFixture[str]) -> None:
    import importlib

    scripts = _pyproject()["project"]["scripts"]
    assert {"sddc-train", "sddc-evaluate", "sddc-solve"} <= set(scripts)
    for name, target in scripts.items():
        module, func = target.split(":")
        fn = getattr(importlib.import_module(module), func)
        with pytest.raises(SystemExit) as exc:
            fn(["--help"])
        assert exc.value.code == 0, name
        assert "usage:" in capsys.readouterr().out, name


def test_citation_and_license_agree_with_the_package() -> None:
    import yaml

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    # the fields CFF 1.2.0 requires, with the schema's types
    assert cff["cff-version"] == "1.2.0"
    assert isinstance(cff["message"], str) and cff["message"]
    assert isinstance(cff["title"], str) and cff["title"]
    assert isinstance(cff["authors"], list) and all(("name" in a) or ("family-names" in a) for a in cff["authors"])
    assert cff["version"] == sddc_gym.__version__
    licence = _pyproject()["project"]["license"]["text"]
    assert cff["license"] == licence == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_zoo_file_is_generated_for_every_registered_id() -> None:
    import gymnasium as gym
    import yaml

    from baselines.config.zoo import ZOO_CONFIG, zoo_configs
    from baselines.config.zoo_gen import render

    text = ZOO_CONFIG.read_text()
    assert text == render(), "baselines/configs/zoo/ppo.yml is stale: run python -m baselines.config.zoo_gen"
    ours = {k for k, s in gym.registry.items() if "sddc_gym" in str(s.entry_point) or "sddc_gym" in str(s.vector_entry_point)}
    assert ours >= {"SDDC-ArmForklift-v0", "SDDC-ArmForklift-Paper-v0"} | {f"SDDC-Factory-N{n}-v0" for n in (2, 4, 8, 16, 32, 64)}
    assert set(yaml.safe_load(text)) == ours
    assert set(zoo_configs()) == ours  # every entry passes the baselines' config type, gamma == alpha 0.8 included


def test_zoo_gamma_is_each_instances_alpha() -> None:
    import json

    from baselines.config.zoo_gen import GAMMA

    for f in sorted((ROOT / "sddc_gym/data/factory").glob("N*.json")):
        assert json.loads(f.read_text())["alpha"] == GAMMA, f.name


def test_factory_plot_creates_missing_parents(tmp_path, monkeypatch) -> None:
    import sddc_gym.factory.cli as cli

    monkeypatch.setattr(cli, "RUNGS", (2, 4))  # two rungs keep it cheap; the folder logic is the same for all
    out = tmp_path / "new" / "nested"
    assert cli.main(["plot", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["factory_N2.png", "factory_N4.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in out.iterdir())


@pytest.mark.parametrize("action", [(True, 0), (1, False), [np.True_, 0]])
def test_bool_actions_are_rejected_like_the_docs_say(action) -> None:
    """The docs say actions are integers: a bool mixed with ints is refused (it was cast to 1/0 silently)."""
    import gymnasium as gym

    env = gym.make("SDDC-ArmForklift-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action: must be integers, not booleans"):
        env.step(action)
    venv = gym.make_vec("SDDC-ArmForklift-v0", num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions: must be integers, not booleans"):
        venv.step([[0, 0], list(action)])
    venv.close()


def test_readme_demo_table_has_the_printed_columns(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's `make demo` table has exactly the columns evaluate.py / make demo print, in order."""
    import re

    from baselines.scoring.report import print_table

    monkeypatch.setenv("COLUMNS", "300")  # rich wraps nothing at this width
    print_table({"T": 0.005, "xi": 0.4, "threshold": 0.38, "episodes": 10, "oracle_cost": 2.0, "policies": []})
    header = next(line for line in capsys.readouterr().out.splitlines() if "policy" in line)
    printed = [c.strip() for c in re.split(r"[┃│|]", header) if c.strip()]
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index("| policy            | J (MC)") :].splitlines()[0]
    assert [c.strip() for c in block.strip("|").split("|")] == printed
