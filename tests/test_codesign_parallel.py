"""The oracle's parallel branch and bound (sddc_gym.codesign.parallel): rounds of nodes give the certified optimum
of the sequential driver, the process and Ray pools give the in-process pool's search node for node, bad options
are one line (the process pool's own faults: tests/test_codesign_pools.py)."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import run_codesign
from test_bnb import F_MIN, Interval, run

from sddc_gym.codesign import mccormick as mc
from sddc_gym.codesign import random_instance, solve
from sddc_gym.codesign.parallel import PER_WORKER, SerialPool, check_workers
from sddc_gym.factory.rungs import rung_instance


@pytest.mark.parametrize("batch", [1, 2, 3, 8])
def test_rounds_find_the_known_optimum(batch: int) -> None:
    """The toy of test_bnb (brute-force optimum): any round size closes on it with a valid bound."""
    model = Interval()
    out = run(model, pool=SerialPool(model, batch))
    assert out.closed and out.best is not None
    assert out.best.cost == pytest.approx(F_MIN, abs=1e-7)
    assert out.lower_bound <= F_MIN + 1e-12 and out.best.cost - out.lower_bound <= 1e-8
    assert np.all(np.diff(out.history_lb) >= -1e-12)  # still best-first between rounds: the bound never falls


def test_round_of_one_is_the_sequential_search() -> None:
    """With one node per round and no incumbent found by polishing, a round is one sequential expansion."""
    model = Interval()
    seq, one = run(), run(model, pool=SerialPool(model, 1))
    assert one.nodes == seq.nodes and one.best.cost == seq.best.cost and one.history_lb == seq.history_lb


def test_node_limit_is_passed_by_less_than_two_rounds_of_children() -> None:
    model = Interval()
    out = run(model, max_nodes=7, pool=SerialPool(model, 4))
    assert not out.closed and 7 <= out.nodes < 7 + 2 * 4
    assert out.lower_bound <= F_MIN + 1e-12 <= out.best.cost + 1e-12


@pytest.mark.parametrize(("kwargs", "field"), [({"batch": 0}, "batch"), ({"batch": 2, "chunks": 0}, "chunks"), ({"batch": True}, "batch")])
def test_serial_pool_refuses_a_bad_size_in_one_line(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}: must be an integer >= 1"):
        SerialPool(Interval(), **kwargs)


def _serial(monkeypatch: pytest.MonkeyPatch, batch: int) -> None:
    """``workers >= 2`` runs on the in-process pool (OBBT split in ``workers`` chunks, as on the remote pools)."""
    monkeypatch.setattr(mc, "make_pool", lambda workers, address: SerialPool(None, batch, chunks=workers))


class _RecordingPool(SerialPool):
    """The in-process pool, noting when it is made, handed its model and closed."""

    def __init__(self, events: list[str], workers: int) -> None:
        events.append("pool")
        super().__init__(None, 2, chunks=workers)
        self.events = events

    def attach(self, model, make_model) -> None:
        self.events.append("attach")
        super().attach(model, make_model)

    def restarts(self, cand, indices, budget):
        assert self.model is not None  # the model came first
        return super().restarts(cand, indices, budget)

    def close(self) -> None:
        self.events.append("close")


def _record(monkeypatch: pytest.MonkeyPatch, fail: bool = False) -> list[str]:
    events: list[str] = []
    monkeypatch.setattr(mc, "make_pool", lambda workers, address: _RecordingPool(events, workers))
    presolve = mc.occupation_bounds

    def occupation_bounds(*args, **kwargs):
        events.append("presolve")
        if fail:
            raise RuntimeError("presolve failed")
        return presolve(*args, **kwargs)

    monkeypatch.setattr(mc, "occupation_bounds", occupation_bounds)
    return events


def test_the_pool_starts_before_the_presolve_and_gets_the_model_after_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """Ray's start (the pool's creation) runs beside the presolve; the model is handed over before any work."""
    events = _record(monkeypatch)
    r = solve(rung_instance(2), method="mccormick", rel_gap=1e-6, workers=2, restarts=2, time_limit=120)
    assert r.status == "optimal"
    assert events == ["pool", "presolve", "attach", "close"]


def test_a_pool_made_before_a_failing_presolve_is_closed(monkeypatch: pytest.MonkeyPatch) -> None:
    events = _record(monkeypatch, fail=True)
    with pytest.raises(RuntimeError, match="presolve failed"):
        solve(rung_instance(2), method="mccormick", rel_gap=1e-6, workers=2, time_limit=120)
    assert events == ["pool", "presolve", "close"]


@pytest.mark.parametrize("name", ["rung2", "rung8", "random4", "random5"])
def test_mccormick_rounds_agree_with_the_sequential_solve(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """Both closed at 1e-6: each one's cost is within the gap of the other's bound, whatever the order of nodes."""
    make = {
        "rung2": lambda: rung_instance(2),
        "rung8": lambda: rung_instance(8),
        "random4": lambda: random_instance(4, 3, 2, 2, norm="next_state"),
        "random5": lambda: random_instance(5, 2, 2, 0, norm="next_state"),
    }
    inst = make[name]()
    seq = solve(inst, method="mccormick", rel_gap=1e-6, time_limit=120)
    _serial(monkeypatch, 3)
    par = solve(inst, method="mccormick", rel_gap=1e-6, time_limit=120, workers=3)
    assert seq.status == par.status == "optimal"
    tol = 1e-6 * abs(seq.cost) + 1e-6
    assert par.lower_bound <= seq.cost + tol and seq.lower_bound <= par.cost + tol
    assert inst.kappa(par.forklift_policy, par.power_policy) <= inst.threshold + 1e-9
    assert inst.cost(par.forklift_policy, par.power_policy) == pytest.approx(par.cost, rel=1e-9)


@pytest.mark.parametrize(
    "workers,address,rule",
    [
        (0, None, "workers must be an integer >= 1"),
        (True, None, "workers must be an integer >= 1"),
        (1.5, None, "workers must be an integer >= 1"),
        (2, "", "address must be a Ray address"),
        (1, "10.0.0.1:6379", "address needs workers >= 2"),
        (2, "nohost", "address must be host:port"),
    ],
)
def test_bad_worker_options_are_one_line(workers: object, address: object, rule: str) -> None:
    with pytest.raises(ValueError) as exc:
        check_workers(workers, address)
    assert rule in str(exc.value) and len(str(exc.value).splitlines()) == 1
    # through solve too, before any Ray starts
    with pytest.raises(ValueError, match="method_options: "):
        solve(random_instance(3, 2, 2, 0, norm="next_state"), method="mccormick", workers=workers, address=address)


@pytest.mark.parametrize("restarts", [-1, 2.5, True, "4"])
def test_bad_restarts_are_one_line(restarts: object) -> None:
    with pytest.raises(ValueError, match="^method_options: restarts must be an integer >= 0 or None") as exc:
        solve(random_instance(3, 2, 2, 0, norm="next_state"), method="mccormick", restarts=restarts)
    assert len(str(exc.value).splitlines()) == 1


def test_restarts_need_next_state_rows() -> None:
    inst = random_instance(4, 2, 2, 0, tightness=0.5, norm="aggregated")
    with pytest.raises(ValueError, match="^method_options: restarts perturb per-state outages: next-state rows only") as exc:
        solve(inst, method="mccormick", restarts=2)
    assert len(str(exc.value).splitlines()) == 1
    assert solve(inst, method="mccormick", restarts=0).status in ("optimal", "infeasible")  # none asked: no refusal


def test_cli_refuses_workers_for_other_methods(inst_file) -> None:
    r = run_codesign("solve", inst_file, "--workers", "2", "--method", "scip", "--json")
    assert r.returncode == 2 and "--workers/--address: only method mccormick" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_codesign("solve", inst_file, "--workers", "0")
    assert r.returncode == 2 and "--workers" in r.stderr and "Traceback" not in r.stderr


def _ray_pool(monkeypatch: pytest.MonkeyPatch) -> None:
    """``workers >= 2`` on a local Ray (:class:`RayPool`, what ``address`` gives on a cluster) instead of processes."""
    pytest.importorskip("ray")
    from sddc_gym.codesign.pools import RayPool

    monkeypatch.setattr(mc, "make_pool", lambda workers, address: RayPool(workers, None, per_worker=PER_WORKER))


@pytest.mark.parametrize("pool", ["process", pytest.param("ray", marks=pytest.mark.slow)])
def test_remote_pools_are_the_serial_pool_node_for_node(monkeypatch: pytest.MonkeyPatch, pool: str) -> None:
    """Two workers (this process and a spawned process, or a Ray actor) run the rounds of the in-process pool
    (``2 PER_WORKER`` nodes a round) and share the start pair's restarts: the same nodes and pair."""
    inst = random_instance(6, 3, 3, 0, tightness=0.5, norm="next_state")
    if pool == "ray":
        _ray_pool(monkeypatch)
    remote = solve(inst, method="mccormick", rel_gap=1e-4, time_limit=300, workers=2, restarts=5)
    _serial(monkeypatch, 2 * PER_WORKER)
    serial = solve(inst, method="mccormick", rel_gap=1e-4, time_limit=300, workers=2, restarts=5)
    assert remote.status == serial.status == "optimal"
    assert remote.nodes == serial.nodes and remote.cost == serial.cost
    assert remote.info["restarts"] == serial.info["restarts"] == 5
    assert remote.info["cost_before_restarts"] == serial.info["cost_before_restarts"] >= remote.cost
    # the LPs run in other processes (fresh HiGHS instances): the bound may differ in its last bits
    assert remote.lower_bound == pytest.approx(serial.lower_bound, rel=1e-12)
    assert np.array_equal(remote.forklift_policy, serial.forklift_policy) and np.array_equal(remote.power_policy, serial.power_policy)


