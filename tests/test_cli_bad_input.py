"""Bad input to train.py / evaluate.py: one ``prog: error: ...`` line on stderr, exit 2, no traceback;
a broken run folder is reported in one line and the other runs are still scored."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import train  # noqa: E402

TINY = ["--algo", "ppo", "--timesteps", "64", "--n-envs", "2", "--no-progress", "--profile", "paper"]
EVAL = ["--episodes", "4", "--curve-episodes", "0", "--no-progress", "--no-plots", "--profile", "paper"]


def _one_error_line(capsys, prog: str, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{prog}: error: ") and "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _config_cases(tmp: Path) -> dict[str, tuple[Path, str]]:
    (tmp / "adir").mkdir()
    (tmp / "bad.yaml").write_text("algo: ppo\nhyperparams: [1, 2\n")
    (tmp / "list.yaml").write_text("- 1\n- 2\n")
    (tmp / "hlist.yaml").write_text("algo: ppo\nhyperparams: [1]\n")
    (tmp / "htype.yaml").write_text("algo: ppo\nhyperparams:\n  n_steps: abc\n")
    (tmp / "hkw.yaml").write_text("algo: ppo\nhyperparams:\n  no_such_keyword: 1\n")
    (tmp / "binary.yaml").write_bytes(b"\x80\x81\xff\xfe")
    return {
        "directory": (tmp / "adir", "folder"),
        "missing": (tmp / "missing.yaml", "not found"),
        "malformed": (tmp / "bad.yaml", "not valid YAML"),
        "not a mapping": (tmp / "list.yaml", "mapping"),
        "hyperparams a list": (tmp / "hlist.yaml", "hyperparams"),
        "hyperparam of a wrong type": (tmp / "htype.yaml", "hyperparams"),
        "unknown hyperparam": (tmp / "hkw.yaml", "no_such_keyword"),
        "binary": (tmp / "binary.yaml", "text"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "directory",
        "missing",
        "malformed",
        "not a mapping",
        "hyperparams a list",
        "hyperparam of a wrong type",
        "unknown hyperparam",
        "binary",
    ],
)
def test_train_bad_config_is_one_line_exit_2(case, tmp_path, capsys) -> None:
    path, needle = _config_cases(tmp_path)[case]
    with pytest.raises(SystemExit) as exc:
        train.main([*TINY, "--config", str(path), "--out", str(tmp_path / "runs")])
    assert exc.value.code == 2
    _one_error_line(capsys, "train.py", "config", needle)
    assert not (tmp_path / "runs" / "ppo").exists()  # refused before any run folder


@pytest.mark.parametrize("prog", ["train.py", "evaluate.py"])
@pytest.mark.parametrize("where", ["proc", "under a file"])
def test_unwritable_out_is_one_line_exit_2(prog, where, tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = "/proc/sddc-gym-test/x" if where == "proc" else str(blocker / "out")
    main, argv = (train.main, TINY) if prog == "train.py" else (evaluate.main, [*EVAL, "--runs", str(tmp_path / "none")])
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", out])
    assert exc.value.code == 2
    _one_error_line(capsys, prog, "--out")


#: Bad flags and their values; the one error line names the first word, the flag.
BAD_FLAGS = {
    "train.py": [
        ["--timesteps", "-5"],
        ["--timesteps", "abc"],
        ["--seeds", "-1"],
        ["--seeds", "0", "0"],
        ["--workers", "0"],
        ["--n-envs", "0"],
        ["--checkpoint-freq", "-1"],
        ["--T", "nan"],
        ["--T", "inf"],
        ["--T", "0"],
        ["--T", "-0.1"],
        ["--algo", "nope"],
        ["--resume", "--overwrite"],
    ],
    "evaluate.py": [
        ["--episodes", "0"],
        ["--episodes", "1"],
        ["--episodes", "x"],
        ["--T", "nan"],
        ["--T", "0"],
        ["--workers", "0"],
        ["--batch", "0"],
        ["--seed", "-1"],
        ["--curve-episodes", "-3"],
    ],
}


@pytest.mark.parametrize("prog,extra", [(prog, extra) for prog, cases in BAD_FLAGS.items() for extra in cases])
def test_bad_flags_are_one_line_exit_2(prog, extra, tmp_path, capsys) -> None:
    if prog == "train.py":
        main, argv = train.main, [*TINY, "--out", str(tmp_path / "runs")]
    else:
        main, argv = evaluate.main, [*EVAL, "--runs", str(tmp_path / "none"), "--out", str(tmp_path / "eval")]
    with pytest.raises(SystemExit) as exc:
        main([*argv, *extra])
    assert exc.value.code == 2
    _one_error_line(capsys, prog, extra[0])


def test_evaluate_reports_each_broken_run_in_one_line_and_scores_the_others(tmp_path, capsys) -> None:
    runs = tmp_path / "runs"
    assert train.main([*TINY, "--out", str(runs)]) == 0
    good = runs / "ppo" / "0"
    broken = {
        1: "algo: ppo\n T: [\n",  # malformed YAML
        2: "- a list\n",  # not a mapping
        3: None,  # T not a number
        4: None,  # obs mode the model was not trained in (a torch shape error if not caught)
        5: None,  # unknown obs mode
    }
    for seed, text in broken.items():
        d = runs / "ppo" / str(seed)
        shutil.copytree(good, d)
        cfg = (d / "config.yaml").read_text()
        if text is None:
            text = {
                3: cfg.replace("\nT: ", "\nT: abc #"),
                4: cfg.replace("obs_mode: forklift", "obs_mode: full"),
                5: cfg.replace("obs_mode: forklift", "obs_mode: weird"),
            }[seed]
        (d / "config.yaml").write_text(text)
    capsys.readouterr()
    ev = tmp_path / "eval"
    assert evaluate.main([*EVAL, "--runs", str(runs), "--out", str(ev)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    summary = json.loads((ev / "summary.json").read_text())
    assert [p["name"] for p in summary["policies"] if p.get("kind") == "run"] == ["ppo/0"]
    problems = summary["problems"]
    assert sorted(p.split(":")[0] for p in problems) == [f"ppo/{s}" for s in sorted(broken)]
    assert all("\n" not in p and p in err for p in problems)
    by_run = {p.split(":")[0]: p for p in problems}
    assert "unreadable" in by_run["ppo/1"] and "mapping" in by_run["ppo/2"] and "T must be" in by_run["ppo/3"]
    assert "obs_mode full" in by_run["ppo/4"] and "shapes cannot be multiplied" not in by_run["ppo/4"]
    assert "weird" in by_run["ppo/5"]
