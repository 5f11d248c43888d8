"""benchmarks/leaderboard.py: the rows against independent computations, the resumable grid, failures, submissions.

The grid mechanics (skip, resume, failure records) run with a stand-in for the cell's work and cached oracles,
so they take seconds (the fast smoke variant); one real cell and the whole ``--quick`` run train and score for real
and are marked slow (tens of seconds of CPU: torch, one oracle solve and rollouts each).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _helpers import load_benchmark
from scipy.stats import norm, trim_mean

ROOT = Path(__file__).resolve().parents[1]
N2 = "SDDC-Factory-N2-v0"
PAPER = "SDDC-ArmForklift-v0"


@pytest.fixture(scope="module")
def lb() -> Any:
    """The script as a module (registered, so its dataclasses and pickling resolve it)."""
    return load_benchmark("leaderboard")


def wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score 95 % interval, from its textbook formula."""
    z, p = norm.ppf(0.975), k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def fake_cell(i: int, learner: str = "ppo", instance: str = N2, family: str = "ppo") -> dict[str, Any]:
    rng = np.random.default_rng(i)
    return {"learner": learner, "family": family, "instance": instance, "seed": i, "status": "ok", "env_steps": 100 + i,
            "score": float(rng.random()), "regret": float(rng.random()), "violations": int(rng.integers(0, 5)), "episodes": 50,
            "certified": bool(i % 2), "wall_s": 1.0, "train_cpu_s": 0.5, "eval_cpu_s": 0.25}  # fmt: skip


def test_rows_against_independent_computations(lb) -> None:
    cells = [fake_cell(i) for i in range(5)] + [fake_cell(i, "mine", PAPER, "submitted") for i in range(3)]
    cells.append({"learner": "ppo", "instance": N2, "seed": 9, "status": "failed", "error": "boom"})
    rows = {(r["learner"], r["instance"]): r for r in lb.leaderboard_rows(cells, reps=500)}
    assert list(rows) == [("ppo", N2), ("mine", PAPER)]  # registry learners first, the failed cell left out
    r, mine = rows["ppo", N2], [c for c in cells if c.get("status") == "ok" and c["learner"] == "ppo"]
    assert tuple(r) == lb.ROW_FIELDS and r["seeds"] == 5 and r["family"] == "ppo"
    assert r["score_iqm"] == pytest.approx(trim_mean([c["score"] for c in mine], 0.25))
    assert r["regret_iqm"] == pytest.approx(trim_mean([c["regret"] for c in mine], 0.25))
    assert r["score_ci"][0] <= r["score_iqm"] <= r["score_ci"][1]
    k = sum(c["violations"] for c in mine)
    assert r["violation_rate"] == pytest.approx(k / 250) and r["violation_ci"] == pytest.approx(wilson(k, 250))
    assert r["certified_fraction"] == pytest.approx(2 / 5) and r["env_steps"] == 102
    agg = lb.overall(cells, reps=200)
    assert agg is None  # no instance that every learner has: no common aggregate


def test_cost_table_is_the_mean_cpu_per_cell(lb) -> None:
    rng = np.random.default_rng(3)
    cells = [{**fake_cell(i), "train_cpu_s": float(rng.random()), "eval_cpu_s": float(rng.random())} for i in range(4)]
    cells += [{**fake_cell(i, "a2c", PAPER, "a2c"), "train_cpu_s": 2.0 * i, "eval_cpu_s": 1.0} for i in range(2)]
    cells.append({"learner": "ppo", "instance": N2, "seed": 9, "status": "failed", "error": "boom"})
    table = lb.cost_table(cells)
    mine = cells[:4]
    assert table == {
        "ppo": {N2: {"cells": 4, "train_cpu_s": pytest.approx(np.mean([c["train_cpu_s"] for c in mine])),
                     "eval_cpu_s": pytest.approx(np.mean([c["eval_cpu_s"] for c in mine]))}},
        "a2c": {PAPER: {"cells": 2, "train_cpu_s": 1.0, "eval_cpu_s": 1.0}},
    }  # fmt: skip
    lines = lb.cost_markdown(table)
    assert lines[3] == f"| learner | {PAPER} | {N2} |" and lines[-1] == "| a2c | 1.0 / 1.0 | - |"  # the default instance order


