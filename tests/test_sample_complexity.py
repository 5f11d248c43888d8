"""benchmarks/sample_complexity.py: steps to within 5 % / 1 % of J*, read off crafted checkpoints of a real run."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from _helpers import load_benchmark

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train  # noqa: E402
from baselines.config.envs import make_instance  # noqa: E402
from baselines.learners.model_based import instance_at_threshold  # noqa: E402
from baselines.learners.registry import load_policy, run_baseline_config  # noqa: E402
from sddc_gym.certificate import CERT_TOL  # noqa: E402
from sddc_gym.codesign import solve  # noqa: E402

PAPER = "SDDC-ArmForklift-v0"


@pytest.fixture(scope="module")
def sc() -> Any:
    return load_benchmark("sample_complexity")


def _run_with_checkpoints(
    out: Path, seed: int, tables: list[tuple[np.ndarray, np.ndarray]], delivered: tuple[np.ndarray, np.ndarray]
) -> Path:
    """A real (tiny) model-based run whose checkpoints are rewritten to hold the given tables, 64 steps apart, and whose
    ``model.zip`` holds ``delivered``: the run's curve is the tables, then ``delivered`` at ``64 * len(tables)``."""
    raw = yaml.safe_load((ROOT / "baselines" / "configs" / "model-based.yaml").read_text())
    raw["hyperparams"] = {**raw["hyperparams"], "n_steps": 32}
    cfg = out / "mb.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    argv = ["--algo", "model-based", "--timesteps", "64", "--n-envs", "2", "--seed", str(seed), "--no-progress"]
    assert train.main([*argv, "--config", str(cfg), "--out", str(out / "runs" / PAPER)]) == 0
    run = out / "runs" / PAPER / "model-based" / str(seed)
    inst = make_instance()
    model = load_policy(
        "model-based",
        run / "model.zip",
        run_baseline_config("model-based", yaml.safe_load((run / "config.yaml").read_text())),
        inst,
        "forklift",
    )
    for old in (run / "checkpoints").glob("*.zip"):
        old.unlink()
    for k, (pi, u) in enumerate([*tables, delivered]):
        model.policy.set_tables(pi, u)  # type: ignore[attr-defined]
        model.save(run / "checkpoints" / f"model_{64 * k}_steps.zip")  # the last one: at the final step, not on the curve
    model.save(run / "model.zip")
    return run


def _cell(out: Path, seed: int, reference: float, steps: int) -> None:
    path = out / "cells" / "model-based" / PAPER / f"seed{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"learner": "model-based", "instance": PAPER, "seed": seed, "status": "ok", "family": "model-based (certified)",
                                "reference": reference, "env_steps": steps}))  # fmt: skip


def test_steps_to_level_are_the_first_certified_checkpoint_within_it(
    sc: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    inst = make_instance()
    res = solve(inst)
    # The oracle's own design sits on the threshold, and float32 weights move its kappa by ~1e-8 either way; a
    # design solved 1e-3 inside the threshold keeps its certificate through the network (and costs a hair more).
    near = solve(instance_at_threshold(inst, inst.threshold - 1e-3))
    assert res.cost is not None and near.forklift_policy is not None and near.power_policy is not None
    oracle = (np.asarray(near.forklift_policy, dtype=float), np.asarray(near.power_policy, dtype=float))
    uniform = (np.full((inst.n_states, inst.n_actions), 1 / inst.n_actions), np.full((inst.n_states, inst.n_levels), 1 / inst.n_levels))
    mixed = tuple(0.5 * a + 0.5 * b for a, b in zip(oracle, uniform, strict=True))
    # seed 0 gets there during training; seed 1 only in its delivered model (as after a final projection); seed 2 never
    runs = {0: [uniform, mixed, oracle, uniform], 1: [uniform, uniform, oracle], 2: [uniform, uniform]}
    for seed, curve in runs.items():
        _run_with_checkpoints(tmp_path, seed, curve[:-1], curve[-1])
        _cell(tmp_path, seed, float(res.cost), 64 * (len(curve) - 1))
    docs = tmp_path / "docs"
    assert sc.main(["--out", str(tmp_path), "--docs", str(docs), "--reps", "200"]) == 0

    def expected(tables: list[tuple[np.ndarray, np.ndarray]], level: float) -> int | None:  # the definition, from the instance
        for k, (pi, u) in enumerate(tables):
            ok = inst.certificate.assess(inst.P, inst.theta, pi, u, inst.T, tol=CERT_TOL).certified
            if ok and (inst.cost(pi, u) - res.cost) / res.cost <= level:
                return 64 * k
        return None

    assert (expected(runs[0], 0.01), expected(runs[1], 0.01)) == (128, 128)  # the near-oracle's points: else the test is vacuous
    for seed, tables in runs.items():
        curve = json.loads((tmp_path / "curves" / PAPER / "model-based" / f"seed{seed}.json").read_text())
        for lv in (0.05, 0.01):
            assert curve["steps_to"][str(lv)] == expected(tables, lv)
        # the tables survive the trip through the network's weights: the exact J of each checkpoint is its tables'
        for k, point in enumerate(curve["points"]):
            assert point["steps"] == 64 * k and point["J"] == pytest.approx(inst.cost(*tables[k]), rel=1e-5)
    board = json.loads((docs / "sample_complexity.json").read_text())
    (row,) = board["rows"]
    s1 = row["steps_to_0.01"]
    assert s1["per_seed"] == [128, 128, None] and s1["reached"] == 2
    assert s1["median"] == 128 and s1["ci"] == [128, None]  # median of {128, 128, never}; some resamples draw 2 "never"s
    assert (docs / "sample_complexity.png").stat().st_size > 0 and "| model-based |" in (docs / "sample_complexity.md").read_text()

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("a cached curve was scored again")

    monkeypatch.setattr(sc, "score_checkpoints", refuse)  # a rerun reads the cached curves and writes the same rows
    assert sc.main(["--out", str(tmp_path), "--docs", str(tmp_path / "again"), "--reps", "200", "--instances", PAPER]) == 0
    assert json.loads((tmp_path / "again" / "sample_complexity.json").read_text())["rows"] == board["rows"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # an instance with no finished cell: one line, nothing written
        sc.main(["--out", str(tmp_path), "--docs", str(tmp_path / "none"), "--instances", PAPER, "SDDC-Factory-N2-v0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and "--instances" in err[-1] and "SDDC-Factory-N2-v0" in err[-1] and not (tmp_path / "none").exists()


@pytest.mark.parametrize("argv, field", [(["--reps", "0"], "--reps"), ([], "--out")])
def test_bad_input_is_one_line(sc: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], field: str) -> None:
    with pytest.raises(SystemExit) as exc:
        sc.main(["--out", str(tmp_path / "nothing"), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert field in err[-1] and "Traceback" not in "".join(err)
