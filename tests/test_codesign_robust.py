"""Robustness of the oracle (issue 13, part 2): huge lambda, extreme alpha, time limits, bad CLI input."""

import contextlib
import io
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from _helpers import run_codesign as run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_budget import StepClock, interrupted, record, value_iteration_bound

from sddc_gym.codesign import CodesignInstance, least_kappa, paper_instance, random_instance, separation, solve
from sddc_gym.codesign.budget import PHASES, Budget
from sddc_gym.forklift import FiniteMDP


def one_line_exit_2(r):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("lam", [1e20, 1e100])
def test_huge_lambda_separation_and_solve(lam):
    inst = replace(paper_instance(T=0.01, profile="paper"), weight=lam)
    sep = separation(inst)
    assert sep.worst_case.status == "optimal" and sep.sequential.status == "optimal"
    # lambda that large: the cheapest power that the constraint allows (independent: the worst case needs
    # sum_s theta_eff[s] <= xi with max_a P = 1; theta(low) = 0.4, 0.9 -> s2 gets the least high power)
    xi = inst.xi
    h2 = (0.9 - (xi - 0.4)) / 0.5
    np.testing.assert_allclose(sep.worst_case.power_policy, [[1, 0], [1 - h2, h2]], atol=1e-8)
    res = solve(inst, time_limit=20)
    assert res.status in ("optimal", "limit") and res.kappa <= res.threshold + 1e-9


def test_lambda_that_overflows_is_refused():
    with pytest.raises(ValueError, match="lambda"):
        replace(paper_instance(), weight=1e308)


@pytest.mark.parametrize("alpha", [0.9999999999999999, 0.9999999999])
def test_alpha_too_close_to_one_is_refused(alpha):
    with pytest.raises(ValueError, match=r"alpha: must be <= 0\.999999"):
        replace(paper_instance(), alpha=alpha)
    d = paper_instance().to_dict()
    d["alpha"] = alpha
    with pytest.raises(ValueError, match="alpha"):
        CodesignInstance.from_dict(d)


def test_alpha_at_the_limit_solves():
    inst = replace(paper_instance(T=0.05, profile="paper"), alpha=0.999999)
    res = solve(inst, time_limit=20)
    assert res.status in ("optimal", "limit") and res.kappa <= res.threshold + 1e-9


def test_solve_never_raises_on_50_states():
    inst = random_instance(50, 5, 3, seed=2)
    assert least_kappa(inst)[0] <= inst.threshold
    budget = Budget(2.0)  # wall clock: wherever the budget runs out (any phase, any load) the result must stand
    res = solve(inst, budget=budget, max_nodes=2000)
    assert res.status in ("optimal", "limit")
    assert res.kappa <= res.threshold + 1e-9 and res.lower_bound <= res.cost
    assert res.stopped_in == budget.stopped_in and res.stopped_in in (None, *PHASES)


@pytest.mark.parametrize("deadline,phase", [(0.5, "presolve"), (1.5, "start")])
def test_time_limit_covers_preprocessing(deadline, phase):
    """The formerly slow case (N = 300, next_state): a budget spent in preprocessing stops it there.

    The fake clock advances 1 s per reading: the budget's creation reads 1, presolve's check 2, the start
    heuristic's 3; every later phase (line searches, polish, SCIP) then sees the budget spent and skips its work.
    """
    inst = random_instance(300, 10, 5, seed=0, norm="next_state")
    clock = StepClock(1.0)
    res = solve(inst, budget=Budget(deadline, clock=clock))
    assert res.stopped_in == phase
    assert clock.readings <= 12  # one reading per phase that checked, no LP loop ran past the deadline
    assert res.status == "limit" and res.cost is not None
    assert res.lower_bound <= res.cost and res.gap == pytest.approx(res.cost - res.lower_bound, abs=1e-12)
    # the lower bound is certified: below the cost of any feasible pair, e.g. V_mdp + lambda min c_p by hand
    assert res.lower_bound <= value_iteration_bound(inst) + 1e-9


