"""The factory-floor generator and its ladder of rungs (docs/factory.md).

Every expected value is computed here independently of the generator: transitions by brute force
over joint states, shadowing from a geometry worked out by hand, outage from the closed form,
least kappa by enumerating deterministic policies on the small rungs.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest

import sddc_gym
from sddc_gym.codesign import least_kappa, mdp_optimum, solve
from sddc_gym.factory import RUNGS, FactoryFloor, env_id, factory_instance, rung_floor, rung_instance, rung_path
from sddc_gym.factory.cli import instance_document, main
from sddc_gym.factory.floor import (
    joint_cost,
    joint_loss_db,
    joint_transitions,
    route_losses,
    segment_cell_distance,
    segment_meets_cell,
)
from sddc_gym.factory.rungs import LADDER_PROFILES, VERSIONS

# A tiny floor: 2 forklifts, routes of 2 and 4 cells, a diagonal line of sight.
TINY = FactoryFloor(
    name="tiny",
    width=3,
    height=3,
    routes=(((0, 0), (1, 0)), ((1, 1), (2, 1), (2, 2), (1, 2))),
    ap=(0.1, 0.3),
    arm=(2.9, 2.7),
    shadow_db=5.0,
    near_db=2.0,
    near_radius=0.1,
    slip=0.2,
    idle_cost=1.0,
    move_cost=0.4,
)


def _single_step(n_cells: int, i: int, j: int, advance: bool, slip: float) -> float:
    """Pr{next cell j | cell i, action} for one forklift, from the verbal rule."""
    p_move = (1.0 - slip) if advance else slip
    return (p_move if j == (i + 1) % n_cells else 0.0) + ((1.0 - p_move) if j == i else 0.0)


# ---- transitions and costs -----------------------------------------------------------------
@pytest.mark.parametrize("floor", [TINY, rung_floor(16)], ids=["tiny", "N16"])
def test_joint_transitions_are_the_product_of_independent_forklifts(floor):
    P = joint_transitions(floor)
    lengths = floor.route_lengths
    n, m = floor.n_states, floor.n_actions
    assert P.shape == (m, n, n)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    # joint state s = (i_0, ..., i_{K-1}) in mixed radix, joint action a = (a_0, ...) in base 2, first forklift most significant
    states = list(itertools.product(*(range(k) for k in lengths)))
    actions = list(itertools.product((0, 1), repeat=floor.n_forklifts))
    brute = np.zeros((m, n, n))
    for a, acts in enumerate(actions):
        for s, src in enumerate(states):
            for t, dst in enumerate(states):
                brute[a, s, t] = math.prod(
                    _single_step(lengths[k], src[k], dst[k], acts[k] == 1, floor.slip) for k in range(floor.n_forklifts)
                )
    np.testing.assert_allclose(P, brute, rtol=0, atol=1e-15)


@pytest.mark.parametrize("n", [128, 256])
def test_large_rungs_are_sparse_kronecker_chains_on_the_same_floor(n):
    """Rungs 128 and 256: the shipped P has exactly the 2^K successors the per-forklift rule gives, with its values."""
    floor, inst = rung_floor(n), rung_instance(n)
    assert (floor.width, floor.height, floor.ap, floor.arm) == (
        rung_floor(64).width,
        rung_floor(64).height,
        rung_floor(64).ap,
        rung_floor(64).arm,
    )
    k, lengths = floor.n_forklifts, floor.route_lengths
    assert math.prod(lengths) == n == inst.n_states and inst.n_actions == 2**k == 8
    P = inst.P
    np.testing.assert_allclose(P.sum(axis=2), 1.0, rtol=0, atol=1e-12)
    assert np.count_nonzero(P) == inst.n_actions * n * 2**k  # each forklift keeps its cell or advances
    radix = [math.prod(lengths[j + 1 :]) for j in range(k)]
    rng = np.random.default_rng(0)
    for a in range(inst.n_actions):
        acts = [(a >> (k - 1 - j)) & 1 for j in range(k)]
        for s in rng.choice(n, size=16, replace=False):
            src = [(int(s) // radix[j]) % lengths[j] for j in range(k)]
            expect = {}
            for moves in itertools.product((0, 1), repeat=k):
                dst = [(src[j] + moves[j]) % lengths[j] for j in range(k)]
                p = math.prod(_single_step(lengths[j], src[j], dst[j], acts[j] == 1, floor.slip) for j in range(k))
                expect[sum(d * r for d, r in zip(dst, radix))] = p
            got = {int(t): float(P[a, s, t]) for t in np.flatnonzero(P[a, s])}
            assert got.keys() == expect.keys()
            np.testing.assert_allclose([got[t] for t in expect], list(expect.values()), rtol=0, atol=1e-15)
    # every route meets or skirts the line of sight, so every forklift's position changes the outage
    assert all(np.ptp(losses) > 0 for losses in route_losses(floor))
    # the McCormick LP is assembled sparse: its entries grow like N M 2^K, not like the dense N^2 M
    from sddc_gym.codesign.mccormick_lp import build_relaxation, relaxation_too_large

    rel = build_relaxation(inst, d_bounds=(np.zeros(n), np.ones(n)))
    assert not relaxation_too_large(inst)
    assert rel.A_eq.nnz + rel.A_ub.nnz < 40 * n * inst.n_actions < rel.c.size * (rel.A_eq.shape[0] + rel.A_ub.shape[0]) / 100


def test_joint_cost_sums_per_forklift_idle_and_move_costs():
    c = joint_cost(TINY)
    # actions (stay, stay), (stay, advance), (advance, stay), (advance, advance)
    np.testing.assert_allclose(c, np.tile([2.0, 1.4, 1.4, 0.8], (TINY.n_states, 1)))


def _positions(floor):
    return list(itertools.product(*(range(k) for k in floor.route_lengths)))


# ---- geometry, shadowing and outage --------------------------------------------------------
def test_segment_cell_intersection_matches_the_hand_computed_diagonal():
    # y = 0.3 + (2.4/2.8)(x - 0.1) crosses y = 1 at x = 0.917 and y = 2 at x = 2.083
    meets = {(x, y) for x in range(3) for y in range(3) if segment_meets_cell(TINY.ap, TINY.arm, (x, y))}
    assert meets == {(0, 0), (0, 1), (1, 1), (2, 1), (2, 2)}
    # corner (1, 1) of cell (1, 0) is |0.9*2.4 - 0.7*2.8| / |(2.8, 2.4)| from the line
    hand = abs(0.9 * 2.4 - 0.7 * 2.8) / math.hypot(2.8, 2.4)
    assert segment_cell_distance(TINY.ap, TINY.arm, (1, 0)) == pytest.approx(hand, rel=1e-12)
    assert segment_cell_distance(TINY.ap, TINY.arm, (1, 2)) == pytest.approx(hand, rel=1e-12)  # its corner (2, 2)
    far = abs(0.9 * 2.4 - 1.7 * 2.8) / math.hypot(2.8, 2.4)  # corner (1, 2) of cell (0, 2)
    assert segment_cell_distance(TINY.ap, TINY.arm, (0, 2)) == pytest.approx(far, rel=1e-12)
    assert segment_cell_distance(TINY.ap, TINY.arm, (1, 1)) == 0.0


def test_shadowing_and_outage_match_the_hand_computed_tiny_floor():
    # forklift 0: (0,0) on the LOS (5 dB), (1,0) near (2 dB); forklift 1: (1,1) on, (2,1) on, (2,2) on, (1,2) near
    per0 = [5.0, 2.0]
    per1 = [5.0, 5.0, 5.0, 2.0]
    hand = np.array([a + b for a in per0 for b in per1])
    np.testing.assert_allclose(joint_loss_db(TINY), hand)
    inst = factory_instance(TINY)
    g = TINY.snr_threshold * TINY.noise_power / (2.0 * TINY.sigma**2)
    psi2 = 10.0 ** (-hand / 10.0)
    p = np.array(TINY.power_levels)
    theta = 1.0 - np.exp(-g / (p[None, :] * psi2[:, None]))
    np.testing.assert_allclose(inst.theta, theta, atol=1e-12)


def test_outage_grows_with_blockers_and_falls_with_power():
    floor = rung_floor(64)
    theta = rung_instance(64).theta
    loss = joint_loss_db(floor)
    assert np.all(np.diff(theta, axis=1) < 0.0)  # more power, less outage
    order = np.argsort(loss, kind="stable")
    for s, t in zip(order[:-1], order[1:]):
        if loss[t] > loss[s]:
            assert np.all(theta[t] > theta[s])  # more blocking loss, more outage at every power
        else:
            np.testing.assert_array_equal(theta[t], theta[s])
    # forklifts standing on the LOS, counted from the geometry: one more blocker (same near count) means more outage
    on = np.array([[segment_meets_cell(floor.ap, floor.arm, floor.routes[k][i]) for k, i in enumerate(pos)] for pos in _positions(floor)])
    blockers = on.sum(axis=1)
    near = np.rint((loss - floor.shadow_db * blockers) / floor.near_db).astype(int)
    assert set(blockers) == {0, 1, 2, 3}
    for s, t in itertools.product(range(floor.n_states), repeat=2):
        if near[s] == near[t] and blockers[t] == blockers[s] + 1:
            assert np.all(theta[t] > theta[s])
    # deeper shadow per blocker: every row with a blocker gets worse, the others stay
    deeper = factory_instance(dataclasses.replace(floor, shadow_db=floor.shadow_db + 1.0)).theta
    assert np.all(deeper[blockers > 0] > theta[blockers > 0])
    np.testing.assert_array_equal(deeper[blockers == 0], theta[blockers == 0])


# ---- validation --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"routes": ()}, "routes"),
        ({"routes": (((0, 0), (2, 0)),)}, "routes[0]"),
        ({"routes": (((0, 0), (0, 1)), ((0, 1), (1, 1)))}, "routes[1]"),
        ({"routes": (((0, 0), (0, 5)),)}, "routes[0]"),
        ({"routes": (((0, 0), (0, 0)),)}, "routes[0]"),
        ({"ap": (9.0, 0.5)}, "ap"),
        ({"arm": TINY.ap}, "arm"),
        ({"power_levels": (2.0, 1.0, 4.0)}, "power_levels"),
        ({"power_cost": (0.1, 0.2)}, "power_cost"),
        ({"shadow_db": 0.0}, "shadow_db"),
        ({"near_radius": -1.0}, "near_radius"),
        ({"slip": 1.0}, "slip"),
        ({"alpha": 1.0}, "alpha"),
        ({"tightness": 0.0}, "tightness"),
        ({"name": ""}, "name"),
    ],
)
def test_bad_floors_raise_one_value_error_naming_the_field(change, field):
    with pytest.raises(ValueError, match=rf"^{re.escape(field)}:"):
        dataclasses.replace(TINY, **change)


@pytest.mark.parametrize("fn", [rung_floor, rung_instance, rung_path, env_id])
@pytest.mark.parametrize("bad", [3, 0, True, "16", 16.0, 512])
def test_bad_rung_names_n_and_lists_the_rungs(fn, bad):
    with pytest.raises(ValueError, match=r"^n: must be one of the rungs \(2, 4, 8, 16, 32, 64, 128, 256\)"):
        fn(bad)


# ---- the shipped rungs -------------------------------------------------------------------
def test_rungs_and_env_ids():
    assert RUNGS == (2, 4, 8, 16, 32, 64, 128, 256)
    assert sddc_gym._FACTORY_RUNGS == RUNGS  # registration repeats them without importing the factory
    assert sddc_gym._FACTORY_VERSIONS == VERSIONS == (0, 1)
    for n in RUNGS:
        assert env_id(n) == f"SDDC-Factory-N{n}-v0"
        assert env_id(n) in gym.registry
        assert env_id(n, 1) == f"SDDC-Factory-N{n}-v1" and env_id(n, 1) in gym.registry
        floor = rung_floor(n)
        assert floor.n_states == n and floor.n_actions <= 9
    assert rung_floor(np.int64(16)) == rung_floor(16)


@pytest.mark.parametrize("fn", [rung_instance, rung_path, env_id])
@pytest.mark.parametrize("bad", [2, -1, True, "1", 1.0])
def test_bad_ladder_version_names_version_and_lists_them(fn, bad):
    with pytest.raises(ValueError, match=r"^version: must be one of the ladder versions \(0, 1\)"):
        fn(2, bad)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("n", RUNGS)
def test_shipped_json_equals_the_generator(n, version):
    shipped = json.loads(rung_path(n, version).read_text())
    assert shipped == instance_document(rung_floor(n), version)
    assert rung_instance(n, version).to_dict() == factory_instance(rung_floor(n), LADDER_PROFILES[version]).to_dict()
    assert rung_instance(n, version).profile == LADDER_PROFILES[version]


def test_generate_check_passes_and_bad_cli_input_exits_2(tmp_path, capsys):
    assert main(["generate", "--check"]) == 0
    (tmp_path / "file").write_text("")  # a missing --out is created (as in every CLI); a file in the way is refused
    assert main(["plot", "--out", str(tmp_path / "file")]) == 2
    assert main(["table", "--solve", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error: --") for line in err)


def _brute_least_kappa(inst) -> float:
    """Least next_state kappa by enumerating every deterministic forklift policy at the least-outage power."""
    theta_min = inst.theta.min(axis=1)
    best = np.inf
    for acts in itertools.product(range(inst.n_actions), repeat=inst.n_states):
        P_pi = inst.P[list(acts), np.arange(inst.n_states)]
        best = min(best, float(np.max(P_pi @ theta_min)))
    return best


@pytest.mark.parametrize("n", RUNGS)
def test_each_rung_is_feasible_and_its_constraint_binds(n):
    inst = rung_instance(n)
    assert inst.profile == "proven-emulation" and inst.norm == "next_state" and inst.n_states == n
    k_min = least_kappa(inst)[0]
    if n <= 8:
        assert k_min == pytest.approx(_brute_least_kappa(inst), abs=1e-12)
    pi_free, _ = mdp_optimum(inst)
    u_cheap = np.zeros((n, inst.n_levels))
    u_cheap[:, int(np.argmin(inst.channel.power_cost))] = 1.0
    k_free = inst.kappa(pi_free, u_cheap)
    assert k_min < inst.threshold < k_free
    # the threshold is the proven profile's at the shipped T: xi(T) minus the bound-level margin
    c = inst.safety
    xi = 1.0 + (c.L2 * c.gamma1 + c.L1 * c.w_lower) * math.expm1(-c.L1 * inst.T) / (c.L1 * c.w_lower)
    margin = c.gamma1 * c.offset * (-math.expm1(-c.L1 * inst.T)) / (c.L1 * c.w_lower * inst.bound_level)
    assert inst.threshold == pytest.approx(xi - margin, rel=1e-12)


@pytest.mark.parametrize("n", RUNGS)
def test_each_lifted_rung_sits_at_a_shipped_proof_that_admits_its_target(n):
    """Ladder v1: ``T`` is the largest interval with a lifted proof admitting the rung's target (tightness 0.5)."""
    from sddc_gym.certificate import CERT_TOL, lifted_proofs

    inst, old = rung_instance(n, 1), rung_instance(n)
    assert inst.profile == "proven" and inst.norm == "lifted" and inst.theta.tolist() == old.theta.tolist()
    k_min = least_kappa(inst)[0]
    pi_free, _ = mdp_optimum(inst)
    u_cheap = np.zeros((n, inst.n_levels))
    u_cheap[:, int(np.argmin(inst.channel.power_cost))] = 1.0
    k_free = inst.kappa(pi_free, u_cheap)
    target = k_min + 0.5 * (k_free - k_min)
    proofs = [p for p in lifted_proofs() if p.bound <= inst.bound_level and p.kappa_star - CERT_TOL >= target]
    assert max(p.T for p in proofs) == inst.T  # no proven interval beyond it admits the target
    at_T = max(p.kappa_star for p in proofs if p.T == inst.T)
    assert inst.threshold == at_T - CERT_TOL and k_min < target <= inst.threshold < k_free


