"""The other learner families (a2c, dqn on the flattened action, recurrent-ppo, model-based) through train.py, and the flat-action wrapper."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train  # noqa: E402
from baselines.config.envs import make_instance, make_train_env  # noqa: E402
from baselines.jobs.runs import read_manifest  # noqa: E402
from baselines.learners.registry import LEARNERS, load_policy, run_baseline_config  # noqa: E402
from baselines.learners.sb3_families import VecFlattenAction  # noqa: E402
from baselines.scoring.evaluation import SB3Scorable  # noqa: E402
from sddc_gym.wrappers import FlattenActionWrapper  # noqa: E402

NEW = ("model-based", "a2c", "dqn", "recurrent-ppo")


def test_flat_action_round_trips_every_action() -> None:
    env = FlattenActionWrapper(gym.make("SDDC-ArmForklift-v0", obs_mode="forklift"))
    m, lv = (int(n) for n in env.unwrapped.action_space.nvec)
    assert env.action_space == gym.spaces.Discrete(m * lv)
    for a in range(m):
        for level in range(lv):
            k = a * lv + level  # the documented order: forklift action major, power level minor
            assert env.reverse_action(np.array([a, level])) == k
            assert env.action(k).tolist() == [a, level]
    with pytest.raises(ValueError, match="action: a flat action must be in 0..3"):
        env.action(m * lv)
    env.close()


def test_flat_action_gives_the_same_trajectory_under_a_seed() -> None:
    rng = np.random.default_rng(5)
    pairs = rng.integers(0, 2, size=(60, 2))
    plain = gym.make("SDDC-ArmForklift-v0", obs_mode="full")
    flat = FlattenActionWrapper(gym.make("SDDC-ArmForklift-v0", obs_mode="full"))
    o1, _ = plain.reset(seed=11)
    o2, _ = flat.reset(seed=11)
    assert np.array_equal(o1, o2)
    for a, level in pairs:
        r1 = plain.step(np.array([a, level]))
        r2 = flat.step(int(a * 2 + level))
        assert np.array_equal(r1[0], r2[0]) and r1[1:4] == r2[1:4]
        assert r1[4]["forklift_action"] == r2[4]["forklift_action"] == a and r2[4]["power_level"] == level
        assert r1[4]["delivered"] == r2[4]["delivered"]
    plain.close()
    flat.close()


def test_vec_flat_action_gives_the_same_training_trajectory() -> None:
    inst = make_instance()
    plain, flat = make_train_env(inst, 3, "forklift", seed=4), VecFlattenAction(make_train_env(inst, 3, "forklift", seed=4))
    assert np.array_equal(plain.reset(), flat.reset())
    rng = np.random.default_rng(2)
    for _ in range(40):
        pairs = rng.integers(0, 2, size=(3, 2))
        o1, r1, d1, _ = plain.step(pairs)
        o2, r2, d2, _ = flat.step(pairs[:, 0] * 2 + pairs[:, 1])
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
    plain.close()
    flat.close()


def test_registry_families() -> None:
    families = {LEARNERS[a].family or a for a in LEARNERS}  # None: the learner's name
    assert {"ppo", "ppo-lagrangian", "a2c", "recurrent-ppo", "dqn", "model-based (certified)", "model-free certified"} <= families


#: smaller settings than the shipped configs, so each smoke run takes seconds (values only; the keys are the shipped files')
SMALL = {
    "model-based": {"n_steps": 64},
    "a2c": {"n_steps": 8},
    "dqn": {"learning_starts": 64, "train_freq": 32, "gradient_steps": 4, "target_update_interval": 64},
    "recurrent-ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 2},
}


def _check_recurrent_scoring(model: object, inst: object) -> None:
    """A recurrent run is scored with its LSTM state carried through the episode, and is not certifiable."""
    from baselines.scoring.adapters import RECURRENT_REASON, PredictScorable, trained_scorable
    from baselines.scoring.evaluation import score

    scorable = trained_scorable("r", model, inst, "forklift")  # type: ignore[arg-type]
    assert isinstance(scorable, PredictScorable) and scorable.exact_tables() is None
    obs = np.eye(2, dtype=np.float32)[[0, 1, 1, 0]]
    scorable.reset(1)
    got = [scorable.probabilities(o[None])[0].argmax(axis=1)[0] for o in obs]
    state, start, want = None, np.ones(1, dtype=bool), []  # the same chain by hand: state in, state out
    for o in obs:
        act, state = model.predict(o[None], state=state, episode_start=start, deterministic=True)  # type: ignore[attr-defined]
        start = np.zeros(1, dtype=bool)
        want.append(int(np.asarray(act).reshape(-1)[0]))
    assert got == want
    row = score(scorable, inst, None, "forklift", 4, 0, 4).to_dict()  # type: ignore[arg-type]
    assert row["exact_cost"] is None and row["certifiable"] is False and row["cert_reason"] == RECURRENT_REASON
    assert np.isfinite(row["cost_mean"]) and row["certified"] is False


@pytest.mark.parametrize("algo", NEW)
def test_train_py_smoke(algo: str, tmp_path: Path) -> None:
    raw = yaml.safe_load((ROOT / "baselines" / "configs" / f"{algo}.yaml").read_text())
    raw["hyperparams"] = {**raw["hyperparams"], **SMALL[algo]}
    cfg_file = tmp_path / f"{algo}.yaml"
    cfg_file.write_text(yaml.safe_dump(raw))
    argv = ["--algo", algo, "--timesteps", "256", "--n-envs", "2", "--checkpoint-freq", "128", "--no-progress"]
    assert train.main([*argv, "--config", str(cfg_file), "--out", str(tmp_path / "runs")]) == 0
    run = tmp_path / "runs" / algo / "0"
    manifest = read_manifest(run)
    assert manifest is not None and manifest["status"] == "done" and manifest["steps_done"] >= 256
    inst = make_instance()
    config = run_baseline_config(algo, yaml.safe_load((run / "config.yaml").read_text()))
    model = load_policy(algo, run / "model.zip", config, inst, "forklift")
    if algo == "recurrent-ppo":  # its policy needs LSTM states: scored through predict, never a stationary table
        _check_recurrent_scoring(model, inst)
        return
    tables = SB3Scorable(algo, model, inst.n_states, "forklift").exact_tables()
    assert tables is not None
    pi, u = tables
    assert pi.shape == (2, 2) and u.shape == (2, 2)
    assert np.allclose(pi.sum(axis=1), 1.0) and np.allclose(u.sum(axis=1), 1.0)
    if algo == "model-based":  # a certified design: its TRUE kappa is within the threshold
        assert inst.kappa(pi, u) <= inst.threshold + 1e-9
    if algo == "dqn":  # the greedy flat action, as its deterministic predict
        action, _ = model.predict(np.eye(2, dtype=np.float32), deterministic=True)
        assert np.array_equal(pi.argmax(axis=1) * 2 + u.argmax(axis=1), action)


def test_recurrent_sequences_run_in_one_lstm_call_with_the_library_result() -> None:
    """``SequenceLstmPolicy._process_sequence`` against sb3-contrib's own, and that training takes the one-call path."""
    import torch as th
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    from baselines.learners.recurrent_ppo import ResumableRecurrentPPO, SequenceLstmPolicy

    th.manual_seed(0)
    lstm = th.nn.LSTM(5, 8)
    n_seq, length = 6, 7
    feats = th.randn(n_seq * length, 5)
    states = (th.randn(1, n_seq, 8), th.randn(1, n_seq, 8))
    first = th.zeros(n_seq, length)
    first[[0, 2, 3], 0] = 1.0  # starts at first steps only: the one-call path
    mid = first.clone()
    mid[4, 3] = 1.0  # a start inside a sequence: the library's loop
    calls = {"n": 0}
    lstm.register_forward_hook(lambda *_: calls.__setitem__("n", calls["n"] + 1))
    for starts, exact in ((first, False), (mid, True)):
        calls["n"] = 0
        ours = SequenceLstmPolicy._process_sequence(feats, states, starts.reshape(-1), lstm)
        assert calls["n"] == (length if exact else 1)  # the library's loop: one call per step; ours: one
        theirs = RecurrentActorCriticPolicy._process_sequence(feats, states, starts.reshape(-1), lstm)
        for a, b in zip((ours[0], *ours[1]), (theirs[0], *theirs[1]), strict=True):
            assert a.shape == b.shape
            assert th.equal(a, b) if exact else th.allclose(a, b, atol=1e-6), (starts, float((a - b).abs().max()))

    env = make_train_env(make_instance(), n_envs=2, seed=0, obs_mode="forklift")
    model = ResumableRecurrentPPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    assert isinstance(model.policy, SequenceLstmPolicy)
    calls = {"n": 0}
    model.policy.lstm_actor.register_forward_hook(lambda *_: calls.__setitem__("n", calls["n"] + 1))
    model.learn(128)  # one rollout of 2 envs x 64 steps; each env's first sequence starts an episode
    collect_calls = 64  # one call per collected step (both envs at once), as the library
    train_calls = 2 * (128 // 64)  # epochs x minibatches of 64: one call each (the library's loop: one per step)
    assert calls["n"] == collect_calls + train_calls
