"""Score policies on common seeded episodes: Monte Carlo ``J``, exact ``J``, regret, certificate.

Episodes: the native vector env, ``batch`` episodes at a time, batch ``b`` reset with seed ``seed + b``; every policy
sees the same seeds (common random numbers for the env's draws: initial states and the channel/forklift uniforms,
drawn in a fixed order). Policies sample their actions from their own generators.

Per episode the Monte Carlo cost is ``(1 - alpha) sum_k alpha^k (-r_k)`` over the episode
(the env's horizon ``ceil(8 s / T)`` steps: 534 at the default T = 0.015, 1600 at T = 0.005, 160 at T = 0.05; ``alpha^160`` is
already negligible), i.e. the objective ``J`` of docs/model.md, section 5 estimated from ``s_0 ~ D0``.
``r_k`` is the env's reward, so an episode that diverges (terminates) includes the env's
divergence penalty.

The *late tracking error* of an episode is the time average of ``|x(t)|_inf`` over the last
:data:`LATE_SECONDS` of the horizon (``ceil(2 s / T)`` steps), the measured counterpart of the
certificate's ultimate bound ``B`` on ``limsup E |x(t)|_inf``; an episode that diverged counts
the env's divergence bound for its missing steps (a lower estimate of an unbounded error).

The *marginal stationary policy* a policy induces is, per forklift state ``s``, its action
and power-level probabilities averaged over the visited observations with weight
``alpha^k`` (the discounted occupation, so it matches the part of the episode ``J``
measures); probabilities rather than sampled actions, which removes the sampling noise.
The undiscounted marginal (weight 1 per step) is computed too, and reported. Policies that are
stationary in the forklift state (the references; memoryless SB3 models in obs mode ``"forklift"``) are
certified from their exact tables, and get an exact ``J``. A policy that sees more than the
forklift state is **not** certified from its marginals (the proof does not cover them, see
:mod:`.contexts`): it is certified at the worst of its finitely many contexts if it declares them
(``kappa_source`` ``"contexts"``), else reported not certifiable with the reason
(``kappa_source`` ``"marginal"``: its ``kappa`` is then the larger marginal's, for information only).

:func:`rollout` is a second Monte Carlo loop beside :mod:`sddc_gym.simulation`'s, kept on purpose:
that one draws stationary policies only (power level before forklift action, streams spawned from
one seed) on an env that never terminates, while scoring needs policies of the observation (obs
mode ``full``), the env's reward and divergence termination, and these seeds (batch ``b`` reset with
``seed + b``, a separate policy stream), which every published table was measured with. Moving to
the simulator's loop would change every Monte Carlo figure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from sddc_gym.certificate import CERT_TOL
from sddc_gym.kernels import sample_categorical
from sddc_gym.model import CodesignInstance

from ..config.envs import make_vector_env
from ..learners.certificate_torch import policy_tables
from .contexts import context_verdict

#: The window of the late tracking error (seconds at the end of the episode).
LATE_SECONDS = 2.0


class Scorable(Protocol):
    """What :func:`rollout` needs: per-observation action probabilities and a sampler."""

    name: str

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p_a (B, M), p_l (B, L))`` for a batch of observations."""

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(pi, u)`` if the policy is stationary in the forklift state, else ``None``."""


class StationaryScorable:
    """A stationary pair ``(pi, u)`` (any object with ``forklift_policy`` and ``power_policy``).

    :param name: report label.
    :param forklift_policy: ``pi[s][a]``.
    :param power_policy: ``u[s][l]``.
    """

    def __init__(self, name: str, forklift_policy: np.ndarray, power_policy: np.ndarray) -> None:
        self.name = name
        self.pi = np.asarray(forklift_policy, dtype=float)
        self.u = np.asarray(power_policy, dtype=float)

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.argmax(obs[:, : self.pi.shape[0]], axis=1)
        return self.pi[s], self.u[s]

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray]:
        return self.pi, self.u


class SB3Scorable:
    """A trained SB3 model on ``MultiDiscrete([M, L])``.

    :param name: report label.
    :param model: the SB3 algorithm (its ``policy`` is used).
    :param n_states: ``N``.
    :param obs_mode: the observation mode the model was trained in.
    """

    def __init__(self, name: str, model: Any, n_states: int, obs_mode: str) -> None:
        self.name = name
        self.policy = model.policy
        self.n_states = n_states
        self.obs_mode = obs_mode

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            dist = self.policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32))
            p = [d.probs.double().numpy() for d in dist.distribution]
        return p[0], p[1]

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self.obs_mode != "forklift":
            return None
        return policy_tables(self.policy, self.n_states)

    def fallback_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows at the one-hot observations (used for states never visited)."""
        return policy_tables(self.policy, self.n_states)

    def context_tables(self) -> None:
        """``None``: in obs mode ``full`` the network's contexts are a continuum (not enumerable)."""
        return None

    #: Why a ``full``-mode model is not certified (docs/baselines.md).
    context_reason = (
        "obs mode full: the network also sees the continuous tracking error and the measurement's age; "
        "its worst context over them is not computed, so the proof does not cover it"
    )


