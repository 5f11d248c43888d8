"""``method="scip"`` and ``method="auto"`` of the oracle, and the scaling benchmark's smoke test.

Independent checks: SCIP against the McCormick B&B (a different algorithm and relaxation) on random
instances, and against a brute-force grid on 2-state instances, for every norm; every returned pair is
re-evaluated with formulas written here from scratch (no package helpers) and must satisfy
``kappa <= threshold`` with no tolerance.
"""

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

from sddc_gym.codesign import AUTO_RULE, METHODS, SOLVE_METHODS, choose_method, paper_instance, random_instance, solve
from sddc_gym.codesign import scip as scip_backend
from sddc_gym.codesign.budget import Budget

NORMS = ("next_state", "aggregated", "aggregated_factor", "paper")
REL = 1e-4


def indep_rows(inst, pi, u):
    """Certificate rows of every norm from scratch (vectorised over leading grid axes of ``pi``, ``u``)."""
    P, th = np.asarray(inst.P), np.asarray(inst.theta)
    P_pi = np.einsum("...sa,ast->...st", pi, P)
    te = np.einsum("...sl,sl->...s", u, th)
    if inst.norm in ("next_state", "lifted"):  # the lifted norm has the next_state rows
        return np.einsum("...st,...t->...s", P_pi, te)
    if inst.norm == "paper":
        return u * np.einsum("...st,s->...t", P_pi, th.sum(axis=1))[..., None]
    return np.einsum("...st,...s->...t", P_pi, te)


def indep_cost(inst, pi, u):
    P = np.asarray(inst.P)
    n = P.shape[1]
    P_pi = np.einsum("sa,ast->st", pi, P)
    d = (1 - inst.alpha) * np.linalg.solve(np.eye(n) - inst.alpha * P_pi.T, inst.mdp.initial)
    return float(d @ ((pi * inst.mdp.cost).sum(1) + inst.weight * u @ inst.channel.power_cost))


def check_exact(inst, res):
    """Certified in the project's arithmetic (no tolerance) and by the independent rows (rounding only)."""
    assert res.status in ("optimal", "limit")
    assert inst.kappa(res.forklift_policy, res.power_policy) <= inst.threshold
    assert res.kappa <= res.threshold
    assert np.max(indep_rows(inst, res.forklift_policy, res.power_policy)) <= inst.threshold + 1e-12
    assert res.cost == pytest.approx(indep_cost(inst, res.forklift_policy, res.power_policy), abs=1e-10)
    assert res.lower_bound <= res.cost
    hl, hu = np.asarray(res.history["lower_bound"]), np.asarray(res.history["upper_bound"])
    assert len(hl) == len(hu) >= 1 and np.all(hl <= hu + 1e-12)


@pytest.mark.parametrize("norm", NORMS)
# n = 4 repeats n = 3 on a larger instance (5 s for the four norms): `make test-all` runs it.
@pytest.mark.parametrize("n,seed", [(3, 11), pytest.param(4, 12, marks=pytest.mark.slow)])
def test_scip_agrees_with_mccormick(norm, n, seed):
    inst = random_instance(n, 3, 2, seed, norm=norm)
    s = solve(inst, method="scip", time_limit=60)
    m = solve(inst, method="mccormick", time_limit=60)
    check_exact(inst, s)
    assert s.status == m.status == "optimal"
    assert s.method == "scip" and s.info["scip_status"] in ("optimal", "gaplimit")
    assert s.gap <= max(1e-6, REL * abs(s.cost))
    # each method's certified bound is below the other's feasible cost; the costs agree to the gap
    assert s.lower_bound <= m.cost + 1e-12 and m.lower_bound <= s.cost + 1e-12
    assert s.cost == pytest.approx(m.cost, rel=2 * REL)


def grid_values(inst, p1, p2, h1, h2):
    """``(J, kappa)`` on a 2-state, 2-action, 2-level instance at ``pi[s] = (p_s, 1 - p_s)``, ``u[s] = (1 - h_s, h_s)``."""
    pi = np.stack([np.stack([p1, 1 - p1], -1), np.stack([p2, 1 - p2], -1)], axis=1)
    u = np.stack([np.stack([1 - h1, h1], -1), np.stack([1 - h2, h2], -1)], axis=1)
    rows = indep_rows(inst, pi, u).reshape(len(p1), -1)
    P_pi = np.einsum("gsa,ast->gst", pi, np.asarray(inst.P))
    A = np.eye(2)[None] - inst.alpha * np.transpose(P_pi, (0, 2, 1))
    d = (1 - inst.alpha) * np.linalg.solve(A, np.broadcast_to(inst.mdp.initial, (len(p1), 2))[..., None])[..., 0]
    r = (pi * inst.mdp.cost).sum(2) + inst.weight * u @ inst.channel.power_cost
    return (d * r).sum(1), rows.max(axis=1)


