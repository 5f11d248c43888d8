"""``SDDC-ArmForklift-v0`` / ``SDDC-ArmForklift-Paper-v0``: schedule a forklift and a radio so that a networked arm stays safe."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ..sampling import inverse_cdf_one
from ._checks import check_action_range, check_delivered, check_reset_options, coerce_actions
from ._compiled import CompiledIntegrator
from ._pinocchio import PinocchioIntegrator
from .core import CoreBacked, EnvCore
from .info import make_info, reset_info

DYNAMICS = ("pinocchio", "compiled")


class ArmForkliftEnv(CoreBacked, gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    A two-link robot arm tracks a sinusoidal reference under a feedback-linearising controller
    whose sensor measurements travel over a wireless link, the State-Dependent Dropout Channel
    (SDDC) of Hu, Wang, Orlik, Koike-Akino and Guo, "Co-design of Safe and Efficient Networked
    Control Systems in Factory Automation with State-dependent Wireless Fading Channels". A
    forklift moves between a region of good channel and a shadow region; where it is, and the
    transmit power chosen, set the probability that a packet is lost (``theta[s][l]``). The
    agent schedules the forklift (which has its own task cost) and the radio power (which costs
    energy) and must keep the arm's tracking error inside the safe set. The model is fixed by
    ``docs/model.md`` (sections 1-4); the oracle of ``sddc_gym.codesign`` solves the stationary
    co-design problem exactly.

    The certificate profile (``sddc_gym.certificate.get_profile``) fixes the default instance and
    so the interval ``T``: ``SDDC-ArmForklift-v0`` is ``profile="proven"`` (the lifted proof,
    ``T = 0.015 s``, 534 steps per 8 s episode), ``SDDC-ArmForklift-Emulation-v0`` is
    ``profile="proven-emulation"`` (the emulation proof, ``T = 0.005 s``, 1600 steps) and
    ``SDDC-ArmForklift-Paper-v0`` is ``profile="paper"`` (the paper's constants, ``T = 0.05 s``, 160 steps).

    One step is one transmission interval ``T``. At step ``k`` (time ``t_k = k T``), with the
    forklift in state ``s_k`` and the action ``(a_k, l_k)``:

    1. the packet ``(q(t_k), qd(t_k))`` is delivered with probability ``1 - theta[s_k][l_k]``
       (drawn from the env's ``np_random`` only); if delivered the controller's held measurement
       is reset to it, else the old one is kept;
    2. the arm is integrated over ``[t_k, t_k + T)`` through Pinocchio (RK4, ``n_sub`` substeps,
       ``pinocchio.aba``) with the controller acting on the held measurement;
    3. the forklift moves: ``s_{k+1} ~ P[a_k][s_k]``.

    ## Action Space

    ``MultiDiscrete([M, L])``: ``action[0]`` is the forklift action ``a`` (paper: 0 stay,
    1 go), ``action[1]`` the power level ``l`` (paper: 0 low ``pL``, 1 high ``pH``).
    ``step`` takes an int array (fast path) or any array-like of 2 integers (integral floats
    too); anything else (wrong shape, out of range, non-integer, NaN, booleans, strings, ``None``)
    raises one ``ValueError`` starting ``"action: "`` and naming the rule, before anything changes.

    ## Observation Space

    ``Box`` of float32. With ``obs_mode="full"`` (shape ``(N + 6,)``, ``N`` forklift states):

    | Num       | Observation                                                  | Min   | Max  |
    |-----------|--------------------------------------------------------------|-------|------|
    | 0..N-1    | one-hot forklift state ``s_k``                               | 0     | 1    |
    | N..N+1    | ``(q - q_d) / r_safe`` per joint, clipped                    | -10   | 10   |
    | N+2..N+3  | ``(qd - qd_d) / r_safe`` per joint, clipped                  | -10   | 10   |
    | N+4       | age of the held measurement, ``min(age, 50) / 50`` (intervals) | 0   | 1    |
    | N+5       | last packet delivered (1) or lost (0)                        | 0     | 1    |

    The age is the number of intervals since the measurement the controller holds was taken:
    1 after a delivery, +1 per loss, 0 right after reset. With ``obs_mode="forklift"`` the
    observation is the one-hot alone (shape ``(N,)``), which is what the oracle's stationary
    policies are functions of. Non-finite errors (after a divergence) are mapped to the clip
    value, so observations are always finite and inside the space.

    ## Rewards

    ``reward_k = -(c[s_k][a_k] + lambda * c_p[l_k])`` (forklift task cost plus weighted power
    cost), so ``(1 - alpha) sum_k alpha^k (-reward_k)`` estimates the oracle's objective ``J``.
    On a divergence the terminating step also charges ``divergence_penalty`` (default: the
    worst per-step cost times the steps left to truncation), so an agent cannot escape costs by
    crashing the arm. Safety is not in the reward: ``info["cost"]`` is ``1.0`` when
    ``|x(t_{k+1})|_inf > r_safe`` (Safety-Gymnasium convention), else ``0.0``.

    ``info`` (per step): ``cost``, ``step_cost`` (``c + lambda c_p``, no penalty), ``delivered``,
    ``outage`` (= not delivered), ``forklift_state`` (``s_k``), ``forklift_action``,
    ``power_level``, ``next_forklift_state`` (``s_{k+1}``), ``tracking_error`` (``x(t_{k+1})``,
    shape ``(4,)``, unscaled), ``diverged``, ``age``, ``time`` (``t_{k+1}``), ``reset`` (False).
    Values are numpy: ``np.float64`` / ``np.int64`` scalars, 0-d ``bool`` arrays, a float64
    ``(4,)`` array (``sddc_gym.envs.info.INFO_FIELDS``). ``reset`` returns the same keys with
    neutral values (cost 0, no packet, ``forklift_action = power_level = -1``, age 0, time 0,
    ``reset = True``), so every vector mode (native, ``"sync"``, ``"async"``) batches the same
    keys and dtypes, autoreset steps included. ``sddc_gym.wrappers`` sums the cost per episode
    (``EpisodeCostWrapper``, also for SB3's ``Monitor``) and offers Safety-Gymnasium's six-tuple
    step (``SafetyGymnasiumAdapter``).

    ## Starting State

    ``s_0 ~ D0``. The arm starts at the reference plus a uniform perturbation:
    ``q(0) = q_d(0) + U(-0.05, 0.05)`` rad and ``qd(0) = qd_d(0) + U(-0.05, 0.05)`` rad/s per
    joint (``init_q_noise``, ``init_qd_noise``). The controller's held measurement starts at the
    true initial state (age 0, last-delivery flag 1). ``reset(options=...)`` accepts
    ``forklift_state`` (integer in ``0..N-1``), ``q`` and ``qd`` (2 finite numbers each) to fix
    the start; they are validated before anything changes, so a refused reset (one
    ``ValueError`` naming ``options.<key>``) leaves the current episode and the RNG intact.

    ## Episode End

    1. Termination (divergence): ``|x(t_{k+1})|_inf > divergence_bound`` (default ``1e3``) or
       ``x`` non-finite. ``info["diverged"]`` is ``True`` and the observation is finite.
    2. Truncation: an episode is ``episode_seconds`` (default 8 s) of simulated time,
       ``max_episode_steps = ceil(episode_seconds / T)`` steps (534 at the default
       ``T = 0.015``, 160 at ``T = 0.05``, 400 for ``gym.make(id, T=0.02)``). The env truncates
       itself at this horizon; the ids are registered without a ``TimeLimit``, so the rule holds
       however the env is made (scalar, ``gym.make_vec`` native, ``"sync"`` or ``"async"``).
       The horizon comes from the constructor's arguments only: ``max_episode_steps=N`` (direct
       construction, ``gym.make_vec`` native) sets it to ``N``; ``episode_seconds`` sets it in
       every way of making the env, ``gym.make`` included. ``gym.make(id, max_episode_steps=N)``
       is Gymnasium's own ``TimeLimit(N)``: Gymnasium consumes ``N`` (the env never sees it), so
       it shortens an episode and cannot lengthen one past the env's horizon, and the divergence
       penalty counts to the env's horizon. ``env.spec.max_episode_steps`` is the limit in force
       (the wrapper's ``N``, else the env's horizon).

    ## Arguments

    ```python
    >>> import gymnasium as gym, sddc_gym
    >>> env = gym.make("SDDC-ArmForklift-v0", obs_mode="full", render_mode="rgb_array")
    >>> envs = gym.make_vec("SDDC-ArmForklift-v0", num_envs=1024)  # native vector env
    ```

    | Parameter            | Type            | Default       | Description                                              |
    |----------------------|-----------------|---------------|----------------------------------------------------------|
    | `instance`           | co-design inst. | profile's     | anything with `mdp, channel, weight, alpha, T`, or its `to_dict()` |
    | `T`                  | float           | `instance.T`  | transmission interval (s), > 0; moves the instance to it |
    | `n_sub`              | int             | 10            | RK4 substeps per interval (at most 10 000)               |
    | `r_safe`             | float           | 0.5           | safe-set radius for `info["cost"]`                       |
    | `obs_mode`           | str             | `"full"`      | `"full"` or `"forklift"`                                 |
    | `max_episode_steps`  | int or None     | `ceil(8/T)`   | truncation horizon (steps)                               |
    | `episode_seconds`    | float           | 8.0           | horizon in simulated seconds, `ceil(episode_seconds/T)`  |
    | `divergence_bound`   | float           | 1e3           | termination threshold on `abs(x).max()`                  |
    | `divergence_penalty` | float or None   | None          | extra cost on divergence (None: worst cost x steps left) |
    | `init_q_noise`       | float           | 0.05          | half-width of the initial angle perturbation (rad)       |
    | `init_qd_noise`      | float           | 0.05          | half-width of the initial velocity perturbation (rad/s)  |
    | `disturbance`        | float           | 0.0           | `M_w`: torque `U[-M_w, M_w]^2` per interval (E2/P2)      |
    | `arm`                | ArmParameters   | paper's       | arm and controller parameters                            |
    | `render_mode`        | str or None     | None          | `"rgb_array"` (matplotlib Agg) or `"human"` (pygame)     |
    | `profile`            | str             | `"proven"`    | default instance: `"proven"` (T=0.015), `"proven-emulation"` (T=0.005) or `"paper"` (T=0.05) |
    | `dynamics`           | str             | `"pinocchio"` | `"pinocchio"` (RK4 on `pinocchio.aba`) or `"compiled"` (the vector env's kernel, batch of one) |

    Numbers must be real numbers (``T=True`` is refused). ``env.spec`` (from ``gym.make``)
    stores an ``instance`` object as its ``to_dict()`` and ``arm`` as a dict, so
    ``env.spec.to_json()`` works and ``gym.make(env.spec)`` rebuilds the env.

    ``render_mode="human"`` shows the ``rgb_array`` frames in a pygame window (drawn on every
    ``reset`` and ``step``); it needs the optional extra ``pip install "sddc-gym[human]"``, and
    without pygame the constructor raises one ``DependencyNotInstalled`` naming it.

    Testing hook: ``env.unwrapped.step(action, delivered=True/False)`` forces the fate of the
    packet (the uniform is still drawn, so the random stream does not shift).

    ## Vectorized environment

    ``gym.make_vec("SDDC-ArmForklift-v0", num_envs=n)`` builds
    :class:`~sddc_gym.envs.vector.ArmForkliftVectorEnv` (next-step autoreset, compiled kernel);
    :func:`sddc_gym.envs.make_sb3_vec_env` wraps it for Stable-Baselines3.

    ## Version History

    * v0: Initial version (docs/model.md, sections 1-4; Pinocchio plant; SDDC from the env's RNG).
      Default profile ``proven`` (``T = 0.005 s``); ``SDDC-ArmForklift-Paper-v0`` for the paper's
      ``T = 0.05 s``; registered without ``max_episode_steps`` (the env's own 8 s horizon).
      The horizon comes from the arguments (``max_episode_steps``, ``episode_seconds``), no longer
      from the ``gym.make`` call's frame; an explicit ``T`` moves the instance to it (one ``T``).
      The default profile ``proven`` became the lifted proof at ``T = 0.015 s`` (534 steps); the
      former default is ``SDDC-ArmForklift-Emulation-v0`` (profile ``proven-emulation``).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(
        self,
        instance: Any = None,
        T: float | None = None,
        n_sub: int = 10,
        r_safe: float = 0.5,
        obs_mode: str = "full",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        dynamics: str = "pinocchio",
        profile: str | None = None,
        **config_kwargs: Any,
    ) -> None:
        """Build the env (arguments: see the class docstring's table).

        :param instance: co-design instance, its ``to_dict()`` mapping, or ``None`` (the paper
            instance of ``profile``).
        :param T: transmission interval (s); ``None`` takes ``instance.T``.
        :param n_sub: RK4 substeps per interval (``1..MAX_N_SUB``).
        :param r_safe: safe-set radius of ``info["cost"]``.
        :param obs_mode: ``"full"`` or ``"forklift"``.
        :param max_episode_steps: truncation horizon in steps; ``None``: ``ceil(episode_seconds / T)``
            (``episode_seconds`` is an :class:`~sddc_gym.envs.config.EnvConfig` field, default 8 s).
        :param render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (needs the ``human`` extra).
        :param dynamics: ``"pinocchio"`` or ``"compiled"``.
        :param profile: ``"proven"`` (default), ``"proven-emulation"`` or ``"paper"``: the default instance and so ``T``.
        :param config_kwargs: further :class:`~sddc_gym.envs.config.EnvConfig` fields.
        """
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode: must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if dynamics not in DYNAMICS:
            raise ValueError(f"dynamics: must be one of {DYNAMICS}, got {dynamics!r}")
        core = EnvCore.from_arguments(
            instance=instance,
            T=T,
            n_sub=n_sub,
            r_safe=r_safe,
            obs_mode=obs_mode,
            max_episode_steps=max_episode_steps,
            profile=profile,
            **config_kwargs,
        )
        self._adopt(core)
        cfg = core.cfg
        self._window: Any = None
        if render_mode == "human":
            from .render import HumanWindow  # matplotlib and pygame only when rendering

            self._window = HumanWindow(self.metadata["render_fps"])
        self.render_mode = render_mode
        self.observation_space, self.action_space = core.observation_space, core.action_space
        # The step's draws read Python lists: one bisect on a list is ~20x faster than numpy on one row.
        self._outage = core.outage.tolist()
        self._cdf = core.cdf.tolist()
        self._cost = core.cost.tolist()
        self._n_actions, self._n_levels, self._n_states = cfg.n_actions, cfg.n_levels, cfg.n_states
        integrator = PinocchioIntegrator if dynamics == "pinocchio" else CompiledIntegrator
        self._arm = integrator(cfg.arm, core.T, cfg.n_sub)
        self.dynamics = dynamics
        p = cfg.arm
        self._om = 2.0 * math.pi * p.frequency
        self._amp = p.amplitude.tolist()
        self._state = 0
        self._k = 0
        self._age = 0
        self._last_delivered = True
        self._last_level = -1
        self._x = np.zeros(4)
        self._needs_reset = True

    # --- helpers -------------------------------------------------------------------------------

    def _error(self, t: float) -> list[float]:
        s, c = math.sin(self._om * t), math.cos(self._om * t)
        (a0, a1), (q0, q1), (v0, v1) = self._amp, self._arm.q, self._arm.qd
        return [q0 - a0 * s, q1 - a1 * s, v0 - a0 * self._om * c, v1 - a1 * self._om * c]

    def _obs(self) -> np.ndarray:
        return self.core.observe(np.array([self._state]), self._x[None, :], np.array([self._age]), np.array([self._last_delivered]))[0]

    @property
    def arm_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qh, vh)`` of the arm (copies)."""
        a = self._arm
        return np.array(a.q), np.array(a.qd), a.qh.copy(), a.vh.copy()

    @property
    def forklift_state(self) -> int:
        """Current forklift state ``s_k``."""
        return self._state

    # --- Gymnasium API -------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        :param seed: seed of ``np_random`` (``None``: keep the stream).
        :param options: ``forklift_state`` (integer in ``0..N-1``), ``q`` and ``qd`` (2 finite
            numbers each) to fix the start. Validated before anything changes: a refused reset
            (``ValueError`` naming the option) leaves the current episode and the RNG untouched.
        :return: ``(obs, info)``; ``info`` has the keys of every step (:data:`INFO_FIELDS`) with
            neutral step values and ``reset = True``.
        """
        opts = check_reset_options(options, self._n_states, None)
        super().reset(seed=seed)
        s0s, q0, qd0 = self.core.draw_start(self.np_random, 1, opts)
        s0 = int(s0s[0])
        self._state = s0
        self._arm.set_state(q0[0], qd0[0])
        self._k = 0
        self._age = 0
        self._last_delivered = True
        self._last_level = -1
        self._x = np.array(self._error(0.0))
        self._needs_reset = False
        if self._window is not None:
            self._show()
        return self._obs(), reset_info(None, s0, self._x)

    def step(self, action: np.ndarray, delivered: bool | None = None) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one transmission interval (see the class docstring).

        :param action: ``(a_k, l_k)``: 2 integers in ``MultiDiscrete([M, L])`` (an int array, or
            any array-like of integers; anything else raises one ``ValueError`` naming ``action``).
        :param delivered: testing hook: force the packet's fate (the uniform is drawn anyway).
        """
        if self._needs_reset:
            raise RuntimeError("Call reset before step (and after an episode ends).")
        if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind in "iu":
            a, lvl = action.tolist()  # fast path: a well-formed int array
            if not (0 <= a < self._n_actions and 0 <= lvl < self._n_levels):
                check_action_range(a, lvl, self._n_actions, self._n_levels, "action", action)
        else:
            a, lvl = coerce_actions(action, (2,), self._n_actions, self._n_levels).tolist()
        forced = None if delivered is None else bool(check_delivered(delivered, ()))  # before the RNG moves
        cfg = self.cfg
        rng = self.np_random
        u_d, u_s = rng.random(2).tolist()
        s = self._state
        dl = u_d >= self._outage[s][lvl] if forced is None else forced
        w = rng.uniform(-cfg.disturbance, cfg.disturbance, size=2) if cfg.disturbance > 0.0 else None
        self._arm.step(self._k * self._T, dl, w)
        s_next = inverse_cdf_one(self._cdf[a][s], u_s)
        step_cost = self._cost[s][a][lvl]
        self._k += 1
        x = self._error(self._k * self._T)
        err = max(abs(x[0]), abs(x[1]), abs(x[2]), abs(x[3]))
        # The rules of a step's outcome (divergence, cost, penalty, truncation) stand again on arrays in
        # ArmForkliftVectorEnv.advance: Python floats keep the scalar step fast; test_env_vector holds the two together.
        diverged = not (err <= cfg.divergence_bound) or not all(map(math.isfinite, x))
        cost = 1.0 if (diverged or err > cfg.r_safe) else 0.0
        self._age = 1 if dl else self._age + 1
        self._last_delivered = dl
        self._last_level = lvl
        self._x = np.array(x)
        self._state = s_next
        reward = -step_cost
        if diverged:
            reward -= float(cfg.penalty(np.array(self._k)))
        terminated = diverged
        truncated = (not terminated) and self._k >= self._horizon
        self._needs_reset = terminated or truncated
        info = make_info(
            None,
            cost=cost,
            step_cost=step_cost,
            delivered=dl,
            forklift_state=s,
            forklift_action=a,
            power_level=lvl,
            next_forklift_state=s_next,
            tracking_error=self._x,
            diverged=diverged,
            age=self._age,
            time=self._k * self._T,
            reset=False,
        )
        if self._window is not None:
            self._show()
        return self._obs(), float(reward), terminated, truncated, info

    def _frame(self) -> np.ndarray:
        from .render import render_frame

        return render_frame(
            self.cfg, self._k * self._T, np.array(self._arm.q), self._x, self._state, self._last_level, self._last_delivered, self._age
        )

    def _show(self) -> None:
        assert self._window is not None
        self._window.show(self._frame())

    def render(self) -> np.ndarray | None:
        """``"rgb_array"``: an RGB frame (arm and reference, forklift region, power, packet fate).

        ``"human"``: the same frame in a pygame window (also drawn by every ``reset`` and ``step``); returns ``None``.
        """
        if self.render_mode is None:
            gym.logger.warn('render() called without render_mode; use gym.make(..., render_mode="rgb_array")')
            return None
        if self.render_mode == "human":
            self._show()
            return None
        return self._frame()

    def close(self) -> None:
        """Close the pygame window of ``render_mode="human"`` (if any)."""
        if self._window is not None:
            self._window.close()
        super().close()