@dataclass
class RolloutResult:
    """Per-episode outcomes and the discounted per-state action statistics.

    :param costs: Monte Carlo ``J`` per episode, ``(E,)``.
    :param violated: at least one safety violation, ``(E,)``.
    :param diverged: the arm diverged (episode terminated), ``(E,)``.
    :param violation_steps: violating steps / steps, over all episodes.
    :param weight: discounted visits per forklift state, ``(N,)``.
    :param action_mass: discounted action probability mass, ``(N, M)``.
    :param level_mass: discounted power-level probability mass, ``(N, L)``.
    :param uniform: the same three masses with weight 1 per step (the undiscounted marginal).
    :param late_error: per episode, the time-average of ``|x|_inf`` over the last :data:`LATE_SECONDS`, ``(E,)``.
    :param horizon: steps per episode (the env's ``max_episode_steps``).
    :param undiscounted: per episode, the undiscounted cost per step ``sum_k c_k / horizon`` (SB3 Monitor's
        return ``-r`` divided by the horizon), ``(E,)``.
    """

    costs: np.ndarray
    violated: np.ndarray
    diverged: np.ndarray
    violation_steps: float
    weight: np.ndarray
    action_mass: np.ndarray
    level_mass: np.ndarray
    uniform: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    late_error: np.ndarray | None = None
    horizon: int = 0
    undiscounted: np.ndarray | None = None

    def marginal(self, fallback: tuple[np.ndarray, np.ndarray] | None = None, discounted: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The marginal ``(pi, u)``; unvisited states take ``fallback`` (or uniform).

        :param fallback: rows for states never visited.
        :param discounted: weight ``alpha^k`` (default) or 1 per step (needs ``uniform``).
        """
        weight, amass, lmass = (self.weight, self.action_mass, self.level_mass) if discounted or self.uniform is None else self.uniform
        n, m = amass.shape
        lv = lmass.shape[1]
        fb_pi, fb_u = fallback if fallback is not None else (np.full((n, m), 1.0 / m), np.full((n, lv), 1.0 / lv))
        seen = weight > 0
        w = np.where(seen, weight, 1.0)[:, None]
        pi = np.where(seen[:, None], amass / w, fb_pi)
        u = np.where(seen[:, None], lmass / w, fb_u)
        return pi / pi.sum(axis=1, keepdims=True), u / u.sum(axis=1, keepdims=True)


@dataclass
class _StateMass:
    """Per-forklift-state sums of a step weight and of the action and level probabilities it carries.

    :param weight: ``(N,)`` summed weight.
    :param action: ``(N, M)`` weighted action probabilities.
    :param level: ``(N, L)`` weighted level probabilities.
    """

    weight: np.ndarray
    action: np.ndarray
    level: np.ndarray

    @classmethod
    def zeros(cls, n: int, m: int, lv: int) -> _StateMass:
        return cls(np.zeros(n), np.zeros((n, m)), np.zeros((n, lv)))

    def add(self, onehot: np.ndarray, s: np.ndarray, w: np.ndarray, pa: np.ndarray, pl: np.ndarray) -> None:
        # per-state sums by bincount (np.add.at is several times slower at 1000 episodes)
        self.weight += np.bincount(s, w, self.weight.size)
        self.action += (onehot * w[:, None]).T @ pa
        self.level += (onehot * w[:, None]).T @ pl


@dataclass
class _Batch:
    """What one batch of episodes contributes to a :class:`RolloutResult` (per-episode arrays and step counts)."""

    cost: np.ndarray
    late_error: np.ndarray
    violated: np.ndarray
    diverged: np.ndarray
    violation_steps: float
    steps: float
    horizon: int
    undiscounted: np.ndarray


def _rollout_batch(
    policy: Scorable, instance: CodesignInstance, venv: Any, rng: np.random.Generator, discounted: _StateMass, uniform: _StateMass
) -> _Batch:
    """Run one reset vector env to its horizon, adding the state masses in place.

    :param policy: the policy to score.
    :param instance: the co-design instance (its ``T``, ``alpha`` and ``N``).
    :param venv: a reset vector env of ``B`` episodes.
    :param rng: the action sampler.
    :param discounted: receives the discounted occupation of states, actions and levels.
    :param uniform: receives the undiscounted one.
    """
    n, alpha = instance.n_states, instance.alpha
    if venv.max_episode_steps is None:
        raise ValueError("the vector env has no horizon (max_episode_steps)")
    horizon = int(venv.max_episode_steps)
    late_start = max(horizon - int(np.ceil(LATE_SECONDS / float(instance.T) - 1e-9)), 0)
    bound = float(venv.cfg.divergence_bound)
    B = venv.num_envs
    alive = np.ones(B, dtype=bool)
    J, late, U = np.zeros(B), np.zeros(B), np.zeros(B)
    viol, div = np.zeros(B, dtype=bool), np.zeros(B, dtype=bool)
    viol_steps = total_steps = 0.0
    disc = 1.0
    getattr(policy, "reset", lambda b: None)(B)  # a policy with memory (outside policies) starts new episodes
    for k in range(horizon):
        obs = venv.observations()
        pa, pl = policy.probabilities(obs)
        actions = np.stack([sample_categorical(pa, rng), sample_categorical(pl, rng)], axis=1)
        reward, term, trunc, info = venv.advance(actions)
        w = disc * alive
        J += (1.0 - alpha) * w * (-reward)
        U += np.where(alive, -reward, 0.0)  # what SB3's Monitor sums (undiscounted), docs/benchmark.md
        s = info["forklift_state"]
        onehot = (s[:, None] == np.arange(n)[None, :]).astype(float)
        discounted.add(onehot, s, w, pa, pl)
        uniform.add(onehot, s, alive.astype(float), pa, pl)
        if k >= late_start:
            err = np.fmin(np.abs(info["tracking_error"]).max(axis=1), bound)  # NaN (diverged) -> bound
            late += np.where(alive, err, bound)
        c = info["cost"] > 0
        viol |= c & alive
        div |= info["diverged"] & alive
        viol_steps += float(np.sum(c & alive))
        total_steps += float(alive.sum())
        alive &= ~(term | trunc)
        disc *= alpha
        if not alive.any():
            late += bound * max(horizon - max(k + 1, late_start), 0)  # every episode ended: the rest of the window
            break
    return _Batch(J, late / max(horizon - late_start, 1), viol, div, viol_steps, total_steps, horizon, U / horizon)


def rollout(
    policy: Scorable,
    instance: CodesignInstance,
    obs_mode: str,
    episodes: int,
    seed: int,
    batch: int = 1000,
    policy_seed: int = 0,
    **env_kwargs: Any,
) -> RolloutResult:
    """Run ``episodes`` seeded episodes of ``policy`` (see module docstring).

    :param policy: the policy to score.
    :param instance: the co-design instance (its ``T`` and ``alpha``).
    :param obs_mode: observation mode fed to the policy.
    :param episodes: number of episodes.
    :param seed: base env seed (batch ``b`` uses ``seed + b``).
    :param batch: episodes simulated together.
    :param policy_seed: seed of the action sampler.
    :param env_kwargs: further env arguments.
    """
    n, m, lv = instance.n_states, instance.n_actions, instance.n_levels
    # A distinct stream: default_rng(k) would replay the env's own stream for reset(seed=k)
    # and correlate actions with initial states and channel draws.
    rng = np.random.default_rng(np.random.SeedSequence([int(policy_seed), int(seed), 0x5DDC]))
    discounted, uniform = _StateMass.zeros(n, m, lv), _StateMass.zeros(n, m, lv)
    batches: list[_Batch] = []
    done_eps = 0
    while done_eps < episodes:
        B = min(batch, episodes - done_eps)
        venv = make_vector_env(instance, B, obs_mode, **env_kwargs)
        venv.reset(seed=seed + len(batches))
        batches.append(_rollout_batch(policy, instance, venv, rng, discounted, uniform))
        venv.close()
        done_eps += B
    # step counts are integers held in floats: summing them per batch first is exact
    total_steps = sum(b.steps for b in batches)
    return RolloutResult(
        costs=np.concatenate([b.cost for b in batches]),
        violated=np.concatenate([b.violated for b in batches]),
        diverged=np.concatenate([b.diverged for b in batches]),
        violation_steps=sum(b.violation_steps for b in batches) / max(total_steps, 1.0),
        weight=discounted.weight,
        action_mass=discounted.action,
        level_mass=discounted.level,
        uniform=(uniform.weight, uniform.action, uniform.level),
        late_error=np.concatenate([b.late_error for b in batches]),
        horizon=batches[-1].horizon if batches else 0,
        undiscounted=np.concatenate([b.undiscounted for b in batches]),
    )


@dataclass
class PolicyScore:
    """One row of the evaluation table (the ``policies`` entries of ``summary.json``)."""

    name: str
    cost_mean: float
    cost_ci95: float
    exact_cost: float | None
    regret: float | None
    regret_pct: float | None
    kappa: float
    certified: bool
    ex_bound: float | None
    ex_late: float
    ex_late_ci95: float
    violation_rate: float
    diverged_rate: float
    violation_step_rate: float
    kappa_source: str
    forklift_policy: list[list[float]]
    power_policy: list[list[float]]
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "extra"}
        d.update(self.extra)
        return d


def score(
    policy: Scorable,
    instance: CodesignInstance,
    oracle_cost: float | None,
    obs_mode: str,
    episodes: int,
    seed: int,
    batch: int = 1000,
    policy_seed: int = 0,
    extra: dict[str, Any] | None = None,
) -> PolicyScore:
    """Roll out and summarise one policy.

    ``regret = J - J_oracle`` with ``J`` the exact cost when available, else the Monte Carlo mean;
    ``regret_pct = 100 regret / J_oracle`` (both ``None`` without an oracle). ``kappa`` uses the
    exact tables when available, else the worst-context tables (:mod:`.contexts`), else the larger
    of the two marginals' (then ``certified`` is ``False`` and ``cert_reason`` says why). ``certified``, the bound
    and the margin come from the instance's :class:`~sddc_gym.certificate.Certificate` (``assess``):
    ``ex_bound`` is the ultimate bound ``B`` on ``E |x|_inf`` (``None`` unless certified by a sound
    norm), ``ex_late`` the measured late mean of ``|x|_inf`` with its 95% half-width ``ex_late_ci95``.

    :param policy: the policy.
    :param instance: the co-design instance.
    :param oracle_cost: the oracle's exact ``J`` (``None``: no oracle at this ``T``, no regret).
    :param obs_mode: observation mode fed to the policy.
    :param episodes: Monte Carlo episodes.
    :param seed: base env seed.
    :param batch: episodes per vector env.
    :param policy_seed: seed of the action sampler.
    :param extra: further keys for the report row.
    """
    res = rollout(policy, instance, obs_mode, episodes, seed, batch, policy_seed)
    exact = policy.exact_tables()
    ctx = None
    if exact is not None:
        pi, u = exact
        exact_cost = float(instance.cost(pi, u))
        source = "exact"
    else:
        # Not stationary in the forklift state: the marginals prove nothing (module docstring).
        # Certify at the worst context if the policy has finitely many, else report the larger
        # marginal kappa for information, uncertified.
        exact_cost = None
        ctx = context_verdict(policy, instance)
        if ctx.forklift_policy is not None and ctx.power_policy is not None:
            pi, u, source = ctx.forklift_policy, ctx.power_policy, "contexts"
        else:
            fallback = policy.fallback_tables() if hasattr(policy, "fallback_tables") else None
            cands = [res.marginal(fallback), res.marginal(fallback, discounted=False)]
            pi, u = max(cands, key=lambda t: instance.kappa(*t))
            source = "marginal"
    verdict = instance.certificate.assess(
        instance.P, instance.theta, np.asarray(pi, dtype=float), np.asarray(u, dtype=float), instance.T, tol=CERT_TOL
    )
    certified = bool(verdict.certified) and (ctx is None or ctx.certifiable)
    k = float(verdict.kappa)
    mean = float(res.costs.mean())
    half = _half_width(res.costs)
    late = res.late_error if res.late_error is not None else np.full(len(res.costs), np.nan)
    ref = exact_cost if exact_cost is not None else mean
    regret = None if oracle_cost is None else float(ref - oracle_cost)
    pi_m, u_m = res.marginal(exact)
    pi_w, u_w = res.marginal(exact, discounted=False)
    row_extra = {
        "kappa_marginal": float(instance.kappa(pi_m, u_m)),
        "kappa_marginal_uniform": float(instance.kappa(pi_w, u_w)),
        "cost_undiscounted": float(res.undiscounted.mean()) if res.undiscounted is not None else None,
        "episodes": int(len(res.costs)),
        "horizon": int(res.horizon),
        "cert_margin": float(verdict.margin),
        "bound_ratio": verdict.bound_ratio if certified else None,
        "certifiable": ctx is None or ctx.certifiable,
        "cert_reason": None if ctx is None else ctx.reason,
        "contexts": None if ctx is None else ctx.n_contexts,
    }
    row_extra.update(extra or {})
    return PolicyScore(
        name=policy.name,
        cost_mean=mean,
        cost_ci95=half,
        exact_cost=exact_cost,
        regret=regret,
        regret_pct=None if regret is None or oracle_cost is None else float(100.0 * regret / oracle_cost),
        kappa=k,
        certified=certified,
        ex_bound=verdict.bound if certified else None,
        ex_late=float(late.mean()),
        ex_late_ci95=_half_width(late),
        violation_rate=float(res.violated.mean()),
        diverged_rate=float(res.diverged.mean()),
        violation_step_rate=float(res.violation_steps),
        kappa_source=source,
        forklift_policy=np.asarray(pi).tolist(),
        power_policy=np.asarray(u).tolist(),
        extra=row_extra,
    )


def _half_width(values: np.ndarray) -> float:
    """95% normal half-width of the mean (``nan`` for fewer than 2 values)."""
    return float(1.96 * values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else float("nan")


def monte_carlo_cost(
    policy: Scorable, instance: CodesignInstance, obs_mode: str, episodes: int, seed: int, batch: int = 1000
) -> tuple[float, float]:
    """``(mean, 95% half-width)`` of the Monte Carlo ``J`` (learning curves).

    :param policy: the policy.
    :param instance: the instance.
    :param obs_mode: observation mode.
    :param episodes: episodes.
    :param seed: base env seed.
    :param batch: episodes per vector env.
    """
    c = rollout(policy, instance, obs_mode, episodes, seed, batch).costs
    return float(c.mean()), float(1.96 * c.std(ddof=1) / np.sqrt(len(c))) if len(c) > 1 else float("nan")


@dataclass(frozen=True)
class RunJob:
    """One trained run to score as an independent task (``evaluate.py --backend ray`` / ``--workers``).

    Everything is a path or a plain value, so a job pickles to any process or Ray worker; the task
    rebuilds the instance and loads the model itself, and scores exactly as the sequential
    pipeline does (same seeds, one torch thread), so the row and curve are the same numbers.

    :param name: report label (``algo/seed``).
    :param algo: baseline name (model class).
    :param model_path: ``model.zip`` (or the newest checkpoint of an unfinished run).
    :param obs_mode: the run's observation mode.
    :param extra: further keys of the report row.
    :param checkpoints: ``(timesteps, path)`` for the learning curve.
    :param T: transmission interval (``None``: the profile's).
    :param constants: certificate constants.
    :param profile: certificate profile.
    :param norm: certificate norm (``None``: the profile's).
    :param oracle_cost: the oracle's exact ``J`` (``None``: no oracle).
    :param episodes: Monte Carlo episodes.
    :param seed: base env seed.
    :param batch: episodes per vector env.
    :param curve_episodes: episodes per checkpoint (0: no curve).
    :param run_config: the run's ``config.yaml`` (the policy is rebuilt from it and only its weights are read).
    :param trust_pickles: load the zips with SB3's ``load`` instead (it unpickles objects, which can run code).
    :param env_id: the evaluation env id (``None``: the paper instance under ``profile``; see :mod:`.envs`).
    """

    name: str
    algo: str
    model_path: str
    obs_mode: str
    extra: dict[str, Any]
    checkpoints: tuple[tuple[int, str], ...]
    T: float | None
    constants: str
    profile: str
    norm: str | None
    oracle_cost: float | None
    episodes: int
    seed: int
    batch: int
    curve_episodes: int
    run_config: dict[str, Any] = field(default_factory=dict)
    trust_pickles: bool = False
    env_id: str | None = None


def obs_mismatch(model: Any, instance: CodesignInstance, obs_mode: str) -> str | None:
    """Why ``model`` cannot act in obs mode ``obs_mode`` (``None``: it can).

    :param model: a loaded SB3 model.
    :param instance: the co-design instance.
    :param obs_mode: the run's recorded observation mode.
    """
    env = make_vector_env(instance, 1, obs_mode)
    want = tuple(env.single_observation_space.shape or ())
    env.close()
    have = tuple(getattr(model.observation_space, "shape", None) or ())
    if have != want:
        return f"its config.yaml says obs_mode {obs_mode} (observation shape {want}) but the model expects shape {have}"
    return None


def score_run_job(job: RunJob) -> dict[str, Any]:
    """Score one run and its learning curve (the per-run work of :func:`baselines.jobs.pipeline.evaluate_all`).

    :param job: the run.
    :return: ``{"row": dict | None, "curve": dict | None, "problems": [lines]}`` (``row`` is ``None`` if the model cannot be loaded).
    """
    from ..learners.registry import load_policy, run_baseline_config
    from .adapters import trained_scorable
    from .envs import env_instance

    instance = env_instance(job.env_id, job.T, job.constants, job.profile, job.norm)
    problems: list[str] = []
    config = None

    def load(path: str) -> Any:
        return load_policy(job.algo, path, config, instance, job.obs_mode, job.trust_pickles)  # type: ignore[arg-type]

    try:
        if not job.trust_pickles:
            config = run_baseline_config(job.algo, job.run_config)
        model = load(job.model_path)
    except ValueError as exc:  # one line naming the file (or the config key)
        problems.append(f"{job.name}: skipped, {str(exc).splitlines()[0]}")
        return {"row": None, "curve": None, "problems": problems}
    except Exception as exc:  # noqa: BLE001 - a corrupt or foreign zip must not stop the others
        problems.append(
            f"{job.name}: skipped, cannot load {Path(job.model_path).name} ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        )
        return {"row": None, "curve": None, "problems": problems}
    mismatch = obs_mismatch(model, instance, job.obs_mode)
    if mismatch is not None:
        problems.append(f"{job.name}: skipped, {mismatch}")
        return {"row": None, "curve": None, "problems": problems}
    row = score(
        trained_scorable(job.name, model, instance, job.obs_mode),
        instance,
        job.oracle_cost,
        job.obs_mode,
        job.episodes,
        job.seed,
        job.batch,
        extra=dict(job.extra),
    ).to_dict()
    curve = None
    if job.curve_episodes > 0:
        ts, means, halves = [], [], []
        for steps, path in job.checkpoints:
            try:
                ckpt_model = load(path)
            except Exception as exc:  # noqa: BLE001 - one unreadable checkpoint skips only its point
                problems.append(f"{job.name}: checkpoint {Path(path).name} skipped ({type(exc).__name__})")
                continue
            m, h = monte_carlo_cost(
                trained_scorable(job.name, ckpt_model, instance, job.obs_mode),
                instance,
                job.obs_mode,
                job.curve_episodes,
                job.seed,
                job.batch,
            )
            ts.append(steps)
            means.append(m)
            halves.append(h)
        if ts:
            curve = {"timesteps": ts, "cost_mean": means, "cost_ci95": halves}
    return {"row": row, "curve": curve, "problems": problems}
