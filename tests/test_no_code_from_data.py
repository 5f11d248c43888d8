"""Nothing in a run folder runs code: crafted pickles in ``model.zip`` and in a resume state create no marker file.

Each crafted file holds a pickle whose unpickling opens (creates) a marker file. The positive
control loads the crafted zip with SB3's own ``load`` and sees the marker appear, so the crafted
files really would run code; ``evaluate.py`` and ``train.py --resume`` must never create it.
"""

from __future__ import annotations

import base64
import builtins
import io
import json
import pickle
import shutil
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _helpers import TINY_RUN_ARGV  # noqa: E402

import evaluate  # noqa: E402
import train  # noqa: E402
from baselines.jobs.codefree import sha256_file  # noqa: E402
from baselines.jobs.resume import pair_paths  # noqa: E402

#: on the xdist worker of the other users of the session's ``tiny_trained_runs`` (tests/conftest.py): the tiny run
#: is trained once, not once per worker (`--dist loadgroup`)
pytestmark = pytest.mark.xdist_group("tiny_trained_runs")

SMALL = TINY_RUN_ARGV


class _Opens:
    """Unpickling this calls ``open(path, "w")``: the marker file appears."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self) -> tuple:
        return (builtins.open, (self.path, "w"))


def _evil(marker: Path) -> bytes:
    return pickle.dumps(_Opens(marker))


def _replace_member(zpath: Path, name: str, payload: bytes) -> None:
    """Rewrite ``zpath`` with the member ``name`` replaced by ``payload``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(zpath) as src, zipfile.ZipFile(buf, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, payload if item.filename == name else src.read(item.filename))
    zpath.write_bytes(buf.getvalue())


def _evil_data(marker: Path) -> bytes:
    """An SB3 ``data`` member whose ``policy_class`` entry is a crafted cloudpickle (SB3 deserialises it on ``load``)."""
    return json.dumps({"policy_class": {":type:": "<class 'type'>", ":serialized:": base64.b64encode(_evil(marker)).decode()}}).encode()


def _vouch(run: Path, *files: Path) -> None:
    """Record the crafted files' checksums in the manifest, as an attacker who also edits the manifest would."""
    m = json.loads((run / "manifest.json").read_text())
    if "files" in m:
        for f in files:
            m["files"][str(f.relative_to(run))] = sha256_file(f)
    (run / "manifest.json").write_text(json.dumps(m))


@pytest.fixture
def trained(tiny_trained_runs) -> Path:
    """The shared tiny run (tests/conftest.py); never written to."""
    return tiny_trained_runs


@pytest.fixture
def runs(trained, tmp_path) -> Path:
    out = tmp_path / "runs"
    shutil.copytree(trained, out)
    return out


def test_the_crafted_zip_would_run_code_under_sb3_load(runs, tmp_path) -> None:
    """Positive control: the crafted ``data`` member does run code when the zip is unpickled."""
    from baselines.learners.registry import load_model

    marker = tmp_path / "marker"
    zpath = runs / "ppo" / "0" / "model.zip"
    _replace_member(zpath, "data", _evil_data(marker))
    with pytest.raises(Exception):  # noqa: B017 - the open file object is no policy class: load fails after running the code
        load_model("ppo", zpath)
    assert marker.exists()


def test_evaluate_scores_a_crafted_zip_from_its_weights_without_running_its_pickles(runs, tmp_path, capsys) -> None:
    marker = tmp_path / "marker"
    run = runs / "ppo" / "0"
    for z in [run / "model.zip", *sorted((run / "checkpoints").glob("*.zip"))]:
        _replace_member(z, "data", _evil_data(marker))
        _vouch(run, z)
    out = tmp_path / "eval"
    argv = ["--runs", str(runs), "--out", str(out), "--episodes", "20", "--curve-episodes", "4", "--no-progress", "--profile", "paper"]
    assert evaluate.main([*argv, "--no-plots"]) == 0
    assert not marker.exists()
    summary = json.loads((out / "summary.json").read_text())
    assert "ppo/0" in [p["name"] for p in summary["policies"]] and summary["learning_curves"]


def test_evaluate_refuses_weights_that_are_a_pickle_in_one_problem_line(runs, tmp_path, capsys) -> None:
    marker = tmp_path / "marker"
    run = runs / "ppo" / "0"
    _replace_member(run / "model.zip", "policy.pth", _evil(marker))
    _vouch(run, run / "model.zip")
    out = tmp_path / "eval"
    argv = ["--runs", str(runs), "--out", str(out), "--episodes", "20", "--curve-episodes", "0", "--no-progress", "--profile", "paper"]
    assert evaluate.main([*argv, "--no-plots"]) == 0
    assert not marker.exists()
    summary = json.loads((out / "summary.json").read_text())
    assert "ppo/0" not in [p["name"] for p in summary["policies"]]
    (line,) = [p for p in summary["problems"] if p.startswith("ppo/0")]
    assert "policy.pth" in line and "--trust-pickles" in line and "\n" not in line


def _interrupt(run: Path) -> None:
    m = json.loads((run / "manifest.json").read_text())
    m["status"] = "interrupted"
    (run / "manifest.json").write_text(json.dumps(m))


def test_resume_refuses_a_pickled_state_in_one_line_and_runs_none_of_it(runs, tmp_path, capsys) -> None:
    marker = tmp_path / "marker"
    run = runs / "ppo" / "0"
    _interrupt(run)
    state = pair_paths(run, 512)[1]
    state.write_bytes(_evil(marker))
    _vouch(run, state)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        train.main([*SMALL, "--out", str(runs), "--resume"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and state.name in err and "--trust-pickles" in err
    assert not marker.exists()


def test_resume_from_a_zip_with_crafted_data_reads_only_its_weights(runs, tmp_path) -> None:
    marker = tmp_path / "marker"
    run = runs / "ppo" / "0"
    _interrupt(run)
    for steps in (0, 512):
        z = pair_paths(run, steps)[0]
        _replace_member(z, "data", _evil_data(marker))
        _vouch(run, z)
    assert train.main([*SMALL, "--out", str(runs), "--resume"]) == 0
    assert not marker.exists()
    assert json.loads((run / "manifest.json").read_text())["status"] == "done"
