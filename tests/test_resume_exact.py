"""``train.py --resume`` after SIGKILL (or SIGINT) reproduces the uninterrupted run exactly.

Per algorithm: an uninterrupted run, and a run with the same seed and total timesteps that is
killed (a forked child process, SIGKILL or SIGINT shortly after a resume point after a few rollouts
exists, so the kill lands mid-rollout) and then resumed. Compared: every policy parameter
(``torch.equal``), the algorithm's own state at the end (multipliers, cost critic), the monitor
CSV rows (all columns but the wall-clock ``t``), and the TensorBoard scalars (all tags but the
wall-clock ``time/fps``). Tiny rollouts (2 envs x 32 steps) keep each case a few seconds.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import signal
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train  # noqa: E402
from baselines.jobs.resume import load_state, pair_paths  # noqa: E402
from baselines.learners.registry import load_model  # noqa: E402

ROLLOUT = 64  # 2 envs x n_steps 32
TOTAL = 8 * ROLLOUT  # one 160-step episode per env (rollout 5), crossed by the resumed part
KILL_AFTER = 2 * ROLLOUT  # kill shortly after this resume point exists (6 rollouts, about 0.6 s, remain)


def _config(tmp: Path, algo: str) -> Path:
    cfg = yaml.safe_load((ROOT / "baselines" / "configs" / f"{algo}.yaml").read_text())
    cfg["hyperparams"].update(n_steps=32, batch_size=32, n_epochs=2, policy_kwargs={"net_arch": [16, 16]})
    if algo == "ppo-lagrangian":
        cfg["learner"].update(cost_vf_epochs=2, cost_vf_net_arch=[16, 16])
    path = tmp / f"{algo}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _argv(algo: str, config: Path, out: Path) -> list[str]:
    return [
        "--algo",
        algo,
        "--config",
        str(config),
        "--timesteps",
        str(TOTAL),
        "--n-envs",
        "2",
        "--checkpoint-freq",
        str(2 * ROLLOUT),
        "--no-progress",
        "--profile",
        "paper",
        "--seeds",
        "3",
        "--out",
        str(out),
    ]


def _train_child(argv: list[str]) -> None:
    sys.exit(train.main(argv))


def _kill_once_resumable(argv: list[str], run: Path, sig: int) -> None:
    """Run ``train.py`` in a spawned child and signal it shortly after the resume point at ``KILL_AFTER`` steps exists.

    Spawned, not forked: a forked child of a test process whose torch thread pools run can deadlock inside torch
    (seen once in test_runs.py's SIGINT test, which then hung the suite); spawning costs the child's imports.
    """
    child = mp.get_context("spawn").Process(target=_train_child, args=(argv,))
    child.start()
    marker = pair_paths(run, KILL_AFTER)[1]
    deadline = time.time() + 120
    while not marker.exists() and child.is_alive() and time.time() < deadline:
        time.sleep(0.002)
    time.sleep(0.1)  # into a later rollout (about 0.1 s each here)
    assert child.pid is not None
    os.kill(child.pid, sig)
    child.join(timeout=120)
    assert child.exitcode == (-signal.SIGKILL if sig == signal.SIGKILL else 130), child.exitcode
    status = json.loads((run / "manifest.json").read_text())["status"]
    assert status == ("running" if sig == signal.SIGKILL else "interrupted"), "the run ended before the signal"


def _monitor_rows(run: Path) -> list[dict[str, str]]:
    with (run / "monitor.csv").open() as fh:
        header = fh.readline()
        assert header.startswith("#")
        rows = list(csv.DictReader(fh))
    for r in rows:
        del r["t"]  # wall clock
    return rows


def _tb_scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    dirs = [p for p in (run / "tb").iterdir()]
    assert [p.name for p in dirs] == ["run_1"]
    acc = EventAccumulator(str(dirs[0]), size_guidance={"scalars": 0})
    acc.Reload()
    return {
        tag: [(e.step, e.value if e.value == e.value else "nan") for e in acc.Scalars(tag)]
        for tag in acc.Tags()["scalars"]
        if tag != "time/fps"
    }


# ppo-certificate carries PPO's whole resume state and more (its extended training loop), and ppo-lagrangian its
# multiplier and the SIGINT path; plain ppo and ppo-penalty (a reward wrapper around PPO) add nothing to resume, so
# `make test-all` runs them (8 s of the fast suite).
CASES = [
    pytest.param("ppo", signal.SIGKILL, marks=pytest.mark.slow),
    pytest.param("ppo-penalty", signal.SIGKILL, marks=pytest.mark.slow),
    ("ppo-certificate", signal.SIGKILL),
    ("ppo-lagrangian", signal.SIGINT),
]


@pytest.mark.parametrize(("algo", "sig"), CASES)
def test_resume_after_a_kill_gives_the_uninterrupted_weights_monitor_and_tensorboard(tmp_path, algo, sig) -> None:
    config = _config(tmp_path, algo)
    ref_out, out = tmp_path / "ref", tmp_path / "killed"
    ref, run = ref_out / algo / "3", out / algo / "3"
    assert train.main(_argv(algo, config, ref_out)) == 0  # first: it also warms up the imports the forked child inherits
    _kill_once_resumable(_argv(algo, config, out), run, sig)
    assert train.main([*_argv(algo, config, out), "--resume"]) == 0

    m = json.loads((run / "manifest.json").read_text())
    assert m["status"] == "done" and m["steps_done"] == TOTAL and m["resumed"] == 1 and m["resume_from"] >= KILL_AFTER - ROLLOUT
    a, b = load_model(algo, run / "model.zip"), load_model(algo, ref / "model.zip")
    pa, pb = dict(a.policy.named_parameters()), dict(b.policy.named_parameters())
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    # the algorithm's own state at the end (not in model.zip's parameters): the final resume points
    sa, sb = load_state(pair_paths(run, TOTAL)[1])["algo"], load_state(pair_paths(ref, TOTAL)[1])["algo"]
    assert sa.keys() == sb.keys()
    if algo == "ppo-lagrangian":
        assert torch.equal(sa["multiplier"], sb["multiplier"]) and float(sa["multiplier"]) != pytest.approx(0.001)  # it moved
        assert all(torch.equal(sa["cost_critic"][k], sb["cost_critic"][k]) for k in sb["cost_critic"])
    if algo == "ppo-certificate":
        assert sa["cert_lambda"] == sb["cert_lambda"] and sa["cert_lambda"] != 1.0  # the dual moved
    # no duplicated or missing history
    rows, rows_ref = _monitor_rows(run), _monitor_rows(ref)
    assert len(rows_ref) >= TOTAL // (2 * 160) and rows == rows_ref  # paper profile: 160-step episodes
    tb, tb_ref = _tb_scalars(run), _tb_scalars(ref)
    assert tb.keys() == tb_ref.keys() and "train/loss" in tb
    for tag in tb_ref:
        assert tb[tag] == tb_ref[tag], tag
    if sig == signal.SIGKILL:  # SIGINT adds its resume point to the checkpoints (what evaluate.py scores)
        assert sorted(p.name for p in (run / "checkpoints").iterdir()) == sorted(p.name for p in (ref / "checkpoints").iterdir())


def test_purge_tensorboard_drops_later_steps_and_a_torn_record(tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from torch.utils.tensorboard import SummaryWriter

    from baselines.jobs.resume import purge_tensorboard

    w = SummaryWriter(str(tmp_path))
    for step in range(1, 6):
        w.add_scalar("x", float(step), step)
    w.close()
    (path,) = tmp_path.glob("events.out.tfevents.*")
    with path.open("ab") as fh:  # a record cut by a kill: a length header announcing more bytes than follow
        fh.write((1000).to_bytes(8, "little") + b"\0\0\0\0" + b"partial")
    assert purge_tensorboard(tmp_path, 3) == 2
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    assert [(e.step, e.value) for e in acc.Scalars("x")] == [(1, 1.0), (2, 2.0), (3, 3.0)]
    assert not path.read_bytes().endswith(b"partial")