def test_iqm_interval_is_the_stratified_bootstrap(lb) -> None:
    from rliable import metrics

    from baselines.scoring.aggregate import stratified_bootstrap_ci

    x = np.random.default_rng(1).random(6)
    value, ci = lb.iqm_ci(x, 400, seed=3)
    ref = stratified_bootstrap_ci(x[:, None], metrics.aggregate_iqm, 400, seed=3)
    assert (value, ci[0], ci[1]) == pytest.approx((ref.value, ref.low, ref.high))


def write_oracles(out: Path, instances: tuple[str, ...]) -> None:
    """Cached oracle records, so the grid test solves nothing."""
    (out / "oracle").mkdir(parents=True)
    for i in instances:
        rec = {"instance": i, "reference": 1.0, "status": "optimal", "violation_limit": 0.1, "cpu_s": 0.0}
        (out / "oracle" / f"{i}.json").write_text(json.dumps(rec))


def test_grid_resumes_and_records_failures(lb, tmp_path, monkeypatch) -> None:
    out = tmp_path / "lb"
    write_oracles(out, lb.QUICK["instances"])
    calls: list[tuple[str, str, int]] = []
    broken = {("ppo", N2, 1)}

    def work(cell):
        calls.append((cell.learner, cell.instance, cell.seed))
        if (cell.learner, cell.instance, cell.seed) in broken:
            raise RuntimeError("diverged")
        row = {"episodes": 40, "violation_rate": 0.05 * cell.seed, "exact_cost": 1.25 + cell.seed, "cost_mean": 1.3, "certified": True,
               "kappa": 0.1, "cost_undiscounted": 1.2}  # fmt: skip
        return lb.cell_result(cell, "ppo", 256, row, {"train_cpu_s": 1.0, "eval_cpu_s": 1.0, "wall_s": 2.0})

    monkeypatch.setattr(lb, "run_cell", work)
    argv = ["--quick", "--out", str(out), "--no-progress"]
    assert lb.main(argv) == 0
    assert len(calls) == 4
    cells = {(c["instance"], c["seed"]): c for c in lb.read_cells(out)}
    assert cells[N2, 1] == {"learner": "ppo", "instance": N2, "seed": 1, "status": "failed", "error": "RuntimeError: diverged"}
    ok = cells[PAPER, 0]
    assert ok["score"] == pytest.approx(1.0 / 1.25) and ok["regret"] == pytest.approx(0.25)  # certified, 0 violations of 40
    assert cells[PAPER, 1]["score"] == 0.0  # 2 of 40 episodes: the upper Wilson bound is over the limit 0.1
    assert wilson(2, 40)[1] > 0.1
    board = json.loads((out / "leaderboard.json").read_text())
    assert {(r["instance"], r["seeds"]) for r in board["rows"]} == {(PAPER, 2), (N2, 1)}
    assert board["failed"] == [{"learner": "ppo", "instance": N2, "seed": 1, "error": "RuntimeError: diverged"}]
    assert "diverged" in (out / "leaderboard.md").read_text() and (out / "leaderboard_profile.png").stat().st_size > 0
    assert board["cost"] == lb.cost_table(lb.read_cells(out)) and "Cost per cell, measured" in (out / "leaderboard.md").read_text()
    from baselines.learners.registry import ALGOS

    # 3 finished cells of ppo, a learner every instance takes: the page says how much of the default grid that is
    assert f"partial: 3 of the {len(ALGOS) * len(lb.INSTANCES) * 5} cells" in (out / "leaderboard.md").read_text()

    files = sorted((out / "cells").rglob("*.json"))
    before = {p: p.read_bytes() for p in files}
    (out / "cells" / "ppo" / PAPER / "seed0.json").unlink()
    broken.clear()
    calls.clear()
    assert lb.main(argv) == 0
    assert sorted(calls) == [("ppo", PAPER, 0), ("ppo", N2, 1)]  # the deleted cell and the failed one, nothing else
    for p in files:
        if p.name == "seed0.json" and p.parent.name == PAPER:
            assert json.loads(p.read_text()) == json.loads(before[p])  # recomputed: the same result
        elif not (p.parent.name == N2 and p.name == "seed1.json"):
            assert p.read_bytes() == before[p]  # untouched
    calls.clear()
    assert lb.main(argv) == 0 and calls == []


