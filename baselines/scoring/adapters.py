"""Outside policies as :class:`~baselines.scoring.evaluation.Scorable` s, and the task that scores one.

* An SB3 model whose policy gives a ``MultiDiscrete([M, L])`` distribution (PPO, A2C, TRPO) is scored on its
  action probabilities, like a ``train.py`` run (:class:`DistributionScorable`).
* Any other SB3 model (DQN, QRDQN, SAC, TD3, TQC, ARS, CrossQ, RecurrentPPO, MaskablePPO) acts through its
  ``predict(obs, deterministic=True)`` (:class:`PredictScorable`): a ``Discrete(M * L)`` action ``k`` is
  ``(k // L, k % L)``, a ``Box`` action of shape ``(2,)`` is rounded and clipped to the ranges.
* A Python callable (:func:`load_callable`) maps one observation to ``(a, l)`` (:class:`CallableScorable`),
  or is a Scorable itself (``probabilities`` and ``exact_tables``), used as it is.

Certification is the scoring path's (:func:`~baselines.scoring.evaluation.score` with :mod:`.contexts`):
a policy counts as stationary in the forklift state (exact tables, certified from them) only when it is a
memoryless function of an observation that is the forklift state alone (obs mode ``forklift``): SB3 models
that are not recurrent; callables that declare ``stationary = True`` (checked at every step of the rollout)
or give ``exact_tables()``. Everything else is not certifiable, with the reason in ``cert_reason``.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pickle
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sddc_gym.model import CodesignInstance

from .evaluation import SB3Scorable, score
from .outside import PolicySpec, algorithm_class

#: Why a recurrent policy is not certified.
RECURRENT_REASON = "recurrent policy: its action depends on its memory (LSTM state), which is not a finite set of contexts"
#: Why a plain callable is not certified.
CALLABLE_REASON = (
    "a plain callable: whether its action depends on the forklift state alone is not known; "
    "declare stationary = True (obs mode forklift) or give exact_tables() to have it certified"
)


def _one_hot(idx: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((len(idx), k))
    out[np.arange(len(idx)), idx] = 1.0
    return out


def one_hot_obs(n: int, dim: int) -> np.ndarray:
    """The ``N`` observations ``[e_s, 0, ..., 0]`` of length ``dim`` (float32)."""
    obs = np.zeros((n, dim), dtype=np.float32)
    obs[:, :n] = np.eye(n, dtype=np.float32)
    return obs


def decode_actions(actions: Any, space: Any, m: int, lv: int) -> tuple[np.ndarray, np.ndarray]:
    """``(a, l)`` integer arrays from an SB3 model's batch of actions (module docstring).

    :param actions: ``predict``'s actions.
    :param space: the model's action space.
    :param m: forklift actions.
    :param lv: power levels.
    """
    from gymnasium import spaces

    arr = np.asarray(actions)
    if isinstance(space, spaces.Discrete):
        flat = arr.reshape(-1).astype(int) - int(space.start)
        return flat // lv, flat % lv
    pair = arr.reshape(-1, 2)
    if isinstance(space, spaces.Box):
        pair = np.rint(pair)
    return np.clip(pair[:, 0], 0, m - 1).astype(int), np.clip(pair[:, 1], 0, lv - 1).astype(int)


class DistributionScorable(SB3Scorable):
    """An SB3 actor-critic model on ``MultiDiscrete([M, L])`` (its probabilities), observations optionally normalised.

    :param name: report label.
    :param model: the loaded model.
    :param n_states: ``N``.
    :param obs_mode: the obs mode its observation space fits.
    :param normalize: RL Zoo's ``VecNormalize`` (``normalize_obs``) or ``None``.
    """

    def __init__(self, name: str, model: Any, n_states: int, obs_mode: str, normalize: Any = None) -> None:
        super().__init__(name, model, n_states, obs_mode)
        self.normalize = normalize
        self.dim = int(np.prod(model.observation_space.shape))

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return super().probabilities(obs if self.normalize is None else self.normalize.normalize_obs(obs))

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self.normalize is None or self.obs_mode != "forklift":
            return super().exact_tables()
        return self.fallback_tables()

    def fallback_tables(self) -> tuple[np.ndarray, np.ndarray]:
        pa, pl = self.probabilities(one_hot_obs(self.n_states, self.dim))
        # float32 probabilities: rows off 1 by ~1e-7, renormalised in float64 as the certificate's checks need
        return pa / pa.sum(axis=1, keepdims=True), pl / pl.sum(axis=1, keepdims=True)


class PredictScorable:
    """Any SB3 model through ``predict(obs, deterministic=True)``: one-hot probabilities of its actions.

    :param name: report label.
    :param model: the loaded model.
    :param instance: the instance (``N``, ``M``, ``L``).
    :param obs_mode: the obs mode its observation space fits.
    :param normalize: RL Zoo's ``VecNormalize`` or ``None``.
    :param recurrent: the model keeps a state between steps (RecurrentPPO).
    """

    def __init__(
        self, name: str, model: Any, instance: CodesignInstance, obs_mode: str, normalize: Any = None, recurrent: bool = False
    ) -> None:
        self.name = name
        self.model = model
        self.n, self.m, self.lv = instance.n_states, instance.n_actions, instance.n_levels
        self.obs_mode = obs_mode
        self.normalize = normalize
        self.recurrent = recurrent
        self.dim = int(np.prod(model.observation_space.shape))
        self.context_reason = RECURRENT_REASON if recurrent else SB3Scorable.context_reason
        self._state: Any = None
        self._start: np.ndarray | None = None

    def reset(self, batch: int) -> None:
        """A new batch of episodes starts (the recurrent state is cleared).

        :param batch: its size.
        """
        self._state, self._start = None, np.ones(batch, dtype=bool)

    def _act(self, obs: np.ndarray, stateless: bool = False) -> tuple[np.ndarray, np.ndarray]:
        o = obs if self.normalize is None else self.normalize.normalize_obs(obs)
        if self.recurrent and not stateless:
            if self._start is None or len(self._start) != len(o):
                self.reset(len(o))
            act, self._state = self.model.predict(o, state=self._state, episode_start=self._start, deterministic=True)
            self._start = np.zeros(len(o), dtype=bool)
        else:
            act, _ = self.model.predict(o, deterministic=True)
        return decode_actions(act, self.model.action_space, self.m, self.lv)

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, lv = self._act(obs)
        return _one_hot(a, self.m), _one_hot(lv, self.lv)

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self.recurrent or self.obs_mode != "forklift":
            return None
        a, lv = self._act(one_hot_obs(self.n, self.dim), stateless=True)
        return _one_hot(a, self.m), _one_hot(lv, self.lv)

    def fallback_tables(self) -> tuple[np.ndarray, np.ndarray]:
        a, lv = self._act(one_hot_obs(self.n, self.dim), stateless=True)
        return _one_hot(a, self.m), _one_hot(lv, self.lv)

    def context_tables(self) -> None:
        """``None``: its contexts (memory, or the continuous observation) are not enumerable."""
        return None


def trained_scorable(name: str, model: Any, instance: CodesignInstance, obs_mode: str) -> Any:
    """The scorable of a model loaded from a ``train.py`` run (or a leaderboard cell).

    A memoryless policy is scored on its action probabilities (:class:`SB3Scorable`); a recurrent one
    (``recurrent-ppo``) acts through ``predict`` with its LSTM state carried along each episode and cleared at
    every episode start (:class:`PredictScorable`), since its distribution at an observation alone is undefined.

    :param name: report label.
    :param model: the loaded SB3 model.
    :param instance: the instance it is scored on.
    :param obs_mode: the obs mode it was trained in.
    """
    from sb3_contrib import RecurrentPPO

    if isinstance(model, RecurrentPPO):
        return PredictScorable(name, model, instance, obs_mode, recurrent=True)
    return SB3Scorable(name, model, instance.n_states, obs_mode)


def check_action(action: Any, m: int, lv: int) -> tuple[int, int]:
    """``(a, l)`` from a callable's return value, or a one-line ``ValueError``.

    :param action: what the callable returned.
    :param m: forklift actions.
    :param lv: power levels.
    """
    arr = np.asarray(action)
    if arr.shape != (2,) or arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer) or not (0 <= arr[0] < m and 0 <= arr[1] < lv):
        raise ValueError(f"the callable returned {action!r}; an action is (a, l), integers with 0 <= a < {m}, 0 <= l < {lv}")
    return int(arr[0]), int(arr[1])


class CallableScorable:
    """A callable ``observation -> (a, l)``, called once per observation (the episodes of a batch interleave).

    :param name: report label.
    :param fn: the callable; ``fn.stationary = True`` declares it a memoryless function of the forklift state
        (obs mode ``forklift`` only; its table at the one-hot observations is then checked at every step);
        ``fn.reset()``, if present, is called when a batch of episodes starts.
    :param instance: the instance (``N``, ``M``, ``L``).
    :param obs_mode: the obs mode it is fed.
    """

    def __init__(self, name: str, fn: Any, instance: CodesignInstance, obs_mode: str) -> None:
        self.name, self.fn, self.obs_mode = name, fn, obs_mode
        self.n, self.m, self.lv = instance.n_states, instance.n_actions, instance.n_levels
        self.stationary = getattr(fn, "stationary", False) is True and obs_mode == "forklift"
        self.context_reason = CALLABLE_REASON
        self._table: np.ndarray | None = None
        if self.stationary:
            self._table = np.array([check_action(fn(o), self.m, self.lv) for o in one_hot_obs(self.n, self.n)])

    def reset(self, batch: int) -> None:
        """Call ``fn.reset()`` if it has one.

        :param batch: the batch's size (unused: the callable sees one observation at a time).
        """
        hook = getattr(self.fn, "reset", None)
        if callable(hook):
            hook()

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        acts = np.array([check_action(self.fn(o), self.m, self.lv) for o in obs], dtype=int).reshape(-1, 2)
        if self._table is not None:
            s = np.argmax(obs[:, : self.n], axis=1)
            bad = np.flatnonzero(np.any(acts != self._table[s], axis=1))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"it declares stationary = True but chose {tuple(acts[i])} in forklift state {int(s[i])}, "
                    f"where its one-hot observation gives {tuple(self._table[s[i]])}"
                )
        return _one_hot(acts[:, 0], self.m), _one_hot(acts[:, 1], self.lv)

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self._table is None:
            return None
        return _one_hot(self._table[:, 0], self.m), _one_hot(self._table[:, 1], self.lv)

    def context_tables(self) -> None:
        """``None``: a callable declares no contexts."""
        return None


class NamedScorable:
    """A Scorable the user's factory returned, under the ``--policy`` name (every other attribute is its own).

    :param name: report label.
    :param inner: the object (``probabilities`` and ``exact_tables``).
    """

    def __init__(self, name: str, inner: Any) -> None:
        self.name = name
        self.inner = inner

    def __getattr__(self, attr: str) -> Any:
        return getattr(self.inner, attr)

    def probabilities(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.probabilities(obs)

    def exact_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self.inner.exact_tables()


def is_scorable(obj: Any) -> bool:
    """Whether ``obj`` has the Scorable methods (``probabilities``, ``exact_tables``)."""
    return callable(getattr(obj, "probabilities", None)) and callable(getattr(obj, "exact_tables", None))


def is_factory(obj: Any) -> bool:
    """A zero-argument factory: a class, or a function whose every parameter has a default (docs/benchmark.md).

    :param obj: the imported attribute.
    """
    if inspect.isclass(obj):
        return True
    if not (inspect.isfunction(obj) or inspect.ismethod(obj)):
        return False  # a callable instance (``__call__``) is the policy itself
    params = inspect.signature(obj).parameters.values()
    return all(p.default is not p.empty or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params)


def load_callable(target: str) -> Any:
    """Import ``package.module:attribute`` and return the policy: the attribute, or what it returns if it is a factory.

    Importing runs the module's code (the user named it on the command line). The module is looked up on the
    Python path, then in the current folder.

    :param target: ``"module:attribute"`` (dots in the attribute walk into it).
    :raises ValueError: the module does not import, has no such attribute, or the result is not callable (one line).
    """
    module_name, _, attr = target.partition(":")
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # the current folder last, as `python -m` would look there (also in spawned workers)
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - any error of the user's module is one line
        raise ValueError(
            f"{target}: module {module_name} is not importable ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{target}: {getattr(obj, '__name__', module_name)} has no attribute {part!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"{target}: is a {type(obj).__name__}, not callable (an observation -> action function, or a factory of one)")
    if is_factory(obj):
        try:
            made = obj()
        except Exception as exc:  # noqa: BLE001 - the factory is the user's code
            raise ValueError(f"{target}: the factory raised {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
        if not (callable(made) or is_scorable(made)):
            raise ValueError(f"{target}: the factory returned a {type(made).__name__}, which is not callable")
        obj = made
    return obj


def load_normalizer(path: str | None) -> Any:
    """RL Zoo's ``vecnormalize.pkl`` (unpickled: only with ``--trust-pickles``), or ``None``.

    :param path: the file or ``None``.
    """
    if path is None:
        return None
    with open(path, "rb") as fh:
        vn = pickle.load(fh)  # --trust-pickles: checked when the spec was resolved
    vn.training = False
    return vn


def build_scorable(spec: PolicySpec, instance: CodesignInstance, obs_mode: str) -> Any:
    """Load ``spec``'s policy and wrap it as a Scorable (module docstring).

    :param spec: the resolved ``--policy``.
    :param instance: the evaluation instance.
    :param obs_mode: the obs mode it is fed.
    """
    if spec.kind == "callable":
        obj = load_callable(spec.target)
        if is_scorable(obj):
            return NamedScorable(spec.name, obj)
        return CallableScorable(spec.name, obj, instance, obs_mode)
    from gymnasium import spaces

    assert spec.algo is not None  # resolved with the spec
    model = algorithm_class(spec.algo).load(spec.target, device="cpu")
    normalize = load_normalizer(spec.normalize)
    recurrent = spec.algo == "RecurrentPPO"
    if isinstance(model.action_space, spaces.MultiDiscrete) and spec.algo in ("PPO", "A2C", "TRPO"):
        return DistributionScorable(spec.name, model, instance.n_states, obs_mode, normalize)
    return PredictScorable(spec.name, model, instance, obs_mode, normalize, recurrent)


@dataclass(frozen=True)
class PolicyJob:
    """One ``--policy`` input to score as an independent task (plain values: it pickles to any worker).

    :param name: report label.
    :param spec: the resolved input.
    :param obs_mode: the obs mode it is fed.
    :param env_id: the evaluation env id.
    :param T: ``--T``.
    :param constants: ``--constants``.
    :param profile: the certificate profile.
    :param norm: ``--norm``.
    :param oracle_cost: the oracle's exact ``J`` (``None``: no oracle).
    :param episodes: Monte Carlo episodes.
    :param seed: base env seed.
    :param batch: episodes per vector env.
    :param curve_episodes: episodes per checkpoint of an RL Zoo folder's learning curve (0: no curve).
    :param extra: further keys of the report row.
    """

    name: str
    spec: PolicySpec
    obs_mode: str
    env_id: str | None
    T: float | None
    constants: str
    profile: str
    norm: str | None
    oracle_cost: float | None
    episodes: int
    seed: int
    batch: int
    curve_episodes: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


#: RL Zoo's checkpoint names in an experiment folder (its ``CheckpointCallback``, ``name_prefix="rl_model"``).
ZOO_CHECKPOINT = re.compile(r"^rl_model_(\d+)_steps\.zip$")


def zoo_curve(job: PolicyJob, instance: CodesignInstance) -> tuple[dict[str, Any] | None, list[str]]:
    """The learning curve of an RL Zoo folder from its checkpoints (``rl_model_<steps>_steps.zip``, RL Zoo's
    ``--save-freq``): the Monte Carlo ``J`` of each on ``job.curve_episodes`` episodes, as for a ``train.py`` run.

    :param job: a ``zoo`` input with ``curve_episodes > 0``.
    :param instance: the evaluation instance.
    :return: ``(curve or None without checkpoints, problem lines)``.
    """
    from dataclasses import replace

    from .evaluation import monte_carlo_cost

    found = sorted((int(m.group(1)), p) for p in Path(job.spec.target).parent.iterdir() if (m := ZOO_CHECKPOINT.match(p.name)))
    ts, means, halves, problems = [], [], [], []
    for steps, path in found:
        try:
            policy = build_scorable(replace(job.spec, target=str(path)), instance, job.obs_mode)
        except Exception as exc:  # noqa: BLE001 - one unreadable checkpoint skips only its point
            problems.append(f"{job.name}: checkpoint {path.name} skipped ({type(exc).__name__})")
            continue
        mean, half = monte_carlo_cost(policy, instance, job.obs_mode, job.curve_episodes, job.seed, job.batch)
        ts.append(steps)
        means.append(mean)
        halves.append(half)
    return ({"timesteps": ts, "cost_mean": means, "cost_ci95": halves} if ts else None), problems


def score_policy_job(job: PolicyJob) -> dict[str, Any]:
    """Score one ``--policy`` input (same return shape as :func:`~baselines.scoring.evaluation.score_run_job`).

    :param job: the input.
    :return: ``{"row": dict | None, "curve": dict | None, "problems": [lines]}`` (a curve for an RL Zoo folder with
        checkpoints, :func:`zoo_curve`).
    """
    from .envs import env_instance

    instance = env_instance(job.env_id, job.T, job.constants, job.profile, job.norm)
    try:
        policy = build_scorable(job.spec, instance, job.obs_mode)
        row = score(policy, instance, job.oracle_cost, job.obs_mode, job.episodes, job.seed, job.batch, extra=dict(job.extra)).to_dict()
    except Exception as exc:  # noqa: BLE001 - the user's policy or file: one line, the other inputs go on
        text = str(exc).strip().splitlines()
        why = text[0] if text and isinstance(exc, ValueError) else f"{type(exc).__name__}: {text[0] if text else ''}"
        label = Path(job.spec.target).name if job.spec.kind != "callable" else job.spec.target
        return {"row": None, "curve": None, "problems": [f"{job.name}: rejected, {label}: {why}"]}
    if job.spec.kind == "zoo" and job.curve_episodes > 0:
        curve, problems = zoo_curve(job, instance)
        return {"row": row, "curve": curve, "problems": problems}
    return {"row": row, "curve": None, "problems": []}
