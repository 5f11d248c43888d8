"""CLI of the oracle: JSON keys, exit code 2 and one stderr line on bad input.

Most calls run ``main(argv)`` in this process (:func:`_helpers.run_codesign`); ``test_solve_json`` and
``test_solve_bad_method_exits_2`` run ``python -m sddc_gym.codesign`` as a subprocess, so the entry point, its
exit code and what reaches the real stdout/stderr stay covered end to end."""

import json

import numpy as np
import pytest
from _helpers import run_codesign as run
from _helpers import run_codesign_subprocess

from sddc_gym.codesign import paper_instance

SOLVE_KEYS = {"status", "cost", "lower_bound", "gap", "forklift_policy", "power_policy", "kappa", "xi", "nodes", "seconds"}
DESIGN_KEYS = {"status", "cost", "forklift_policy", "power_policy", "kappa", "xi"}


def test_solve_json(inst_file):
    r = run_codesign_subprocess("solve", inst_file, "--gap", "1e-4", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= SOLVE_KEYS
    assert out["status"] == "optimal"
    assert np.array(out["forklift_policy"]).shape == (2, 2) and np.array(out["power_policy"]).shape == (2, 2)
    assert out["kappa"] <= out["xi"] + 1e-9 and out["lower_bound"] <= out["cost"]


def test_solve_infeasible_json(tmp_path):
    p = tmp_path / "i.json"
    paper_instance(T=0.2, profile="paper").to_json(p)
    out = json.loads(run("solve", p, "--json").stdout)
    assert out["status"] == "infeasible" and out["cost"] is None and out["forklift_policy"] is None
    assert out["kappa"] > out["xi"]


def test_separation_and_evaluate(inst_file, tmp_path):
    r = run("separation", inst_file, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= DESIGN_KEYS and set(out["sequential"]) >= DESIGN_KEYS
    pol = tmp_path / "pol.json"
    pol.write_text(json.dumps({"forklift_policy": [[0.6, 0.4], [0.4, 0.6]], "power_policy": [[0, 1], [0, 1]]}))
    ev = json.loads(run("evaluate", inst_file, pol, "--json").stdout)
    assert ev["kappa"] == pytest.approx(0.3, abs=1e-12)
    assert {"cost", "kappa"} <= set(ev)


def test_human_readable(inst_file):
    r = run("solve", inst_file)
    assert r.returncode == 0 and "optimal" in r.stdout


def _bad(tmp_path, name, mutate):
    d = paper_instance().to_dict()
    mutate(d)
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(d))
    return p


BAD = {
    "shape": lambda d: d.__setitem__("cost", [[1, 2, 3], [1, 2, 3]]),
    "nonstochastic": lambda d: d["transitions"][0].__setitem__(0, [0.5, 0.6]),
    "theta_one": lambda d: d["theta"][0].__setitem__(0, 1.0),
    "theta_zero": lambda d: d["theta"][1].__setitem__(1, 0.0),
    "negative_cost": lambda d: d["cost"][0].__setitem__(0, -1.0),
    "alpha": lambda d: d.__setitem__("alpha", 1.0),
    "power_cost_shape": lambda d: d.__setitem__("power_cost", [1.0]),
    "initial": lambda d: d.__setitem__("initial", [0.2, 0.2]),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_instance_exits_2_with_one_line(tmp_path, name):
    p = _bad(tmp_path, name, BAD[name])
    for cmd in ("solve", "separation"):
        r = run(cmd, p, "--json")
        assert r.returncode == 2
        assert r.stdout == ""
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in r.stderr and lines[0].startswith("error:")


def test_missing_file_bad_json_bad_policy(tmp_path, inst_file):
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    bad_pol = tmp_path / "pol.json"
    bad_pol.write_text(json.dumps({"forklift_policy": [[0.5, 0.6], [1, 0]], "power_policy": [[0, 1], [0, 1]]}))
    for args in (
        ("solve", tmp_path / "nope.json", "--json"),
        ("solve", broken, "--json"),
        ("evaluate", inst_file, bad_pol, "--json"),
        ("evaluate", inst_file, tmp_path / "nope.json"),
        ("solve",),
        ("solve", inst_file, "--gap", "abc"),
    ):
        r = run(*args)
        assert r.returncode == 2, args
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in r.stderr, (args, r.stderr)


def test_solve_methods_scip_and_auto(inst_file):
    auto = json.loads(run("solve", inst_file, "--json").stdout)  # default: auto
    scip = json.loads(run("solve", inst_file, "--json", "--method", "scip", "--progress").stdout)
    mc = json.loads(run("solve", inst_file, "--json", "--method", "mccormick").stdout)
    assert auto["method"] in ("mccormick", "scip") and scip["method"] == "scip" and mc["method"] == "mccormick"
    for out in (auto, scip, mc):
        assert out["status"] == "optimal" and out["kappa"] <= out["threshold"]
        assert out["cost"] == pytest.approx(mc["cost"], rel=2e-4)
    assert scip["lower_bound"] <= mc["cost"] and mc["lower_bound"] <= scip["cost"]


def test_solve_bad_method_exits_2(inst_file):
    r = run_codesign_subprocess("solve", inst_file, "--method", "baron")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "auto" in r.stderr
