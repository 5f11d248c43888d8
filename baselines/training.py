"""Train one baseline run, or several seeds in parallel processes (what ``train.py`` calls).

Every run writes ``<out>/<algo>/<seed>/``: ``model.zip`` (the SB3 model), ``config.yaml`` (the
resolved config: file contents plus CLI overrides, ``gamma``, ``T``, ``obs_mode``),
``monitor.csv`` (SB3 monitor: return ``r``, length ``l``, time ``t``, ``episode_cost``),
``tb/`` (TensorBoard) and ``checkpoints/model_<timesteps>_steps.zip`` (including step 0), which
``evaluate.py`` turns into learning curves.

Threads: each run calls ``torch.set_num_threads(1)``; parallelism is across seeds (processes).
With torch's default two threads SB3 PPO ran 25-50x slower whenever the other core was busy
(OpenMP busy-waiting), so never leave it at the default on a shared machine.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from tqdm.auto import tqdm

from sddc_gym.codesign.problem import CodesignInstance

from .config import check_algo, load_config
from .envs import check_obs_mode, make_instance, make_train_env


def limit_threads() -> None:
    """One torch/OpenMP thread in this process (see module docstring)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    torch.set_num_threads(1)


@dataclass(frozen=True)
class RunSpec:
    """One training run.

    :param algo: baseline name.
    :param seed: seed of the env and the algorithm.
    :param out: root folder; the run goes to ``out/algo/seed``.
    :param timesteps: total environment steps (``None``: the config's ``n_timesteps``).
    :param n_envs: parallel sub-envs (``None``: the config's).
    :param T: transmission interval (``None``: the profile's).
    :param obs_mode: ``"full"`` or ``"forklift"``.
    :param config_path: YAML file (``None``: the shipped default).
    :param checkpoint_freq: timesteps between checkpoints (``None``: the config's).
    :param progress: show a progress bar.
    :param position: line of the progress bar (parallel runs).
    :param constants: certificate constants, ``"default"`` (the profile's) or ``"estimated"`` (see :func:`baselines.envs.make_instance`).
    :param profile: certificate profile, ``"proven"`` (default) or ``"paper"``.
    :param norm: certificate norm (``None``: the profile's).
    """

    algo: str
    seed: int
    out: str
    timesteps: int | None = None
    n_envs: int | None = None
    T: float | None = None
    obs_mode: str = "forklift"
    config_path: str | None = None
    checkpoint_freq: int | None = None
    progress: bool = True
    position: int = 0
    constants: str = "default"
    profile: str = "proven"
    norm: str | None = None

    @property
    def run_dir(self) -> Path:
        """``out/algo/seed``."""
        return Path(self.out) / self.algo / str(self.seed)


class TqdmCallback(BaseCallback):
    """A tqdm progress bar over timesteps (positionable, so parallel runs do not collide).

    :param total: total timesteps.
    :param desc: bar label.
    :param position: bar line.
    :param disable: hide the bar.
    """

    def __init__(self, total: int, desc: str, position: int = 0, disable: bool = False) -> None:
        super().__init__()
        self.total, self.desc, self.position, self.disable = total, desc, position, disable
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, desc=self.desc, position=self.position, leave=True, disable=self.disable, unit="step", dynamic_ncols=True, mininterval=2.0)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


def spec_instance(spec: RunSpec) -> CodesignInstance:
    """The co-design instance a run trains on (profile, constants, norm, ``T``).

    :param spec: the run.
    """
    return make_instance(spec.T, spec.constants, spec.profile, spec.norm)


def resolve_config(spec: RunSpec) -> dict[str, Any]:
    """The config file with the run's overrides applied and the run's settings recorded.

    :param spec: the run.
    """
    cfg = load_config(spec.algo, spec.config_path)
    if spec.timesteps is not None:
        cfg["n_timesteps"] = int(spec.timesteps)
    if spec.n_envs is not None:
        cfg["n_envs"] = int(spec.n_envs)
    if spec.checkpoint_freq is not None:
        cfg["checkpoint_freq"] = int(spec.checkpoint_freq)
    instance = spec_instance(spec)
    cfg.update(
        seed=int(spec.seed), T=float(instance.T), profile=spec.profile, norm=instance.norm, constants=spec.constants, obs_mode=spec.obs_mode,
        gamma=float(instance.alpha), xi=float(instance.xi), threshold=float(instance.threshold), bound_level=instance.bound_level, r_safe=float(instance.r_safe),
    )
    cfg["config_file"] = str(spec.config_path) if spec.config_path else f"baselines/configs/{spec.algo}.yaml"
    return cfg


def train_run(spec: RunSpec) -> dict[str, Any]:
    """Train one run and save everything under ``spec.run_dir``; returns a small summary.

    :param spec: the run.
    """
    limit_threads()
    from .registry import build_model

    check_algo(spec.algo)
    check_obs_mode(spec.obs_mode)
    cfg = resolve_config(spec)
    instance = spec_instance(spec)
    run_dir = spec.run_dir
    if (run_dir / "checkpoints").exists():
        shutil.rmtree(run_dir / "checkpoints")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    env = make_train_env(
        instance,
        cfg["n_envs"],
        spec.obs_mode,
        seed=spec.seed,
        monitor_path=run_dir / "monitor.csv",
        penalty_weight=cfg.get("penalty_weight") if spec.algo == "ppo-penalty" else None,
    )
    model = build_model(spec.algo, env, cfg, instance, spec.obs_mode, spec.seed, tensorboard_log=run_dir / "tb")
    ckpt_dir = run_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    model.save(ckpt_dir / "model_0_steps.zip")
    callbacks = CallbackList(
        [
            CheckpointCallback(save_freq=max(cfg["checkpoint_freq"] // cfg["n_envs"], 1), save_path=str(ckpt_dir), name_prefix="model"),
            TqdmCallback(cfg["n_timesteps"], f"{spec.algo}/{spec.seed}", spec.position, disable=not spec.progress),
        ]
    )
    started = time.perf_counter()
    model.learn(total_timesteps=cfg["n_timesteps"], callback=callbacks, tb_log_name="run", progress_bar=False)
    seconds = time.perf_counter() - started
    model.save(run_dir / "model.zip")
    env.close()
    summary = {"algo": spec.algo, "seed": spec.seed, "run_dir": str(run_dir), "timesteps": int(model.num_timesteps), "seconds": seconds}
    (run_dir / "train_summary.yaml").write_text(yaml.safe_dump(summary, sort_keys=False))
    return summary


def train_many(specs: list[RunSpec], workers: int = 1) -> list[dict[str, Any]]:
    """Train several runs, ``workers`` processes at a time (spawned; each uses one torch thread).

    :param specs: the runs.
    :param workers: processes in parallel (1: in this process, sequentially).
    """
    if workers <= 1 or len(specs) == 1:
        return [train_run(s) for s in specs]
    specs = [RunSpec(**{**asdict(s), "position": i % workers}) for i, s in enumerate(specs)]
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=limit_threads) as pool:
        return list(pool.map(train_run, specs))
