"""Baselines: differentiable certificate, policy tables, Lagrange rule, wrappers, smoke training of each baseline."""

from __future__ import annotations

import tempfile

import numpy as np
import pytest
import torch

from baselines.config.envs import make_instance, make_train_env
from baselines.config.schema import ALGOS, load_config
from baselines.learners.certificate_torch import TORCH_NORMS, certificate_rows_torch, kappa_torch, policy_tables
from baselines.learners.lagrange import Lagrange
from baselines.learners.registry import build_learner, load_model
from sddc_gym.certificate import NORM_MODES, certificate_rows
from sddc_gym.certificate import kappa as kappa_np
from sddc_gym.wrappers import unflatten_action

torch.set_num_threads(1)


def random_rows(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    return rng.dirichlet(np.ones(k), size=n)


@pytest.mark.parametrize("norm", NORM_MODES)
def test_kappa_torch_matches_numpy_certificate(norm: str) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        n, m, lv = rng.integers(1, 5), rng.integers(1, 4), rng.integers(1, 4)
        P = rng.dirichlet(np.ones(n), size=(m, n))
        theta = -np.sort(-rng.uniform(0.05, 0.95, size=(n, lv)), axis=1)
        pi, u = random_rows(rng, n, m), random_rows(rng, n, lv)
        got = kappa_torch(*(torch.as_tensor(x, dtype=torch.float64) for x in (P, theta, pi, u)), norm=norm)
        assert float(got) == pytest.approx(kappa_np(P, theta, pi, u, norm), abs=1e-12)


def _rows_by_loops(P: np.ndarray, theta: np.ndarray, pi: np.ndarray, u: np.ndarray, norm: str) -> np.ndarray:
    """The certificate rows written out with explicit sums (independent of both implementations)."""
    m, n, _ = P.shape
    lv = theta.shape[1]
    P_pi = [[sum(pi[s][a] * P[a][s][t] for a in range(m)) for t in range(n)] for s in range(n)]
    th_eff = [sum(u[s][l] * theta[s][l] for l in range(lv)) for s in range(n)]
    if norm in ("next_state", "lifted"):  # from s: expected outage at the next state (the lifted norm's rows too)
        return np.array([sum(P_pi[s][t] * th_eff[t] for t in range(n)) for s in range(n)])
    if norm in ("aggregated", "aggregated_factor"):  # into s': outage-weighted inflow
        return np.array([sum(P_pi[s][t] * th_eff[s] for s in range(n)) for t in range(n)])
    return np.array([[u[t][k] * sum(P_pi[s][t] * sum(theta[s]) for s in range(n)) for k in range(lv)] for t in range(n)])


# the norms _rows_by_loops writes out (tests/test_norms.py holds every registered norm to its own loop)
@pytest.mark.parametrize("norm", ("next_state", "aggregated_factor", "aggregated", "paper"))
def test_certificate_rows_torch_match_the_package_and_explicit_sums(norm: str) -> None:
    assert set(TORCH_NORMS) == set(NORM_MODES)
    rng = np.random.default_rng(11)
    for _ in range(25):
        n, m, lv = rng.integers(1, 6), rng.integers(1, 4), rng.integers(1, 4)
        P = rng.dirichlet(np.ones(n), size=(m, n))
        theta = rng.uniform(0.0, 1.0, size=(n, lv))
        pi, u = random_rows(rng, n, m), random_rows(rng, n, lv)
        got = certificate_rows_torch(*(torch.as_tensor(x, dtype=torch.float64) for x in (P, theta, pi, u)), norm=norm).numpy()
        np.testing.assert_allclose(got, certificate_rows(P, theta, pi, u, norm), atol=1e-12)
        np.testing.assert_allclose(got, _rows_by_loops(P, theta, pi, u, norm), atol=1e-12)
    # The paper's forklift (action 0 stays, 1 moves), high power: theta_eff = (0.1, 0.4).
    P = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]]])
    theta = np.array([[0.4, 0.1], [0.9, 0.4]])
    u = np.array([[0.0, 1.0], [0.0, 1.0]])
    go_go = np.array([[0.0, 1.0], [0.0, 1.0]])  # s -> 1 - s: both norms give (0.4, 0.1)
    stay_go = np.array([[1.0, 0.0], [0.0, 1.0]])  # every state -> 0: next_state (0.1, 0.1), aggregated (0.5, 0)
    for pi, want_next, want_agg in ((go_go, [0.4, 0.1], [0.4, 0.1]), (stay_go, [0.1, 0.1], [0.5, 0.0])):
        t = [torch.as_tensor(x, dtype=torch.float64) for x in (P, theta, pi, u)]
        np.testing.assert_allclose(certificate_rows_torch(*t, norm="next_state").numpy(), want_next, atol=1e-15)
        np.testing.assert_allclose(certificate_rows_torch(*t, norm="aggregated").numpy(), want_agg, atol=1e-15)
    with pytest.raises(ValueError, match="norm"):
        kappa_torch(*(torch.as_tensor(x) for x in (P, theta, pi, u)), norm="spectral")


