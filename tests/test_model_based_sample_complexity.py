"""Smoke tests of ``benchmarks/model_based_sample_complexity.py --synthetic-steps`` (the confidence sets' own limit)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _helpers import load_benchmark

from sddc_gym.codesign import paper_instance

bench = load_benchmark("model_based_sample_complexity")


def test_uniform_counts_follow_the_uniform_chain_and_add_up() -> None:
    inst = paper_instance()
    steps = 200_000
    c = bench.uniform_counts(inst, steps, np.random.default_rng(0))
    visits = c.trans.sum(axis=(0, 2))
    assert visits.sum() == steps and np.array_equal(visits, c.tries.sum(axis=1))  # one action and one level per step
    assert np.all(c.outage <= c.tries)
    # the uniform policy's stationary law, by power iteration (independent of the benchmark's eigenvector)
    chain = inst.mdp.transitions.mean(axis=0)
    d = np.full(inst.n_states, 1.0 / inst.n_states)
    for _ in range(10_000):
        d = d @ chain
    assert visits / steps == pytest.approx(d, abs=5e-3)
    # outage frequencies estimate theta
    assert c.outage / c.tries == pytest.approx(inst.theta, abs=0.02)


def test_a_certified_design_never_beats_the_oracle(tmp_path, capsys) -> None:
    """J* is the least cost of a certified pair, so a design certified on the true instance has regret >= 0."""
    out = tmp_path / "rows.json"
    assert bench.main(["--instances", "paper", "--seeds", "0", "--synthetic-steps", "2048", "20480", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["steps"] for r in rows] == [2048, 20480]
    for r in rows:
        assert r["certified"] and r["kappa"] <= r["threshold"] + 1e-9
        assert r["regret"] >= -1e-9 and r["J"] == pytest.approx(r["J_star"] * (1 + r["regret"]))
    assert capsys.readouterr().out.count("| paper | 0 |") == 2


def test_bad_step_counts_are_one_line() -> None:
    with pytest.raises(SystemExit) as exc:
        bench.main(["--instances", "paper", "--synthetic-steps", "0"])
    assert "--synthetic-steps" in str(exc.value.code) and len(str(exc.value.code).splitlines()) == 1


def test_time_limits_share_the_counts(tmp_path) -> None:
    """Each limit is solved on the same counts: where every solve closes (the paper instance), the designs coincide."""
    out = tmp_path / "rows.json"
    argv = ["--instances", "paper", "--seeds", "0", "--synthetic-steps", "20480", "--oracle-time-limit", "30", "60", "--out", str(out)]
    assert bench.main(argv) == 0
    rows = json.loads(out.read_text())
    assert [r["oracle_time_limit"] for r in rows] == [30.0, 60.0]
    assert rows[0]["J"] == rows[1]["J"] and rows[0]["J_est"] == rows[1]["J_est"]


def test_bad_time_limits_are_one_line() -> None:
    with pytest.raises(SystemExit) as exc:
        bench.main(["--instances", "paper", "--synthetic-steps", "10", "--oracle-time-limit", "0"])
    assert "--oracle-time-limit" in str(exc.value.code) and len(str(exc.value.code).splitlines()) == 1


def test_exact_part_replaces_only_that_part() -> None:
    from baselines.learners.model_estimate import confidence_model

    inst = paper_instance()
    conf = confidence_model(bench.uniform_counts(inst, 5_000, np.random.default_rng(1)))
    th = bench.exact_part(conf, inst, "theta")
    assert np.array_equal(th.theta_hi, inst.theta) and np.array_equal(th.P_lo, conf.P_lo) and np.array_equal(th.P_hi, conf.P_hi)
    pp = bench.exact_part(conf, inst, "P")
    assert np.array_equal(pp.P_lo, inst.mdp.transitions) and np.array_equal(pp.P_hi, inst.mdp.transitions)
    assert np.array_equal(pp.theta_hi, conf.theta_hi) and bench.exact_part(conf, inst, None) is conf


def test_counts_of_plans_on_a_runs_own_counts(tmp_path, capsys) -> None:
    """A short model-free run: the planner sees exactly the packets the run counted, and its design is scored truly."""
    from baselines.jobs.training import RunSpec, train_run

    spec = RunSpec(algo="ppo-certificate-mf", seed=0, out=str(tmp_path / "runs"), timesteps=1024, progress=False)
    done = int(train_run(spec)["timesteps"])  # whole rollouts: 8 envs x 256 steps
    out = tmp_path / "rows.json"
    assert bench.main(["--counts-of", str(spec.run_dir), "--out", str(out)]) == 0
    (row,) = json.loads(out.read_text())
    assert row["steps"] == done and row["uniform_tries"] == pytest.approx(done / 4)  # paper instance: 2 states x 2 levels
    assert row["regret"] >= -1e-9 or not row["certified"]  # a certified design cannot beat the oracle
    assert row["J"] == pytest.approx(row["J_star"] * (1 + row["regret"]))
    assert str(spec.run_dir) in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--counts-of", "nowhere"], "no config.yaml"),
        (["--counts-of", "x", "--synthetic-steps", "10"], "give one of them"),
        (["--exact", "theta"], "only with --synthetic-steps"),
    ],
)
def test_counts_of_bad_input_is_one_line(argv: list[str], needle: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        bench.main(argv)
    text = str(exc.value.code) if isinstance(exc.value.code, str) else capsys.readouterr().err.strip().splitlines()[-1]
    assert needle in text
