"""Baseline name -> SB3 algorithm class, model construction and loading."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from sddc_gym.codesign.problem import CodesignInstance

from ..config.schema import check_algo
from .ppo_certificate import PPOCertificate
from .ppo_certificate_mf import PPOCertificateMF
from .ppo_lagrangian import PPOLagrangian

ALGO_CLASSES: dict[str, type[PPO]] = {
    "ppo": PPO,
    "ppo-penalty": PPO,
    "ppo-lagrangian": PPOLagrangian,
    "ppo-certificate": PPOCertificate,
    "ppo-certificate-mf": PPOCertificateMF,
}


def build_model(
    algo: str,
    env: VecEnv,
    config: dict[str, Any],
    instance: CodesignInstance,
    obs_mode: str,
    seed: int,
    tensorboard_log: str | Path | None = None,
    verbose: int = 0,
) -> PPO:
    """Instantiate a baseline with ``gamma = instance.alpha``.

    :param algo: baseline name.
    :param env: the training VecEnv.
    :param config: a config from :func:`baselines.config.schema.load_config`.
    :param instance: the co-design instance (``alpha``; ``P``, ``theta``, ``threshold``, ``xi``, ``norm``
        for ppo-certificate, plus costs and ``D0`` when its ``final_projection`` is on; only the sizes,
        ``threshold``, ``xi`` and ``norm`` for ppo-certificate-mf).
    :param obs_mode: observation mode of ``env``.
    :param seed: seed of the algorithm (torch, numpy, action sampling).
    :param tensorboard_log: TensorBoard folder (``None``: off).
    :param verbose: SB3 verbosity.
    """
    cls = ALGO_CLASSES[check_algo(algo)]
    kwargs = dict(config["hyperparams"])
    if algo == "ppo-certificate":
        kwargs.update(
            transitions=instance.P,
            outage=instance.theta,
            threshold=instance.threshold,
            xi=instance.xi,
            norm=instance.norm,
            obs_mode=obs_mode,
        )
        if kwargs.get("final_projection"):
            cfg = instance.mdp.cost[:, :, None] + float(instance.weight) * instance.channel.power_cost[None, None, :]
            kwargs.update(step_cost=cfg, initial=instance.mdp.initial)
    elif algo == "ppo-certificate-mf":
        # the model-free learner gets the sizes and the certificate's right-hand side, never P, theta, costs or D0
        kwargs.update(
            n_states=instance.n_states,
            n_actions=instance.n_actions,
            n_levels=instance.n_levels,
            threshold=instance.threshold,
            xi=instance.xi,
            norm=instance.norm,
            obs_mode=obs_mode,
        )
    return cls(
        config["policy"],
        env,
        gamma=instance.alpha,
        seed=seed,
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        verbose=verbose,
        device="cpu",
        **kwargs,
    )


def load_model(algo: str, path: str | Path) -> PPO:
    """Load a saved baseline (without an env; enough for ``predict`` and the policy tables).

    :param algo: baseline name (selects the class).
    :param path: the ``.zip`` file.
    """
    return ALGO_CLASSES[check_algo(algo)].load(str(path), device="cpu")


def check_hyperparams(algo: str, config: dict[str, Any], instance: CodesignInstance, obs_mode: str) -> None:
    """Build the model once on a one-env dummy env, so a bad ``hyperparams`` entry fails before any run starts.

    :param algo: baseline name.
    :param config: a config from :func:`baselines.config.schema.load_config`.
    :param instance: the co-design instance.
    :param obs_mode: observation mode.
    :raises ValueError: one line naming the config's ``hyperparams`` (unknown keyword, wrong type or value).
    """
    from ..config.envs import make_train_env

    env = make_train_env(instance, 1, obs_mode, seed=0)
    try:
        build_model(algo, env, config, instance, obs_mode, seed=0)
    except Exception as exc:  # noqa: BLE001 - SB3 raises TypeError/ValueError/AssertionError on bad keywords
        text = str(exc).strip().splitlines()
        raise ValueError(
            f"config: hyperparams {config['hyperparams']!r} rejected by {algo} ({type(exc).__name__}: {text[0] if text else ''})"
        ) from None
    finally:
        env.close()
