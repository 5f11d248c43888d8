"""The model-free certified learner: estimator, confidence bounds, pessimistic certificate, projection, training."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from baselines.config.envs import make_instance, make_train_env
from baselines.config.schema import load_config
from baselines.learners.certificate_torch import policy_tables
from baselines.learners.certified_projection import cheapest_power, estimated_cost, least_kappa_pair, project_policy
from baselines.learners.model_estimate import (
    ConfidenceModel,
    ModelCounts,
    box_worst_case,
    box_worst_case_torch,
    clopper_pearson_upper,
    confidence_model,
    mixture_bounds,
    pessimistic_kappa,
    pessimistic_kappa_torch,
)
from baselines.learners.registry import build_learner, load_model
from sddc_gym.certificate.core import kappa as true_kappa
from sddc_gym.codesign import random_instance


def simulate(P: np.ndarray, theta: np.ndarray, steps: int, rng: np.random.Generator) -> ModelCounts:
    """A stream of uniformly random actions on the model, counted (independent of any learner)."""
    m, n, _ = P.shape
    lv = theta.shape[1]
    counts = ModelCounts(n, m, lv)
    s = rng.integers(n, size=64)
    for _ in range(steps // 64):
        a, lvl = rng.integers(m, size=64), rng.integers(lv, size=64)
        cum = P[a, s].cumsum(axis=1)
        s_next = np.minimum((rng.random(64)[:, None] > cum).sum(axis=1), n - 1)
        out = rng.random(64) < theta[s, lvl]
        counts.update(s, a, lvl, s_next, out)
        s = s_next
    return counts


def test_estimator_converges_to_the_true_model() -> None:
    inst = random_instance(3, 2, 2, seed=1, norm="next_state")
    counts = simulate(inst.P, inst.theta, 200_000, np.random.default_rng(0))
    conf = confidence_model(counts)
    np.testing.assert_allclose(conf.P_hat, inst.P, atol=0.01)
    np.testing.assert_allclose(conf.theta_hat, inst.theta, atol=0.01)
    assert np.all(conf.P_lo <= inst.P) and np.all(conf.P_hi >= inst.P) and np.all(inst.theta <= conf.theta_hi)
    assert np.all(conf.P_hi - conf.P_lo < 0.05)


def test_bounds_against_closed_forms() -> None:
    # k = 0: Clopper-Pearson upper is 1 - delta^(1/n); the mixture martingale is 1 / ((n + 1) (1 - p)^n), so its end solves (n + 1) (1 - p)^n = delta
    n, d = np.array([50.0]), 0.01
    assert clopper_pearson_upper(np.array([0.0]), n, d)[0] == pytest.approx(1.0 - d ** (1 / 50), rel=1e-9)
    p = mixture_bounds(np.array([0.0]), n, d)[0]
    assert 51.0 * (1.0 - p) ** 50 == pytest.approx(d, rel=1e-6)
    assert mixture_bounds(np.array([3.0]), np.array([0.0]), d)[0] == 1.0  # no sample: no information


def test_mixture_bound_covers_at_every_count() -> None:
    """Anytime coverage: over 400 streams of 2000 Bernoulli(0.3) draws, the bound fails at some count in <= delta of them."""
    rng = np.random.default_rng(5)
    p, delta, streams, length = 0.3, 0.1, 400, 2000
    k = np.cumsum(rng.random((streams, length)) < p, axis=1).astype(float)
    n = np.broadcast_to(np.arange(1, length + 1, dtype=float), k.shape)
    ever_below = (mixture_bounds(k[:, ::7], n[:, ::7], delta) < p).any(axis=1)
    assert ever_below.mean() <= delta


def test_box_worst_case_matches_brute_force() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        n = 4
        p = rng.dirichlet(np.ones(n))
        lo, hi = np.clip(p - rng.uniform(0, 0.2, n), 0, 1), np.clip(p + rng.uniform(0, 0.2, n), 0, 1)
        v = rng.uniform(0, 1, n)
        # brute force: the optimum is a vertex; vertices of the box slice have all but one coordinate at a bound
        best = -np.inf
        for free in range(n):
            for bits in itertools.product((0, 1), repeat=n - 1):
                q = np.empty(n)
                others = [i for i in range(n) if i != free]
                for i, b in zip(others, bits):
                    q[i] = hi[i] if b else lo[i]
                q[free] = 1.0 - q[others].sum()
                if lo[free] - 1e-12 <= q[free] <= hi[free] + 1e-12:
                    best = max(best, float(q @ v))
        got = box_worst_case(lo[None], hi[None], v)[0]
        assert got == pytest.approx(best, abs=1e-12)
        t = box_worst_case_torch(torch.tensor(lo[None]), torch.tensor(hi[None]), torch.tensor(v))
        assert float(t[0]) == pytest.approx(best, abs=1e-12)


def test_pessimistic_kappa_bounds_the_true_kappa_with_the_stated_frequency() -> None:
    """Repeated simulated samples: the pessimistic kappa of random policies is >= the true one in >= 1 - delta of them."""
    inst = random_instance(3, 2, 2, seed=4, norm="next_state")
    rng = np.random.default_rng(11)
    delta, trials, fails, gaps = 0.2, 60, 0, []
    for _ in range(trials):
        counts = simulate(inst.P, inst.theta, 3_000, rng)
        conf = confidence_model(counts, delta=delta)
        bad = False
        for _ in range(5):
            pi, u = rng.dirichlet(np.ones(2), size=3), rng.dirichlet(np.ones(2), size=3)
            k_true = true_kappa(inst.P, inst.theta, pi, u, "next_state")
            k_pess = pessimistic_kappa(conf, pi, u)
            bad |= k_pess < k_true
            gaps.append(k_pess - k_true)
        fails += bad
    assert fails / trials <= delta
    assert np.median(gaps) < 0.5  # informative, not the trivial bound 1


def test_pessimistic_torch_equals_numpy_and_has_gradients() -> None:
    inst = random_instance(3, 2, 2, seed=4, norm="next_state")
    conf = confidence_model(simulate(inst.P, inst.theta, 2_000, np.random.default_rng(0)))
    pi = torch.tensor(np.full((3, 2), 0.5), requires_grad=True)
    u = torch.tensor(np.full((3, 2), 0.5), requires_grad=True)
    k = pessimistic_kappa_torch(*(torch.as_tensor(x) for x in (conf.P_lo, conf.P_hi, conf.theta_hi)), pi, u)
    assert float(k.detach()) == pytest.approx(pessimistic_kappa(conf, pi.detach().numpy(), u.detach().numpy()), abs=1e-12)
    k.backward()
    assert u.grad is not None and float(u.grad.abs().sum()) > 0


def test_projection_lp_recovers_the_oracle_power_policy() -> None:
    """With the true model as a point, the LP for the oracle's forklift policy gives the oracle's power policy and J."""
    from baselines.scoring.references import solve_oracle

    inst = make_instance()
    res = solve_oracle(inst)
    cost = inst.mdp.cost[:, :, None] + inst.weight * inst.channel.power_cost[None, None, :]
    conf = ConfidenceModel(inst.P, inst.theta, inst.P, inst.P, inst.theta, inst.mdp.initial, cost, 0.0)
    pi = np.round(res.forklift_policy)
    u = cheapest_power(conf, pi, inst.threshold, inst.alpha, margin=1e-9)
    assert u is not None
    np.testing.assert_allclose(u, res.power_policy, atol=1e-5)
    assert estimated_cost(conf, pi, u, inst.alpha) == pytest.approx(inst.cost(pi, u), abs=1e-12)
    assert inst.cost(pi, u) == pytest.approx(res.cost, abs=1e-5)
    # the same LP with no time to solve it: no policy (the caller falls back), not an exception
    assert cheapest_power(conf, pi, inst.threshold, inst.alpha, margin=1e-9, time_limit=0.0) is None
    assert cheapest_power(conf, pi, inst.threshold, inst.alpha, margin=1e-9, time_limit=60.0) is not None


def test_mf_trains_never_reads_the_model_and_resumes(tmp_path) -> None:
    inst = make_instance()
    cfg = load_config("ppo-certificate-mf").with_hyperparams(n_steps=64, batch_size=128, n_epochs=2)
    env = make_train_env(inst, 4, "forklift", seed=0)
    model = build_learner("ppo-certificate-mf", env, cfg, inst, "forklift", seed=0)
    assert not np.any(model.transitions) and not np.any(model.outage) and model.step_cost is None
    model.learn(total_timesteps=512)
    counts = model.model_counts
    assert counts.trans.sum() == 512 and counts.tries.sum() == 512 and counts.initial.sum() >= 4
    assert np.isfinite(model.last_kappa) and model.projection is not None
    conf = model.confidence()
    assert np.all(conf.P_lo <= inst.P + 1e-12) and np.all(conf.P_hi + 1e-12 >= inst.P)
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = load_model("ppo-certificate-mf", path)
    np.testing.assert_array_equal(loaded.model_counts.trans, counts.trans)
    fresh = build_learner("ppo-certificate-mf", env, cfg, inst, "forklift", seed=0)
    fresh.set_extra_state(model.extra_state())
    np.testing.assert_array_equal(fresh.model_counts.outage, counts.outage)
    env.close()


def test_mf_training_is_deterministic() -> None:
    inst = make_instance()
    cfg = load_config("ppo-certificate-mf").with_hyperparams(n_steps=64, batch_size=128, n_epochs=1).with_learner(final_projection=False)
    outs = []
    for _ in range(2):
        env = make_train_env(inst, 2, "forklift", seed=3)
        model = build_learner("ppo-certificate-mf", env, cfg, inst, "forklift", seed=3)
        model.learn(total_timesteps=256)
        outs.append((model.model_counts.trans.copy(), [p.detach().clone() for p in model.policy.parameters()]))
        env.close()
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    for a, b in zip(outs[0][1], outs[1][1]):
        assert torch.equal(a, b)


def test_mf_rejects_bad_settings() -> None:
    inst = make_instance()
    env = make_train_env(inst, 1, "forklift", seed=0)
    cfg = load_config("ppo-certificate-mf")
    for key, bad in (("cert_delta", 1.5), ("cert_prior", 0.0), ("cert_training", "optimistic")):
        c = cfg.with_learner(**{key: bad})
        with pytest.raises(ValueError, match=key):
            build_learner("ppo-certificate-mf", env, c, inst, "forklift", seed=0)
    with pytest.raises(ValueError, match="norm"):
        build_learner("ppo-certificate-mf", env, cfg, inst.with_norm("aggregated"), "forklift", seed=0)
    env.close()


def test_estimate_mode_trains_on_the_plug_in_kappa_and_projects_on_the_sets() -> None:
    """``cert_training: estimate``: the training term is kappa of the point estimates; the confidence model is unchanged."""
    inst = make_instance()
    cfg = load_config("ppo-certificate-mf").with_hyperparams(n_steps=64, batch_size=128, n_epochs=1)
    env = make_train_env(inst, 2, "forklift", seed=1)
    model = build_learner("ppo-certificate-mf", env, cfg.with_learner(cert_training="estimate"), inst, "forklift", seed=1)
    model.learn(total_timesteps=256)
    env.close()
    conf = model.confidence()
    assert np.all(conf.P_lo <= conf.P_hat) and np.any(conf.P_lo < conf.P_hi)  # the sets are still sets
    rng = np.random.default_rng(0)
    for _ in range(5):
        pi, u = rng.dirichlet(np.ones(2), size=2), rng.dirichlet(np.ones(2), size=2)
        plug_in = true_kappa(conf.P_hat, conf.theta_hat, pi, u, "next_state")
        trained = float(model._kappa_of(torch.as_tensor(pi, dtype=torch.float32), torch.as_tensor(u, dtype=torch.float32)))
        assert trained == pytest.approx(plug_in, rel=1e-5)
        assert pessimistic_kappa(conf, pi, u) > plug_in  # what the projection and the bound use
    assert model.projection is not None and model.projection["kappa_bound"] == pytest.approx(
        pessimistic_kappa(conf, *policy_tables(model.policy, 2)), rel=1e-6
    )


def test_least_kappa_pair_is_the_least_over_deterministic_pairs() -> None:
    """Brute force over every deterministic (pi, u); a level with few tries (wide bound) is not picked for being high."""
    inst = random_instance(3, 2, 3, seed=2, norm="next_state")
    counts = simulate(inst.P, inst.theta, 3_000, np.random.default_rng(1))
    counts.tries[:, -1], counts.outage[:, -1] = 3, 0  # the top level barely tried: its upper bound is wide
    conf = confidence_model(counts)
    pi, u = least_kappa_pair(conf)
    assert not np.any(u[:, -1] == 1.0)
    eye_a, eye_l = np.eye(2), np.eye(3)
    brute = min(
        pessimistic_kappa(conf, eye_a[list(acts)], eye_l[list(levels)])
        for acts in itertools.product(range(2), repeat=3)
        for levels in itertools.product(range(3), repeat=3)
    )
    assert pessimistic_kappa(conf, pi, u) == pytest.approx(brute, abs=1e-15)
    # bounds non-increasing in the level (the model-based learner's tightened sets): maximum power, as before
    tight = ConfidenceModel(
        conf.P_hat,
        conf.theta_hat,
        conf.P_lo,
        conf.P_hi,
        np.minimum.accumulate(conf.theta_hi, axis=1),
        conf.initial_hat,
        conf.cost_hat,
        0.05,
    )
    assert np.all(least_kappa_pair(tight)[1][:, -1] == 1.0)


def untrained_with_known_model() -> tuple:
    """The paper instance, an untrained model-free learner on it (uniform policy) and the true model as a point."""
    inst = make_instance()
    env = make_train_env(inst, 1, "forklift", seed=0)
    model = build_learner("ppo-certificate-mf", env, load_config("ppo-certificate-mf"), inst, "forklift", seed=0)
    env.close()
    cost = inst.mdp.cost[:, :, None] + inst.weight * inst.channel.power_cost[None, None, :]
    return inst, model, ConfidenceModel(inst.P, inst.theta, inst.P, inst.P, inst.theta, inst.mdp.initial, cost, 0.0)


def test_projection_falls_back_to_the_least_kappa_pair_when_nothing_certifies() -> None:
    """A threshold below every candidate's kappa: the kept pair is the least-kappa pair, written into the network."""
    inst, model, conf = untrained_with_known_model()
    pi_s, u_s = least_kappa_pair(conf)
    k_least = pessimistic_kappa(conf, pi_s, u_s)
    learned = pessimistic_kappa(conf, *policy_tables(model.policy, 2))
    assert k_least < learned  # the untrained (uniform) policy is worse
    out = project_policy(model.policy, conf, threshold=0.5 * k_least, alpha=inst.alpha)
    assert out["chosen"] == "least-kappa"
    pi_w, u_w = policy_tables(model.policy, 2)
    np.testing.assert_allclose(pi_w, pi_s, atol=1e-6)
    np.testing.assert_allclose(u_w, u_s, atol=1e-6)
    assert out["kappa_bound"] == pytest.approx(k_least, abs=1e-6) and np.isfinite(out["J_est"])
    # with a threshold the least pair meets, the cheapest certified candidate is kept instead
    out = project_policy(model.policy, conf, threshold=inst.threshold, alpha=inst.alpha)
    assert out["chosen"] == "projected" and out["kappa_bound"] <= inst.threshold


