"""Smoke test of benchmarks/ladder.py: one random rung, minimal training, resumable CSV."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from _helpers import load_benchmark

ROOT = Path(__file__).resolve().parents[1]


def load_ladder():
    return load_benchmark("ladder", "ladder_bench")


def test_ladder_smoke(tmp_path) -> None:
    ladder = load_ladder()
    out, png = tmp_path / "ladder", tmp_path / "ladder.png"
    argv = ["--instances", "random", "--rungs", "2", "--actions", "2", "--levels", "2", "--seeds", "0", "--timesteps", "64",
            "--n-envs", "2", "--n-steps", "32", "--episodes", "2", "--oracle-time-limit", "10", "--out", str(out), "--plot", str(png)]  # fmt: skip
    assert ladder.main(argv) == 0
    with (out / "ladder.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["algo"] for r in rows] == list(ladder.LEARNERS)
    for r in rows:
        J, oracle = float(r["J"]), float(r["oracle_J"])
        assert r["oracle_status"] == "optimal" and r["regret_is_bound"] == "False"
        assert float(r["regret_pct"]) == pytest.approx(100.0 * (J - oracle) / oracle, rel=1e-9, abs=1e-9)
        assert (r["certified"] == "True") == (float(r["kappa"]) <= float(r["threshold"]) + 1e-9)
        assert float(r["oracle_lb"]) - 1e-6 <= J or r["certified"] == "False"  # no certified pair beats the lower bound
    assert png.is_file() and png.stat().st_size > 0 and "| 2 | ppo-certificate-mf | 1 |" in (out / "ladder.md").read_text()
    assert ladder.main(argv) == 0  # resumed: nothing retrained, no row added
    with (out / "ladder.csv").open(newline="") as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)


def test_ladder_rejects_bad_arguments(capsys) -> None:
    ladder = load_ladder()
    with pytest.raises(SystemExit) as exc:
        ladder.main(["--instances", "random", "--timesteps", "0"])
    assert exc.value.code == 2 and "--timesteps" in capsys.readouterr().err
