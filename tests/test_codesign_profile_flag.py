"""``--profile`` against an instance file's own keys: refused with one line naming them; JSON says what was used."""

from __future__ import annotations

import json
from importlib.resources import files

import pytest

from sddc_gym.certificate import get_profile
from sddc_gym.codesign import least_kappa, paper_instance
from sddc_gym.codesign.cli import main

PAPER_FILE = files("sddc_gym") / "data" / "paper_instance.json"


def _run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_profile_against_the_files_own_keys_is_refused_naming_them(capsys):
    """The issue's trap: the shipped paper file with --profile proven no longer solves the file's printed form."""
    raw = json.loads(PAPER_FILE.read_text())
    prof = get_profile("proven")
    # independent: which of the profile's keys the file sets to something else, read off the file itself
    assert raw["T"] != prof.T and raw["norm"] != prof.norm and "bound_level" not in raw and "profile" not in raw
    for cmd in ("solve", "separation"):
        code, out, err = _run(capsys, cmd, PAPER_FILE, "--profile", "proven", "--json")
        assert code == 2 and out == ""
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --profile proven")
        for key in ("safety", "norm", "T"):
            assert f"{key} (" in lines[0]
        assert "bound_level" not in lines[0] and "'aggregated'" in lines[0] and "'lifted'" in lines[0]


def test_keys_equal_to_the_profile_are_no_conflict(capsys, tmp_path):
    """The shipped file under --profile paper sets T, norm and constants exactly as that profile does: solved."""
    code, out, err = _run(capsys, "solve", PAPER_FILE, "--profile", "paper", "--json")
    assert code == 0, err
    got = json.loads(out)
    assert got["profile"] == "paper" and got["norm"] == "aggregated"
    # the same answer as the file alone (the profile changes nothing here)
    code, out_plain, _ = _run(capsys, "solve", PAPER_FILE, "--json")
    plain = json.loads(out_plain)
    assert plain["profile"] is None and plain["norm"] == "aggregated" and plain["cost"] == pytest.approx(got["cost"], abs=1e-9)


def test_a_files_own_profile_key_against_the_flag_is_refused(capsys, tmp_path):
    d = paper_instance().to_dict()  # proven profile, next_state
    for k in ("safety", "norm", "T", "bound_level"):
        d.pop(k, None)
    assert d["profile"] == "proven"
    p = tmp_path / "own.json"
    p.write_text(json.dumps(d))
    pol = tmp_path / "pol.json"
    pol.write_text(json.dumps({"forklift_policy": [[1, 0], [0, 1]], "power_policy": [[0, 1], [0, 1]]}))
    code, _, err = _run(capsys, "evaluate", p, pol, "--profile", "paper", "--json")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "profile (file 'proven', profile 'paper')" in err
    # one key the profile also sets, changed: only that key is named
    d["profile"] = "paper"
    d["T"] = 0.02
    p.write_text(json.dumps(d))
    code, _, err = _run(capsys, "solve", p, "--profile", "paper")
    assert code == 2 and "T (file 0.02, profile 0.05)" in err and "norm" not in err and "safety" not in err


def test_solve_json_reports_the_profile_and_norm_used(capsys, tmp_path):
    """A bare file (no profile keys) under each profile: the JSON names the profile and its norm."""
    d = paper_instance(profile="paper").to_dict()
    for k in ("safety", "norm", "T", "profile", "bound_level", "r_safe"):
        d.pop(k, None)
    p = tmp_path / "bare.json"
    p.write_text(json.dumps(d))
    for name in ("proven", "paper"):
        code, out, err = _run(capsys, "solve", p, "--profile", name, "--json")
        assert code == 0, err
        got = json.loads(out)
        prof = get_profile(name)
        assert got["profile"] == name and got["norm"] == prof.norm
        assert got["threshold"] == pytest.approx(prof.certificate.threshold(prof.T, 2), abs=1e-12)


def test_lifted_file_at_an_interval_without_a_proof_says_which_intervals_are_proven(capsys, tmp_path):
    """The default's norm certifies at its proof records' intervals only: an instance at T = 0.02 is infeasible, and says why."""
    data = paper_instance().to_dict()
    data["T"] = 0.02
    data.pop("profile", None)  # the file as written: lifted norm, b = 0.125, T = 0.02
    path = tmp_path / "lifted_T002.json"
    path.write_text(json.dumps(data))
    code, out, _ = _run(capsys, "solve", path)
    assert code == 3 and out.count("\n") == 1
    from sddc_gym.certificate import get_norm

    norm = get_norm("lifted")
    largest = norm.largest_T(least_kappa(paper_instance())[0], paper_instance().safety, 2, 0.125)
    assert largest in norm.proven_intervals and largest < 0.02
    assert "T = 0.02" in out and f"largest certifiable T is {largest:g}" in out
    assert f"holds at T in {{{', '.join(f'{t:g}' for t in norm.proven_intervals)}}} s only" in out