def test_a_projection_lp_past_its_time_limit_is_skipped_with_a_warning(monkeypatch) -> None:
    """No LP finishes in its time: every candidate is skipped (one warning each), and the least-kappa pair is kept."""
    import baselines.learners.certified_projection as cp

    inst, model, conf = untrained_with_known_model()
    assert cp.project_policy(model.policy, conf, inst.threshold, inst.alpha)["chosen"] == "projected"  # with time: an LP pair
    _, model, _ = untrained_with_known_model()
    monkeypatch.setattr(cp, "PROJECTION_LP_SECONDS", 0.0)
    with pytest.warns(RuntimeWarning, match="HiGHS stopped at its limit"):
        out = cp.project_policy(model.policy, conf, inst.threshold, inst.alpha)
    pi_s, u_s = least_kappa_pair(conf)
    assert out["chosen"] == "least-kappa" and out["kappa_bound"] == pytest.approx(pessimistic_kappa(conf, pi_s, u_s), abs=1e-6)


def test_a_write_that_drifts_above_the_certificate_is_solved_again_lower(monkeypatch) -> None:
    """The first write lands above the rows (as a rank-deficient head does on big rungs); the retry holds the LP lower."""
    import baselines.learners.certified_projection as cp

    inst, model, conf = untrained_with_known_model()
    calls: list[np.ndarray] = []
    exact = cp.write_tables

    def drifting(policy, forklift_policy, power_policy, floor=1e-9):
        calls.append(power_policy.copy())
        u = power_policy.copy()
        if len(calls) == 1:  # less power than asked: kappa above the rows
            u[:, 0] += 0.01
            u[:, 1:] -= 0.01 / (u.shape[1] - 1)
        exact(policy, forklift_policy, np.clip(u, 0.0, 1.0), floor)

    monkeypatch.setattr(cp, "write_tables", drifting)
    assert pessimistic_kappa(conf, *policy_tables(model.policy, 2)) > inst.threshold  # the untrained pair is not certified
    out = cp.project_policy(model.policy, conf, inst.threshold, inst.alpha)
    assert out["chosen"] == "projected" and len(calls) == 2
    assert out["kappa_bound"] <= inst.threshold
    assert pessimistic_kappa(conf, *policy_tables(model.policy, 2)) <= inst.threshold  # the tables the network holds
    assert calls[1][:, -1].sum() > calls[0][:, -1].sum()  # the second LP was held lower: more power
    # a certified learned pair is kept after one drifting write (no retry: the fallback is already certified)
    calls.clear()
    before = policy_tables(model.policy, 2)
    out = cp.project_policy(model.policy, conf, inst.threshold, inst.alpha)
    assert len(calls) == 1 and out["chosen"] == "learned"
    np.testing.assert_allclose(policy_tables(model.policy, 2)[1], before[1], atol=1e-12)
