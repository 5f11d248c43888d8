"""``evaluate.py --policy NAME=SPEC``: every SPEC kind is scored through the same Scorable path, bad ones are
rejected with one line and a nonzero exit; ``--env``; the table's ``score`` column; the learning-curve bands.

One evaluation (module fixture, 4 episodes) scores an A2C zip, a DQN zip (``Discrete(M * L)``), an RL Zoo
folder, a stationary callable, a plain callable, a callable that returns a bad action and a ``train.py`` run
(also passed through ``--runs``, so the two paths can be compared); the tests check each row against an
independent computation (the model's own tables, the instance's exact cost).
"""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import sys
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402

#: on the xdist worker of the other users of the session's ``tiny_trained_runs`` (tests/conftest.py): the tiny run
#: is trained once, and the module fixtures below are built once, not once per worker (`--dist loadgroup`)
pytestmark = pytest.mark.xdist_group("tiny_trained_runs")

PAPER = "SDDC-ArmForklift-Paper-v0"
EVAL = ["--episodes", "4", "--batch", "4", "--curve-episodes", "0", "--no-progress", "--no-plots"]
MODULE = "anypolicy_user_policies"
POLICY_SOURCE = '''
import numpy as np

def always_low(obs):
    """A plain callable: observation -> (a, l)."""
    return (1, 0)

def make_stationary():
    """A zero-argument factory of a callable that declares itself stationary in the forklift state."""
    def act(obs):
        return np.array([int(np.argmax(obs[:2])), 1])
    act.stationary = True
    act.obs_mode = "forklift"
    return act

def bad_action(obs):
    return (0, 7)

NOT_CALLABLE = 3
'''


def _paper_instance() -> Any:
    from baselines.config.envs import make_instance

    return make_instance(profile="paper")


