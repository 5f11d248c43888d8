"""train.py / evaluate.py --backend ray: the same runs, weights and summary as the process backend; per-task failures kept apart."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from _helpers import two_seed_argv

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import train  # noqa: E402
from baselines.jobs import ray_backend  # noqa: E402
from baselines.learners.registry import load_model  # noqa: E402

TINY = two_seed_argv("ppo")


#: the whole module on one xdist worker (`--dist loadgroup`): one local Ray starts once, not once per worker
pytestmark = pytest.mark.xdist_group("ray_backend")


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module (the backends reuse a running Ray and leave it up); skip only if it cannot start here."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    try:
        ray_backend.start_ray(2, None)
    except Exception as exc:  # noqa: BLE001 - sandbox without the resources Ray needs
        pytest.skip(f"Ray cannot start in this sandbox: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    yield ray
    ray_backend.stop_ray()


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if "tb" not in p.parts)


# slow: two sweeps and two evaluations; the Ray task path stays in `make test` (the failing-task test below)
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_ray_sweep_gives_the_same_runs_weights_and_summary_as_processes(tmp_path, local_ray) -> None:
    proc, ray_out = tmp_path / "proc", tmp_path / "ray"
    assert train.main([*TINY, "--out", str(proc)]) == 0
    assert train.main([*TINY, "--out", str(ray_out), "--backend", "ray"]) == 0
    assert _files(proc) == _files(ray_out)  # same runs/<algo>/<seed> layout, checkpoints included
    for seed in (0, 1):
        a = load_model("ppo", proc / f"ppo/{seed}/model.zip").policy.state_dict()
        b = load_model("ppo", ray_out / f"ppo/{seed}/model.zip").policy.state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), f"seed {seed}: weights differ between backends"
        rows = [(proc if i == 0 else ray_out) / f"ppo/{seed}/monitor.csv" for i in (0, 1)]
        strip = [
            [",".join(c for j, c in enumerate(line.split(",")) if j != 2) for line in r.read_text().splitlines()[1:]] for r in rows
        ]  # drop wall time t
        assert strip[0] == strip[1]
        assert json.loads((ray_out / f"ppo/{seed}/manifest.json").read_text())["status"] == "done"
    # evaluate: each run as one Ray task gives the sequential summary exactly
    common = ["--runs", str(ray_out), "--episodes", "60", "--curve-episodes", "10", "--no-progress", "--profile", "paper"]
    assert evaluate.main([*common, "--out", str(tmp_path / "e_seq")]) == 0
    assert evaluate.main([*common, "--out", str(tmp_path / "e_ray"), "--backend", "ray", "--workers", "2"]) == 0
    s, r = (json.loads((tmp_path / n / "summary.json").read_text()) for n in ("e_seq", "e_ray"))
    s.pop("seconds"), r.pop("seconds")
    assert s == r and {p["name"] for p in r["policies"]} >= {"ppo/0", "ppo/1"}


#: The Ray part of the failing-task test, run in a fresh interpreter: a local Ray that dies with its driver (as
#: seen under load in an xdist worker after a long run of other tests) then fails this test, not the whole worker.
_FAILING_TASK_CHILD = """
import json, math, sys
sys.path.insert(0, sys.argv[1])
from baselines.jobs import ray_backend
from baselines.jobs.training import RunSpec, train_many
try:
    ray_backend.start_ray(2, None)
except Exception as exc:  # a sandbox without the resources Ray needs
    print(json.dumps({"skip": f"{type(exc).__name__}: {exc}".splitlines()[0]}))
    raise SystemExit(0)
out = ray_backend.run_tasks(math.sqrt, [4.0, -1.0, 9.0], ["a", "b", "c"], backend="ray", workers=2, progress=False)
spec = dict(algo="ppo", out=sys.argv[2], timesteps=512, n_envs=2, checkpoint_freq=256, progress=False, profile="paper")
bad = RunSpec(seed=1, config_path=sys.argv[2] + "/missing.yaml", **spec)
res = train_many([RunSpec(seed=0, **spec), bad], workers=2, backend="ray", raise_on_error=False)
ray_backend.stop_ray()
print(json.dumps({
    "results": [o.result for o in out], "errors": [o.error for o in out], "ok": [o.ok for o in out],
    "status": [r["status"] for r in res], "bad_error": res[1].get("error", ""),
}))
"""


# Slow: a local Ray's start-up is most of it (105 s with -n 2 beside mypy on 2 idle cores, the longest test of
# `make test`). `make test` keeps Ray's argument and address checks (tests/test_ray_security.py).
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_failing_task_reports_its_error_and_keeps_the_others(tmp_path) -> None:
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    proc = subprocess.run(
        [sys.executable, "-c", _FAILING_TASK_CHILD, str(ROOT), str(tmp_path)], capture_output=True, text=True, timeout=590
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    if "skip" in got:
        pytest.skip(f"Ray cannot start in this sandbox: {got['skip']}")
    assert got["results"] == [2.0, None, 3.0]
    assert got["errors"][1] == "ValueError: math domain error" and got["ok"][0] and got["ok"][2]
    assert got["status"] == ["done", "failed"] and (tmp_path / "ppo/0/model.zip").is_file()
    assert "missing.yaml" in got["bad_error"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--address", "127.0.0.1:6379"], "--address: only with --backend ray"),
        (["--backend", "ray", "--address", " "], "--address"),
    ],
)
def test_bad_backend_flags_exit_2_with_one_line(argv, needle, capsys) -> None:
    for main, extra in ((train.main, ["--algo", "ppo"]), (evaluate.main, [])):
        with pytest.raises(SystemExit) as exc:
            main([*extra, *argv])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err


def test_backend_ray_without_ray_says_to_install_the_extra(monkeypatch, capsys) -> None:
    monkeypatch.setattr(ray_backend, "ray_available", lambda: False)
    with pytest.raises(SystemExit) as exc:
        train.main(["--algo", "ppo", "--backend", "ray"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ray extra" in err