def test_smallest_rung_optimum_pays_for_the_constraint():
    inst = rung_instance(2)
    res = solve(inst, time_limit=30)
    assert res.status == "optimal"
    assert inst.kappa(res.forklift_policy, res.power_policy) <= inst.threshold + 1e-9
    _, v_mdp = mdp_optimum(inst)
    assert res.cost > v_mdp + inst.weight * float(inst.channel.power_cost.min()) + 1e-3  # the cheap pair is not feasible


# ---- envs --------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 4, 8, 16, 64])
def test_env_ids_make_reset_step(n):
    env = gym.make(env_id(n))
    assert env.spec.max_episode_steps == math.ceil(8.0 / rung_instance(n).T - 1e-9)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(env.unwrapped.cfg.instance.theta, rung_instance(n).theta)
    for _ in range(1 if n == 64 else 5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not terminated and not truncated
        assert 0 <= int(info["forklift_state"]) < n
    assert gym.make(env.spec).unwrapped.rung == n
    env.close()


@pytest.mark.parametrize("n", [2, 64])
def test_lifted_ladder_env_ids_make_the_v1_rung(n):
    env = gym.make(env_id(n, 1))
    inst = rung_instance(n, 1)
    assert env.unwrapped.cfg.T == inst.T != rung_instance(n).T
    assert env.spec.max_episode_steps == math.ceil(8.0 / inst.T - 1e-9)
    assert env.spec.kwargs == {"rung": n, "version": 1}
    rebuilt = gym.make(env.spec).unwrapped
    assert (rebuilt.rung, rebuilt.version) == (n, 1) and rebuilt.cfg.instance.threshold == inst.threshold
    obs, _ = env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    venv = gym.make_vec(env_id(n, 1), num_envs=2)
    assert (venv.unwrapped.rung, venv.unwrapped.version) == (n, 1) and venv.reset(seed=0)[0].shape[0] == 2
    env.close()
    venv.close()


def test_env_horizon_rule_and_vector_env():
    env = gym.make(env_id(2), max_episode_steps=3)
    env.reset(seed=1)
    steps = 0
    while True:
        steps += 1
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert steps == 3 and env.spec.max_episode_steps == 3  # gym.make's TimeLimit(3)
    T = env.unwrapped.cfg.T
    assert gym.make(env_id(2), episode_seconds=3 * T).unwrapped.max_episode_steps == 3  # the env's own horizon
    venv = gym.make_vec(env_id(4), num_envs=2)
    obs, _ = venv.reset(seed=0)
    assert obs.shape[0] == 2
    with pytest.raises(ValueError, match="^instance:"):
        gym.make(env_id(2), instance=rung_instance(4))


def test_floor_plot_writes_a_png(tmp_path):
    from sddc_gym.factory.plot import draw_floor

    path = tmp_path / "f.png"
    draw_floor(TINY, "tiny", path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("n", [128, 256])
def test_large_rung_solve_returns_a_certified_pair_and_a_valid_bound(n):
    """On rungs 128 and 256 the McCormick method runs (sparse LP) and returns an exactly certified pair and a bound
    below it; the pair's cost is re-evaluated here by a dense solve of the occupation measure."""
    inst = rung_instance(n)
    res = solve(inst, method="mccormick", rel_gap=1e-3, time_limit=600)
    assert res.method == "mccormick" and res.status in ("optimal", "limit")
    pi, u = res.forklift_policy, res.power_policy
    assert inst.kappa(pi, u) <= inst.threshold
    P_pi = np.einsum("sa,ast->st", pi, inst.P)
    d = (1 - inst.alpha) * np.linalg.solve(np.eye(n) - inst.alpha * P_pi.T, inst.mdp.initial)
    assert float(d @ ((pi * inst.mdp.cost).sum(1) + inst.weight * (u @ inst.channel.power_cost))) == pytest.approx(res.cost, rel=1e-10)
    _, v_mdp = mdp_optimum(inst)
    assert v_mdp + inst.weight * float(inst.channel.power_cost.min()) - 1e-9 <= res.lower_bound <= res.cost
