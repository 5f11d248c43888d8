"""Bad input ("Nothing lost"): one clear ValueError naming the field, nothing changed by a refused call."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sddc_gym.envs import MAX_N_SUB, ArmForkliftEnv, ArmForkliftVectorEnv

BAD_ACTIONS = [
    (np.array([0.7, 1.9]), "integers"),
    ([1, 1, 1], "shape"),
    ("11", "array-like"),
    (None, "array-like"),
    (1, "shape"),
    ({}, "array-like"),
    ([], "shape"),
    ([1], "shape"),
    ([np.nan, 0], "finite"),
    ([np.inf, 0], "finite"),
    ([True, False], "booleans"),
    ([2, 0], "lie in"),
    (np.array([0, -1]), "lie in"),
    (np.array([0, 5], dtype=np.uint8), "lie in"),
    ([[0, 1], [1]], "array-like"),
    (object(), "array-like"),
    ([1e300, 0], "range"),
]


@pytest.fixture(scope="module")
def env() -> ArmForkliftEnv:
    return ArmForkliftEnv(profile="paper")


@pytest.mark.parametrize(("action", "rule"), BAD_ACTIONS)
def test_bad_action_raises_one_value_error(env: ArmForkliftEnv, action: object, rule: str) -> None:
    env.reset(seed=0)
    before = (env.forklift_state, env.arm_state[0].copy(), env.np_random.bit_generator.state)
    with pytest.raises(ValueError, match=rf"^action: .*{rule}"):
        env.step(action)
    after = (env.forklift_state, env.arm_state[0], env.np_random.bit_generator.state)
    assert before[0] == after[0] and np.array_equal(before[1], after[1]) and before[2] == after[2]
    env.step(np.array([0, 1]))  # still usable


@pytest.mark.parametrize("action", [[0, 1], (1, 0), np.array([1.0, 0.0]), np.array([1, 1], dtype=np.int8), [np.int64(1), 0]])
def test_well_formed_actions_are_accepted(env: ArmForkliftEnv, action: object) -> None:
    env.reset(seed=0)
    ref = ArmForkliftEnv(profile="paper")
    ref.reset(seed=0)
    out, want = env.step(action), ref.step(np.asarray(action, dtype=np.int64))
    np.testing.assert_array_equal(out[0], want[0])
    assert out[1] == want[1]


@pytest.mark.parametrize(
    ("actions", "rule"),
    [
        (np.full((3, 2), 0.5), "integers"),
        (np.ones((2, 2), dtype=int), "shape"),
        (np.ones(6, dtype=int), "shape"),
        ("11", "array"),
        (None, "array"),
        ([[0, 1], [1, 0], [np.nan, 0]], "finite"),
        (np.array([[0, 1], [1, 0], [0, 2]]), "lie in"),
        (np.ones((3, 2), dtype=bool), "booleans"),
    ],
)
def test_bad_vector_actions(actions: object, rule: str) -> None:
    venv = ArmForkliftVectorEnv(3, profile="paper")
    venv.reset(seed=0)
    state = venv.state.copy()
    with pytest.raises(ValueError, match=rf"^actions: .*{rule}"):
        venv.step(actions)
    np.testing.assert_array_equal(venv.state, state)
    venv.step([[0, 1], [1, 0], [1, 1]])  # lists of ints are fine


BAD_OPTIONS = [
    (42, "options"),
    ("q", "options"),
    ({"forklift_state": 0.7}, "options.forklift_state"),
    ({"forklift_state": 2}, "options.forklift_state"),
    ({"forklift_state": -1}, "options.forklift_state"),
    ({"forklift_state": True}, "options.forklift_state"),
    ({"forklift_state": "0"}, "options.forklift_state"),
    ({"forklift_state": [0, 1, 1]}, "options.forklift_state"),
    ({"q": [np.nan, np.nan]}, "options.q"),
    ({"q": [1, 2, 3]}, "options.q"),
    ({"q": "ab"}, "options.q"),
    ({"q": None}, "options.q"),
    ({"qd": [0.0, np.inf]}, "options.qd"),
    ({"qd": [[0.0, 1.0]]}, "options.qd"),
    ({"bogus": 1}, "options"),
]


@pytest.mark.parametrize(("options", "field"), BAD_OPTIONS)
def test_bad_reset_options_leave_the_episode_intact(options: object, field: str) -> None:
    env = ArmForkliftEnv(profile="paper")
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.array([1, 0]))
    snap = (env.forklift_state, *env.arm_state, env.np_random.bit_generator.state, env._k)
    with pytest.raises(ValueError, match=rf"^{field}:"):
        env.reset(seed=99, options=options)
    now = (env.forklift_state, *env.arm_state, env.np_random.bit_generator.state, env._k)
    assert snap[0] == now[0] and snap[-2] == now[-2] and snap[-1] == now[-1] == 5
    for a, b in zip(snap[1:5], now[1:5]):
        np.testing.assert_array_equal(a, b)
    env.step(np.array([1, 0]))  # the episode goes on


@pytest.mark.parametrize(("options", "field"), BAD_OPTIONS)
def test_bad_vector_reset_options(options: object, field: str) -> None:
    venv = ArmForkliftVectorEnv(2, profile="paper")
    venv.reset(seed=3)
    venv.step(np.ones((2, 2), dtype=int))
    q, rng_state = venv.q.copy(), venv.np_random.bit_generator.state
    with pytest.raises(ValueError, match=rf"^{field}:"):
        venv.reset(seed=5, options=options)
    np.testing.assert_array_equal(venv.q, q)
    assert venv.np_random.bit_generator.state == rng_state


def test_good_reset_options() -> None:
    env = ArmForkliftEnv(profile="paper")
    obs, info = env.reset(seed=0, options={"forklift_state": np.int64(1), "q": (0.01, 0.02), "qd": np.zeros(2)})
    assert info["forklift_state"] == 1 and obs[1] == 1.0
    np.testing.assert_allclose(env.arm_state[0], [0.01, 0.02])
    venv = ArmForkliftVectorEnv(3, profile="paper")
    venv.reset(seed=0, options={"forklift_state": [0, 1, 1], "q": np.zeros((3, 2))})
    np.testing.assert_array_equal(venv.state, [0, 1, 1])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"T": True}, "T"),
        ({"T": np.bool_(True)}, "T"),
        ({"T": "0.05"}, "T"),
        ({"r_safe": True}, "r_safe"),
        ({"disturbance": False}, "disturbance"),
        ({"n_sub": 10**9}, "n_sub"),
        ({"n_sub": MAX_N_SUB + 1}, "n_sub"),
        ({"T": 1e-320}, "T"),
        ({"max_episode_steps": True}, "max_episode_steps"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}:"):
        ArmForkliftEnv(**kwargs)
    with pytest.raises(ValueError, match=rf"^{field}:"):
        ArmForkliftVectorEnv(2, **kwargs)


def test_n_sub_limit_message_names_the_limit() -> None:
    with pytest.raises(ValueError, match=str(MAX_N_SUB)):
        ArmForkliftEnv(n_sub=10**9)
    assert ArmForkliftEnv(n_sub=MAX_N_SUB, profile="paper").cfg.n_sub == MAX_N_SUB


# --- fuzz ------------------------------------------------------------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 4),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3),
    st.just({}),
)
_actions = st.one_of(
    _scalars,
    st.lists(_scalars, max_size=4),
    st.lists(st.integers(-1, 2), min_size=2, max_size=2),
    st.lists(st.floats(-1, 3), min_size=2, max_size=2),
    st.lists(st.lists(st.integers(0, 1), max_size=3), max_size=3),
    st.tuples(st.integers(0, 1), st.integers(0, 1)).map(np.array),
)
_values = st.one_of(_scalars, st.lists(_scalars, max_size=3), st.lists(st.floats(-1, 1), min_size=2, max_size=2))
_options = st.one_of(
    _scalars,
    st.dictionaries(st.sampled_from(["forklift_state", "q", "qd", "other"]), _values, max_size=3),
)

_FUZZ_ENV = ArmForkliftEnv(profile="paper", n_sub=1)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(action=_actions, options=_options)
def test_fuzz_step_and_reset(action: object, options: object) -> None:
    """Any action / reset options: a correct step or reset, or a ValueError naming the field."""
    env = _FUZZ_ENV
    try:
        obs, info = env.reset(seed=0, options=options)
        assert env.observation_space.contains(obs)
    except ValueError as exc:
        assert str(exc).startswith("options"), exc
        env.reset(seed=0)
    try:
        obs, r, te, tr, info = env.step(action)
    except ValueError as exc:
        assert str(exc).startswith("action: "), exc
        return
    a = np.asarray(action)
    assert a.shape == (2,) and 0 <= a[0] < 2 and 0 <= a[1] < 2
    assert env.observation_space.contains(obs) and np.isfinite(r)
    assert info["forklift_action"] == int(a[0]) and info["power_level"] == int(a[1])


_FUZZ_VENV = ArmForkliftVectorEnv(2, profile="paper", n_sub=1)


@settings(max_examples=150, deadline=None)
@given(
    actions=st.one_of(_actions, st.lists(st.lists(st.integers(-1, 2), min_size=2, max_size=2), min_size=2, max_size=2)), options=_options
)
def test_fuzz_vector_step_and_reset(actions: object, options: object) -> None:
    venv = _FUZZ_VENV
    try:
        venv.reset(seed=0, options=options)
    except ValueError as exc:
        assert str(exc).startswith("options"), exc
        venv.reset(seed=0)
    try:
        obs, *_ = venv.step(actions)
    except ValueError as exc:
        assert str(exc).startswith("actions: "), exc
        return
    a = np.asarray(actions)
    assert a.shape == (2, 2) and np.all((a >= 0) & (a < 2))
    assert venv.observation_space.contains(obs)