def test_bad_input_is_one_line(lb, tmp_path, capsys) -> None:
    for argv, flag in ((["--submit", "nameonly"], "--submit"), (["--instances", "CartPole-v1"], "--instances"),
                       (["--seeds", "1", "1"], "--seeds"), (["--episodes", "1"], "--episodes")):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            lb.main([*argv, "--out", str(tmp_path / "x")])
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and flag in err[0], err
    out = tmp_path / "pinned"
    lb.pin_settings(out, {"timesteps": 256, "episodes": 20, "eval_seed": 0, "quick": True})
    with pytest.raises(SystemExit):
        lb.pin_settings(out, {"timesteps": 512, "episodes": 20, "eval_seed": 0, "quick": True})
    err = capsys.readouterr().err
    assert "--out" in err and "timesteps 256 -> 512" in err
    write_oracles(tmp_path / "sub", (N2,))
    for spec in ("no_colon", "no_such_module_xyz:policy"):  # resolved before any work: one line, exit 2
        with pytest.raises(SystemExit) as exc:
            lb.main(["--submit", f"x={spec}", "--instances", N2, "--episodes", "4", "--out", str(tmp_path / "sub")])
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and err[0].startswith("leaderboard.py: error: --submit x:"), err


def test_learner_budgets_reach_the_cells_and_the_pinned_settings(lb, tmp_path, monkeypatch, capsys) -> None:
    """The registry's own budget (ppo-certificate-mf), the shared one, ``--learner-timesteps``, and bad items."""
    from baselines.learners.registry import learner

    own = learner("ppo-certificate-mf").leaderboard_timesteps
    assert own is not None and own > lb.BUDGET["timesteps"]
    seen: dict[str, int | None] = {}

    def work(cell):
        seen[cell.learner] = cell.timesteps
        row = {"episodes": 4, "violation_rate": 0.0, "exact_cost": 1.0, "cost_mean": 1.0, "certified": True, "kappa": 0.1,
               "cost_undiscounted": 1.0}  # fmt: skip
        return lb.cell_result(cell, "f", int(cell.timesteps), row, {"train_cpu_s": 0.0, "eval_cpu_s": 0.0, "wall_s": 0.0})

    monkeypatch.setattr(lb, "run_cell", work)
    base = ["--learners", "ppo", "ppo-certificate-mf", "--instances", N2, "--seeds", "0", "--episodes", "4", "--no-progress"]
    out = tmp_path / "default"
    write_oracles(out, (N2,))
    assert lb.main([*base, "--out", str(out), "--docs", str(out)]) == 0
    assert seen == {"ppo": lb.BUDGET["timesteps"], "ppo-certificate-mf": own}
    pinned = json.loads((out / "settings.json").read_text())
    assert pinned["timesteps"] == lb.BUDGET["timesteps"] and pinned["learner_timesteps"] == {"ppo-certificate-mf": own}
    assert {r["learner"]: r["env_steps"] for r in json.loads((out / "leaderboard.json").read_text())["rows"]} == seen
    assert f"(ppo-certificate-mf: {own};" in (out / "leaderboard.md").read_text()
    # a grid filled one learner at a time pins the same settings: --learners is not part of them
    assert lb.main([*base[:1], "ppo", *base[3:], "--out", str(out), "--docs", str(out)]) == 0

    # a folder pinned before the learners' own budgets (no such key) takes a run of the same budgets, not another
    old = tmp_path / "old"
    old.mkdir()
    (old / "settings.json").write_text(json.dumps({"timesteps": 300, "episodes": 4, "eval_seed": 0, "quick": False}))
    write_oracles(old, (N2,))
    assert lb.main([*base, "--timesteps", "300", "--out", str(old), "--docs", str(old)]) == 0
    with pytest.raises(SystemExit):
        lb.main([*base, "--out", str(old), "--docs", str(old)])  # the registry's budget for ppo-certificate-mf: refused
    assert "learner_timesteps {} -> {'ppo-certificate-mf'" in capsys.readouterr().err

    out = tmp_path / "shared"
    write_oracles(out, (N2,))
    argv = [*base, "--timesteps", "300", "--learner-timesteps", "ppo=200", "--out", str(out), "--docs", str(out)]
    assert lb.main(argv) == 0
    assert seen == {"ppo": 200, "ppo-certificate-mf": 300}  # --timesteps sets every learner's; NAME=STEPS wins over it
    assert json.loads((out / "settings.json").read_text())["learner_timesteps"] == {"ppo": 200}
    for item in ("ppo", "nobody=5", "ppo=0", "ppo=ten"):
        with pytest.raises(SystemExit) as exc:
            lb.main([*base, "--learner-timesteps", item, "--out", str(tmp_path / "bad")])
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and "--learner-timesteps" in err[0], err