@pytest.mark.parametrize("norm", ["next_state", "aggregated"])
def test_kappa_torch_gradient_matches_finite_differences(norm: str) -> None:
    inst = make_instance()
    rng = np.random.default_rng(0)
    logits = torch.tensor(rng.normal(size=(2, 2, 2)), dtype=torch.float64, requires_grad=True)
    P, theta = (torch.tensor(np.array(x), dtype=torch.float64) for x in (inst.P, inst.theta))

    def f(z: torch.Tensor) -> torch.Tensor:
        return kappa_torch(P, theta, torch.softmax(z[0], dim=1), torch.softmax(z[1], dim=1), norm)

    f(logits).backward()
    h = 1e-6
    fd = np.zeros((2, 2, 2))
    for idx in np.ndindex(2, 2, 2):
        e = torch.zeros_like(logits)
        e[idx] = h
        fd[idx] = (float(f(logits.detach() + e)) - float(f(logits.detach() - e))) / (2 * h)
    np.testing.assert_allclose(logits.grad.numpy(), fd, atol=1e-7)


def test_ppo_certificate_uses_the_instance_norm_and_threshold() -> None:
    for inst in (make_instance(), make_instance(profile="paper"), make_instance(norm="aggregated_factor")):
        env = make_train_env(inst, 2, "forklift", seed=0)
        model = build_learner("ppo-certificate", env, load_config("ppo-certificate"), inst, "forklift", seed=0)
        assert model.norm == inst.norm and model.constraint_threshold == pytest.approx(inst.threshold)
        pi, u = policy_tables(model.policy, 2)
        with torch.no_grad():
            assert float(model.certificate_value()) == pytest.approx(inst.kappa(pi, u), abs=1e-6)


def test_lagrange_follows_the_omnisafe_rule() -> None:
    lag = Lagrange(cost_limit=1.0, lagrangian_multiplier_init=0.001, lambda_lr=0.035)
    # Adam's first step moves by lr in the direction of -grad = +(Jc - limit).
    assert lag.update(3.0) == pytest.approx(0.001 + 0.035, rel=1e-4)
    for _ in range(50):
        lag.update(0.0)  # Jc below the limit: lambda decreases and is clamped at 0
    assert lag.value == 0.0
    bounded = Lagrange(cost_limit=0.0, lambda_lr=1.0, lagrangian_upper_bound=0.5)
    for _ in range(5):
        bounded.update(10.0)
    assert bounded.value == pytest.approx(0.5)


def test_penalty_wrapper_subtracts_weight_times_cost() -> None:
    inst = make_instance(0.05, profile="paper")  # 160 steps at T = 0.05: low power violates
    plain = make_train_env(inst, 16, "full", seed=7)
    penal = make_train_env(inst, 16, "full", seed=7, penalty_weight=3.0)
    plain.reset(), penal.reset()
    low = np.zeros((16, 2), dtype=np.int64)  # always low power: violations happen
    low[:, 0] = 1
    total = 0.0
    for _ in range(160):
        _, r0, _, info0 = plain.step(low)
        _, r1, _, _ = penal.step(low)
        c = np.array([i["cost"] for i in info0])
        np.testing.assert_allclose(r1, r0 - 3.0 * c, atol=1e-6)
        total += c.sum()
    assert total > 0  # the check above was not vacuous


