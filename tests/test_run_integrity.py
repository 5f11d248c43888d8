"""Run-folder integrity: the manifest records the SHA-256 of every file it vouches for; a damaged run
(unreadable manifest, a file that does not match) is reported ``damaged`` by ``evaluate.py`` and refused by
``train.py --resume`` in one line; ``--overwrite`` replaces it."""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _helpers import TINY_RUN_ARGV  # noqa: E402

import evaluate  # noqa: E402
import train  # noqa: E402
from baselines.jobs.resume import pair_paths  # noqa: E402
from baselines.jobs.runs import damage, find_runs  # noqa: E402

#: on the xdist worker of the other users of the session's ``tiny_trained_runs`` (tests/conftest.py): the tiny run
#: is trained once, not once per worker (`--dist loadgroup`)
pytestmark = pytest.mark.xdist_group("tiny_trained_runs")

SMALL = TINY_RUN_ARGV


@pytest.fixture
def trained(tiny_trained_runs) -> Path:
    """The shared tiny run (tests/conftest.py); never written to."""
    return tiny_trained_runs


@pytest.fixture
def run(trained, tmp_path) -> Path:
    """A copy of the trained run, marked interrupted (so --resume would continue it)."""
    out = tmp_path / "runs"
    shutil.copytree(trained, out)
    d = out / "ppo" / "0"
    m = json.loads((d / "manifest.json").read_text())
    m["status"] = "interrupted"
    (d / "manifest.json").write_text(json.dumps(m))
    return d


def test_the_manifest_holds_the_sha256_of_every_model_checkpoint_and_resume_file(trained) -> None:
    d = trained / "ppo" / "0"
    files = json.loads((d / "manifest.json").read_text())["files"]
    on_disk = [d / "model.zip", *(d / "checkpoints").iterdir(), *(d / "resume").iterdir()]
    assert sorted(files) == sorted(p.relative_to(d).as_posix() for p in on_disk)
    for p in on_disk:
        assert files[p.relative_to(d).as_posix()] == hashlib.sha256(p.read_bytes()).hexdigest()
    assert damage(d) is None


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _truncate_manifest(d: Path) -> None:
    text = (d / "manifest.json").read_text()
    (d / "manifest.json").write_text(text[: len(text) // 2])


DAMAGES = {
    "manifest truncated": _truncate_manifest,
    "checkpoint flipped": lambda d: _flip(d / "checkpoints" / "model_256_steps.zip"),
    "resume state flipped": lambda d: _flip(pair_paths(d, 512)[1]),
}


@pytest.mark.parametrize("how", list(DAMAGES))
def test_a_damaged_run_is_refused_by_resume_in_one_line_and_overwrite_replaces_it(run, how, capsys) -> None:
    DAMAGES[how](run)
    out = run.parent.parent
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        train.main([*SMALL, "--out", str(out), "--resume"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "damaged" in err and "--overwrite" in err
    problems: list[str] = []
    assert find_runs(out, problems) == []
    assert len(problems) == 1 and problems[0].startswith("ppo/0: damaged")
    assert train.main([*SMALL, "--out", str(out), "--overwrite"]) == 0
    assert damage(run) is None and json.loads((run / "manifest.json").read_text())["status"] == "done"


def test_evaluate_reports_a_damaged_run_as_a_problem_line_and_scores_it_not(run, tmp_path) -> None:
    _truncate_manifest(run)
    out = tmp_path / "eval"
    argv = ["--runs", str(run.parent.parent), "--out", str(out), "--episodes", "20", "--curve-episodes", "0", "--no-progress", "--no-plots"]
    assert evaluate.main([*argv, "--profile", "paper"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "ppo/0" not in [p["name"] for p in summary["policies"]]
    assert [p for p in summary["problems"] if p.startswith("ppo/0")][0].startswith("ppo/0: damaged, manifest.json unreadable")