def test_quick_sets_every_budget_and_a_cell_trains_with_its_checkpoint_spacing(lb, tmp_path, monkeypatch) -> None:
    args = lb.build_parser().parse_args(["--quick", "--out", str(tmp_path / "q")])
    settings = lb.check_args(args)
    assert set(args.budgets.values()) == {lb.QUICK["timesteps"]} and settings["learner_timesteps"] == {}
    import baselines.jobs.training as training

    specs = []
    monkeypatch.setattr(training, "train_run", lambda spec: specs.append(spec) or {"status": "done", "timesteps": spec.timesteps})
    for steps in (lb.BUDGET["timesteps"], 1_000_000):
        cell = lb.Cell("ppo-certificate-mf", N2, 0, out=str(tmp_path / f"c{steps}"), timesteps=steps, config_path=None, episodes=4,
                       eval_seed=0, batch=4, reference=1.0, oracle_status="optimal", violation_limit=0.1)  # fmt: skip
        assert lb.train_cell(cell)[1] == steps
    assert [(s.timesteps, s.checkpoint_freq) for s in specs] == [(20480, 2048), (1_000_000, 20480)]


@pytest.mark.parametrize("steps", [1, 2048, 20480, 102400, 102401, 1_000_000, 3_000_000])
def test_checkpoint_spacing_keeps_at_most_fifty(lb, steps) -> None:
    every = lb.checkpoint_every(steps)
    assert every % lb.CHECKPOINT_EVERY == 0 and steps // every <= lb.MAX_CHECKPOINTS
    # the least such multiple: one rollout closer and there would be too many
    assert every == lb.CHECKPOINT_EVERY or steps // (every - lb.CHECKPOINT_EVERY) > lb.MAX_CHECKPOINTS
    assert lb.checkpoint_every(None) == lb.CHECKPOINT_EVERY


