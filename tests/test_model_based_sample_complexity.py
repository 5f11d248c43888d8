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