def _rung_model(n: int) -> tuple[mc.McCormickModel, object, float]:
    from sddc_gym.codesign.budget import Budget
    from sddc_gym.codesign.flow_bounds import occupation_bounds

    inst = rung_instance(n)
    model = mc.McCormickModel(inst, mc.build_relaxation(inst, occupation_bounds(inst, Budget()), "auto", None))
    return model, model.root(), solve(inst, method="mccormick", rel_gap=1e-6).cost


def test_split_obbt_keeps_the_optimum() -> None:
    """One chunk is the sequential pass (the same box); with two chunks the box stays inside the root and its relaxation
    still bounds the optimum from below (a necessary condition of not cutting it off)."""
    from sddc_gym.codesign.budget import Budget

    model, root, best = _rung_model(4)
    seq = model.tighten_root(root, best, Budget())
    one = model.tighten_root(root, best, Budget(), pool=SerialPool(model, 1))
    two = model.tighten_root(root, best, Budget(), pool=SerialPool(model, 2))
    assert np.array_equal(seq.lo, one.lo) and np.array_equal(seq.hi, one.hi)
    for box in (seq, two):
        assert np.all(box.lo >= root.lo - 1e-12) and np.all(box.hi <= root.hi + 1e-12)
        out = model.bound(box, Budget())
        assert out is not None and out[0] <= best * (1 + 1e-9)


def test_a_search_in_rounds_resumes_from_its_checkpoint_to_the_same_answer(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """Saved between rounds (the heap is whole then), a node-limited search in rounds resumes to the uninterrupted one."""
    import math

    from sddc_gym.codesign.checkpoint import Checkpoint, load_checkpoint

    _serial(monkeypatch, 3)
    inst = random_instance(4, 3, 2, 2, norm="next_state")
    full = solve(inst, method="mccormick", rel_gap=1e-6, workers=3)
    path = tmp_path / "ck.npz"
    part = solve(inst, method="mccormick", rel_gap=1e-6, workers=3, max_nodes=full.nodes // 2, checkpoint=Checkpoint(path, math.inf))
    assert part.status == "limit" and 0 < part.nodes < full.nodes
    res = solve(inst, method="mccormick", rel_gap=1e-6, workers=3, resume=load_checkpoint(path))
    assert res.info["resumed_nodes"] == part.nodes
    assert res.status == full.status == "optimal" and res.nodes == full.nodes
    assert res.cost == full.cost and res.lower_bound == full.lower_bound
    assert np.array_equal(res.forklift_policy, full.forklift_policy) and np.array_equal(res.power_policy, full.power_policy)
