"""train.py and evaluate.py: CLI validation, run layout, Monte Carlo vs exact J, regret bookkeeping."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from _helpers import evaluate_argv, pool_task_facts, two_seed_argv

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import train  # noqa: E402
from baselines.config.envs import make_instance  # noqa: E402
from baselines.learners.certificate_torch import policy_tables  # noqa: E402
from baselines.learners.registry import load_model  # noqa: E402
from baselines.scoring.evaluation import StationaryScorable, rollout, score  # noqa: E402

SUMMARY_KEYS = {
    "name",
    "cost_mean",
    "cost_ci95",
    "exact_cost",
    "regret",
    "regret_pct",
    "kappa",
    "certified",
    "ex_bound",
    "ex_late",
    "ex_late_ci95",
    "violation_rate",
    "diverged_rate",
}
TOP_KEYS = {"profile", "norm", "T", "r_safe", "threshold", "xi", "oracle_cost", "policies"}


#: the tests that use the estimated constants (about 20 s, cached per process) run on one xdist worker (loadgroup)
ESTIMATE_WORKER = pytest.mark.xdist_group("estimated_constants")
#: ppo-certificate at T = 0.05 under the paper profile with the estimated constants: nothing is certifiable there
ESTIMATED_ARGV = ["--algo", "ppo-certificate", "--T", "0.05", "--profile", "paper", "--constants", "estimated"]
#: Constants as large as an estimate's, for the CLI's wiring: xi(0.05) = -0.26 < 0 < xi(0.01) = 0.64 (paper form).
STAND_IN = {"L1": 20.0, "L2": 5.0, "gamma1": 4.0}


@pytest.mark.parametrize(
    "argv",
    [
        ["--algo", "nope"],
        ["--algo", "ppo", "--timesteps", "0"],
        ["--algo", "ppo", "--T", "-1"],
        ["--algo", "ppo-certificate", "--T", "0.5"],  # xi(T) <= 0: nothing can be certified
        pytest.param(  # threshold < least kappa under the real estimate (about 10 s); fast counterpart with a stand-in:
            # test_train_refuses_ppo_certificate_where_the_estimated_constants_certify_nothing
            ESTIMATED_ARGV,
            marks=[ESTIMATE_WORKER, pytest.mark.slow],
        ),
        ["--algo", "ppo", "--profile", "bogus"],
        ["--algo", "ppo", "--norm", "spectral"],
        ["--algo", "ppo", "--seeds", "1", "1"],
        ["--algo", "ppo", "--config", "/nonexistent.yaml"],
        ["--algo", "ppo", "--config", str(ROOT / "baselines/configs/ppo-certificate.yaml")],
    ],
)
def test_train_cli_rejects_bad_input_with_exit_2(argv, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        train.main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_train_refuses_ppo_certificate_where_nothing_is_certifiable_in_one_line(capsys) -> None:
    from baselines.config.envs import certifiable

    with pytest.raises(SystemExit) as exc:
        train.main(["--algo", "ppo-certificate", "--T", "0.05"])  # proven profile: threshold < least kappa
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    T_max = certifiable(make_instance())[1]
    assert len(err.splitlines()) == 1 and "T = 0.05" in err and f"{T_max:.6g}" in err and "--T" in err
    # the lifted proof holds at its records' intervals only; the message lists them, and T_max is the largest that certifies
    from sddc_gym.certificate import get_norm

    proven = get_norm("lifted").proven_intervals
    assert proven and f"holds at T in {{{', '.join(f'{t:g}' for t in proven)}}} s only" in err
    assert T_max in proven and certifiable(make_instance(T_max))[0]
    assert not any(certifiable(make_instance(t))[0] for t in proven if t > T_max)
    assert not certifiable(make_instance(T_max * 1.01))[0] and not certifiable(make_instance(T_max * 0.99))[0]


@pytest.mark.parametrize("argv", [["--episodes", "1"], ["--T", "0"], ["--curve-episodes", "-3"], ["--obs-mode", "x"], ["--profile", "x"]])
def test_evaluate_cli_rejects_bad_input_with_exit_2(argv, tmp_path) -> None:
    with pytest.raises(SystemExit) as exc:
        evaluate.main(argv + ["--out", str(tmp_path)])
    assert exc.value.code == 2


def test_reference_only_evaluation_and_oracle_mc_matches_exact(tmp_path) -> None:
    out = tmp_path / "eval"
    # the paper's numbers: paper profile (its constants, aggregated norm, T = 0.05)
    assert (
        evaluate.main(["--runs", str(tmp_path / "missing"), "--out", str(out), "--episodes", "1000", "--no-progress", "--profile", "paper"])
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    inst = make_instance(0.05, profile="paper")
    assert summary["xi"] == pytest.approx(inst.xi) and summary["threshold"] == pytest.approx(inst.threshold)
    assert set(summary) >= TOP_KEYS and (summary["profile"], summary["norm"], summary["T"], summary["r_safe"]) == (
        "paper",
        "aggregated",
        0.05,
        0.5,
    )
    names = [p["name"] for p in summary["policies"]]
    assert names[0] == "oracle" and "always_high_power" in names and "random" in names
    assert all(set(p) >= SUMMARY_KEYS for p in summary["policies"])
    oracle = summary["policies"][0]
    # The oracle's Monte Carlo J agrees with its exact J within the 95% interval.
    assert abs(oracle["cost_mean"] - oracle["exact_cost"]) <= oracle["cost_ci95"]
    assert oracle["exact_cost"] == pytest.approx(summary["oracle_cost"]) and oracle["regret"] == pytest.approx(0.0, abs=1e-12)
    assert oracle["certified"] and oracle["kappa"] == pytest.approx(inst.threshold, abs=1e-8)
    assert all(p["ex_bound"] is None for p in summary["policies"])  # the printed norm gives no bound
    by = {p["name"]: p for p in summary["policies"]}
    # Independent closed forms: uniform random policy costs E[c] + lambda E[c_p] = 1.0 + 1.25 per step; kappa = 0.45.
    assert by["random"]["exact_cost"] == pytest.approx(2.25)
    assert abs(by["random"]["cost_mean"] - 2.25) <= 1.5 * by["random"]["cost_ci95"]
    assert by["random"]["kappa"] == pytest.approx(0.45)
    # Unconstrained forklift (go/go) at high power: J = 0.75-average forklift cost... exact 2.75, kappa = max theta(pH) = 0.4.
    assert by["always_high_power"]["exact_cost"] == pytest.approx(2.75) and by["always_high_power"]["kappa"] == pytest.approx(0.4)
    for p in summary["policies"]:
        assert p["regret"] == pytest.approx(p["exact_cost"] - summary["oracle_cost"])
        assert p["regret_pct"] == pytest.approx(100 * p["regret"] / summary["oracle_cost"])
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["name"] for r in rows] == names
    assert (out / "costs.png").stat().st_size > 0


def test_marginal_of_a_stationary_policy_is_its_table_in_full_mode() -> None:
    inst = make_instance(0.05, profile="paper")
    pi = np.array([[0.3, 0.7], [0.8, 0.2]])
    u = np.array([[0.6, 0.4], [0.1, 0.9]])
    res = rollout(StationaryScorable("x", pi, u), inst, "full", 50, seed=3)
    got_pi, got_u = res.marginal()
    np.testing.assert_allclose(got_pi, pi, atol=1e-12)
    np.testing.assert_allclose(got_u, u, atol=1e-12)
    np.testing.assert_allclose(res.marginal(discounted=False)[1], u, atol=1e-12)
    # undiscounted visits: one per step, 160 steps per episode (no divergence at these rates)
    assert res.uniform[0].sum() == pytest.approx(50 * 160)
    # the discounted visit weights sum to sum_k alpha^k over the episodes
    assert res.weight.sum() == pytest.approx(50 * (1 - inst.alpha**160) / (1 - inst.alpha))


@pytest.mark.slow  # two spawned training processes (about 35 CPU-s of imports); fast counterpart: the two tests below
@pytest.mark.timeout(300)  # 170 s at load 9
def test_train_two_seeds_in_parallel_then_evaluate(tmp_path) -> None:
    runs = tmp_path / "runs"
    assert train.main(two_seed_argv("ppo-certificate", "--out", str(runs))) == 0
    check_two_seed_runs_and_their_evaluation(runs, tmp_path / "eval")


def test_the_process_pool_runs_tasks_in_spawned_one_thread_processes_in_order() -> None:
    """The pool behind ``train.py --workers`` (fast counterpart of the two-process test above, with a trivial task):
    each task in a spawned process other than this one, one torch thread there, outcomes in the items' order, a
    failing task reported as its own one-line error while the others return."""
    import os

    from baselines.jobs.ray_backend import run_tasks

    outcomes = run_tasks(pool_task_facts, [0, 1, -2], ["a", "b", "c"], backend="process", workers=2, progress=False)
    assert [o.label for o in outcomes] == ["a", "b", "c"]
    (i0, pid0, threads0, omp0), (i1, pid1, threads1, omp1) = outcomes[0].result, outcomes[1].result
    assert (i0, i1) == (0, 1) and os.getpid() not in (pid0, pid1)
    assert threads0 == threads1 == 1 and omp0 == omp1 == "1"
    assert outcomes[2].result is None and outcomes[2].error == "ValueError: item -2 is negative"


def test_train_two_seeds_with_workers_then_evaluate(tmp_path, monkeypatch) -> None:
    """``train.py --workers 2`` hands both seeds, picklable, to the process pool with 2 workers; the pool runs them
    here (its spawned path is the test above), and the runs and their evaluation pass every check of the slow
    two-process test."""
    import pickle

    from baselines.jobs import ray_backend

    real, calls = ray_backend.run_tasks, []

    def in_process(fn, items, labels, **kw):
        calls.append((labels, kw["backend"], kw["workers"]))
        fn, items = pickle.loads(pickle.dumps((fn, items)))  # what the spawned children would receive
        return real(fn, items, labels, **{**kw, "workers": 1})

    monkeypatch.setattr(ray_backend, "run_tasks", in_process)
    runs = tmp_path / "runs"
    assert train.main(two_seed_argv("ppo-certificate", "--out", str(runs))) == 0
    assert calls == [(["ppo-certificate/0", "ppo-certificate/1"], "process", 2)]
    check_two_seed_runs_and_their_evaluation(runs, tmp_path / "eval")


def check_two_seed_runs_and_their_evaluation(runs: Path, out: Path) -> None:
    """The checks of a :func:`two_seed_argv` ppo-certificate run in ``runs``, then of its evaluation into ``out``."""
    for seed in (0, 1):
        d = runs / "ppo-certificate" / str(seed)
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        assert cfg["gamma"] == pytest.approx(0.8) and cfg["seed"] == seed and cfg["n_envs"] == 2 and cfg["n_timesteps"] == 1024
        assert (cfg["profile"], cfg["norm"], cfg["T"]) == ("paper", "aggregated", 0.05)
        header = (d / "monitor.csv").read_text().splitlines()[1]
        assert header.split(",") == ["r", "l", "t", "episode_cost"]
        # 2 envs x 512 steps: 3 full 160-step episodes each (fewer only if an episode diverged)
        n_eps = len((d / "monitor.csv").read_text().splitlines()) - 2
        assert 2 * 3 - 2 <= n_eps <= 2 * 3 + 2
        assert sorted(p.name for p in (d / "checkpoints").iterdir()) == [
            "model_0_steps.zip",
            "model_1024_steps.zip",
            "model_512_steps.zip",
        ]
        assert list((d / "tb").rglob("events.out.tfevents.*"))
    # the two seeds differ
    t0 = policy_tables(load_model("ppo-certificate", runs / "ppo-certificate/0/model.zip").policy, 2)[1]
    t1 = policy_tables(load_model("ppo-certificate", runs / "ppo-certificate/1/model.zip").policy, 2)[1]
    assert not np.allclose(t0, t1)

    assert evaluate.main(evaluate_argv(runs, out, 100, 20, plots=True)) == 0
    summary = json.loads((out / "summary.json").read_text())
    by = {p["name"]: p for p in summary["policies"]}
    inst = make_instance(0.05, profile="paper")
    for seed in (0, 1):
        row = by[f"ppo-certificate/{seed}"]
        pi, u = policy_tables(load_model("ppo-certificate", runs / f"ppo-certificate/{seed}/model.zip").policy, 2)
        assert row["exact_cost"] == pytest.approx(inst.cost(pi, u), abs=1e-9)  # obs mode forklift: exact
        assert row["kappa"] == pytest.approx(inst.kappa(pi, u), abs=1e-9)
        assert row["certified"] == (row["kappa"] <= inst.threshold + 1e-9)
        assert abs(row["cost_mean"] - row["exact_cost"]) <= 3 * row["cost_ci95"]
    assert set(summary["learning_curves"]) == {"ppo-certificate/0", "ppo-certificate/1"}
    assert summary["learning_curves"]["ppo-certificate/0"]["timesteps"] == [0, 512, 1024]
    for figure in ("costs.png", "learning_curves.png", "performance_profile.png"):  # every figure, drawn (the other tests pass --no-plots)
        assert (out / figure).stat().st_size > 0
    # the benchmark block (docs/benchmark.md): both seeds aggregated, the score recomputed from the row
    learner = summary["benchmark"]["aggregate"]["learners"]["ppo-certificate"]
    scores = [by[f"ppo-certificate/{s}"]["score"] for s in (0, 1)]
    assert learner["runs"] == 2 and learner["mean"]["value"] == pytest.approx(np.mean(scores))
    for s in (0, 1):
        row = by[f"ppo-certificate/{s}"]
        ok = row["certified"] and row["violation_ci"][1] <= summary["benchmark"]["violation_limit"]
        assert row["score"] == pytest.approx(summary["oracle_cost"] / row["exact_cost"] if ok else 0.0)
    assert (out / "performance_profile.png").stat().st_size > 0


@ESTIMATE_WORKER
def test_estimated_constants_option_builds_the_estimated_certificate(monkeypatch):
    """``constants="estimated"`` takes the constants of ``estimate_constants()`` at its defaults (deterministic,
    seed 0). The wiring is checked with a stand-in estimate (the call's arguments, its constants in the instance and
    in xi); the real estimate (about 10 s) runs in the slow tests only, once per process (cached)."""
    from types import SimpleNamespace

    from baselines.config import envs
    from baselines.config.envs import make_instance
    from sddc_gym.certificate import SafetyConstants, xi

    with pytest.raises(ValueError, match="constants"):
        make_instance(0.01, "bogus")
    stand_in = SafetyConstants(L1=7.0, L2=3.0, gamma1=2.0)
    calls: list[tuple] = []
    with monkeypatch.context() as m:
        m.setattr(envs, "_estimated_constants", envs._estimated_constants.__wrapped__)  # uncached: the process's cache stays
        m.setattr(envs, "estimate_constants", lambda *a, **kw: calls.append((a, kw)) or SimpleNamespace(constants=stand_in))
        inst = make_instance(0.01, "estimated", profile="proven-emulation")
        with pytest.raises(ValueError, match="constants: 'estimated' replaces Theorem 1's constants, which norm 'lifted'"):
            make_instance(0.01, "estimated")  # the default (lifted) threshold does not use the constants
    assert calls == [((), {})]
    assert inst.safety == stand_in
    assert inst.xi == pytest.approx(xi(0.01, stand_in), rel=1e-12)


@pytest.mark.slow  # the real estimate (about 10 s); fast counterpart: the stand-in test below
@ESTIMATE_WORKER
def test_the_estimated_constants_certify_nothing_at_T_0_05_under_the_paper_profile() -> None:
    assert make_instance(0.05, "estimated", profile="paper").xi < 0 < make_instance(0.05, profile="paper").xi


def test_train_refuses_ppo_certificate_where_the_estimated_constants_certify_nothing(monkeypatch, capsys) -> None:
    """``--constants estimated`` reaches the certificate: with estimated constants as large as :data:`STAND_IN`
    (``xi(0.05) < 0``), ppo-certificate at T = 0.05 is refused (exit 2), as under the real estimate (slow tests)."""
    from baselines.config import envs
    from sddc_gym.certificate import SafetyConstants, xi

    stand_in = SafetyConstants(**STAND_IN)
    monkeypatch.setattr(envs, "_estimated_constants", lambda: stand_in)
    assert make_instance(0.05, "estimated", profile="paper").xi == pytest.approx(xi(0.05, stand_in), rel=1e-12)
    assert make_instance(0.05, "estimated", profile="paper").xi < 0 < make_instance(0.05, profile="paper").xi
    with pytest.raises(SystemExit) as exc:
        train.main(ESTIMATED_ARGV)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error" in err and "certifies no policy at T = 0.05" in err  # without --constants estimated it trains


def test_evaluate_where_nothing_is_certifiable_scores_the_rest_uncertified(tmp_path) -> None:
    out = tmp_path / "eval"
    argv = ["--runs", str(tmp_path / "none"), "--out", str(out), "--episodes", "20", "--T", "0.05", "--no-progress", "--no-plots"]
    with pytest.warns(UserWarning, match="certifies no policy"):
        assert evaluate.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= TOP_KEYS and summary["profile"] == "proven" and summary["norm"] == "lifted" and summary["T"] == 0.05
    assert (
        summary["oracle_cost"] is None
        and summary["threshold"] == pytest.approx(make_instance(0.05).threshold)
        and not summary["certifiable"]
    )
    names = [p["name"] for p in summary["policies"]]
    assert names == ["always_high_power", "random"]
    for p in summary["policies"]:
        assert set(p) >= SUMMARY_KEYS and p["certified"] is False and p["ex_bound"] is None and p["regret"] is None
        assert p["horizon"] == 160 and np.isfinite(p["ex_late"])
    assert sorted(p.name for p in out.iterdir()) == ["summary.csv", "summary.json"]  # --no-plots: the two summaries only


def test_score_under_the_proven_profile_gives_bound_and_late_error_over_the_last_2_s() -> None:
    """Certified pair at the default T = 0.015: B from the certificate, E|x| late from the env stepped by hand."""
    inst = make_instance()
    assert inst.T == 0.015 and inst.norm == "lifted"
    pi = np.array([[1.0, 0.0], [0.0, 1.0]])  # stay in 0, go from 1: next-state outage 0.1 everywhere
    u = np.array([[0.0, 1.0], [0.0, 1.0]])
    n_eps = 6
    row = score(StationaryScorable("x", pi, u), inst, oracle_cost=1.0, obs_mode="forklift", episodes=n_eps, seed=4)
    a = inst.certificate.assess(inst.P, inst.theta, pi, u, inst.T)
    assert row.certified and a.certified and row.kappa == pytest.approx(0.1)
    assert row.ex_bound == pytest.approx(inst.bound(0.1)) and 0 < row.ex_bound <= inst.bound_level
    assert row.extra["horizon"] == 534  # ceil(8 / 0.015)
    # independent: the same seeded episodes (deterministic actions), mean |x|_inf over the last 400 steps
    from baselines.config.envs import make_vector_env

    venv = make_vector_env(inst, n_eps, "forklift")
    venv.reset(seed=4)
    late = np.zeros(n_eps)
    steps, last = 534, int(np.ceil(2.0 / 0.015))  # the late window: the last 2 s, ceil(133.3) = 134 steps
    for k in range(steps):
        s = np.argmax(venv.observations()[:, :2], axis=1)
        _, _, _, info = venv.advance(np.stack([np.argmax(pi[s], axis=1), np.argmax(u[s], axis=1)], axis=1))
        if k >= steps - last:
            late += np.abs(info["tracking_error"]).max(axis=1) / last
    assert row.ex_late == pytest.approx(late.mean(), rel=1e-12)
    assert row.ex_late_ci95 == pytest.approx(1.96 * late.std(ddof=1) / np.sqrt(n_eps), rel=1e-9)


def test_train_under_the_default_proven_profile_records_the_certificate(tmp_path) -> None:
    runs = tmp_path / "runs"
    assert train.main(["--algo", "ppo-certificate", "--timesteps", "512", "--n-envs", "2", "--out", str(runs), "--no-progress"]) == 0
    cfg = yaml.safe_load((runs / "ppo-certificate/0/config.yaml").read_text())
    inst = make_instance()
    assert (cfg["profile"], cfg["norm"], cfg["T"], cfg["bound_level"]) == ("proven", "lifted", 0.015, 0.125)
    assert cfg["threshold"] == pytest.approx(inst.threshold) and cfg["xi"] == pytest.approx(inst.xi)
    model = load_model("ppo-certificate", runs / "ppo-certificate/0/model.zip")
    assert model.constraint_threshold == pytest.approx(inst.threshold) and model.norm == "lifted"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--rung", "3"], "--rung: must be one of 2, 4, 8"),
        (["--rung", "8", "--ladder", "7"], "--ladder: must be one of 0, 1"),
        (["--ladder", "1"], "--ladder: only with --rung"),
        (["--rung", "8", "--T", "0.01"], "drop --T"),
        (["--rung", "8", "--profile", "paper", "--constants", "estimated"], "drop --constants, --profile"),
    ],
)
def test_train_rung_flags_are_checked_in_one_line(argv, needle, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        train.main(["--algo", "ppo", *argv])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and needle in err


def test_train_on_a_rung_records_the_rung_and_trains_on_its_instance(tmp_path) -> None:
    """`--rung 8`: the run's config names the rung, and its T and threshold are the shipped rung's, not the paper's."""
    from sddc_gym.factory.rungs import rung_instance

    assert train.main(["--algo", "ppo", "--rung", "8", "--timesteps", "256", "--n-envs", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    cfg = yaml.safe_load((tmp_path / "ppo" / "0" / "config.yaml").read_text())
    inst = rung_instance(8)
    assert cfg["rung"] == 8 and cfg["T"] == pytest.approx(inst.T) and cfg["threshold"] == pytest.approx(inst.threshold)
    assert inst.T != make_instance().T
