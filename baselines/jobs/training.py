"""Train one baseline run, or several seeds in parallel processes (what ``train.py`` calls).

Nothing lost: a run folder appears atomically (built under a temporary name, then renamed) with
``manifest.json`` (config, seed, steps done, package version, status ``running | done |
interrupted``, resume points) and a ``.lock`` naming the writer (pid, host, start time; a second
writer is refused, a lock whose process is gone is stale and taken over, see
:mod:`baselines.jobs.runs`). Checkpoints, resume points and the final model are written atomically.
A resume point is taken at every rollout boundary (:mod:`baselines.jobs.resume`); ``resume``
continues from the newest one exactly as if the run had never stopped, after cutting
``monitor.csv`` and TensorBoard back to it. SIGINT finishes the rollout in progress, takes a
resume point and marks the run ``interrupted``.

Every run writes ``<out>/<algo>/<seed>/``: ``model.zip`` (the SB3 model), ``config.yaml`` (the
resolved config: file contents plus CLI overrides, ``gamma``, ``T``, ``obs_mode``),
``monitor.csv`` (SB3 monitor: return ``r``, length ``l``, time ``t``, ``episode_cost``),
``tb/`` (TensorBoard), ``checkpoints/model_<timesteps>_steps.zip`` (including step 0), which
``evaluate.py`` turns into learning curves, and ``resume/`` (the last two resume points).

Threads: each run calls ``torch.set_num_threads(1)``; parallelism is across seeds: spawned
processes (``backend="process"``) or Ray tasks (``backend="ray"``, :mod:`baselines.jobs.ray_backend`),
which give the same weights for the same seeds.
With torch's default two threads SB3 PPO ran 25-50x slower whenever the other core was busy
(OpenMP busy-waiting), so never leave it at the default on a shared machine.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sddc_gym.files import atomic_write_bytes, atomic_write_text
from sddc_gym.model import CodesignInstance

from ..config.envs import check_obs_mode, make_instance, make_train_env
from ..config.schema import BaselineConfig, check_algo, load_config
from .callbacks import TqdmCallback, sigint_sets
from .ray_backend import limit_threads
from .resume import (
    RESUME_DIR,
    load_resume_model,
    load_state,
    newest_resume_point,
    pair_paths,
    restore_logger,
    restore_state,
    resume_refusal,
    rewind,
    save_model_atomic,
    save_resume_point,
)
from .runs import (
    LOCK,
    STALE,
    acquire_lock,
    lock_message,
    lock_text,
    locked_by_other,
    read_lock,
    read_manifest,
    release_lock,
    run_status,
    vouch,
    write_manifest,
)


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
    :param constants: certificate constants, ``"default"`` (the profile's) or ``"estimated"`` (see :func:`baselines.config.envs.make_instance`).
    :param profile: certificate profile, ``"proven"`` (default), ``"proven-emulation"`` or ``"paper"``.
    :param norm: certificate norm (``None``: the profile's).
    :param resume: continue an unfinished run from its newest checkpoint.
    :param overwrite: replace an existing run.
    :param trust_pickles: let ``resume`` unpickle what only a pickle can restore (a state file of the old
        format, a checkpoint without a resume point); such files can run code.
    :param rung: train on the shipped instance of this factory rung (:func:`sddc_gym.factory.rung_instance`) instead
        of the paper instance; ``T``, ``constants``, ``profile`` and ``norm`` are then the rung's own and ignored.
    :param ladder: the factory ladder version of ``rung`` (:data:`sddc_gym.factory.rungs.VERSIONS`; 0: ``-v0``).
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
    resume: bool = False
    overwrite: bool = False
    trust_pickles: bool = False
    rung: int | None = None
    ladder: int = 0

    @property
    def run_dir(self) -> Path:
        """``out/algo/seed``."""
        return Path(self.out) / self.algo / str(self.seed)


def spec_instance(spec: RunSpec) -> CodesignInstance:
    """The co-design instance a run trains on (profile, constants, norm, ``T``).

    :param spec: the run.
    """
    if spec.rung is not None:
        from sddc_gym.factory import rung_instance

        return rung_instance(spec.rung, spec.ladder)
    return make_instance(spec.T, spec.constants, spec.profile, spec.norm)


def run_config(spec: RunSpec) -> BaselineConfig:
    """The config file with the run's overrides (``timesteps``, ``n_envs``, ``checkpoint_freq``) applied.

    :param spec: the run.
    """
    overrides = {"n_timesteps": spec.timesteps, "n_envs": spec.n_envs, "checkpoint_freq": spec.checkpoint_freq}
    return load_config(spec.algo, spec.config_path).replace(**{k: int(v) for k, v in overrides.items() if v is not None})


def resolve_config(spec: RunSpec) -> dict[str, Any]:
    """The run's config as recorded in its folder: :func:`run_config` plus the run's settings.

    :param spec: the run.
    """
    cfg = run_config(spec).to_dict()
    instance = spec_instance(spec)
    cfg.update(
        seed=int(spec.seed),
        T=float(instance.T),
        profile=spec.profile,
        norm=instance.norm,
        constants=spec.constants,
        obs_mode=spec.obs_mode,
        gamma=float(instance.alpha),
        xi=float(instance.xi),
        threshold=float(instance.threshold),
        bound_level=instance.bound_level,
        r_safe=float(instance.r_safe),
    )
    if spec.rung is not None:  # recorded only when set: the config of a paper-instance run is unchanged
        cfg["rung"] = int(spec.rung)
        if spec.ladder:  # likewise: a v0 rung's config is unchanged
            cfg["ladder"] = int(spec.ladder)
    cfg["config_file"] = str(spec.config_path) if spec.config_path else f"baselines/configs/{spec.algo}.yaml"
    return cfg


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("sddc-gym")
    except Exception:  # noqa: BLE001 - metadata missing in a source checkout
        return "unknown"


def last_checkpoint(run_dir: Path) -> tuple[int, Path] | None:
    """``(timesteps, path)`` of the newest checkpoint, or ``None``.

    :param run_dir: the run folder.
    """
    out = []
    for p in (run_dir / "checkpoints").glob("model_*_steps.zip"):
        m = re.search(r"model_(\d+)_steps\.zip$", p.name)
        if m:
            out.append((int(m.group(1)), p))
    return max(out) if out else None


class RunSaver(BaseCallback):
    """Learning-curve checkpoints, resume points and the SIGINT stop.

    * ``checkpoints/model_<steps>_steps.zip`` every ``save_freq`` vector steps (as before: these
      may fall inside a rollout; they are for ``evaluate.py``'s learning curves);
    * a resume point (:func:`save_resume_point`) at every rollout boundary;
    * once ``stop`` is set (SIGINT), training ends at the first step after the next resume point,
      so the rollout in progress and its update are finished and nothing is lost.

    :param save_freq: vector steps between checkpoints.
    :param run_dir: the run folder.
    :param manifest: the manifest to update.
    :param stop: set by the SIGINT handler.
    :param last_point: timesteps of the newest resume point already on disk.
    :param resume_state: the state being resumed from (its logger values are put back at the start).
    """

    def __init__(
        self,
        save_freq: int,
        run_dir: Path,
        manifest: dict[str, Any],
        stop: threading.Event,
        last_point: int | None = None,
        resume_state: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.save_freq, self.run_dir, self.manifest, self.stop = int(save_freq), run_dir, manifest, stop
        self.last_point, self.resume_state = last_point, resume_state
        self.stopping = self.stopped = False

    def _on_training_start(self) -> None:
        if self.resume_state is not None:
            restore_logger(self.model, self.resume_state)
            self.resume_state = None

    def _on_rollout_start(self) -> None:
        if self.last_point is None or self.model.num_timesteps > self.last_point:
            self.last_point = save_resume_point(self.model, self.run_dir, self.manifest)
        self.stopping = self.stop.is_set()

    def checkpoint(self) -> None:
        """Checkpoint now (at ``num_timesteps``)."""
        steps = int(self.model.num_timesteps)
        path = self.run_dir / "checkpoints" / f"model_{steps}_steps.zip"
        save_model_atomic(self.model, path)
        vouch(self.manifest, self.run_dir, path)
        self.manifest["steps_done"] = steps
        write_manifest(self.run_dir, self.manifest)

    def _on_step(self) -> bool:
        if self.stopping:
            self.stopped = True
            return False
        if (self.model.num_timesteps // self.training_env.num_envs) % self.save_freq == 0:
            self.checkpoint()
        return True


def check_run_dir(spec: RunSpec) -> None:
    """Refuse (one-line ``ValueError``) before any work what :func:`train_run` would refuse.

    :param spec: the run.
    """
    run_dir = spec.run_dir
    if not run_dir.exists():
        return
    holder = locked_by_other(run_dir)
    if holder is not None:
        raise ValueError(lock_message(run_dir, holder))
    if spec.overwrite:
        return
    old = read_manifest(run_dir)
    status = run_status(run_dir, old)
    if spec.resume and status == "done":
        raise ValueError(f"--resume: {run_dir} is a finished run; pass --overwrite to train it again")
    refusal = resume_refusal(run_dir, old, spec.trust_pickles) if spec.resume else None
    if refusal is not None:
        raise ValueError(refusal)
    if not spec.resume and status == STALE:
        info = read_lock(run_dir)
        pid = f" {info['pid']}" if info and info["pid"] else ""
        raise ValueError(
            f"{run_dir}: the run was interrupted (its process{pid} is gone); pass --resume to continue it or --overwrite to replace it"
        )
    if not spec.resume:
        raise ValueError(f"{run_dir}: a {status} run exists; pass --resume to continue it or --overwrite to replace it")


def _prepare_run_dir(spec: RunSpec, cfg: dict[str, Any]) -> tuple[Path, tuple[int, Path] | None, dict[str, Any]]:
    """Create (atomically) or reopen the run folder and take its lock.

    :param spec: the run.
    :param cfg: the resolved config.
    :return: ``(run_dir, checkpoint to resume from or None, manifest)``; with a complete resume
        point the checkpoint is its zip (``manifest["resume_from"]`` names it), else the newest
        checkpoint (a run from before resume points: continued approximately).
    :raises ValueError: the run exists and neither ``resume`` nor ``overwrite`` allows touching it, or it is locked.
    """
    run_dir = spec.run_dir
    manifest: dict[str, Any] = {
        "algo": spec.algo,
        "seed": int(spec.seed),
        "status": "running",
        "steps_done": 0,
        "n_timesteps": int(cfg["n_timesteps"]),
        "package_version": _package_version(),
        "config": cfg,
        "resume_points": [],
    }
    if run_dir.exists():
        old = read_manifest(run_dir)
        status = old.get("status", "unknown") if old else ("done" if (run_dir / "model.zip").is_file() else "unknown")
        if spec.overwrite:
            acquire_lock(run_dir)  # refuses while another process writes it
            shutil.rmtree(run_dir)
        elif spec.resume:
            if status == "done":
                raise ValueError(f"--resume: {run_dir} is a finished run; pass --overwrite to train it again")
            acquire_lock(run_dir)
            refusal = resume_refusal(run_dir, old, spec.trust_pickles)
            if refusal is not None:
                release_lock(run_dir)
                raise ValueError(refusal)
            point = newest_resume_point(run_dir, old)
            ckpt = (int(point["steps"]), pair_paths(run_dir, int(point["steps"]))[0]) if point else last_checkpoint(run_dir)
            if old:
                manifest.update(
                    steps_done=int(ckpt[0]) if ckpt else 0,
                    resumed=int(old.get("resumed", 0)) + 1,
                    resume_points=list(old.get("resume_points") or []),
                )
                if isinstance(old.get("files"), dict):
                    manifest["files"] = dict(old["files"])
            if point is not None:
                rewind(run_dir, point, manifest)
                manifest["resume_from"] = int(point["steps"])
            atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
            write_manifest(run_dir, manifest)
            return run_dir, ckpt, manifest
        else:
            check_run_dir(spec)  # the one-line refusal (interrupted, stale lock, ...)
            raise ValueError(f"{run_dir}: a {status} run exists; pass --resume to continue it or --overwrite to replace it")
    # A new run folder appears complete (manifest, config, lock) or not at all: build it under a temporary name.
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{run_dir.name}.", suffix=".tmp", dir=run_dir.parent))
    try:
        (tmp / LOCK).write_text(lock_text())
        (tmp / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        (tmp / "checkpoints").mkdir()
        (tmp / RESUME_DIR).mkdir()
        write_manifest(tmp, manifest)
        os.rename(tmp, run_dir)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ValueError(f"{run_dir}: created by another process meanwhile; pass --resume or --overwrite") from None
    return run_dir, None, manifest


def _build(
    spec: RunSpec, config: BaselineConfig, run_dir: Path, ckpt: tuple[int, Path] | None, manifest: dict[str, Any]
) -> tuple[Any, Any, dict[str, Any] | None]:
    """The env and the model of a run: new, restored exactly from a resume point, or loaded from a bare checkpoint.

    :param spec: the run.
    :param config: the run's config (:func:`run_config`).
    :param run_dir: the run folder.
    :param ckpt: what to resume from (see :func:`_prepare_run_dir`).
    :param manifest: the manifest (``resume_from`` marks an exact resume).
    :return: ``(env, model, the restored state or None)``.
    """
    from ..learners.registry import build_learner, learner_class

    instance = spec_instance(spec)
    exact = ckpt is not None and manifest.get("resume_from") == ckpt[0]
    monitor = run_dir / "monitor.csv"
    env = make_train_env(
        instance,
        config.n_envs,
        spec.obs_mode,
        # exact: the env state is restored below; a bare checkpoint continues on a fresh, deterministic stream
        seed=spec.seed + (0 if exact or ckpt is None else ckpt[0]),
        monitor_path=monitor,
        **config.env_kwargs(),
        append_monitor=ckpt is not None and monitor.is_file() and monitor.stat().st_size > 0,
    )
    if ckpt is None:
        model = build_learner(spec.algo, env, config, instance, spec.obs_mode, spec.seed, tensorboard_log=run_dir / "tb")
        save_model_atomic(model, run_dir / "checkpoints" / "model_0_steps.zip")
        vouch(manifest, run_dir, run_dir / "checkpoints" / "model_0_steps.zip")
        save_resume_point(model, run_dir, manifest)
        return env, model, None
    if not exact:  # a checkpoint without a resume point (older runs; resume_refusal allowed it: --trust-pickles)
        model = learner_class(spec.algo).load(str(ckpt[1]), env=env, device="cpu", tensorboard_log=str(run_dir / "tb"))
        return env, model, None
    try:
        state = load_state(pair_paths(run_dir, ckpt[0])[1], spec.trust_pickles)
        model = load_resume_model(spec.algo, ckpt[1], env, config, instance, spec.obs_mode, spec.seed, tensorboard_log=run_dir / "tb")
        restore_state(model, state)
    except BaseException:
        env.close()
        raise
    return env, model, state


def _finish_interrupted(model: Any, saver: RunSaver, run_dir: Path) -> int:
    """After a stop: the run's resumable step, its model copied to ``checkpoints/`` for ``evaluate.py``.

    :param model: the algorithm.
    :param saver: the run's saver (its newest resume point).
    :param run_dir: the run folder.
    :return: the timesteps of the newest resume point (what ``--resume`` continues from).
    """
    if saver.last_point is None:  # no resume point at all (cannot happen after _build): keep the model as it is
        saver.init_callback(model)
        saver.checkpoint()
        return int(model.num_timesteps)
    steps = int(saver.last_point)
    dest = run_dir / "checkpoints" / f"model_{steps}_steps.zip"
    if not dest.is_file():
        atomic_write_bytes(dest, pair_paths(run_dir, steps)[0].read_bytes())
        vouch(saver.manifest, run_dir, dest)
    return steps


def train_run(spec: RunSpec) -> dict[str, Any]:
    """Train one run and save everything under ``spec.run_dir``; returns a small summary.

    The folder is created atomically with ``manifest.json`` (config, seed, steps done, package
    version, status ``running | done | interrupted``, resume points) and a lock; checkpoints,
    resume points and the final model are written atomically. ``spec.resume`` continues exactly
    from the newest resume point (:mod:`baselines.jobs.resume`; monitor CSV and TensorBoard cut back to
    it, then appended); SIGINT finishes the rollout in progress, saves a resume point and marks the
    run ``interrupted``.

    :param spec: the run.
    :raises ValueError: the run exists (without ``resume``/``overwrite``), is finished (``resume``), or is locked.
    """
    limit_threads()
    check_algo(spec.algo)
    check_obs_mode(spec.obs_mode)
    cfg = resolve_config(spec)
    run_dir, ckpt, manifest = _prepare_run_dir(spec, cfg)
    try:
        env, model, state = _build(spec, run_config(spec), run_dir, ckpt, manifest)
        steps_done = int(model.num_timesteps)
        stop = threading.Event()
        points = manifest.get("resume_points") or []
        saver = RunSaver(
            max(cfg["checkpoint_freq"] // cfg["n_envs"], 1),
            run_dir,
            manifest,
            stop,
            last_point=max((int(p["steps"]) for p in points), default=None),
            resume_state=state,
        )
        bar = TqdmCallback(cfg["n_timesteps"] - steps_done, f"{spec.algo}/{spec.seed}", spec.position, disable=not spec.progress)
        started = time.perf_counter()
        remaining = max(cfg["n_timesteps"] - steps_done, 0)
        try:
            with sigint_sets(stop):
                if remaining > 0:
                    model.learn(
                        total_timesteps=remaining,
                        callback=CallbackList([saver, bar]),
                        tb_log_name="run",
                        progress_bar=False,
                        reset_num_timesteps=ckpt is None,
                    )
        except KeyboardInterrupt:  # off the main thread: the rollout in progress is lost, the last resume point stands
            saver.stopped = True
        status = "interrupted" if saver.stopped else "done"
        seconds = time.perf_counter() - started
        if status == "done":
            save_resume_point(model, run_dir, manifest)
            save_model_atomic(model, run_dir / "model.zip")
            vouch(manifest, run_dir, run_dir / "model.zip")
            steps = int(model.num_timesteps)
        else:
            steps = _finish_interrupted(model, saver, run_dir)
        env.close()
        manifest.update(status=status, steps_done=steps)
        write_manifest(run_dir, manifest)
        summary = {"algo": spec.algo, "seed": spec.seed, "run_dir": str(run_dir), "timesteps": steps, "seconds": seconds, "status": status}
        if status == "done":
            atomic_write_text(run_dir / "train_summary.yaml", yaml.safe_dump(summary, sort_keys=False))
        return summary
    except BaseException:
        m = read_manifest(run_dir) or manifest
        if m.get("status") == "running":
            m["status"] = "interrupted"
            write_manifest(run_dir, m)
        raise
    finally:
        release_lock(run_dir)


class RunsFailed(RuntimeError):
    """Some runs of :func:`train_many` failed; the others finished (their results are in ``results``).

    :param results: one summary per run; a failed one has ``status == "failed"`` and ``error``.
    """

    def __init__(self, results: list[dict[str, Any]]) -> None:
        self.results = results
        failed = [f"{r['algo']}/{r['seed']}: {r['error']}" for r in results if r["status"] == "failed"]
        super().__init__(f"{len(failed)} of {len(results)} runs failed: " + "; ".join(failed))


def train_many(
    specs: list[RunSpec],
    workers: int = 1,
    backend: str = "process",
    address: str | None = None,
    raise_on_error: bool = True,
) -> list[dict[str, Any]]:
    """Train several runs, ``workers`` at a time, on local processes or on Ray (each task uses one torch thread).

    Both backends call :func:`train_run` on the same specs, so the same seeds give the same
    weights and the same ``runs/<algo>/<seed>`` folders. A run that fails does not stop the
    others (see :func:`baselines.jobs.ray_backend.run_tasks`); a tqdm bar counts finished runs.

    :param specs: the runs.
    :param workers: runs in parallel: spawned processes (``"process"``; 1: in this process,
        sequentially) or CPUs of the local Ray (``"ray"``).
    :param backend: ``"process"`` (default) or ``"ray"``.
    :param address: Ray cluster address (``None``: start a local Ray; only with ``"ray"``).
    :param raise_on_error: raise :class:`RunsFailed` after all runs ended if any failed; else
        return the failed runs' summaries (``status "failed"``, ``error``) among the others.
    """
    from .ray_backend import check_backend, run_tasks

    check_backend(backend, address)
    progress = any(s.progress for s in specs)
    many = len(specs) > 1
    if backend == "ray":
        # Ray workers need absolute paths (their cwd is not the driver's); their stderr is not shown.
        tasks = [RunSpec(**{**asdict(s), "out": os.path.abspath(s.out), "progress": False}) for s in specs]
    elif workers <= 1 or not many:
        tasks = [RunSpec(**{**asdict(s), "position": s.position + int(many and progress)}) for s in specs]
    else:
        tasks = [RunSpec(**{**asdict(s), "position": 1 + i % workers}) for i, s in enumerate(specs)]
    outcomes = run_tasks(
        train_run,
        tasks,
        [f"{s.algo}/{s.seed}" for s in specs],
        backend=backend,
        workers=workers,
        address=address,
        desc="runs",
        progress=progress and many,
    )
    results: list[dict[str, Any]] = []
    for spec, out in zip(specs, outcomes, strict=True):
        if out.ok:
            results.append({**out.result, "run_dir": str(spec.run_dir)})
        else:
            m = read_manifest(spec.run_dir) or {}
            results.append(
                {
                    "algo": spec.algo,
                    "seed": spec.seed,
                    "run_dir": str(spec.run_dir),
                    "timesteps": int(m.get("steps_done", 0)),
                    "seconds": float("nan"),
                    "status": "failed",
                    "error": out.error,
                }
            )
    if raise_on_error and any(r["status"] == "failed" for r in results):
        raise RunsFailed(results)
    return results