def grid_optimum(inst, k=25, zooms=4, keep=6):
    """Brute force: a grid over the 4 free parameters, then finer grids around the best feasible points.

    Every value returned is ``J`` of a pair that is feasible by the rows written above, so it is an
    upper bound on the optimum; the zooms bring it to the optimum where the grid found its basin.
    """
    g = np.linspace(0.0, 1.0, k)
    pts = np.stack([x.ravel() for x in np.meshgrid(g, g, g, g, indexing="ij")], axis=1)
    step, best = 1.0 / (k - 1), np.inf
    for _ in range(zooms + 1):
        J, kap = grid_values(inst, *pts.T)
        feas = kap <= inst.threshold
        if not feas.any():
            return None if not np.isfinite(best) else best
        best = min(best, float(J[feas].min()))
        centres = pts[feas][np.argsort(J[feas])[:keep]]
        loc = np.linspace(-step, step, 9)
        off = np.stack([x.ravel() for x in np.meshgrid(loc, loc, loc, loc, indexing="ij")], axis=1)
        pts = np.clip((centres[:, None, :] + off[None]).reshape(-1, 4), 0.0, 1.0)
        step /= 4
    return best


@pytest.mark.parametrize("norm", NORMS)
@pytest.mark.parametrize("seed", [3])
def test_scip_against_grid_on_two_states(norm, seed):
    inst = random_instance(2, 2, 2, seed, norm=norm)
    res = solve(inst, method="scip", time_limit=60)
    check_exact(inst, res)
    ref = grid_optimum(inst)
    assert ref is not None
    # the grid's best is feasible, so the certified bound is below it; the cost is optimal to the gap
    assert res.lower_bound <= ref + 1e-12
    assert res.cost <= ref + max(1e-6, REL * abs(ref))
    assert res.cost == pytest.approx(ref, rel=2e-4)  # measured: the zoomed grid is within 6e-5 of the cost


def test_scip_repair_moves_pi_when_no_power_certifies_it():
    # paper norm, T = 0.02: SCIP's pi sits just past r[s'] / L = threshold (its feasibility tolerance), where no
    # power policy certifies it; the repair moves pi towards the least-kappa policy (measured: SCIP's own pairs
    # violate, the repaired cost is within 1e-6 of the McCormick optimum)
    inst = paper_instance(T=0.02, norm="paper", profile="paper")
    s = solve(inst, method="scip")
    m = solve(inst, method="mccormick")
    check_exact(inst, s)
    assert s.status == "optimal" and s.cost == pytest.approx(m.cost, rel=REL)
    assert s.lower_bound <= m.cost and m.lower_bound <= s.cost


class StepClock:
    """A clock that advances by ``step`` seconds at every reading (the budget's time, independent of the load)."""

    def __init__(self, step: float) -> None:
        self.now, self.step, self.readings = 0.0, step, 0

    def __call__(self) -> float:
        self.now += self.step
        self.readings += 1
        return self.now


def test_scip_time_limit_falls_back_to_a_feasible_pair(monkeypatch):
    models = []  # SCIP's own time limit, read back from the model (not a stopwatch around the solve)
    build = scip_backend.build_scip_model

    def spy(*args, **kwargs):
        out = build(*args, **kwargs)
        models.append(out[0])
        return out

    monkeypatch.setattr(scip_backend, "build_scip_model", spy)
    inst = random_instance(8, 3, 3, 0, norm="next_state")
    # A budget of 1 s on a clock that moves 1e-6 s per reading: the start pairs spend a few readings of it whatever
    # the load (on the wall clock they took 2.1-2.5 s at load 7, which left a short real limit no time for SCIP),
    # and SCIP gets the rest as its own (wall-clock) limit. SCIP needs minutes on this instance (still open after
    # 60 s), so that limit binds at any load; 1 s of SCIP, where a wall-clock budget needed 8 s to leave it any.
    clock = StepClock(1e-6)
    res = solve(inst, method="scip", budget=Budget(1.0, clock=clock))
    check_exact(inst, res)
    assert res.status == "limit" and res.gap > 0 and res.info["scip_status"] == "timelimit"
    # SCIP got what the start pairs left: the budget less the readings taken before SCIP's solve
    assert len(models) == 1 and 1.0 - 1e-6 * clock.readings <= models[0].getParam("limits/time") < 1.0
    res = solve(inst, method="scip", max_nodes=1)
    check_exact(inst, res)
    assert res.nodes <= 1 and res.info["scip_status"] == "nodelimit"


def test_scip_rejects_method_options():
    with pytest.raises(ValueError, match="method_options"):
        solve(random_instance(2, 2, 2, 0), method="scip", eps=1e-3)


def test_scip_progress_bar(capfd):
    inst = random_instance(3, 2, 2, 1, norm="next_state")
    res = solve(inst, method="scip", progress=True)
    check_exact(inst, res)
    assert "scip next_state" in capfd.readouterr().err


