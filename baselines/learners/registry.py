"""The learners' registry: each baseline's name, SB3 class, own options (with their defaults) and what it reads.

Adding a learner is its module in :mod:`baselines.learners`, one :class:`Learner` entry in
:data:`LEARNERS` (with its options dataclass here, when it has options) and its shipped config
``baselines/configs/<name>.yaml``; train.py, evaluate.py, the config checks and the run folders
take everything else from the entry.

The options dataclasses hold the **one** default of every learner option: the learner classes take
their constructor defaults from them, the shipped YAML files and docs/baselines.md must quote the
same values (``tests/test_config.py``). This module imports no torch: the CLIs read it at parse time.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv

    from sddc_gym.model import CodesignInstance

    from ..config.schema import BaselineConfig


@dataclass(frozen=True)
class NoOptions:
    """A learner without options of its own (``ppo``)."""


@dataclass(frozen=True)
class PenaltyOptions:
    """``ppo-penalty``: the training reward is ``r - penalty_weight * info["cost"]``.

    :param penalty_weight: fixed weight of the per-step safety cost, ``>= 0``.
    """

    penalty_weight: float = 10.0


@dataclass(frozen=True)
class LagrangianOptions:
    """``ppo-lagrangian`` (OmniSafe's PPOLag rule; :class:`baselines.learners.ppo_lagrangian.PPOLagrangian`).

    :param cost_limit: ``Jc <= cost_limit`` per episode (OmniSafe's 25 is per 1000-step episode).
    :param lagrangian_multiplier_init: initial multiplier (OmniSafe 0.001).
    :param lambda_lr: multiplier learning rate (OmniSafe 0.035).
    :param lambda_optimizer: ``torch.optim`` name (OmniSafe ``"Adam"``).
    :param lagrangian_upper_bound: optional clamp of the multiplier (``None``: none).
    :param cost_gamma: discount of the cost critic (OmniSafe 1.0).
    :param cost_gae_lambda: GAE lambda of the cost.
    :param cost_vf_learning_rate: Adam learning rate of the cost critic.
    :param cost_vf_epochs: epochs of cost-critic regression per update.
    :param cost_vf_net_arch: hidden layers of the cost critic.
    """

    cost_limit: float = 1.0
    lagrangian_multiplier_init: float = 0.001
    lambda_lr: float = 0.035
    lambda_optimizer: str = "Adam"
    lagrangian_upper_bound: float | None = None
    cost_gamma: float = 1.0
    cost_gae_lambda: float = 0.95
    cost_vf_learning_rate: float = 1e-3
    cost_vf_epochs: int = 10
    cost_vf_net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class CertificateOptions:
    """``ppo-certificate`` (:class:`baselines.learners.ppo_certificate.PPOCertificate`).

    :param cert_margin: target ``threshold - cert_margin``.
    :param cert_lambda_init: initial multiplier.
    :param cert_lambda_lr: dual-ascent step on ``g``.
    :param cert_lambda_max: upper clamp of the multiplier.
    :param cert_penalty: ``rho`` of the quadratic term on ``max(g, 0)`` (2000: seeds 0-2 certified at 60 000 steps
        under the proven profile; 100 ended uncertified).
    :param cert_batch: rollout-buffer observations per minibatch term in obs mode ``full``.
    :param cert_weighting: ``"discounted"``, ``"uniform"`` or ``"both"`` (obs mode ``full``).
    :param final_projection: project the power policy onto the certificate at the end of training.
    """

    cert_margin: float = 0.005
    cert_lambda_init: float = 1.0
    cert_lambda_lr: float = 20.0
    cert_lambda_max: float = 100.0
    cert_penalty: float = 2000.0
    cert_batch: int = 512
    cert_weighting: str = "both"
    final_projection: bool = False


@dataclass(frozen=True)
class CertificateMFOptions(CertificateOptions):
    """``ppo-certificate-mf``: :class:`CertificateOptions` plus the confidence model's.

    :param cert_delta: level of the confidence statement, in ``(0, 1)``.
    :param cert_prior: pseudo-count of the point estimates.
    :param cert_anytime: time-uniform bounds (valid at the data-dependent final count).
    :param final_projection: the end-of-training projection on the estimated model (on by default).
    :param cert_training: the model the certificate term uses *during* training: ``"pessimistic"`` (the
        confidence sets, as the projection) or ``"estimate"`` (the point estimates, so a poorly known cell
        is not avoided and gets sampled; the logged ``cert/kappa`` is then the plug-in value). The projection and
        the returned bound use the sets either way. Default ``"estimate"``: at 10^6 steps it is the closer of the
        two to ``J*`` on the rungs run both ways, 8, 32 and 64 (clearly only on 32; docs/baselines.md, "Training on
        the estimates").
    """

    cert_delta: float = 0.05
    cert_prior: float = 0.5
    cert_anytime: bool = True
    final_projection: bool = True
    cert_training: str = "estimate"


@dataclass(frozen=True)
class ModelBasedOptions:
    """``model-based`` (:class:`baselines.learners.model_based.ModelBasedCertified`).

    :param delta: level of the confidence statement, in ``(0, 1)``: certified with probability ``>= 1 - delta``.
    :param prior: pseudo-count of the point estimates (not of the bounds), ``> 0``.
    :param anytime: time-uniform bounds (valid at the data-dependent final count); else Clopper-Pearson at a fixed count.
    :param margin: the robust certificate rows are held at ``threshold - margin``, ``>= 0``.
    :param oracle_time_limit: seconds per oracle solve (one per rollout), ``> 0``.
    """

    delta: float = 0.05
    prior: float = 0.5
    anytime: bool = True
    margin: float = 1e-6
    oracle_time_limit: float = 10.0


def _options_kwargs(instance: CodesignInstance, obs_mode: str, options: Any) -> dict[str, Any]:
    """The learner's options as its constructor keywords."""
    return asdict(options)


def _no_kwargs(instance: CodesignInstance, obs_mode: str, options: Any) -> dict[str, Any]:
    return {}


def _certificate_rhs(instance: CodesignInstance, obs_mode: str) -> dict[str, Any]:
    """What both certificate learners get, with or without the model: the right-hand side, the norm, the obs mode."""
    return dict(threshold=instance.threshold, xi=instance.xi, norm=instance.norm, obs_mode=obs_mode)


def _certificate_kwargs(instance: CodesignInstance, obs_mode: str, options: Any) -> dict[str, Any]:
    """The known-model certificate learner reads ``P``, ``theta`` and the right-hand side; costs and ``D0`` for its projection."""
    kwargs: dict[str, Any] = dict(**asdict(options), transitions=instance.P, outage=instance.theta, **_certificate_rhs(instance, obs_mode))
    if options.final_projection:
        cost = instance.mdp.cost[:, :, None] + float(instance.weight) * instance.channel.power_cost[None, None, :]
        kwargs.update(step_cost=cost, initial=instance.mdp.initial)
    return kwargs


def _model_free_kwargs(instance: CodesignInstance, obs_mode: str, options: Any) -> dict[str, Any]:
    """The model-free learner gets the sizes and the certificate's right-hand side, never ``P``, ``theta``, costs or ``D0``."""
    sizes = dict(n_states=instance.n_states, n_actions=instance.n_actions, n_levels=instance.n_levels)
    return dict(**asdict(options), **sizes, **_certificate_rhs(instance, obs_mode))


def _model_based_kwargs(instance: CodesignInstance, obs_mode: str, options: Any) -> dict[str, Any]:
    """The model-based learner gets the sizes and what the certificate's right-hand side is made of, never ``P``, ``theta``,
    costs or ``D0``."""
    rhs = dict(T=instance.T, safety=instance.safety, bound_level=instance.bound_level, r_safe=instance.r_safe)
    return dict(**_model_free_kwargs(instance, obs_mode, options), **rhs)


def _no_env_kwargs(options: Any) -> dict[str, Any]:
    return {}


@dataclass(frozen=True)
class Learner:
    """One baseline.

    :param cls: ``"module:Class"`` of its SB3 algorithm (imported when a model is built or loaded).
    :param options: its options dataclass (:class:`NoOptions` for none).
    :param model_kwargs: ``(instance, obs_mode, options) ->`` the constructor's arguments besides SB3's (default: the options).
    :param env_kwargs: ``options ->`` extra :func:`baselines.config.envs.make_train_env` arguments.
    :param certificate: it constrains the certificate, so a ``T`` that certifies no policy is refused before training.
    :param norms: the certificate norms it supports (``None``: every norm).
    :param family: its family in the leaderboard (``benchmarks/leaderboard.py``; ``None``: its name, as for ``ppo``,
        ``ppo-penalty`` and ``ppo-lagrangian``).
    :param sb3_base: ``"module:Class"`` of the SB3 algorithm whose keyword arguments its config's ``hyperparams`` may set.
    :param leaderboard_timesteps: training steps of its leaderboard cells (``None``: the leaderboard's shared budget,
        ``benchmarks/leaderboard.py``'s ``BUDGET``). Set for a learner that certifies from its own data: its confidence
        sets, not its optimiser, need the steps (docs/benchmark.md, "Budgets").
    """

    cls: str
    options: type = NoOptions
    model_kwargs: Callable[[CodesignInstance, str, Any], dict[str, Any]] = field(default=_options_kwargs)
    env_kwargs: Callable[[Any], dict[str, Any]] = field(default=_no_env_kwargs)
    certificate: bool = False
    norms: tuple[str, ...] | None = None
    family: str | None = None
    sb3_base: str = "stable_baselines3:PPO"
    leaderboard_timesteps: int | None = None

    def option_names(self) -> tuple[str, ...]:
        """The names of its options."""
        return tuple(f.name for f in fields(self.options))


#: The baselines, in the order they are reported.
LEARNERS: dict[str, Learner] = {
    "ppo": Learner("stable_baselines3:PPO"),
    "ppo-penalty": Learner(
        "stable_baselines3:PPO", PenaltyOptions, _no_kwargs, env_kwargs=lambda options: {"penalty_weight": options.penalty_weight}
    ),
    "ppo-lagrangian": Learner("baselines.learners.ppo_lagrangian:PPOLagrangian", LagrangianOptions),
    "ppo-certificate": Learner(
        "baselines.learners.ppo_certificate:PPOCertificate",
        CertificateOptions,
        _certificate_kwargs,
        certificate=True,
        family="ppo-certificate (white-box)",
    ),
    "ppo-certificate-mf": Learner(
        "baselines.learners.ppo_certificate_mf:PPOCertificateMF",
        CertificateMFOptions,
        _model_free_kwargs,
        certificate=True,
        norms=("next_state", "lifted"),  # the pessimistic bound is derived for the next_state rows (lifted's too)
        family="model-free certified",
        leaderboard_timesteps=1_000_000,  # its own sets allow 5 % of J* only near 10^6 steps (docs/baselines.md)
    ),
    "model-based": Learner(
        "baselines.learners.model_based:ModelBasedCertified",
        ModelBasedOptions,
        _model_based_kwargs,
        certificate=True,
        norms=("next_state", "lifted"),  # the pessimistic rows are the next_state rows (lifted's too)
        family="model-based (certified)",
    ),
    "a2c": Learner("stable_baselines3:A2C", sb3_base="stable_baselines3:A2C"),
    "recurrent-ppo": Learner("baselines.learners.recurrent_ppo:ResumableRecurrentPPO", sb3_base="sb3_contrib:RecurrentPPO"),
    "dqn": Learner("baselines.learners.sb3_families:FlatDQN", sb3_base="stable_baselines3:DQN"),
}
ALGOS: tuple[str, ...] = tuple(LEARNERS)


def learner(algo: str) -> Learner:
    """The registry entry of a baseline, or a one-line ``ValueError``.

    :param algo: a baseline name, one of :data:`ALGOS`.
    """
    if algo not in LEARNERS:
        raise ValueError(f"algo: must be one of {', '.join(ALGOS)}, got {algo!r}")
    return LEARNERS[algo]


def learner_class(algo: str) -> type[PPO]:
    """The SB3 algorithm class of a baseline.

    :param algo: a baseline name.
    """
    module, name = learner(algo).cls.split(":")
    return getattr(importlib.import_module(module), name)


def build_learner(
    algo: str,
    env: VecEnv,
    config: BaselineConfig,
    instance: CodesignInstance,
    obs_mode: str,
    seed: int,
    tensorboard_log: str | Path | None = None,
    verbose: int = 0,
) -> PPO:
    """Instantiate a baseline with ``gamma = instance.alpha``.

    :param algo: baseline name.
    :param env: the training VecEnv.
    :param config: its config (:func:`baselines.config.schema.load_config`).
    :param instance: the co-design instance (``alpha``, and what the learner's ``model_kwargs`` read).
    :param obs_mode: observation mode of ``env``.
    :param seed: seed of the algorithm (torch, numpy, action sampling).
    :param tensorboard_log: TensorBoard folder (``None``: off, and no log folder at all).
    :param verbose: SB3 verbosity.
    """
    entry = learner(algo)
    kwargs = {**config.hyperparams, **entry.model_kwargs(instance, obs_mode, config.options)}
    model = learner_class(algo)(
        config.policy,
        env,
        gamma=instance.alpha,
        seed=seed,
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        verbose=verbose,
        device="cpu",
        **kwargs,
    )
    if tensorboard_log is None:
        model.set_logger(folderless_logger(verbose))
    return model


def folderless_logger(verbose: int = 0) -> Any:
    """An SB3 ``Logger`` writing no files (standard output at ``verbose >= 1``).

    Without TensorBoard, SB3's own logger (``logger.configure(None, ...)``) makes an empty ``/tmp/SB3-<time>``
    folder per ``learn``; a logger set with ``set_logger`` replaces it (SB3's hook for a custom logger).

    :param verbose: SB3 verbosity.
    """
    import sys

    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose >= 1 else [])


def load_model(algo: str, path: str | Path) -> PPO:
    """Load a saved baseline with SB3's ``load`` (without an env; enough for ``predict`` and the policy tables).

    SB3's ``load`` unpickles the zip's ``data`` member, which can run code: only for files this
    process wrote or the user trusts (``--trust-pickles``); run folders are read with :func:`load_policy`.

    :param algo: baseline name (selects the class).
    :param path: the ``.zip`` file.
    """
    return learner_class(algo).load(str(path), device="cpu")


def run_baseline_config(algo: str, run_config: dict[str, Any], where: str = "config.yaml") -> BaselineConfig:
    """The config part of a run's resolved ``config.yaml``, validated as a config file is.

    :param algo: the run's baseline.
    :param run_config: the parsed ``config.yaml`` (the config's keys plus the run's settings).
    :param where: the file, for the errors.
    :raises ValueError: one line naming the key.
    """
    from ..config.schema import TOP_LEVEL_KEYS, parse_config

    return parse_config({k: v for k, v in run_config.items() if k in TOP_LEVEL_KEYS}, algo, where)


def _shape_mismatch(module: Any, saved: dict[str, Any]) -> str:
    """The first parameter whose saved shape differs from the module's, as text (or what is missing/extra)."""
    have = module.state_dict()
    for key, value in saved.items():
        if key in have and tuple(getattr(value, "shape", ())) != tuple(have[key].shape):
            return f"{key} has shape {tuple(value.shape)}, the policy needs {tuple(have[key].shape)}"
    missing, extra = sorted(set(have) - set(saved)), sorted(set(saved) - set(have))
    return f"missing {missing[:3]}, unexpected {extra[:3]}"


def load_weights(model: PPO, path: str | Path, optimizer: bool = False, built_from: str = "") -> None:
    """Put the policy weights (and the optimizer's state) of an SB3 zip into ``model``, never unpickling objects.

    Reads ``policy.pth`` (and ``policy.optimizer.pth``) with torch's weights-only loader; the zip's
    ``data`` member (cloudpickled objects) is not read.

    :param model: a model built from the run's config (:func:`build_learner`).
    :param path: the ``.zip`` file.
    :param optimizer: also load the optimizer state (resume).
    :param built_from: what the policy was built from, for the message (e.g. ``" (obs_mode full)"``).
    :raises ValueError: one line naming the file: not a zip, a member missing, or weights of another shape.
    """
    from ..jobs.codefree import zip_weights

    members = ("policy.pth", "policy.optimizer.pth") if optimizer else ("policy.pth",)
    weights = zip_weights(path, members)
    name, saved = Path(path).name, weights["policy.pth"]
    if not isinstance(saved, dict):
        raise ValueError(f"{name}: policy.pth holds a {type(saved).__name__}, not a state dict")
    try:
        model.policy.load_state_dict(saved)
    except (RuntimeError, ValueError, KeyError, TypeError):
        why = _shape_mismatch(model.policy, saved)
        raise ValueError(f"{name}: its weights do not fit the policy its config.yaml builds{built_from}: {why}") from None
    if optimizer:
        try:
            model.policy.optimizer.load_state_dict(weights["policy.optimizer.pth"])
        except (RuntimeError, ValueError, KeyError, TypeError) as exc:
            text = str(exc).strip().splitlines()
            raise ValueError(f"{name}: its optimizer state does not fit ({text[0] if text else type(exc).__name__})") from None


def load_policy(
    algo: str, path: str | Path, config: BaselineConfig, instance: CodesignInstance, obs_mode: str, trust_pickles: bool = False
) -> PPO:
    """A saved baseline for scoring: rebuilt from the run's config, its weights loaded weights-only (:func:`load_weights`).

    :param algo: baseline name.
    :param path: the ``.zip`` file.
    :param config: the run's config (:func:`run_baseline_config`).
    :param instance: the co-design instance the model is built for.
    :param obs_mode: the run's observation mode.
    :param trust_pickles: load the whole zip with SB3's ``load`` instead (unpickles; can run code).
    :raises ValueError: one line naming the file.
    """
    if trust_pickles:
        return load_model(algo, path)
    from ..config.envs import make_train_env

    env = make_train_env(instance, 1, obs_mode, seed=0)
    try:
        model = build_learner(algo, env, config, instance, obs_mode, seed=0)
    finally:
        env.close()
    load_weights(model, path, built_from=f" (obs_mode {obs_mode})")
    return model


def check_hyperparams(algo: str, config: BaselineConfig, instance: CodesignInstance, obs_mode: str) -> None:
    """Build the model once on a one-env dummy env, so a bad value fails before any run starts.

    :param algo: baseline name.
    :param config: its config.
    :param instance: the co-design instance.
    :param obs_mode: observation mode.
    :raises ValueError: one line naming the config's ``hyperparams`` and ``learner`` (wrong type or value).
    """
    from ..config.envs import make_train_env

    env = make_train_env(instance, 1, obs_mode, seed=0)
    try:
        build_learner(algo, env, config, instance, obs_mode, seed=0)
    except Exception as exc:  # noqa: BLE001 - SB3 raises TypeError/ValueError/AssertionError on bad keywords
        text = str(exc).strip().splitlines()
        raise ValueError(
            f"config: hyperparams {dict(config.hyperparams)!r}, learner {config.to_dict()['learner']!r} rejected by {algo} "
            f"({type(exc).__name__}: {text[0] if text else ''})"
        ) from None
    finally:
        env.close()
