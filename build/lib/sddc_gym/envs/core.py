"""The core the scalar and the vector env share: settings, tables, spaces, start draws, observations and infos.

Both envs build an :class:`EnvCore` from their arguments and keep only their stepping loop: the
scalar env in Python floats on a Pinocchio (or compiled) integrator, the vector env in numpy on
the compiled kernel. What a step means (docs/model.md, sections 1-3) is written once here: the
tables the draws read, the start distribution, the observation and the info layout
(:mod:`.info`); the divergence penalty is :meth:`EnvConfig.penalty`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from ..arm import reference
from ..sampling import inverse_cdf
from .config import AGE_CAP, OBS_ERROR_CLIP, EnvConfig
from .spec import normalise_spec


class EnvCore:
    """What one arm-forklift env is, whatever steps it: the validated settings and what is derived from them.

    :param cfg: the validated settings (instance, ``T``, horizon, ...).
    :ivar cfg: the settings.
    :ivar T: the interval (s), ``cfg.T == cfg.instance.T``.
    :ivar horizon: the truncation horizon in steps (``cfg.max_episode_steps``).
    :ivar observation_space: one env's observation space.
    :ivar action_space: one env's action space, ``MultiDiscrete([M, L])``.
    :ivar outage: ``theta[s][l]``, C-contiguous.
    :ivar cdf: ``cumsum(P[a][s][:])``, the transition CDFs the forklift draws invert.
    :ivar d0_cdf: the CDF of ``D0``.
    :ivar cost: ``C[s][a][l] = c[s][a] + lambda c_p[l]``.
    """

    def __init__(self, cfg: EnvConfig) -> None:
        T, horizon = cfg.T, cfg.max_episode_steps
        assert T is not None and horizon is not None  # EnvConfig.__post_init__ resolved both
        self.cfg = cfg
        self.T: float = T
        self.horizon: int = horizon
        self.observation_space, self.action_space = make_spaces(cfg)
        inst = cfg.instance
        self.outage = np.ascontiguousarray(inst.channel.outage)
        self.cdf = np.cumsum(inst.mdp.transitions, axis=2)  # [a][s][s']
        self.d0_cdf = np.cumsum(inst.mdp.initial)
        self.cost = cfg.step_cost_table  # [s][a][l]

    @classmethod
    def from_arguments(cls, **arguments: Any) -> EnvCore:
        """The core of an env built with these constructor arguments (the fields of :class:`EnvConfig`).

        :param arguments: ``instance``, ``T``, ``n_sub``, ``r_safe``, ``obs_mode``,
            ``max_episode_steps``, ``episode_seconds``, ``profile``, ... (validated by :class:`EnvConfig`).
        """
        return cls(EnvConfig(**arguments))

    def draw_start(
        self, rng: np.random.Generator, n: int, options: dict[str, np.ndarray] | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Starting states of ``n`` envs: ``s_0 ~ D0``, then ``q(0)``, ``qd(0)`` (:func:`sample_initial_arm`), then the options.

        The draws come first and in this order whatever the options, so options never shift the stream.

        :param rng: the env's generator.
        :param n: how many envs start.
        :param options: validated reset options (``check_reset_options``): ``forklift_state``,
            ``q``, ``qd``, broadcast to the ``n`` envs.
        :return: ``(s0, q0, qd0)``, shapes ``(n,)``, ``(n, 2)``, ``(n, 2)``.
        """
        s0 = inverse_cdf(self.d0_cdf, rng.random(n))
        q0, qd0 = sample_initial_arm(self.cfg, rng, n)
        if options:
            s0 = np.broadcast_to(options.get("forklift_state", s0), (n,))
            q0 = np.broadcast_to(options.get("q", q0), (n, 2))
            qd0 = np.broadcast_to(options.get("qd", qd0), (n, 2))
        return s0, q0, qd0

    def observe(
        self, state: np.ndarray, x: np.ndarray, age: np.ndarray, last_delivered: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """A batch of observations (:func:`build_observation` with these settings).

        :param state: forklift states, int ``(B,)``.
        :param x: tracking errors ``(B, 4)``.
        :param age: ages of the held measurements, int ``(B,)``.
        :param last_delivered: fates of the last packets, bool ``(B,)``.
        :param out: optional float32 ``(B, obs_dim)`` buffer.
        """
        return build_observation(self.cfg, state, x, age, last_delivered, out)


class CoreBacked:
    """What both env classes expose of their :class:`EnvCore`, and their ``spec``: a mixin listed before the Gymnasium base.

    :ivar core: the core.
    :ivar cfg: its settings.
    :ivar profile: the certificate profile of the instance (``None`` for none).
    :ivar max_episode_steps: the horizon.
    """

    _spec: EnvSpec | None = None

    def _adopt(self, core: EnvCore) -> None:
        """Take the core's settings, interval and horizon (the stepping loops read ``_T`` and ``_horizon``).

        :param core: the env's core.
        """
        self.core = core
        self.cfg = core.cfg
        self.profile = core.cfg.profile
        self.max_episode_steps = core.horizon
        self._T = core.T
        self._horizon = core.horizon

    @property
    def spec(self) -> EnvSpec | None:
        """The ``EnvSpec`` given by ``gym.make`` / ``gym.make_vec``, with ``max_episode_steps`` = the horizon where it had none and JSON-able kwargs."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = normalise_spec(value, self.max_episode_steps)


def make_spaces(cfg: EnvConfig) -> tuple[spaces.Box, spaces.MultiDiscrete]:
    """Single-env observation and action spaces.

    :param cfg: the settings (``obs_mode``, ``N``, ``M``, ``L``).
    """
    if cfg.obs_mode == "full":
        low = np.concatenate([np.zeros(cfg.n_states), np.full(4, -OBS_ERROR_CLIP), [0.0, 0.0]])
        high = np.concatenate([np.ones(cfg.n_states), np.full(4, OBS_ERROR_CLIP), [1.0, 1.0]])
    else:
        low, high = np.zeros(cfg.n_states), np.ones(cfg.n_states)
    obs_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
    act_space = spaces.MultiDiscrete([cfg.n_actions, cfg.n_levels])
    return obs_space, act_space


def build_observation(
    cfg: EnvConfig, state: np.ndarray, x: np.ndarray, age: np.ndarray, last_delivered: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Assemble a batch of observations (float32, always finite and inside the space).

    :param state: forklift states, int ``(B,)``.
    :param x: tracking errors, ``(B, 4)`` (may be non-finite after a divergence).
    :param age: intervals since the held measurement was taken, int ``(B,)``.
    :param last_delivered: fate of the last packet, bool ``(B,)``.
    :param out: optional float32 ``(B, obs_dim)`` buffer to fill.
    :return: ``(B, obs_dim)`` float32.
    """
    B = state.shape[0]
    obs = np.zeros((B, cfg.obs_dim), dtype=np.float32) if out is None else out
    if out is not None:
        obs[:, : cfg.n_states] = 0.0
    obs[np.arange(B), state] = 1.0
    if cfg.obs_mode == "full":
        n = cfg.n_states
        scaled = np.nan_to_num(x / cfg.r_safe, nan=OBS_ERROR_CLIP, posinf=OBS_ERROR_CLIP, neginf=-OBS_ERROR_CLIP)
        obs[:, n : n + 4] = np.clip(scaled, -OBS_ERROR_CLIP, OBS_ERROR_CLIP)
        obs[:, n + 4] = np.minimum(age, AGE_CAP) / AGE_CAP
        obs[:, n + 5] = last_delivered
    return obs


def sample_initial_arm(cfg: EnvConfig, rng: np.random.Generator, B: int) -> tuple[np.ndarray, np.ndarray]:
    """``q(0) = q_d(0) + U(+-init_q_noise)``, ``qd(0) = qd_d(0) + U(+-init_qd_noise)``, per joint, shape ``(B, 2)`` each."""
    q_ref, qd_ref, _ = reference(0.0, cfg.arm)
    u = rng.uniform(-1.0, 1.0, size=(B, 4))
    return q_ref + cfg.init_q_noise * u[:, :2], qd_ref + cfg.init_qd_noise * u[:, 2:]