def test_policy_tables_average_per_state() -> None:
    inst = make_instance()
    env = make_train_env(inst, 4, "full", seed=0)
    model = build_learner("ppo", env, load_config("ppo"), inst, "full", seed=0)
    rng = np.random.default_rng(1)
    obs = np.zeros((50, env.observation_space.shape[0]), dtype=np.float32)
    s = rng.integers(0, 2, 50)
    obs[np.arange(50), s] = 1.0
    obs[:, 2:6] = rng.uniform(-2, 2, (50, 4))
    pi, u = policy_tables(model.policy, 2, obs)
    with torch.no_grad():
        d = model.policy.get_distribution(torch.as_tensor(obs))
        pa, pl = (c.probs.numpy() for c in d.distribution)
    for k in range(2):
        np.testing.assert_allclose(pi[k], pa[s == k].mean(axis=0), atol=1e-6)
        np.testing.assert_allclose(u[k], pl[s == k].mean(axis=0), atol=1e-6)


TINY = {"n_steps": 128, "batch_size": 128, "n_epochs": 2}
#: the same size for the families whose SB3 class takes other arguments
TINY_OF = {
    "model-based": {"n_steps": 128},
    "a2c": {"n_steps": 16},
    "dqn": {"learning_starts": 128, "train_freq": 64, "gradient_steps": 4},
}