@pytest.mark.parametrize("phase", ["presolve", "start", "line_search", "improve_by_outage"])
def test_time_limit_covers_the_line_searches(phase):
    """next_state's start heuristics (the shared line search and the LP alternation) stop at their first check."""
    inst = random_instance(40, 5, 3, seed=0, norm="next_state")
    full, checks = record(inst, max_nodes=0)
    res, _ = interrupted(inst, phase, checks[phase], max_nodes=0)
    assert res.stopped_in == phase and res.status == "limit"
    assert res.kappa <= res.threshold + 1e-12 and res.lower_bound <= res.cost
    assert res.cost >= full.cost - 1e-12  # cut short, the start pair is at best the uninterrupted one
    assert res.lower_bound <= value_iteration_bound(inst) + 1e-9


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(2, 4),
    m=st.integers(1, 3),
    lv=st.integers(1, 3),
    seed=st.integers(0, 10_000),
    lam=st.sampled_from([0.0, 1e-8, 1.0, 1e6, 1e15]),
    cscale=st.sampled_from([0.0, 1e-6, 1.0, 1e6]),
    norm=st.sampled_from(["next_state", "aggregated", "aggregated_factor", "paper"]),
)
def test_solve_never_raises_when_feasible(n, m, lv, seed, lam, cscale, norm):
    inst = random_instance(n, m, lv, seed, norm=norm)
    mdp = FiniteMDP(transitions=inst.P, cost=inst.mdp.cost * cscale, initial=inst.mdp.initial)
    inst = replace(inst, mdp=mdp, weight=lam)
    k_min = least_kappa(inst)[0]
    res = solve(inst, time_limit=3, max_nodes=300)
    if k_min <= inst.threshold:
        assert res.status in ("optimal", "limit")
        assert res.kappa <= res.threshold + 1e-9
        assert res.lower_bound <= res.cost + 1e-9 * max(1.0, abs(res.cost))
    else:
        assert res.status == "infeasible"


def test_cli_deeply_nested_json(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text("[" * 200000 + "]" * 200000)
    one_line_exit_2(run("solve", p, "--json"))
    pol = tmp_path / "pol.json"
    pol.write_text("[" * 200000 + "]" * 200000)
    paper_instance().to_json(tmp_path / "i.json")
    one_line_exit_2(run("evaluate", tmp_path / "i.json", pol))


def test_cli_directory_arguments(tmp_path, inst_file):
    d = tmp_path / "somedir"
    d.mkdir()
    one_line_exit_2(run("evaluate", inst_file, d))
    one_line_exit_2(run("solve", d))


@pytest.mark.parametrize(
    "flag,value", [("--time-limit", "-5"), ("--time-limit", "nan"), ("--time-limit", "inf"), ("--max-nodes", "-3"), ("--gap", "-1")]
)
def test_cli_bad_limits(inst_file, flag, value):
    one_line_exit_2(run("solve", inst_file, flag, value))


def test_solve_api_bad_limits():
    inst = paper_instance()
    for kw in ({"time_limit": -5}, {"time_limit": float("nan")}, {"max_nodes": -3}, {"time_limit": True}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            solve(inst, **kw)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.__setitem__("T", True),
        lambda d: d["transitions"][0].__setitem__(0, [True, False]),
        lambda d: d.__setitem__("alpha", True),
        lambda d: d["cost"][0].__setitem__(0, False),
    ],
)
def test_cli_booleans_are_not_numbers(tmp_path, mutate):
    d = paper_instance(profile="paper").to_dict()
    mutate(d)
    p = tmp_path / "b.json"
    p.write_text(json.dumps(d))
    one_line_exit_2(run("solve", p, "--json"))
    with pytest.raises(ValueError):
        CodesignInstance.from_dict(d)


