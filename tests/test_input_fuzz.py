"""Every input checked before any work, one place per kind (issue: "nothing runs that you did not ask for").

Hostile cases (instance files, CLI arguments, env actions, exit codes), then a Hypothesis harness over the
same three kinds: every generated input gets a correct result (judged by an independent rule written here)
or one line naming the field, never a traceback or a hang. The harness is derandomized (same cases every
run) with explicit ``max_examples`` and ``deadline=None``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import train  # noqa: E402
from sddc_gym.codesign import paper_instance  # noqa: E402
from sddc_gym.codesign.cli import main as codesign_main  # noqa: E402
from sddc_gym.envs import ArmForkliftEnv  # noqa: E402
from sddc_gym.files import MAX_JSON_BYTES  # noqa: E402

SEED_MAX = 2**32 - 1
FUZZ = settings(
    max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)


def _solve(path: Path, *extra: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = codesign_main(["solve", str(path), *extra])
    return rc, out.getvalue(), err.getvalue()


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def instance_text() -> str:
    return json.dumps(paper_instance(profile="paper").to_dict())


# ---- instance files -----------------------------------------------------------------------------


def test_a_fifo_and_a_device_are_refused_without_reading(tmp_path) -> None:
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)  # nobody writes: opening it for reading would block forever
    for path in (fifo, Path("/dev/zero")):
        rc, _, err = _solve(path)
        assert rc == 2 and "not a regular file" in _one_line(err)


def test_a_file_over_the_size_limit_is_refused_naming_the_limit(tmp_path) -> None:
    big = tmp_path / "big.json"
    with big.open("wb") as fh:
        fh.truncate(MAX_JSON_BYTES + 1)  # sparse: no disk is used
    rc, _, err = _solve(big)
    assert rc == 2 and str(MAX_JSON_BYTES) in _one_line(err)


def test_a_key_given_twice_is_refused_naming_it(tmp_path, instance_text) -> None:
    doc = instance_text.replace('"alpha": 0.8', '"alpha": 0.8, "alpha": 0.9')
    assert doc.count('"alpha"') == 2
    path = tmp_path / "dup.json"
    path.write_text(doc)
    rc, _, err = _solve(path)
    assert rc == 2 and "alpha" in _one_line(err) and "twice" in err


@pytest.mark.parametrize("number", ["1" + "0" * 400, "-" + "9" * 500, "1e400", "1" + "0" * 5000])
def test_a_number_no_float_holds_is_one_line_naming_its_field(tmp_path, instance_text, number) -> None:
    doc = json.loads(instance_text)
    doc["lambda"] = 12345.0
    path = tmp_path / "big.json"
    path.write_text(json.dumps(doc).replace("12345.0", number))
    rc, _, err = _solve(path)
    assert rc == 2 and "lambda" in _one_line(err)


def test_solve_exit_codes_are_distinct(tmp_path) -> None:
    ok, bad = tmp_path / "ok.json", tmp_path / "infeasible.json"
    paper_instance(profile="paper").to_json(ok)
    paper_instance(T=0.2, profile="paper").to_json(bad)
    rc, out, _ = _solve(ok, "--json")
    assert rc == 0 and json.loads(out)["status"] == "optimal" and json.loads(out)["stop_reason"] is None
    rc, out, _ = _solve(bad, "--json")
    assert rc == 3 and json.loads(out)["status"] == "infeasible" and json.loads(out)["stop_reason"].startswith("infeasible")
    rc, _, err = _solve(tmp_path / "missing.json")
    assert rc == 2 and _one_line(err)


def test_a_node_limit_names_its_reason(tmp_path) -> None:
    path = tmp_path / "ok.json"
    paper_instance(profile="paper").to_json(path)
    rc, out, _ = _solve(path, "--json", "--max-nodes", "0", "--gap", "0", "--method", "mccormick")
    res = json.loads(out)
    assert rc == 0
    assert (res["status"] == "optimal") == (res["stop_reason"] is None)
    if res["status"] == "limit":
        assert res["stop_reason"].split(":")[0] in ("nodes", "time", "memory")


# ---- CLI arguments ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [str(SEED_MAX + 1), str(2**64), "-1"])
def test_a_seed_outside_the_rng_range_is_refused_before_any_folder(tmp_path, capsys, seed) -> None:
    out = tmp_path / "runs"
    with pytest.raises(SystemExit) as exc:
        train.main(["--algo", "ppo", "--seeds", seed, "--out", str(out), "--no-progress"])
    assert exc.value.code == 2 and "--seeds" in _one_line(capsys.readouterr().err) and not out.exists()
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--seed", seed, "--out", str(tmp_path / "eval")])
    assert exc.value.code == 2 and "--seed" in _one_line(capsys.readouterr().err) and not (tmp_path / "eval").exists()


# ---- env actions ------------------------------------------------------------------------------------


def test_an_action_out_of_range_says_out_of_range() -> None:
    env = ArmForkliftEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^action: out of range"):
        env.step(np.array([env.action_space.nvec[0], 0]))
    with pytest.raises(ValueError, match=r"^action: must be integers, not booleans"):
        env.step([True, False])
    with pytest.raises(ValueError, match=r"^delivered: must be None or booleans"):
        env.step(np.array([0, 0]), delivered="yes")


# ---- the harness ----------------------------------------------------------------------------------

numbers = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from(["1" + "0" * 400, "1e400", "-1e999", "NaN", "Infinity", "0.0", "-0", "1" * 5000]),
)


@st.composite
def instance_texts(draw: st.DrawFn, base: str) -> str:
    """The paper instance's JSON text with one top-level number replaced (as text) and maybe a key duplicated."""
    doc = json.loads(base)
    key = draw(st.sampled_from(sorted(k for k, v in doc.items() if isinstance(v, (int, float)) and not isinstance(v, bool))))
    marker = "987654.321"
    doc[key] = float(marker)
    text = json.dumps(doc)
    value = draw(numbers)
    text = text.replace(marker, value if isinstance(value, str) else json.dumps(value), 1)
    if draw(st.booleans()):
        dup = draw(st.sampled_from(sorted(doc)))
        text = text.replace("{", f'{{"{dup}": 1, ', 1)
    return text