@pytest.mark.parametrize("algo", ALGOS)
def test_each_baseline_trains_saves_and_loads(algo: str, tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    # ppo-lagrangian counts finished 160-step episodes (the paper's T = 0.05); the others train at the default (proven)
    inst = make_instance(0.05, profile="paper") if algo == "ppo-lagrangian" else make_instance()
    cfg = load_config(algo).with_hyperparams(**TINY_OF.get(algo, TINY))
    if algo == "ppo-lagrangian":
        cfg = cfg.with_learner(cost_limit=0.0)  # any measured cost raises lambda
    env = make_train_env(inst, 4, "forklift", seed=0, **cfg.env_kwargs())
    model = build_learner(algo, env, cfg, inst, "forklift", seed=0)
    assert model.gamma == pytest.approx(inst.alpha)
    scratch = tmp_path / "system_tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where SB3's default logger would make its folder
    model.learn(total_timesteps=1024)
    assert list(scratch.iterdir()) == []  # no empty SB3-<time> folder (build_learner's folderless logger)
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = load_model(algo, path)
    obs = np.eye(2, dtype=np.float32)
    if algo == "recurrent-ppo":  # no stationary tables: the same actions from the same (initial) LSTM state
        starts = np.ones(2, dtype=bool)
        a1, _ = loaded.predict(obs, episode_start=starts, deterministic=True)
        a2, _ = model.predict(obs, episode_start=starts, deterministic=True)
        np.testing.assert_array_equal(a1, a2)
    else:
        np.testing.assert_allclose(policy_tables(loaded.policy, 2)[0], policy_tables(model.policy, 2)[0], atol=1e-7)
    actions, _ = loaded.predict(obs)
    if algo == "dqn":  # it acts on the flattened action k = a L + l
        actions = unflatten_action(actions, (2, 2))
    assert actions.shape == (2, 2) and set(actions[:, 0]) <= {0, 1} and set(actions[:, 1]) <= {0, 1}
    if algo == "ppo-lagrangian":
        # one full 160-step episode per env finished (1024 / 4 = 256 steps): Jc >= 0 = limit, lambda never fell
        assert model.lagrange.value >= 0.001 - 1e-9
        assert np.isfinite(model.last_episode_cost)
    if algo == "ppo-certificate":
        pi, u = policy_tables(model.policy, 2)
        assert model.last_kappa == pytest.approx(inst.kappa(pi, u), abs=0.05)  # last rollout's value vs now
        with torch.no_grad():
            assert float(model.certificate_value()) == pytest.approx(inst.kappa(pi, u), abs=1e-6)
        # the constraint is the instance's: its norm and threshold (not xi)
        assert model.norm == inst.norm == "lifted"
        # the lifted threshold is the proof's kappa* at b = 0.125 (no separate xi): 0.184 at T = 0.015
        assert model.constraint_threshold == pytest.approx(inst.threshold) and inst.threshold <= inst.xi
        assert loaded.constraint_threshold == pytest.approx(inst.threshold) and loaded.norm == "lifted"


def _certificate_term_only(timesteps: int) -> tuple[float, float, bool, float]:
    """Train ``ppo-certificate`` from a violating policy with the PPO learning signal off (zero advantages, no value
    or entropy terms), so the certificate term alone moves the policy.

    :param timesteps: training steps (4 envs x 128 steps per rollout).
    :return: ``(kappa before, kappa after, certified after, threshold)``.
    """
    inst = make_instance()
    cfg = load_config("ppo-certificate").with_hyperparams(**TINY, learning_rate=3e-3).with_learner(cert_lambda_init=5.0)
    env = make_train_env(inst, 4, "forklift", seed=0)
    model = build_learner("ppo-certificate", env, cfg, inst, "forklift", seed=0)
    # start from a violating policy: low power everywhere (bias of the power head)
    with torch.no_grad():
        model.policy.action_net.bias[2:] = torch.tensor([4.0, -4.0])
    with torch.no_grad():
        k0 = float(model.certificate_value())
    model.ent_coef = 0.0
    model.vf_coef = 0.0
    model.normalize_advantage = False
    orig = model.collect_rollouts

    def zero_adv(*a, **k):
        ok = orig(*a, **k)
        model.rollout_buffer.advantages[:] = 0.0
        return ok

    model.collect_rollouts = zero_adv  # type: ignore[method-assign]
    model.learn(total_timesteps=timesteps)
    with torch.no_grad():
        k1 = float(model.certificate_value())
    return k0, k1, inst.is_certified(*policy_tables(model.policy, 2)), float(inst.threshold)


@pytest.mark.slow  # 16 rollouts (26 s under load); the fast variant below checks the direction on 2
def test_certificate_term_pushes_kappa_down() -> None:
    """With the PPO learning signal off (zero advantages) the certificate term alone must lower kappa below the threshold."""
    k0, k1, certified, threshold = _certificate_term_only(8192)
    assert k1 < threshold < k0
    assert certified


def test_certificate_term_lowers_kappa_within_two_rollouts() -> None:
    """The same, on 2 rollouts: from a violating policy the certificate term alone moves kappa down."""
    k0, k1, _, threshold = _certificate_term_only(1024)
    assert k0 > threshold and k1 < k0


def test_full_mode_certificate_is_the_larger_of_discounted_and_uniform_buffer_kappas() -> None:
    inst = make_instance(0.05, profile="paper")  # 160-step episodes: the buffer holds episode starts
    cfg = load_config("ppo-certificate").with_hyperparams(**TINY)
    env = make_train_env(inst, 4, "full", seed=0)
    model = build_learner("ppo-certificate", env, cfg, inst, "full", seed=0)
    model.learn(total_timesteps=512)  # two rollouts: the buffer cache holds the last one
    obs, w = model._cert_data
    # weights are alpha^k with k the step inside the episode: 1 at every episode start
    assert float(w.max()) <= 1.0 and float(w.min()) > 0.0
    k = np.log(w.numpy().astype(float)) / np.log(inst.alpha)
    assert np.all(np.abs(k - np.round(k)) < 1e-3) and k.min() == pytest.approx(0.0, abs=1e-6) and k.max() < 160.5
    pi_d, u_d = policy_tables(model.policy, 2, obs.numpy(), w.numpy())
    pi_u, u_u = policy_tables(model.policy, 2, obs.numpy())
    expect = max(inst.kappa(pi_d, u_d), inst.kappa(pi_u, u_u))
    with torch.no_grad():
        assert float(model.certificate_value(obs, w)) == pytest.approx(expect, abs=1e-6)
