"""Nothing lost (train.py / evaluate.py): atomic run folders with a manifest, locks, resume, SIGINT, robust scoring."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from _helpers import evaluate_argv

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import train  # noqa: E402
from baselines.jobs.runs import find_runs  # noqa: E402


def _ppo(timesteps: int, checkpoint_freq: int) -> list[str]:
    """``train.py`` arguments of a one-seed ppo run on 2 envs under the paper profile."""
    size = ["--timesteps", str(timesteps), "--n-envs", "2", "--checkpoint-freq", str(checkpoint_freq)]
    return ["--algo", "ppo", *size, "--no-progress", "--profile", "paper"]


SMALL = _ppo(512, 256)


def _train(out: Path, *extra: str) -> int:
    return train.main([*SMALL, "--out", str(out), *extra])


def _manifest(out: Path, algo: str = "ppo", seed: int = 0) -> dict:
    return json.loads((out / algo / str(seed) / "manifest.json").read_text())


def test_run_folder_has_a_manifest_and_refuses_to_be_overwritten(tmp_path, capsys) -> None:
    out = tmp_path / "runs"
    assert _train(out) == 0
    m = _manifest(out)
    assert m["status"] == "done" and m["steps_done"] == 512 and m["seed"] == 0 and m["package_version"]
    assert m["config"]["n_timesteps"] == 512 and m["config"]["profile"] == "paper"
    d = out / "ppo" / "0"
    assert not (d / ".lock").exists() and [p.name for p in (out / "ppo").iterdir()] == ["0"]  # no lock, no temporary folder left
    assert sorted(p.name for p in (d / "checkpoints").iterdir()) == ["model_0_steps.zip", "model_256_steps.zip", "model_512_steps.zip"]
    capsys.readouterr()
    for extra in ((), ("--resume",)):
        with pytest.raises(SystemExit) as exc:
            _train(out, *extra)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--overwrite" in err
    before = (d / "model.zip").stat().st_mtime_ns
    assert _train(out, "--overwrite") == 0
    assert (d / "model.zip").stat().st_mtime_ns != before and _manifest(out)["status"] == "done"


def test_a_live_lock_refuses_a_second_writer_and_a_stale_one_is_taken_over(tmp_path, capsys) -> None:
    out = tmp_path / "runs"
    assert _train(out) == 0
    d = out / "ppo" / "0"
    m = _manifest(out)
    m["status"] = "interrupted"
    (d / "manifest.json").write_text(json.dumps(m))
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (d / ".lock").write_text(str(sleeper.pid))
        capsys.readouterr()
        with pytest.raises(SystemExit) as exc:
            _train(out, "--resume")
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "locked" in err and str(sleeper.pid) in err
    finally:
        sleeper.kill()
        sleeper.wait(timeout=60)
    # the holder is gone: its lock is stale; resuming an interrupted run at its target finishes it
    assert _train(out, "--resume") == 0
    assert _manifest(out)["status"] == "done" and not (d / ".lock").exists()


def _tiny_ppo_config(tmp: Path) -> list[str]:
    """``--config`` of a ppo with 64-step rollouts per env (2 epochs, a 16x16 net): the real process's work is
    mostly its start-up, not its training."""
    cfg = yaml.safe_load((ROOT / "baselines" / "configs" / "ppo.yaml").read_text())
    cfg["hyperparams"].update(n_steps=64, batch_size=64, n_epochs=2, policy_kwargs={"net_arch": [16, 16]})
    path = tmp / "ppo_tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return ["--config", str(path)]


def _train_child(argv: list[str], stderr: Path) -> None:
    """The child: ``train.main(argv)`` as its exit code, its standard error into ``stderr``."""
    fd = os.open(stderr, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 2)
    sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115 - the child's stderr until it exits
    sys.exit(train.main(argv))


def test_sigint_saves_a_checkpoint_then_resume_appends_history_and_evaluate_scores_both(tmp_path) -> None:
    out = tmp_path / "runs"
    tiny = _tiny_ppo_config(tmp_path)
    stderr = tmp_path / "stderr.txt"
    # train.py in a child process with its own signal handling. Spawned, not forked: a forked child of the xdist
    # worker (torch's thread pools already running) deadlocked once inside torch's weight init, with no CPU used,
    # and the suite hung; spawning costs the child's imports (about 5 s). `python train.py` itself runs in
    # test_runs_kill.py and the learner smoke tests.
    child = mp.get_context("spawn").Process(target=_train_child, args=([*_ppo(200000, 128), *tiny, "--out", str(out)], stderr))
    child.start()
    ckpt = out / "ppo" / "0" / "checkpoints" / "model_128_steps.zip"
    deadline = time.time() + 120
    while not ckpt.exists() and child.is_alive() and time.time() < deadline:
        time.sleep(0.05)
    assert ckpt.exists() and child.pid is not None
    os.kill(child.pid, signal.SIGINT)
    child.join(timeout=300)  # generous: a loaded 2-core machine ran this 3x slower
    assert child.exitcode == 130 and "Traceback" not in stderr.read_text()
    m = _manifest(out)
    d = out / "ppo" / "0"
    assert m["status"] == "interrupted" and not (d / "model.zip").exists() and not (d / ".lock").exists()
    steps = m["steps_done"]
    assert steps >= 128 and (d / "checkpoints" / f"model_{steps}_steps.zip").is_file()
    rows_before = len((d / "monitor.csv").read_text().splitlines())

    # evaluate scores the interrupted run from its newest checkpoint; a broken folder is reported in one line
    (out / "ppo" / "7").mkdir()
    (out / "ppo" / "7" / "config.yaml").write_text("algo: ppo\n")
    problems: list[str] = []
    runs = find_runs(out, problems)
    assert [r.name for r in runs] == ["ppo/0"] and runs[0].status == "interrupted" and runs[0].model_path.name == f"model_{steps}_steps.zip"
    assert len(problems) == 1 and problems[0].startswith("ppo/7: skipped")
    ev = tmp_path / "eval"
    assert evaluate.main(evaluate_argv(out, ev, 20, 0)) == 0
    summary = json.loads((ev / "summary.json").read_text())
    row = {p["name"]: p for p in summary["policies"]}["ppo/0"]
    assert row["status"] == "interrupted" and row["model"] == f"model_{steps}_steps.zip"
    assert summary["complete"] and summary["problems"] == problems

    # resume to a target just past the checkpoint: monitor rows appended under one header, one TensorBoard run
    target = steps + 256
    assert train.main([*_ppo(target, 128), *tiny, "--out", str(out), "--resume"]) == 0
    m = _manifest(out)
    assert m["status"] == "done" and m["steps_done"] >= target and m["resumed"] == 1 and (d / "model.zip").is_file()
    lines = (d / "monitor.csv").read_text().splitlines()
    assert len(lines) >= rows_before and sum(1 for line in lines if line.startswith("r,l,t")) == 1
    assert [p.name for p in (d / "tb").iterdir()] == ["run_1"]
    assert yaml.safe_load((d / "config.yaml").read_text())["n_timesteps"] == target


def test_evaluate_checks_out_is_writable_before_any_work(tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit) as exc:
        evaluate.main(
            ["--runs", str(tmp_path / "none"), "--out", str(blocker / "eval"), "--episodes", "2", "--no-progress", "--profile", "paper"]
        )
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait(timeout=60)
    return p.pid  # exited and reaped: os.kill(pid, 0) finds nothing (unless recycled within the test)


def test_a_sigkilled_run_is_reported_interrupted_and_scored_from_its_last_checkpoint(tmp_path, capsys) -> None:
    """What a SIGKILL leaves (status running, the writer's lock, no model.zip), built by hand: train.py
    without --resume says in one line that the process is gone; evaluate.py marks the stale lock and
    scores the newest checkpoint; a lock from another host counts as live."""
    import socket

    out = tmp_path / "runs"
    assert _train(out) == 0
    d = out / "ppo" / "0"
    m = _manifest(out)
    assert m["resume_points"] and all((d / "resume" / f"model_{p['steps']}_steps.state").is_file() for p in m["resume_points"])
    m["status"] = "running"
    (d / "manifest.json").write_text(json.dumps(m))
    (d / "model.zip").unlink()
    pid = _dead_pid()
    (d / ".lock").write_text(json.dumps({"pid": pid, "host": socket.gethostname(), "started": "2026-01-01T00:00:00Z", "proc_start": None}))
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        _train(out)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert (
        len(err.splitlines()) == 1
        and "interrupted" in err
        and f"process {pid} is gone" in err
        and "--resume" in err
        and "--overwrite" in err
    )
    ev = tmp_path / "eval"
    args = ["--runs", str(out), "--out", str(ev), "--episodes", "4", "--curve-episodes", "0", "--no-progress", "--profile", "paper"]
    assert evaluate.main([*args, "--no-plots"]) == 0
    row = {p["name"]: p for p in json.loads((ev / "summary.json").read_text())["policies"]}["ppo/0"]
    assert row["status"] == "interrupted (stale lock)" and row["model"] == "model_512_steps.zip"
    # a lock written on another machine cannot be checked from here: treated as live (refused, shown running)
    (d / ".lock").write_text(json.dumps({"pid": pid, "host": "elsewhere.invalid", "started": "2026-01-01T00:00:00Z"}))
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        _train(out, "--resume")
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "locked" in err and "elsewhere.invalid" in err
    assert find_runs(out)[0].status == "running"
    # back on this host, the stale lock is taken over by --resume, which finishes the run
    (d / ".lock").write_text(str(pid))  # the bare-pid format of older runs
    assert _train(out, "--resume") == 0
    assert _manifest(out)["status"] == "done" and not (d / ".lock").exists()


def test_a_resume_point_missing_its_state_file_is_ignored(tmp_path) -> None:
    """The newest pair without its .state file is skipped: --resume goes back to the previous one (here step 0,
    before any env reset) and still ends on the uninterrupted run's weights, with monitor.csv cut back and regrown."""
    import torch

    from baselines.learners.registry import load_model

    out = tmp_path / "runs"
    assert _train(out) == 0
    d = out / "ppo" / "0"
    before = {k: v.clone() for k, v in load_model("ppo", d / "model.zip").policy.state_dict().items()}
    monitor = (d / "monitor.csv").read_text().splitlines()
    m = _manifest(out)
    assert [p["steps"] for p in m["resume_points"]] == [0, 512]
    (d / "resume" / "model_512_steps.state").unlink()
    m["status"] = "interrupted"
    (d / "manifest.json").write_text(json.dumps(m))
    assert _train(out, "--resume") == 0
    m = _manifest(out)
    assert m["resume_from"] == 0 and m["status"] == "done" and m["steps_done"] == 512
    after = load_model("ppo", d / "model.zip").policy.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    rows = (d / "monitor.csv").read_text().splitlines()
    assert len(rows) == len(monitor) and [r.split(",")[:2] for r in rows[2:]] == [r.split(",")[:2] for r in monitor[2:]]
