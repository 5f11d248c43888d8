"""Budget and progress of the oracle's B&B: the gap at a limit, progress reports, and a checkpoint that a solve resumes
from to the same certified result, without bounding a finished node again (docs/oracle.md, "Budget, progress and
resuming")."""

from __future__ import annotations

import io
import json
import math
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
from _helpers import run_codesign as run

from sddc_gym.codesign import mccormick as mc
from sddc_gym.codesign import random_instance, solve
from sddc_gym.codesign.budget import Budget
from sddc_gym.codesign.checkpoint import Checkpoint, Progress, ProgressPrinter, load_checkpoint

GAP = 1e-4


def _inst():
    """A random next_state instance whose McCormick B&B takes some 200 nodes (a few seconds)."""
    return random_instance(4, 3, 3, 1, tightness=0.5, norm="next_state")


class _CountBounds:
    """Counts the node LPs (every McCormickModel.bound call, strong branching's included)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls = 0
        orig = mc.McCormickModel.bound

        def spy(model, node, budget):
            self.calls += 1
            return orig(model, node, budget)

        monkeypatch.setattr(mc.McCormickModel, "bound", spy)


def _same_answer(a, b) -> None:
    assert a.status == b.status
    assert a.cost == b.cost and a.lower_bound == b.lower_bound and a.nodes == b.nodes
    assert np.array_equal(a.forklift_policy, b.forklift_policy) and np.array_equal(a.power_policy, b.power_policy)


def test_interrupted_then_resumed_solve_equals_the_uninterrupted_one(monkeypatch, tmp_path):
    inst = _inst()
    lps = _CountBounds(monkeypatch)
    full = solve(inst, rel_gap=GAP)
    full_lps = lps.calls
    assert full.status == "optimal" and full.nodes > 20
    # interrupted: a node limit half way, saving every 7 nodes
    lps.calls = 0
    path = tmp_path / "ck.npz"
    ckpt = Checkpoint(path, every_seconds=math.inf, every_nodes=7)
    part = solve(inst, rel_gap=GAP, max_nodes=full.nodes // 2, checkpoint=ckpt)
    part_lps = lps.calls
    assert part.status == "limit" and part.stop_reason.startswith("nodes:")
    assert ckpt.saves > 2  # periodic saves (about one per 7 nodes) plus the final one
    saved = load_checkpoint(path)
    assert saved.meta["nodes"] == part.nodes and saved.meta["open_nodes"] > 0
    # resumed: continues to the same certified answer, bounding only the nodes not yet bounded
    lps.calls = 0
    res = solve(inst, rel_gap=GAP, resume=saved)
    assert res.info["resumed_nodes"] == part.nodes
    assert part_lps + lps.calls == full_lps  # no node LP done twice, none skipped
    _same_answer(res, full)
    assert res.history == full.history
    assert inst.is_certified(res.forklift_policy, res.power_policy)
    assert res.gap <= max(1e-6, GAP * abs(res.cost))


def test_checkpoint_file_holds_plain_arrays_and_refuses_other_settings(tmp_path):
    inst = _inst()
    path = tmp_path / "ck.npz"
    solve(inst, rel_gap=GAP, max_nodes=5, checkpoint=Checkpoint(path, every_seconds=math.inf))
    with zipfile.ZipFile(path) as z:
        assert all(n.endswith(".npy") for n in z.namelist())
    with np.load(path, allow_pickle=False) as z:  # loads without pickle: data only
        assert all(z[k].dtype != object for k in z.files)
    saved = load_checkpoint(path)
    for kwargs, field in (
        ({"rel_gap": 1e-3}, "rel_gap"),
        ({"abs_gap": 1e-5, "rel_gap": GAP}, "abs_gap"),
        ({"rel_gap": GAP, "flow_rows": False}, "options"),
    ):
        with pytest.raises(ValueError, match=field):
            solve(inst, resume=saved, **kwargs)
    other = random_instance(4, 3, 3, 2, tightness=0.5, norm="next_state")
    with pytest.raises(ValueError, match="another instance"):
        solve(other, rel_gap=GAP, resume=saved)
    with pytest.raises(ValueError, match="only method 'mccormick'"):
        solve(inst, method="ggp", rel_gap=GAP, resume=saved)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(bad)


def test_limit_reports_bound_incumbent_and_gap():
    """At a node or time limit the answer is the incumbent with a certified bound and the gap, never a bare failure."""
    inst = _inst()
    full = solve(inst, rel_gap=GAP)
    clock = iter(range(10**9))  # one second per reading: the deadline falls at a fixed reading, whatever the load
    for res in (
        solve(inst, rel_gap=GAP, max_nodes=3),
        solve(inst, rel_gap=GAP, budget=Budget(40.0, clock=lambda: float(next(clock)))),
    ):
        assert res.status == "limit" and res.stop_reason
        assert res.cost is not None and inst.is_certified(res.forklift_policy, res.power_policy)
        assert res.lower_bound <= full.cost + 1e-9 <= res.cost + 1e-9  # the bound and the incumbent bracket the optimum
        assert res.gap == pytest.approx(res.cost - res.lower_bound) and res.gap > 0


def test_progress_reports_track_the_search_and_the_printer_throttles():
    inst = _inst()
    now = [0.0]

    def clock() -> float:  # advances 0.25 s per reading
        now[0] += 0.25
        return now[0]

    reports: list[Progress] = []
    res = solve(inst, rel_gap=GAP, budget=Budget(math.inf, clock=clock), on_progress=reports.append)
    assert len(reports) > 10
    nodes = [p.nodes for p in reports]
    assert nodes == sorted(nodes) and nodes[-1] <= res.nodes
    assert all(p.bound <= p.incumbent and p.gap == pytest.approx(p.incumbent - p.bound) for p in reports)
    assert np.all(np.diff([p.bound for p in reports]) >= -1e-12)  # best-first: the bound never falls
    assert reports[-1].incumbent >= res.cost - 1e-12
    out = io.StringIO()
    printer = ProgressPrinter(out, every=5.0)
    for p in reports:
        printer(p)
    # independently: a line whenever 5 s passed since the previous line
    expected, last = 0, 0.0
    for p in reports:
        if p.elapsed - last >= 5.0:
            expected, last = expected + 1, p.elapsed
    lines = out.getvalue().splitlines()
    assert len(lines) == expected == printer.lines > 0
    assert all(line.startswith("bnb: nodes ") and " gap " in line and " elapsed " in line for line in lines)


def test_cli_quiet_flags_and_bad_resume(tmp_path):
    inst_file = tmp_path / "i.json"
    _inst().to_json(inst_file)
    ck = tmp_path / "ck.npz"
    r = run("solve", inst_file, "--json", "--max-nodes", "4", "--checkpoint", ck)
    assert r.returncode == 0 and r.stderr == "" and ck.is_file()
    r = run("solve", inst_file, "--json", "--gap", "1e-3", "--resume", ck)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "rel_gap" in r.stderr
    r = run("solve", inst_file, "--json", "--resume", tmp_path / "missing.npz")
    assert r.returncode == 2 and "file not found" in r.stderr
    r = run("solve", inst_file, "--json", "--checkpoint", tmp_path / "no" / "ck.npz")
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sigkilled_cli_solve_resumes_to_the_same_certified_result(tmp_path):
    inst_file = tmp_path / "i.json"
    _inst().to_json(inst_file)
    base = [sys.executable, "-m", "sddc_gym.codesign", "solve", str(inst_file), "--gap", str(GAP), "--json"]
    full = json.loads(subprocess.run(base, capture_output=True, text=True, timeout=240, check=True).stdout)
    ck = tmp_path / "ck.npz"
    proc = subprocess.Popen([*base, "--checkpoint", str(ck), "--checkpoint-every", "0.05"], stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240  # a safety stop, not a timing assertion
        while not ck.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert ck.exists()
    saved = load_checkpoint(ck).meta["nodes"]
    out = json.loads(subprocess.run([*base, "--resume", str(ck)], capture_output=True, text=True, timeout=240, check=True).stdout)
    assert out["status"] == full["status"] == "optimal"
    assert out["cost"] == full["cost"] and out["lower_bound"] == full["lower_bound"] and out["nodes"] == full["nodes"]
    assert 0 < saved < full["nodes"]  # killed during the B&B
    assert out["resumed_nodes"] == saved  # the nodes before the kill were not bounded again