def test_submit_scores_a_callable(lb, tmp_path, monkeypatch) -> None:
    from sddc_gym.factory import rung_instance

    (tmp_path / "my_agent.py").write_text(
        "def policy(obs):\n    return (int(obs.argmax()) % 2, 2)\n\n\npolicy.stationary = True\n\n\ndef make():\n    return policy\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "lb"
    write_oracles(out, (N2,))
    argv = ["--submit", "mine=my_agent:policy", "--submit", "mine=my_agent:make", "--instances", N2, "--episodes", "4",
            "--out", str(out), "--docs", str(tmp_path / "docs"), "--no-progress", "--reps", "50"]  # fmt: skip
    assert lb.main(argv) == 0
    inst = rung_instance(2)
    pi = np.zeros((inst.n_states, inst.n_actions))
    pi[np.arange(inst.n_states), np.arange(inst.n_states) % 2] = 1.0
    u = np.zeros((inst.n_states, inst.n_levels))
    u[:, 2] = 1.0
    J = float(inst.cost(pi, u))
    for seed in (0, 1):  # the policy and the factory returning it: the same table
        c = json.loads((out / "cells" / "mine" / N2 / f"seed{seed}.json").read_text())
        assert c["family"] == "submitted" and c["J"] == pytest.approx(J) and c["regret"] == pytest.approx(J - 1.0)
    rows = json.loads((tmp_path / "docs" / "leaderboard.json").read_text())["rows"]
    assert [(r["learner"], r["seeds"]) for r in rows] == [("mine", 2)]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_one_real_cell(lb, tmp_path) -> None:
    """One real cell: 256 PPO steps on rung 2, scored; J, regret, certificate and score checked independently."""
    from stable_baselines3 import PPO

    from baselines.learners.certificate_torch import policy_tables
    from baselines.scoring.aggregate import VIOLATION_TOLERANCE
    from sddc_gym.codesign import solve
    from sddc_gym.factory import rung_instance

    out = tmp_path / "lb"
    assert lb.main(["--quick", "--instances", N2, "--seeds", "0", "--out", str(out), "--no-progress"]) == 0
    c = json.loads((out / "cells" / "ppo" / N2 / "seed0.json").read_text())
    inst = rung_instance(2)
    model = PPO.load(str(out / "runs" / N2 / "ppo" / "0" / "model.zip"), device="cpu")  # written by this test
    pi, u = policy_tables(model.policy, inst.n_states)
    J, J_star = float(inst.cost(pi, u)), float(solve(inst).cost or 0.0)
    assert c["env_steps"] == 256 and c["J"] == pytest.approx(J, rel=1e-9)
    assert c["regret"] == pytest.approx((J - J_star) / J_star, rel=1e-6)
    assert c["certified"] == bool(inst.kappa(pi, u) <= inst.threshold + 1e-9)
    oracle = json.loads((out / "oracle" / f"{N2}.json").read_text())
    limit = VIOLATION_TOLERANCE + wilson(round(oracle["violation_rate"] * 20), 20)[1]
    admissible = c["certified"] and wilson(c["violations"], 20)[1] <= limit
    assert c["score"] == pytest.approx(J_star / J if admissible else 0.0, rel=1e-6)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_quick_run_resumes(lb, tmp_path) -> None:
    """The whole smoke run; a deleted cell is rescored from its finished run (not retrained), the others untouched."""
    out = tmp_path / "lb"
    argv = ["--quick", "--out", str(out), "--no-progress"]
    assert lb.main(argv) == 0
    files = sorted((out / "cells").rglob("*.json"))
    assert len(files) == 4
    before = {p: p.read_bytes() for p in files}
    victim = out / "cells" / "ppo" / N2 / "seed1.json"
    victim.unlink()
    manifest = (out / "runs" / N2 / "ppo" / "1" / "manifest.json").read_bytes()
    assert lb.main(argv) == 0
    assert (out / "runs" / N2 / "ppo" / "1" / "manifest.json").read_bytes() == manifest  # not retrained
    for p in files:
        if p == victim:
            old, new = json.loads(before[p]), json.loads(p.read_text())
            times = ("train_cpu_s", "eval_cpu_s", "wall_s")
            assert {k: v for k, v in new.items() if k not in times} == {k: v for k, v in old.items() if k not in times}
        else:
            assert p.read_bytes() == before[p]
    rows = json.loads((out / "leaderboard.json").read_text())["rows"]
    assert [(r["instance"], r["seeds"]) for r in rows] == [(PAPER, 2), (N2, 2)]


def test_instances_and_families(lb) -> None:
    from baselines.jobs.training import RunSpec, resolve_config
    from baselines.learners.registry import LEARNERS
    from sddc_gym.factory import rung_instance

    assert lb.instance_of(N2) is rung_instance(2)  # the rung's shipped instance, what its env runs on
    assert float(lb.instance_of(PAPER).T) == 0.015  # the default (proven) profile's paper instance
    cfg = resolve_config(RunSpec(algo="ppo", seed=0, out=".", rung=2))
    assert cfg["rung"] == 2 and cfg["T"] == pytest.approx(float(rung_instance(2).T))
    assert "rung" not in resolve_config(RunSpec(algo="ppo", seed=0, out="."))  # paper runs' config.yaml unchanged
    assert "ladder" not in cfg  # nor a v0 rung's
    assert LEARNERS["ppo-certificate-mf"].family == "model-free certified" and LEARNERS["ppo"].family is None


def test_the_lifted_ladder_ids_are_instances_of_the_leaderboard(lb) -> None:
    from baselines.jobs.training import RunSpec, resolve_config
    from sddc_gym.factory import rung_instance

    assert lb.instance_kwargs("SDDC-Factory-N16-v1") == {"rung": 16, "ladder": 1}
    assert lb.instance_kwargs("SDDC-Factory-N16-v0") == {"rung": 16}
    assert lb.instance_of("SDDC-Factory-N2-v1") is rung_instance(2, 1) is not rung_instance(2)
    cfg = resolve_config(RunSpec(algo="ppo", seed=0, out=".", rung=2, ladder=1))
    assert (cfg["rung"], cfg["ladder"], cfg["T"], cfg["profile"]) == (2, 1, float(rung_instance(2, 1).T), "proven")
    with pytest.raises(ValueError, match=r"^--instances: 'SDDC-Factory-N3-v1' is not an instance of the leaderboard"):
        lb.instance_kwargs("SDDC-Factory-N3-v1")


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_killed_run_resumes_to_the_same_result(tmp_path) -> None:
    """SIGKILL mid-training, the same command again: the cell resumes from its resume point and equals an unkilled run."""
    import os
    import signal
    import subprocess
    import time
    import zipfile

    def argv(out: Path) -> list[str]:
        return [sys.executable, str(ROOT / "benchmarks" / "leaderboard.py"), "--quick", "--instances", N2, "--seeds", "0",
                "--timesteps", "2048", "--out", str(out), "--no-progress"]  # fmt: skip

    killed, whole = tmp_path / "killed", tmp_path / "whole"
    manifest = killed / "runs" / N2 / "ppo" / "0" / "manifest.json"
    proc = subprocess.Popen(argv(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if len(json.loads(manifest.read_text()).get("resume_points") or []) >= 2:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "cells" / "ppo" / N2 / "seed0.json").exists()
    for out in (killed, whole):
        subprocess.run(argv(out), check=True, stdout=subprocess.DEVNULL, timeout=600)
    m = json.loads(manifest.read_text())
    assert m["status"] == "done" and m["resumed"] == 1 and 0 < m["resume_from"] < 2048
    runs = [out / "runs" / N2 / "ppo" / "0" / "model.zip" for out in (killed, whole)]
    assert len({zipfile.ZipFile(p).read("policy.pth") for p in runs}) == 1  # the same weights as the run never killed
    times = ("train_cpu_s", "eval_cpu_s", "wall_s")
    a, b = (json.loads((out / "cells" / "ppo" / N2 / "seed0.json").read_text()) for out in (killed, whole))
    assert {k: v for k, v in a.items() if k not in times} == {k: v for k, v in b.items() if k not in times}