@FUZZ
@given(data=st.data())
def test_fuzz_instance_files_solve_or_one_line_naming_a_field(tmp_path, instance_text, data) -> None:
    text = data.draw(instance_texts(instance_text))
    path = tmp_path / "fuzz.json"
    path.write_text(text)
    rc, out, err = _solve(path, "--json")
    assert rc in (0, 2, 3), (rc, err)
    if rc == 2:
        line = _one_line(err)
        assert line.startswith("error: ") and line.count(": ") >= 2, line
    else:
        res = json.loads(out)
        assert (res["status"] == "infeasible") == (rc == 3)


cli_values = st.one_of(st.integers(-(2**70), 2**70).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=6))
SEED_FLAGS = {"train": "--seeds", "evaluate": "--seed"}


@FUZZ
@given(which=st.sampled_from(sorted(SEED_FLAGS)), value=cli_values)
def test_fuzz_seed_arguments_parse_iff_in_the_rng_range_else_one_line(which, value) -> None:
    """Parse level only (no work starts): the value is accepted exactly when it is an integer in 0..2**32-1."""
    parser = (train if which == "train" else evaluate).build_parser()
    flag = SEED_FLAGS[which]
    argv = ["--algo", "ppo"] if which == "train" else []
    try:
        expected: int | None = int(value.strip())
    except ValueError:
        expected = None
    valid = expected is not None and 0 <= expected <= SEED_MAX and value.strip().lstrip("+-").isdigit()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = parser.parse_args([*argv, f"{flag}={value}"])
        except SystemExit as exc:
            assert exc.code == 2 and not valid, (value, err.getvalue())
            assert flag in _one_line(err.getvalue())
            return
    got = args.seeds[0] if which == "train" else args.seed
    assert valid and got == expected, (value, got)


actions = st.one_of(
    st.lists(st.one_of(st.integers(-3, 5), st.floats(allow_nan=True), st.booleans(), st.none(), st.text(max_size=2)), max_size=3),
    st.integers(-3, 5),
    st.none(),
    st.text(max_size=3),
    st.tuples(st.integers(-(2**70), 2**70), st.integers(-3, 5)),
)


def _valid_action(action: Any, nvec: np.ndarray) -> bool:
    """The documented rule, written independently: 2 integers (integral floats allowed, no bools), each in range."""
    if not isinstance(action, (list, tuple)) or len(action) != 2:
        return False
    for x, n in zip(action, nvec, strict=True):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return False
        if isinstance(x, float) and not (np.isfinite(x) and x == int(x)):
            return False
        if not 0 <= x < n:
            return False
    return True


@FUZZ
@given(action=actions)
def test_fuzz_env_actions_step_or_one_line_naming_the_action(action) -> None:
    env = ArmForkliftEnv()
    env.reset(seed=0)
    before = env.np_random.bit_generator.state
    try:
        env.step(action)
    except ValueError as exc:
        assert str(exc).startswith("action: ") and "\n" not in str(exc), str(exc)
        assert not _valid_action(action, env.action_space.nvec), action
        assert env.np_random.bit_generator.state == before  # refused before any work
        return
    assert _valid_action(action, env.action_space.nvec), action


# ---- output folders -------------------------------------------------------------------------------


def test_every_cli_creates_missing_parents_of_its_output_folder(tmp_path) -> None:
    """The factory generator, like train.py and evaluate.py (check_writable), creates a missing --out and its parents."""
    from sddc_gym.factory.cli import main as factory_main
    from sddc_gym.factory.rungs import RUNGS

    out = tmp_path / "a" / "b"
    assert factory_main(["generate", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([*(f"N{n}.json" for n in RUNGS), "v1"])
    assert sorted(p.name for p in (out / "v1").iterdir()) == sorted(f"N{n}.json" for n in RUNGS)  # ladder v1's own folder
    blocker = tmp_path / "file"
    blocker.write_text("")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert factory_main(["generate", "--out", str(blocker / "x")]) == 2
    assert "--out" in _one_line(err.getvalue())
