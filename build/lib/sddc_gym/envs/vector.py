"""Native vectorised ``SDDC-ArmForklift-v0``: every sub-env advanced together (numpy + numba kernel).

Semantics are those of :class:`~sddc_gym.envs.ArmForkliftEnv` (see its docstring); the arm is
integrated by the compiled closed-form kernel :func:`sddc_gym.kernels.arm_interval` instead of
Pinocchio (``tests/test_env_vector.py`` holds the two to 1e-9 given the same delivery flags).

Autoreset follows Gymnasium's ``AutoresetMode.NEXT_STEP`` (as ``CartPoleVectorEnv``): the step
after a sub-env reports ``terminated or truncated`` resets it, ignores its action and returns its
first observation with reward 0 and both flags ``False``; its info entries are those of a reset
(``info["reset"]`` marks it; cost 0, no packet, action and power level ``-1``, age 0, time 0), so
nothing of the discarded step leaks into them.

``info`` has the keys and dtypes of :data:`~sddc_gym.envs.info.INFO_FIELDS` plus Gymnasium's
``"_key"`` masks, on every ``step`` and ``reset``: the same dict Gymnasium's ``SyncVectorEnv`` /
``AsyncVectorEnv`` assemble from the scalar env (``vectorization_mode="sync"/"async"``).

For Stable-Baselines3 use :class:`~sddc_gym.envs.sb3.SB3VecEnvAdapter`, which builds on the
lower-level :meth:`ArmForkliftVectorEnv.advance` / :meth:`ArmForkliftVectorEnv.reset_envs`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import kernels
from ..arm import reference
from ._checks import check_action_range, check_delivered, check_reset_options, coerce_actions
from .core import CoreBacked, EnvCore
from .info import INFO_FIELDS, add_info_masks, make_info, reset_info


class ArmForkliftVectorEnv(CoreBacked, VectorEnv):
    """``num_envs`` copies of the arm-forklift env stepped as one batch.

    :param num_envs: number of sub-environments, positive integer.
    :param instance: co-design instance (mdp, channel, weight, alpha, T) or its ``to_dict()``
        mapping; ``None``: the paper instance of ``profile``.
    :param T: transmission interval (s); ``None`` takes ``instance.T``.
    :param n_sub: RK4 substeps per interval.
    :param r_safe: safe-set radius for ``info["cost"]``.
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param max_episode_steps: truncation horizon; ``None`` gives ``ceil(episode_seconds / T)``
        (default 8 s of simulated time, the scalar env's rule; ``gym.make_vec(id, max_episode_steps=N)``
        passes ``N`` here).
    :param render_mode: ``None`` or ``"rgb_array"`` (renders every sub-env).
    :param parallel: use the multi-threaded (``prange``) kernel; default ``False`` (on a shared,
        loaded machine the threaded build was slower than the serial one); ``None`` decides by
        batch size (threads from ``kernels.PARALLEL_MIN_BATCH`` envs).
    :param config_kwargs: further :class:`~sddc_gym.envs.config.EnvConfig` fields
        (``episode_seconds``, ``divergence_bound``, ``init_q_noise``, ``init_qd_noise``,
        ``disturbance``, ``divergence_penalty``, ``arm``).
    :param profile: ``"proven"`` (default, ``T = 0.005 s``) or ``"paper"`` (``T = 0.05 s``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        instance: Any = None,
        T: float | None = None,
        n_sub: int = 10,
        r_safe: float = 0.5,
        obs_mode: str = "full",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        parallel: bool | None = False,
        profile: str | None = None,
        **config_kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs <= 0:
            raise ValueError(f"num_envs: must be a positive integer, got {num_envs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: must be None or 'rgb_array', got {render_mode!r}")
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
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.parallel = parallel
        self.single_observation_space, self.single_action_space = core.observation_space, core.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        self._params = kernels.pack_params(cfg.arm)
        self._outage, self._cdf, self._cost = core.outage, core.cdf, core.cost
        B = self.num_envs
        self.q = np.zeros((B, 2))
        self.qd = np.zeros((B, 2))
        self.qh = np.zeros((B, 2))
        self.vh = np.zeros((B, 2))
        self.x = np.zeros((B, 4))
        self.state = np.zeros(B, dtype=np.int64)
        self.steps = np.zeros(B, dtype=np.int64)
        self.age = np.zeros(B, dtype=np.int64)
        self.last_delivered = np.ones(B, dtype=bool)
        self.last_level = np.full(B, -1, dtype=np.int64)
        self.prev_done = np.zeros(B, dtype=bool)
        self._w = np.zeros((B, 2))
        self._obs = np.zeros((B, cfg.obs_dim), dtype=np.float32)
        self._has_reset = False

    # --- low-level API (also used by the SB3 adapter) ---------------------------------------

    def reset_envs(self, mask: np.ndarray | None = None, options: dict[str, Any] | None = None) -> None:
        """Draw fresh starting states for the sub-envs in ``mask`` (all if ``None``) from ``np_random``.

        ``s_0 ~ D0``; ``q(0) = q_d(0) + U(+-init_q_noise)``, ``qd(0) = qd_d(0) + U(+-init_qd_noise)``;
        the held measurement starts at the true initial state (age 0, last flag 1).

        :param options: optional overrides, each broadcast to the selected envs:
            ``"forklift_state"`` (int or ``(k,)``), ``"q"`` and ``"qd"`` (``(2,)`` or ``(k, 2)``),
            validated before anything changes (one ``ValueError`` naming the option).
        """
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        n = idx.size
        opts = check_reset_options(options, self.cfg.n_states, n)
        if n == 0:
            return
        s0, q0, qd0 = self.core.draw_start(self.np_random, n, opts)
        self.state[idx] = s0
        self.q[idx] = q0
        self.qd[idx] = qd0
        self.qh[idx] = q0
        self.vh[idx] = qd0
        q_ref, qd_ref, _ = reference(0.0, self.cfg.arm)
        self.x[idx, :2] = q0 - q_ref
        self.x[idx, 2:] = qd0 - qd_ref
        self.steps[idx] = 0
        self.age[idx] = 0
        self.last_delivered[idx] = True
        self.last_level[idx] = -1
        self.prev_done[idx] = False

    @property
    def disturbance_torque(self) -> np.ndarray:
        """The disturbance torques ``w`` of the last :meth:`advance`, ``(num_envs, 2)`` (a copy; zeros without disturbance)."""
        return self._w.copy()

    def observations(self) -> np.ndarray:
        """Current observations of all sub-envs (a new float32 array)."""
        return self.core.observe(self.state, self.x, self.age, self.last_delivered)

    def advance(
        self, actions: np.ndarray, delivered: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """One transmission interval for every sub-env, **without** any autoreset.

        :param actions: int array ``(num_envs, 2)``: forklift action ``a_k``, power level ``l_k``
            (any array-like of integers; anything else raises one ``ValueError`` naming ``actions``).
        :param delivered: testing hook: bool ``(num_envs,)`` packet fates to use instead of the
            sampled ones (the uniforms are drawn anyway, so the random stream is unchanged).
        :return: ``(reward, terminated, truncated, info)``; ``info`` holds one array per key.
        """
        cfg = self.cfg
        B = self.num_envs
        if type(actions) is np.ndarray and actions.shape == (B, 2) and actions.dtype.kind in "iu":
            a = actions[:, 0].astype(np.int64)  # fast path: a well-formed int array
            lvl = actions[:, 1].astype(np.int64)
            if a.min() < 0 or a.max() >= cfg.n_actions or lvl.min() < 0 or lvl.max() >= cfg.n_levels:
                check_action_range(a, lvl, cfg.n_actions, cfg.n_levels, "actions", actions)
        else:
            arr = coerce_actions(actions, (B, 2), cfg.n_actions, cfg.n_levels, "actions")
            a, lvl = arr[:, 0].copy(), arr[:, 1].copy()
        forced = check_delivered(delivered, (B,))  # before the RNG moves
        rng = self.np_random
        u = rng.random((2, B))
        s = self.state
        dl = u[0] >= self._outage[s, lvl] if forced is None else forced
        if cfg.disturbance > 0.0:
            self._w = rng.uniform(-cfg.disturbance, cfg.disturbance, size=(B, 2))
        T = self._T
        t = self.steps * T
        kernels.arm_interval(self._params, t, self.q, self.qd, self.qh, self.vh, self._w, dl, T, cfg.n_sub, self.parallel)
        s_next = kernels.inverse_cdf(self._cdf[a, s], u[1])
        step_cost = self._cost[s, a, lvl]
        self.steps += 1
        q_ref, qd_ref, _ = reference(self.steps * T, cfg.arm)
        x = self.x
        np.subtract(self.q, q_ref, out=x[:, :2])
        np.subtract(self.qd, qd_ref, out=x[:, 2:])
        err = np.abs(x).max(axis=1)
        # ArmForkliftEnv.step applies the same outcome rules on Python floats (it says there why twice).
        diverged = ~(err <= cfg.divergence_bound)  # NaN counts as diverged
        cost = ((err > cfg.r_safe) | diverged).astype(np.float64)
        self.age = np.where(dl, 1, self.age + 1)
        self.last_delivered = dl.copy()
        self.last_level = lvl.copy()
        reward = -step_cost
        if diverged.any():
            reward = reward - np.where(diverged, cfg.penalty(self.steps), 0.0)
        terminated = diverged
        truncated = (self.steps >= self._horizon) & ~terminated
        info = make_info(
            B,
            cost=cost,
            step_cost=step_cost,
            delivered=dl,
            forklift_state=s,
            forklift_action=a,
            power_level=lvl,
            next_forklift_state=s_next,
            tracking_error=x,
            diverged=diverged,
            age=self.age,
            time=self.steps * T,
            reset=False,
        )
        self.state = s_next
        return reward, terminated, truncated, info

    # --- Gymnasium VectorEnv API --------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env (``options``: see :meth:`reset_envs`; validated before the seed is applied).

        :return: ``(obs, info)``; ``info`` is the batched reset info (every key of a step, ``reset`` all ``True``).
        """
        check_reset_options(options, self.cfg.n_states, self.num_envs)
        super().reset(seed=seed)
        self.reset_envs(None, options)
        self._has_reset = True
        return self.observations(), add_info_masks(reset_info(self.num_envs, self.state, self.x), self.num_envs)

    def step(
        self, actions: np.ndarray, delivered: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all sub-envs with next-step autoreset.

        :param actions: ``(num_envs, 2)`` ints in the action space.
        :param delivered: testing hook, see :meth:`advance`.
        :return: ``(obs, reward, terminated, truncated, info)``, reward float64 ``(num_envs,)``.
        """
        if not self._has_reset:
            raise RuntimeError("Call reset before step.")
        reset_mask = self.prev_done.copy()
        reward, terminated, truncated, info = self.advance(actions, delivered)
        if reset_mask.any():
            self.reset_envs(reset_mask)
            reward[reset_mask] = 0.0
            terminated[reset_mask] = False
            truncated[reset_mask] = False
            fresh = reset_info(self.num_envs, self.state, self.x)
            for key in INFO_FIELDS:
                info[key][reset_mask] = fresh[key][reset_mask]
        self.prev_done = terminated | truncated
        return self.observations(), reward, terminated, truncated, add_info_masks(info, self.num_envs)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per sub-env (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        from .render import render_frame

        return tuple(
            render_frame(
                self.cfg,
                float(self.steps[i] * self._T),
                self.q[i],
                self.x[i],
                int(self.state[i]),
                int(self.last_level[i]),
                bool(self.last_delivered[i]),
                int(self.age[i]),
            )
            for i in range(self.num_envs)
        )