def test_auto_picks_by_the_rule_and_reports_it():
    for n in (2, 3, 6):
        inst = random_instance(n, 2, 2, 0, norm="next_state")
        name, why = choose_method(inst)
        assert name in METHODS and why
        rungs = AUTO_RULE.get(inst.norm, AUTO_RULE["*"])
        assert name == next(m for largest, m in rungs if n <= largest)
        res = solve(inst)
        assert res.method == name and res.info["auto"] == why
        check_exact(inst, res)


def test_auto_takes_mccormick_wherever_its_lp_is_built():
    from sddc_gym.codesign.mccormick_lp import relaxation_size
    from sddc_gym.factory import rung_instance

    for inst in (rung_instance(128), rung_instance(256)):  # sparse floors: their LP is built, the B&B certifies them
        assert choose_method(inst)[0] == "mccormick"
    dense = random_instance(40, 3, 3, 0, norm="next_state")
    columns, rows = relaxation_size(dense)
    assert columns * rows > 30_000_000  # a dense LP of this size is refused by the McCormick backend
    name, why = choose_method(dense)
    assert name == "scip" and "relaxation_too_large" in why


def test_bad_method_lists_the_methods():
    with pytest.raises(ValueError, match="method: must be one of") as exc:
        solve(random_instance(2, 2, 2, 0), method="baron")
    for m in SOLVE_METHODS:
        assert m in str(exc.value)


def test_oracle_scaling_smoke(tmp_path, capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import oracle_scaling

    out = tmp_path / "scaling"
    args = ["--sizes", "2,3", "--methods", "scip,auto", "--time-limit", "5", "--out", str(out)]
    assert oracle_scaling.main(args) == 0
    with out.with_suffix(".csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["N"], r["method"]) for r in rows] == [(n, m) for n in ("2", "3") for m in ("scip", "auto")]
    for r in rows:
        assert r["status"] in ("optimal", "limit") and float(r["seconds"]) >= 0  # time recorded; no bound on it (load)
        assert r["method_used"] in METHODS
        assert float(r["cpu_seconds"]) >= 0 and float(r["peak_rss_mb"]) > 0
        assert abs(float(r["cost_check"])) <= 1e-9 * abs(float(r["cost"]))  # the independent exact evaluation agrees
    assert "| random N=2 seed=0 | 2 |" in out.with_suffix(".md").read_text()
    assert out.with_suffix(".png").stat().st_size > 0
    # resumable: a second run redoes nothing
    before = out.with_suffix(".csv").read_text()
    assert oracle_scaling.main(args) == 0
    assert out.with_suffix(".csv").read_text() == before


# rung 8 (3.1 CPU-s, 1203 nodes without the rows) in the slow tests; rung 4 (0.7 CPU-s, the same checks) in `make test`
@pytest.mark.parametrize("rung", [pytest.param(8, marks=pytest.mark.slow), 4])
def test_scip_with_the_flow_rows_keeps_the_optimum(rung):
    """``flow_rows=True`` hands SCIP the McCormick method's flow rows (exact identities): the same optimum, one
    ``F`` and one ``X`` per support pair of ``P``, and two rows per state more; a non-bool value is refused."""
    from sddc_gym.codesign.scip import build_scip_model
    from sddc_gym.factory import rung_instance

    inst = rung_instance(rung)
    with_rows = solve(inst, method="scip", rel_gap=1e-6, time_limit=60, flow_rows=True)
    without = solve(inst, method="scip", rel_gap=1e-6, time_limit=60)
    assert with_rows.status == without.status == "optimal"
    assert abs(with_rows.cost - without.cost) <= 1e-5 * abs(without.cost)
    mdl, var = build_scip_model(inst, flow_rows=True)
    assert {"F", "X"} <= set(var["aux"]) and len(var["aux"]["X"][0]) == int(np.count_nonzero(inst.P.any(axis=0)))
    base, _ = build_scip_model(inst)
    assert mdl.getNConss() == base.getNConss() + 2 * len(var["aux"]["X"][0]) + 2 * inst.n_states
    with pytest.raises(ValueError, match="flow_rows"):
        solve(inst, method="scip", flow_rows="yes")


def test_oracle_scaling_growth_exponent_is_the_log_log_slope():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import oracle_scaling

    rows = [{"method": "auto", "target_gap": "0.001", "status": "optimal", "N": str(n), "seconds": str(3.0 * n**2.5)} for n in (4, 8, 32)]
    rows.append({"method": "auto", "target_gap": "0.001", "status": "limit", "N": "64", "seconds": "1"})  # open runs are not fitted
    assert oracle_scaling.growth_exponent(rows, "auto", "0.001") == pytest.approx(2.5, abs=1e-12)
    assert oracle_scaling.growth_exponent(rows[:1], "auto", "0.001") is None