def test_cli_dev_full(inst_file):
    import os

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    # one real process (its exit-time flush must not print a traceback either); the other printers in this process,
    # with sys.stdout a /dev/full file (the same OSError at main's flush, without a 2 s interpreter start each)
    with open("/dev/full", "w") as full:
        r = subprocess.run(
            [sys.executable, "-m", "sddc_gym.codesign", "solve", str(inst_file), "--json"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    one_line_exit_2(r)
    from sddc_gym.codesign.cli import main

    for args in (("solve", inst_file), ("separation", inst_file, "--json")):
        err = io.StringIO()
        with open("/dev/full", "w") as full, contextlib.redirect_stdout(full), contextlib.redirect_stderr(err):
            code = main([*map(str, args)])
        one_line_exit_2(subprocess.CompletedProcess(list(args), code, "", err.getvalue()))


def test_cli_infeasible_human_line_and_json(tmp_path):
    p = tmp_path / "i.json"
    paper_instance(T=0.2, profile="paper").to_json(p)
    r = run("solve", p)
    assert r.returncode == 3  # infeasible has its own exit code (docs/model.md, section 7)
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("infeasible") and "largest certifiable T" in lines[0]
    out = json.loads(run("solve", p, "--json").stdout)
    # independent: least kappa 0.25 (see test_codesign_solver), MATI ln(10 / (5 + 5 * 0.25)) / 5
    assert out["status"] == "infeasible" and out["largest_feasible_T"] == pytest.approx(np.log(10 / 6.25) / 5, abs=1e-9)


def test_cli_profile_flag_and_evaluate(tmp_path):
    d = paper_instance(profile="paper").to_dict()
    for k in ("safety", "norm", "T"):
        d.pop(k)
    d.pop("profile")
    p = tmp_path / "bare.json"
    d["T"] = 0.05
    p.write_text(json.dumps(d))
    pol = tmp_path / "pol.json"
    pol.write_text(json.dumps({"forklift_policy": [[0.6, 0.4], [0.4, 0.6]], "power_policy": [[0, 1], [0, 1]]}))
    old = json.loads(run("evaluate", p, pol, "--json").stdout)  # no profile: aggregated, paper constants
    assert old["kappa"] == pytest.approx(0.3, abs=1e-12) and old["bound"] is None
    # the file's own T (required without a profile) contradicts the proven profile's: refused, naming T
    clash_T = run("evaluate", p, pol, "--json", "--profile", "proven")
    assert clash_T.returncode == 2 and "T (file 0.05, profile 0.015)" in clash_T.stderr
    d.pop("T")  # the profile supplies T
    p.write_text(json.dumps(d))
    new = json.loads(run("evaluate", p, pol, "--json", "--profile", "proven").stdout)
    # the lifted norm has the next_state rows; by hand: theta_eff = (0.1, 0.4); s1 stays w.p. 0.6: 0.6*0.1 + 0.4*0.4 = 0.22;
    # s2 stays w.p. 0.4: 0.4*0.4 + 0.6*0.1 = 0.22
    assert new["kappa"] == pytest.approx(0.22, abs=1e-12)
    inst = CodesignInstance.from_dict(d, profile="proven")
    assert new["threshold"] == pytest.approx(inst.threshold, abs=0) and new["xi"] == pytest.approx(inst.xi, abs=0)
    assert {"cost", "kappa", "xi", "threshold", "certified", "bound"} <= set(new)
    assert new["profile"] == "proven" and new["norm"] == "lifted"
    d["profile"] = "paper"  # the file's own profile contradicts --profile: refused, one line (no silent winner)
    d["T"] = 0.05
    p.write_text(json.dumps(d))
    clash = run("evaluate", p, pol, "--json", "--profile", "proven")
    assert clash.returncode == 2 and clash.stdout == "" and len(clash.stderr.strip().splitlines()) == 1 and "profile" in clash.stderr
    own = json.loads(run("evaluate", p, pol, "--json").stdout)  # without the flag the file's own profile applies
    assert own["kappa"] == pytest.approx(0.3, abs=1e-12) and own["profile"] == "paper"


def test_shipped_instance_keeps_its_meaning():
    from importlib.resources import files

    inst = CodesignInstance.from_json(files("sddc_gym") / "data" / "paper_instance.json")
    assert inst.norm == "aggregated" and inst.T == 0.05 and inst.bound_level is None and inst.profile is None
    res = solve(inst, time_limit=120, max_nodes=20_000)
    # the paper instance at T = 0.05 in the printed norm (the optimum before the certificate package: 1.5844)
    assert res.status == "optimal" and res.cost == pytest.approx(1.58443, rel=1e-4)
