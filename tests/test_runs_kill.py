"""SIGKILL at random moments: every run folder is complete or cleanly resumable, nothing truncated is
ever read, evaluate.py scores what can be scored and reports the rest in one line each; resume after a kill."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from _helpers import wait_for_file

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
from baselines.jobs.runs import STALE  # noqa: E402
from baselines.learners.registry import load_model  # noqa: E402

#: kill moments in the suite (the issue's 10: SDDC_KILL_MOMENTS=10 pytest tests/test_runs_kill.py)
KILL_MOMENTS = int(os.environ.get("SDDC_KILL_MOMENTS", "3"))
ARGS = ["--algo", "ppo", "--timesteps", "4096", "--checkpoint-freq", "512", "--n-envs", "2", "--no-progress", "--profile", "paper"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _start(out: Path, seeds: list[int], *extra: str) -> subprocess.Popen:
    argv = [sys.executable, str(ROOT / "train.py"), *ARGS, "--out", str(out), "--seeds", *map(str, seeds), *extra]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV)


def _kill_after(proc: subprocess.Popen, delay: float) -> None:
    deadline = time.time() + delay
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)


def _check_run(d: Path) -> str:
    """Assert the folder's invariants after a kill; return its status."""
    m = json.loads((d / "manifest.json").read_text())  # always valid JSON: written atomically, the folder appears with it
    status = m["status"]
    assert status in ("running", "interrupted", "done"), status
    assert (d / "config.yaml").is_file()
    ckpts = sorted((d / "checkpoints").glob("model_*_steps.zip"))
    zips = ckpts + ([d / "model.zip"] if (d / "model.zip").exists() else [])
    for z in zips:
        assert zipfile.is_zipfile(z) and zipfile.ZipFile(z).testzip() is None, z
        load_model("ppo", z)
    if status == "done":
        assert (d / "model.zip").is_file() and m["steps_done"] >= 4096
    return status


@pytest.mark.slow
def test_sigkill_at_random_moments_leaves_complete_or_resumable_runs(tmp_path, capsys) -> None:
    """Slow: three training processes killed at random moments, then a resumed one (about 20 s idle). `make test`
    keeps the same properties with cheaper tests: test_resume_exact.py (SIGKILL mid-rollout of a forked run, then
    --resume reaches the uninterrupted weights, monitor and TensorBoard) and test_runs.py's
    test_a_sigkilled_run_is_reported_interrupted_and_scored_from_its_last_checkpoint (what a kill leaves: the run
    reported in one line, scored from its last checkpoint, resumed to done)."""
    rng = random.Random(20260415)
    out = tmp_path / "runs"
    statuses: dict[str, str] = {}
    for i in range(KILL_MOMENTS):
        seeds = [2 * i, 2 * i + 1]  # each moment its own seeds, one runs root: one evaluation at the end
        _kill_after(_start(out, seeds), rng.uniform(1.0, 9.0))
        for s in seeds:
            d = out / "ppo" / str(s)
            statuses[f"ppo/{s}"] = _check_run(d) if d.exists() else "absent"
        folders = list((out / "ppo").iterdir()) if (out / "ppo").is_dir() else []  # a kill during the imports leaves nothing
        assert not [p for p in folders if p.name.startswith(".") and (p / "manifest.json").is_file() and p.is_file()]
    print(f"kill moments: {statuses}")
    # evaluate: a row per run with model.zip or a checkpoint, one problem line per other run folder, no traceback
    ev = tmp_path / "eval"
    capsys.readouterr()
    rc = evaluate.main(
        ["--runs", str(out), "--out", str(ev), "--episodes", "4", "--curve-episodes", "0", "--no-progress", "--profile", "paper"]
    )
    err = capsys.readouterr().err
    assert rc == 0 and "Traceback" not in err
    summary = json.loads((ev / "summary.json").read_text())
    scored = {p["name"]: p for p in summary["policies"] if p.get("kind") == "run"}
    for name, status in statuses.items():
        d = out / name
        if status == "absent":
            assert name not in scored
            continue
        has_model = (d / "model.zip").is_file() or any((d / "checkpoints").glob("model_*_steps.zip"))
        if has_model:
            # a SIGKILLed run stays "running" in its manifest; its writer is gone, so evaluate.py marks the stale lock
            assert name in scored and scored[name]["status"] == (STALE if status == "running" else status)
        else:
            assert [p for p in summary["problems"] if p.startswith(f"{name}:")] == [p for p in err.splitlines() if f" {name}:" in p][:1]
    assert all("\n" not in p for p in summary["problems"])
    # every unfinished run resumes to completion
    unfinished = sorted(int(n.split("/")[1]) for n, s in statuses.items() if s in ("running", "interrupted"))
    if unfinished:
        proc = _start(out, unfinished, "--resume")
        _, e = proc.communicate(timeout=120)
        assert proc.returncode == 0, e
        for s in unfinished:
            assert _check_run(out / "ppo" / str(s)) == "done"


def _weights(path: Path) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in load_model("ppo", path).policy.parameters()]


@pytest.mark.slow  # two training processes plus a resumed one; the resume after a kill is also in test_resume_exact.py
@pytest.mark.timeout(600)
def test_resume_after_sigkill_reaches_the_target_without_losing_history(tmp_path) -> None:
    """kill + --resume vs an uninterrupted run with the same seed: the same total timesteps, the same
    monitor rows (the killed process's rows after the resume point are cut, not duplicated; only the
    wall-clock ``t`` differs), bit-identical final weights (tests/test_resume_exact.py checks more)."""
    ref, out = tmp_path / "ref", tmp_path / "killed"
    p_ref = _start(ref, [0])
    p = _start(out, [0])
    ckpt = out / "ppo" / "0" / "checkpoints" / "model_2048_steps.zip"
    wait_for_file(ckpt, p, poll=0.05)
    p.send_signal(signal.SIGKILL)
    p.communicate(timeout=60)
    d = out / "ppo" / "0"
    m = json.loads((d / "manifest.json").read_text())
    assert m["status"] == "running" and not (d / "model.zip").exists()  # SIGKILL: no handler ran; the stale lock is taken over
    proc = _start(out, [0], "--resume")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert p_ref.wait(timeout=120) == 0
    m, m_ref = json.loads((d / "manifest.json").read_text()), json.loads((ref / "ppo" / "0" / "manifest.json").read_text())
    assert m["status"] == m_ref["status"] == "done" and m["steps_done"] == m_ref["steps_done"] == 4096 and m["resumed"] == 1

    def rows(run: Path) -> list[list[str]]:
        lines = (run / "monitor.csv").read_text().splitlines()
        assert lines[0].startswith("#") and lines[1].startswith("r,l,t") and sum(r.startswith("r,l,t") for r in lines) == 1
        return [r.split(",")[:2] + r.split(",")[3:] for r in lines[2:]]  # without t (wall clock)

    assert rows(d) == rows(ref / "ppo" / "0") and len(rows(d)) >= 4096 // (2 * 160)
    a, b = _weights(d / "model.zip"), _weights(ref / "ppo" / "0" / "model.zip")
    assert [x.shape for x in a] == [y.shape for y in b] and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