def _flat_env(env: Any) -> Any:
    """The env with a ``Discrete(M * L)`` action ``k -> (k // L, k % L)`` (how a DQN user would train it)."""
    import gymnasium as gym
    from gymnasium import spaces

    class Flat(gym.ActionWrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.levels = int(inner.action_space.nvec[1])
            self.action_space = spaces.Discrete(int(np.prod(inner.action_space.nvec)))

        def action(self, k: Any) -> np.ndarray:
            return np.array([int(k) // self.levels, int(k) % self.levels])

    return Flat(env)


def _zoo_folder(root: Path, algo: str, env_id: str, model: Path) -> Path:
    """An RL Zoo log layout: ``<root>/<algo>/<env_id>_1/<env_id>.zip`` and ``<env_id>/config.yml`` (an OrderedDict dump)."""
    exp = root / algo / f"{env_id}_1"
    (exp / env_id).mkdir(parents=True)
    shutil.copy(model, exp / f"{env_id}.zip")
    (exp / env_id / "config.yml").write_text(yaml.dump(OrderedDict([("n_timesteps", 64), ("policy", "MlpPolicy"), ("normalize", False)])))
    return exp


@pytest.fixture(scope="module")
def user_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Untrained models saved right after construction (their tables are what is scored), a zoo folder, a policy module."""
    import gymnasium as gym
    from stable_baselines3 import A2C, DQN

    import sddc_gym  # noqa: F401 - registers the ids

    tmp = tmp_path_factory.mktemp("anypolicy")
    env = gym.make(PAPER, obs_mode="forklift")
    A2C("MlpPolicy", env, seed=0, device="cpu").save(tmp / "a2c.zip")
    DQN("MlpPolicy", _flat_env(env), seed=0, device="cpu", learning_starts=0).save(tmp / "dqn.zip")
    (tmp / f"{MODULE}.py").write_text(POLICY_SOURCE)
    (tmp / "notes.txt").write_text("not a model")
    zoo = tmp / "logs"
    _zoo_folder(zoo, "a2c", PAPER, tmp / "a2c.zip")
    _zoo_folder(tmp / "other", "a2c", "SDDC-ArmForklift-v0", tmp / "a2c.zip")
    return {"root": tmp, "a2c": tmp / "a2c.zip", "dqn": tmp / "dqn.zip", "zoo": zoo}


@pytest.fixture(scope="module")
def scored(user_files: dict[str, Path], tiny_trained_runs: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One evaluation of every SPEC kind (and the run through --runs too)."""
    out = tmp_path_factory.mktemp("anypolicy_eval")
    argv = [
        *("--policy", f"a2c={user_files['a2c']}"),
        *("--policy", f"dqn={user_files['dqn']}"),
        *("--policy", f"zoo={user_files['zoo']}"),
        *("--policy", f"stationary={MODULE}:make_stationary"),
        *("--policy", f"plain={MODULE}:always_low"),
        *("--policy", f"bad={MODULE}:bad_action"),
        *("--policy", f"run={tiny_trained_runs / 'ppo' / '0'}"),
        *("--runs", str(tiny_trained_runs), "--env", PAPER, "--trust-pickles", "--out", str(out), *EVAL),
    ]
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(user_files["root"]))
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()) as stdout:
            rc = evaluate.main(argv)
    summary = json.loads((out / "summary.json").read_text())
    return {
        "rc": rc,
        "err": err.getvalue(),
        "out": stdout.getvalue(),
        "rows": {r["name"]: r for r in summary["policies"]},
        "summary": summary,
    }


def _tables_of_model(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The A2C model's action and level probabilities at the one-hot observations, read straight from its network."""
    import torch
    from stable_baselines3 import A2C

    model = A2C.load(path, device="cpu")
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.eye(2))
    pa, pl = (d.probs.double().numpy() for d in dist.distribution)
    return pa / pa.sum(axis=1, keepdims=True), pl / pl.sum(axis=1, keepdims=True)


def test_an_a2c_zip_is_scored_with_its_exact_tables(scored: dict[str, Any], user_files: dict[str, Path]) -> None:
    row = scored["rows"]["a2c"]
    pi, u = _tables_of_model(user_files["a2c"])
    inst = _paper_instance()
    assert row["algo"] == "A2C" and row["kind"] == "zip" and row["kappa_source"] == "exact"
    assert row["exact_cost"] == pytest.approx(float(inst.cost(pi, u)), rel=1e-6)
    assert row["kappa"] == pytest.approx(float(inst.kappa(pi, u)), rel=1e-6)
    assert row["certified"] == bool(inst.kappa(pi, u) <= inst.threshold + 1e-9)


def test_a_dqn_zip_acts_by_its_greedy_flat_action(scored: dict[str, Any], user_files: dict[str, Path]) -> None:
    import torch
    from stable_baselines3 import DQN

    model = DQN.load(user_files["dqn"], device="cpu")
    with torch.no_grad():
        k = model.q_net(torch.eye(2)).argmax(dim=1).numpy()
    inst = _paper_instance()
    pi, u = np.eye(inst.n_actions)[k // inst.n_levels], np.eye(inst.n_levels)[k % inst.n_levels]
    row = scored["rows"]["dqn"]
    assert row["algo"] == "DQN" and row["kappa_source"] == "exact"
    assert row["exact_cost"] == pytest.approx(float(inst.cost(pi, u)), rel=1e-9)
    assert np.allclose(row["forklift_policy"], pi) and np.allclose(row["power_policy"], u)


def test_a_zoo_folder_is_its_final_model_on_its_env(scored: dict[str, Any]) -> None:
    zoo, a2c = scored["rows"]["zoo"], scored["rows"]["a2c"]
    assert zoo["kind"] == "zoo" and zoo["algo"] == "A2C" and zoo["trained_env"] == PAPER
    assert zoo["cost_mean"] == a2c["cost_mean"] and zoo["exact_cost"] == a2c["exact_cost"]  # the same zip, the same seeds


def test_a_stationary_callable_factory_is_certified_from_its_table(scored: dict[str, Any]) -> None:
    inst = _paper_instance()
    pi, u = np.eye(inst.n_actions)[[0, 1]], np.tile(np.eye(inst.n_levels)[1], (2, 1))  # a = forklift state, l = 1
    row = scored["rows"]["stationary"]
    assert row["kind"] == "callable" and row["kappa_source"] == "exact"
    assert row["exact_cost"] == pytest.approx(float(inst.cost(pi, u)), rel=1e-12)
    assert row["certified"] == bool(inst.kappa(pi, u) <= inst.threshold + 1e-9)


def test_a_plain_callable_is_scored_but_not_certifiable(scored: dict[str, Any]) -> None:
    row = scored["rows"]["plain"]
    assert row["certifiable"] is False and row["certified"] is False and row["score"] == 0.0
    assert "plain callable" in row["cert_reason"]
    assert np.allclose(row["forklift_policy"], [[0, 1], [0, 1]])  # always a = 1 (its marginal)


def test_a_train_py_run_via_policy_matches_runs(scored: dict[str, Any]) -> None:
    mine, via_runs = scored["rows"]["run"], scored["rows"]["ppo/0"]
    assert mine["kind"] == "run" and mine["algo"] == "ppo"
    for key in ("cost_mean", "exact_cost", "kappa", "certified", "score"):
        assert mine[key] == via_runs[key]
    assert scored["summary"]["benchmark"]["aggregate"]["learners"]["ppo"]["runs"] == 1  # the --policy row is not a second seed


def test_a_failing_policy_is_one_line_and_exit_1(scored: dict[str, Any]) -> None:
    assert scored["rc"] == 1 and "bad" not in scored["rows"] and "Traceback" not in scored["err"]
    lines = [line for line in scored["err"].splitlines() if "bad:" in line]
    assert lines == [
        f"evaluate.py: bad: rejected, {MODULE}:bad_action: the callable returned (0, 7); an action is (a, l), integers with 0 <= a < 2, 0 <= l < 2"
    ]


def test_the_table_has_a_score_column(scored: dict[str, Any]) -> None:
    header = next(line for line in scored["out"].splitlines() if "policy" in line and "J (MC)" in line)
    assert header.rstrip("┃│| ").endswith("score")
    assert scored["rows"]["oracle"]["score"] == 1.0 and scored["summary"]["env_id"] == PAPER


def _bad(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    with pytest.raises(SystemExit) as exc:
        evaluate.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _unknown_policy_zip(path: Path) -> Path:
    """A zip whose data names a policy class of no known algorithm (a pickle naming collections.OrderedDict)."""
    entry = {":type:": "<class 'type'>", ":serialized:": base64.b64encode(pickle.dumps(OrderedDict)).decode()}
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", json.dumps({"policy_class": entry}))
    return path


@pytest.mark.parametrize(
    ("spec", "extra", "needles"),
    [
        ("noequals", [], ("expected NAME=SPEC",)),
        ("x=nosuch.zip", [], ("no such file or folder",)),
        ("x=no_such_module_zz:fn", [], ("module no_such_module_zz is not importable",)),
        (f"x={MODULE}:NOT_CALLABLE", [], ("is a int, not callable",)),
        (f"x={MODULE}:missing", [], ("has no attribute 'missing'",)),
        ("x={root}/notes.txt", [], ("not an SB3 .zip",)),
        ("x={root}/a2c.zip", [], ("--trust-pickles",)),
        ("x={root}/unknown.zip", ["--trust-pickles"], ("cannot tell its algorithm", "--algo")),
        ("x={root}/other", ["--trust-pickles"], ("trained on SDDC-ArmForklift-v0", "--force")),
        ("x={root}/dqn.zip", ["--trust-pickles", "--env", "SDDC-Factory-N4-v0"], ("observation space",)),
    ],
)
def test_bad_specs_are_one_line_and_exit_2(
    spec: str, extra: list[str], needles: tuple[str, ...], user_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = user_files["root"]
    _unknown_policy_zip(root / "unknown.zip")
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(root))
        argv = ["--policy", spec.format(root=root), *extra, "--profile", "paper", "--out", str(tmp_path / "o"), *EVAL]
        if "--env" in extra:
            argv.remove("--profile")
            argv.remove("paper")
        line = _bad(capsys, argv, *needles)
    assert line.startswith("evaluate.py: error: --policy ")
    assert not (tmp_path / "o" / "summary.json").exists()  # rejected before any work


def test_an_unknown_algo_and_env_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    _bad(capsys, ["--algo", "FOO", "--policy", "x=y:z", "--out", str(tmp_path)], "--algo", "FOO", "unknown")
    _bad(capsys, ["--env", "CartPole-v1", "--out", str(tmp_path)], "--env", "SDDC-Factory-N2-v0")
    _bad(capsys, ["--env", "SDDC-Factory-N2-v0", "--T", "0.01", "--out", str(tmp_path)], "--T", "factory rung")
    _bad(capsys, ["--env", PAPER, "--profile", "proven", "--out", str(tmp_path)], "--profile", "paper")


def test_force_scores_a_policy_on_another_env(user_files: dict[str, Path]) -> None:
    from baselines.scoring.resolve import Resolution, resolve_policy

    res = Resolution(PAPER, _paper_instance(), "forklift", trust_pickles=True)
    with pytest.raises(ValueError, match="pass --force"):
        resolve_policy("x", str(user_files["root"] / "other"), res)
    spec, obs_mode = resolve_policy("x", str(user_files["root"] / "other"), Resolution(**{**res.__dict__, "force": True}))
    assert spec.trained_env == "SDDC-ArmForklift-v0" and spec.algo == "A2C" and obs_mode == "forklift"


@pytest.mark.parametrize("version", [0, 1])
def test_a_factory_env_id_is_its_rung_instance(user_files: dict[str, Path], version: int) -> None:
    """Fast: the policy task on SDDC-Factory-N2-v0 and -v1 (2 episodes of 1179 or 468 steps) scores on that
    ladder's instance (v1's T is not v0's)."""
    from baselines.scoring.adapters import PolicyJob, score_policy_job
    from baselines.scoring.envs import env_instance, resolve_env
    from baselines.scoring.outside import PolicySpec
    from sddc_gym.factory.rungs import rung_instance

    ev = resolve_env(f"SDDC-Factory-N2-v{version}", None, None, "default", None)
    inst = rung_instance(2, version)
    assert (ev.rung, ev.version) == (2, version) and ev.profile == inst.profile
    assert env_instance(ev.env_id, None, "default", ev.profile, None) is inst
    spec = PolicySpec("c", "callable", f"{MODULE}:always_low")
    job = PolicyJob("c", spec, "forklift", ev.env_id, None, "default", ev.profile, None, None, 2, 0, 2)
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(user_files["root"]))
        row = score_policy_job(job)["row"]
    assert row["horizon"] == int(np.ceil(8.0 / float(inst.T) - 1e-9))
    assert np.allclose(row["forklift_policy"], np.eye(inst.n_actions)[[1] * inst.n_states])  # always a = 1
    assert np.allclose(row["power_policy"], np.eye(inst.n_levels)[[0] * inst.n_states])  # always l = 0


@pytest.mark.slow
def test_a_factory_env_scores_a_callable_on_its_instance(tmp_path: Path, user_files: dict[str, Path]) -> None:
    from sddc_gym.factory.rungs import rung_instance

    out = tmp_path / "eval"
    argv = ["--env", "SDDC-Factory-N2-v0", "--policy", f"c={MODULE}:always_low", "--out", str(out), *EVAL]
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(user_files["root"]))
        assert evaluate.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    inst = rung_instance(2)
    row = next(r for r in summary["policies"] if r["name"] == "c")
    assert summary["env_id"] == "SDDC-Factory-N2-v0" and summary["T"] == float(inst.T)
    assert np.allclose(row["forklift_policy"], np.eye(inst.n_actions)[[1] * inst.n_states])  # always a = 1
    assert np.allclose(row["power_policy"], np.eye(inst.n_levels)[[0] * inst.n_states])  # always l = 0


def test_learning_curve_bands_are_a_bootstrap_of_the_seed_mean(tmp_path: Path) -> None:
    from baselines.scoring.report import curve_bands, plot_learning_curves

    rng = np.random.default_rng(1)
    vals = rng.normal(2.0, 0.3, size=(40, 3))
    curves = {f"ppo/{i}": {"timesteps": [10, 20, 30], "cost_mean": v.tolist(), "cost_ci95": [0.1] * 3} for i, v in enumerate(vals)}
    curves["solo/0"] = {"timesteps": [10, 20], "cost_mean": [1.0, 1.5], "cost_ci95": [0.2, 0.1]}
    bands = curve_bands({"learning_curves": curves}, reps=300)
    b = bands["ppo"]
    half = 1.96 * vals.std(axis=0, ddof=1) / np.sqrt(len(vals))  # the normal interval the bootstrap approaches
    assert np.allclose(b["mean"], vals.mean(axis=0))
    assert np.allclose(np.array(b["high"]) - np.array(b["low"]), 2 * half, rtol=0.25)
    assert np.allclose(b["iqm"], [np.mean(np.sort(c)[10:30]) for c in vals.T])  # 25 % trimmed on each side
    assert bands["solo"]["band"] == "monte_carlo" and np.allclose(bands["solo"]["low"], [0.8, 1.4])
    plot_learning_curves({"learning_curves": curves, "learning_curve_bands": bands, "oracle_cost": 1.9}, tmp_path / "lc.png")
    assert (tmp_path / "lc.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _box_env(env: Any) -> Any:
    """The env with a ``Box`` action of shape (2,) rounded to ``(a, l)`` (how a SAC/TD3 user would train it)."""
    import gymnasium as gym
    from gymnasium import spaces

    class Cont(gym.ActionWrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.action_space = spaces.Box(0.0, (inner.action_space.nvec - 1).astype(np.float32), dtype=np.float32)

        def action(self, a: Any) -> np.ndarray:
            return np.rint(a).astype(int)

    return Cont(env)


def test_the_algorithm_is_read_from_the_zip_without_unpickling(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every algorithm's untrained zip is named right by detect_algo, which never calls pickle.loads."""
    import gymnasium as gym
    import sb3_contrib as contrib
    import stable_baselines3 as sb3

    from baselines.scoring.outside import detect_algo, zip_data

    env = gym.make(PAPER, obs_mode="forklift")
    cases = [
        (sb3.PPO, env, "MlpPolicy"),
        (sb3.A2C, env, "MlpPolicy"),
        (contrib.TRPO, env, "MlpPolicy"),
        (contrib.RecurrentPPO, env, "MlpLstmPolicy"),
        (contrib.MaskablePPO, env, "MlpPolicy"),
        (sb3.DQN, _flat_env(env), "MlpPolicy"),
        (contrib.QRDQN, _flat_env(env), "MlpPolicy"),
        (sb3.SAC, _box_env(env), "MlpPolicy"),
        (sb3.TD3, _box_env(env), "MlpPolicy"),
        (sb3.DDPG, _box_env(env), "MlpPolicy"),
    ]
    saved = []
    for cls, e, policy in cases:
        kw = {"buffer_size": 10} if cls in (sb3.DQN, contrib.QRDQN, sb3.SAC, sb3.TD3, sb3.DDPG) else {}
        cls(policy, e, device="cpu", **kw).save(tmp_path / f"{cls.__name__}.zip")
        saved.append(cls.__name__)

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("detect_algo unpickled something")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    assert [detect_algo(zip_data(tmp_path / f"{name}.zip"), name) for name in saved] == saved


def _job(name: str, spec: Any) -> Any:
    from baselines.scoring.adapters import PolicyJob

    return PolicyJob(name, spec, "forklift", PAPER, None, "default", "paper", None, None, 4, 0, 4)


@pytest.mark.parametrize("ours", [False, True], ids=["sb3-contrib", "recurrent-ppo"])
def test_a_recurrent_zip_is_scored_but_not_certifiable(tmp_path: Path, ours: bool) -> None:
    """sb3-contrib's own zip, and one of ``recurrent-ppo`` (its policy class is ours): told apart, scored, not certified."""
    import gymnasium as gym
    from sb3_contrib import RecurrentPPO

    from baselines.learners.recurrent_ppo import ResumableRecurrentPPO
    from baselines.scoring.adapters import RECURRENT_REASON, score_policy_job
    from baselines.scoring.outside import PolicySpec, detect_algo, zip_data

    cls = ResumableRecurrentPPO if ours else RecurrentPPO
    cls("MlpLstmPolicy", gym.make(PAPER, obs_mode="forklift"), device="cpu", seed=0).save(tmp_path / "lstm.zip")
    assert detect_algo(zip_data(tmp_path / "lstm.zip"), "lstm.zip") == "RecurrentPPO"
    result = score_policy_job(_job("lstm", PolicySpec("lstm", "zip", str(tmp_path / "lstm.zip"), algo="RecurrentPPO")))
    row = result["row"]
    assert result["problems"] == [] and row["exact_cost"] is None and row["certifiable"] is False and row["cert_reason"] == RECURRENT_REASON


def test_a_zoo_folder_with_normalize_feeds_normalised_observations(user_files: dict[str, Path], tmp_path: Path) -> None:
    """The scored tables are the model's probabilities at the VecNormalize-d one-hot observations."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import A2C
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from baselines.scoring.adapters import score_policy_job
    from baselines.scoring.resolve import Resolution, resolve_policy

    exp = _zoo_folder(tmp_path / "logs", "a2c", PAPER, user_files["a2c"])
    (exp / PAPER / "config.yml").write_text(yaml.dump(OrderedDict([("normalize", True)])))
    vn = VecNormalize(DummyVecEnv([lambda: gym.make(PAPER, obs_mode="forklift")]))
    vn.obs_rms.mean, vn.obs_rms.var = np.array([0.3, 0.7]), np.array([0.2, 0.5])  # a fixed, visible normalisation
    vn.save(str(exp / PAPER / "vecnormalize.pkl"))
    spec, obs_mode = resolve_policy("zn", str(exp), Resolution(PAPER, _paper_instance(), "forklift", trust_pickles=True))
    assert spec.normalize is not None and obs_mode == "forklift"
    result = score_policy_job(_job("zn", spec))
    assert result["problems"] == []
    row = result["row"]
    obs = (np.eye(2) - vn.obs_rms.mean) / np.sqrt(vn.obs_rms.var + vn.epsilon)  # VecNormalize's formula, clip 10 not reached
    with torch.no_grad():
        dist = A2C.load(user_files["a2c"], device="cpu").policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32))
    pa = dist.distribution[0].probs.double().numpy()
    assert np.allclose(row["forklift_policy"], pa / pa.sum(axis=1, keepdims=True), atol=1e-6)


def test_a_zoo_folder_with_checkpoints_gets_a_learning_curve(user_files: dict[str, Path], tmp_path: Path) -> None:
    """One point per readable ``rl_model_<steps>_steps.zip``, in step order; the last checkpoint is the final model, so its
    point is the Monte Carlo mean of the row's own rollout on the same episodes; an unreadable one is one problem line."""
    from dataclasses import replace

    import gymnasium as gym
    import torch
    from stable_baselines3 import A2C

    from baselines.scoring.adapters import score_policy_job
    from baselines.scoring.resolve import Resolution, resolve_policy

    exp = _zoo_folder(tmp_path / "logs", "a2c", PAPER, user_files["a2c"])
    early = A2C("MlpPolicy", gym.make(PAPER, obs_mode="forklift"), seed=7, device="cpu")
    with torch.no_grad():  # an early model that always picks (0, 0): a cost unlike the near-uniform final model's
        early.policy.action_net.bias.copy_(torch.tensor([20.0, 0.0, 20.0, 0.0]))
    early.save(exp / "rl_model_32_steps.zip")
    shutil.copy(user_files["a2c"], exp / "rl_model_64_steps.zip")  # the final model
    (exp / "rl_model_48_steps.zip").write_bytes(b"not a zip")
    spec, _ = resolve_policy("zc", str(exp), Resolution(PAPER, _paper_instance(), "forklift", trust_pickles=True))
    result = score_policy_job(replace(_job("zc", spec), curve_episodes=4))
    curve, row = result["curve"], result["row"]
    assert curve is not None and curve["timesteps"] == [32, 64]
    assert len(result["problems"]) == 1 and result["problems"][0].startswith("zc: checkpoint rl_model_48_steps.zip skipped (")
    assert curve["cost_mean"][-1] == pytest.approx(row["cost_mean"], rel=1e-12)  # _job scores 4 episodes, seed 0, batch 4
    assert curve["cost_mean"][0] != pytest.approx(curve["cost_mean"][1])  # another model, another cost: the points are not copies
