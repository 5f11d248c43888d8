"""Train one baseline run, or several seeds in parallel processes (what ``train.py`` calls).

Nothing lost: a run folder appears atomically (built under a temporary name, then renamed) with
``manifest.json`` (config, seed, steps done, package version, status ``running | done |
interrupted``) and a ``.lock`` holding the writer's pid (a second writer is refused; a lock of a
dead process is stale and taken over). Checkpoints and the final model are written atomically;
SIGINT saves a last checkpoint and marks the run ``interrupted``; ``resume`` continues from the
newest checkpoint, appending to the monitor CSV and the TensorBoard run.

Every run writes ``<out>/<algo>/<seed>/``: ``model.zip`` (the SB3 model), ``config.yaml`` (the
resolved config: file contents plus CLI overrides, ``gamma``, ``T``, ``obs_mode``),
``monitor.csv`` (SB3 monitor: return ``r``, length ``l``, time ``t``, ``episode_cost``),
``tb/`` (TensorBoard) and ``checkpoints/model_<timesteps>_steps.zip`` (including step 0), which
``evaluate.py`` turns into learning curves.

Threads: each run calls ``torch.set_num_threads(1)``; parallelism is across seeds: spawned
processes (``backend="process"``) or Ray tasks (``backend="ray"``, :mod:`baselines.ray_backend`),
which give the same weights for the same seeds.
With torch's default two threads SB3 PPO ran 25-50x slower whenever the other core was busy
(OpenMP busy-waiting), so never leave it at the default on a shared machine.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from tqdm.auto import tqdm

from sddc_gym._io import atomic_write_bytes, atomic_write_text
from sddc_gym.codesign.problem import CodesignInstance

from .config import check_algo, load_config
from .envs import check_obs_mode, make_instance, make_train_env
from .ray_backend import limit_threads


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
    :param resume: continue an unfinished run from its newest checkpoint.
    :param overwrite: replace an existing run.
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
        self.bar = tqdm(
            total=self.total,
            desc=self.desc,
            position=self.position,
            leave=True,
            disable=self.disable,
            unit="step",
            dynamic_ncols=True,
            mininterval=2.0,
        )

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
    cfg["config_file"] = str(spec.config_path) if spec.config_path else f"baselines/configs/{spec.algo}.yaml"
    return cfg


MANIFEST = "manifest.json"
LOCK = ".lock"
STATUSES: tuple[str, ...] = ("running", "done", "interrupted")


def read_manifest(run_dir: str | Path) -> dict[str, Any] | None:
    """The run's ``manifest.json`` (``None``: missing or unreadable).

    :param run_dir: the run folder.
    """
    try:
        return json.loads((Path(run_dir) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def write_manifest(run_dir: Path, manifest: dict[str, Any]) -> None:
    """Write ``manifest.json`` atomically.

    :param run_dir: the run folder.
    :param manifest: config, seed, steps done, package version, status.
    """
    atomic_write_text(run_dir / MANIFEST, json.dumps(manifest, indent=2) + "\n")


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("sddc-gym")
    except Exception:  # noqa: BLE001 - metadata missing in a source checkout
        return "unknown"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def acquire_lock(run_dir: Path) -> None:
    """Create ``run_dir/.lock`` holding this pid; a stale lock (dead pid) is taken over.

    :param run_dir: the run folder.
    :raises ValueError: another live process holds the lock (one line).
    """
    path = run_dir / LOCK
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(path.read_text().strip() or "0")
            except (OSError, ValueError):
                pid = 0
            if pid and pid != os.getpid() and _pid_alive(pid):
                raise ValueError(f"{run_dir}: locked by running process {pid} (another train.py writes this run)") from None
            path.unlink(missing_ok=True)  # stale
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return
    raise ValueError(f"{run_dir}: cannot take the lock {path}")


def release_lock(run_dir: Path) -> None:
    """Remove the lock if this process holds it.

    :param run_dir: the run folder.
    """
    path = run_dir / LOCK
    try:
        if int(path.read_text().strip() or "0") == os.getpid():
            path.unlink()
    except (OSError, ValueError):
        pass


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


def save_model_atomic(model: Any, path: Path) -> None:
    """``model.save`` through a temporary file and a rename (a reader never sees half a zip).

    :param model: an SB3 algorithm.
    :param path: destination ``.zip``.
    """
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())


class StopOnSignal(BaseCallback):
    """Ends ``learn()`` at the next step once ``flag`` is set (SIGINT, see :func:`sigint_sets`).

    :param flag: set by the signal handler.
    """

    def __init__(self, flag: threading.Event) -> None:
        super().__init__()
        self.flag = flag

    def _on_step(self) -> bool:
        return not self.flag.is_set()


@contextmanager
def sigint_sets(flag: threading.Event) -> Iterator[None]:
    """While inside, SIGINT sets ``flag`` instead of raising ``KeyboardInterrupt``.

    A ``KeyboardInterrupt`` raised at an arbitrary bytecode can land in a destructor, where Python
    swallows it and training runs on; a flag checked at step boundaries cannot be lost and never
    interrupts a checkpoint mid-write. Off the main thread (no handler can be installed there) the
    default behaviour is kept.

    :param flag: the event to set.
    """
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: flag.set())
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class AtomicCheckpointCallback(BaseCallback):
    """Save ``checkpoints/model_<steps>_steps.zip`` atomically every ``save_freq`` calls and record the steps in the manifest.

    :param save_freq: calls (vector steps) between checkpoints.
    :param run_dir: the run folder.
    :param manifest: the manifest to update.
    """

    def __init__(self, save_freq: int, run_dir: Path, manifest: dict[str, Any]) -> None:
        super().__init__()
        self.save_freq, self.run_dir, self.manifest = int(save_freq), run_dir, manifest

    def save(self) -> None:
        """Checkpoint now (at ``num_timesteps``)."""
        save_model_atomic(self.model, self.run_dir / "checkpoints" / f"model_{self.model.num_timesteps}_steps.zip")
        self.manifest["steps_done"] = int(self.model.num_timesteps)
        write_manifest(self.run_dir, self.manifest)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save()
        return True


def check_run_dir(spec: RunSpec) -> None:
    """Refuse (one-line ``ValueError``) before any work what :func:`train_run` would refuse.

    :param spec: the run.
    """
    run_dir = spec.run_dir
    if not run_dir.exists() or spec.overwrite and not _locked(run_dir):
        return
    if _locked(run_dir):
        raise ValueError(f"{run_dir}: locked by running process {(run_dir / LOCK).read_text().strip()} (another train.py writes this run)")
    old = read_manifest(run_dir)
    status = old.get("status", "unknown") if old else ("done" if (run_dir / "model.zip").is_file() else "unknown")
    if spec.resume and status == "done":
        raise ValueError(f"--resume: {run_dir} is a finished run; pass --overwrite to train it again")
    if not spec.resume:
        raise ValueError(f"{run_dir}: a {status} run exists; pass --resume to continue it or --overwrite to replace it")


def _locked(run_dir: Path) -> bool:
    try:
        pid = int((run_dir / LOCK).read_text().strip() or "0")
    except (OSError, ValueError):
        return False
    return bool(pid) and pid != os.getpid() and _pid_alive(pid)


def _prepare_run_dir(spec: RunSpec, cfg: dict[str, Any]) -> tuple[Path, tuple[int, Path] | None, dict[str, Any]]:
    """Create (atomically) or reopen the run folder and take its lock.

    :param spec: the run.
    :param cfg: the resolved config.
    :return: ``(run_dir, checkpoint to resume from or None, manifest)``.
    :raises ValueError: the run exists and neither ``resume`` nor ``overwrite`` allows touching it, or it is locked.
    """
    run_dir = spec.run_dir
    manifest = {
        "algo": spec.algo,
        "seed": int(spec.seed),
        "status": "running",
        "steps_done": 0,
        "n_timesteps": int(cfg["n_timesteps"]),
        "package_version": _package_version(),
        "config": cfg,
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
            ckpt = last_checkpoint(run_dir)
            if old:
                manifest.update(steps_done=int(ckpt[0]) if ckpt else 0, resumed=int(old.get("resumed", 0)) + 1)
            manifest["status"] = "running"
            atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
            write_manifest(run_dir, manifest)
            return run_dir, ckpt, manifest
        else:
            raise ValueError(f"{run_dir}: a {status} run exists; pass --resume to continue it or --overwrite to replace it")
    # A new run folder appears complete (manifest, config, lock) or not at all: build it under a temporary name.
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{run_dir.name}.", suffix=".tmp", dir=run_dir.parent))
    try:
        (tmp / LOCK).write_text(str(os.getpid()))
        (tmp / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        (tmp / "checkpoints").mkdir()
        write_manifest(tmp, manifest)
        os.rename(tmp, run_dir)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ValueError(f"{run_dir}: created by another process meanwhile; pass --resume or --overwrite") from None
    return run_dir, None, manifest


def train_run(spec: RunSpec) -> dict[str, Any]:
    """Train one run and save everything under ``spec.run_dir``; returns a small summary.

    The folder is created atomically with ``manifest.json`` (config, seed, steps done, package
    version, status ``running | done | interrupted``) and a lock; checkpoints and the final model
    are written atomically. ``spec.resume`` continues from the newest checkpoint (monitor CSV and
    TensorBoard appended); SIGINT (``KeyboardInterrupt``) saves a last checkpoint and marks the run
    ``interrupted``.

    :param spec: the run.
    :raises ValueError: the run exists (without ``resume``/``overwrite``), is finished (``resume``), or is locked.
    """
    limit_threads()
    from .registry import ALGO_CLASSES, build_model

    check_algo(spec.algo)
    check_obs_mode(spec.obs_mode)
    cfg = resolve_config(spec)
    instance = spec_instance(spec)
    run_dir, ckpt, manifest = _prepare_run_dir(spec, cfg)
    try:
        steps_done = ckpt[0] if ckpt else 0
        env = make_train_env(
            instance,
            cfg["n_envs"],
            spec.obs_mode,
            seed=spec.seed + steps_done,  # a resumed run continues on a fresh, deterministic env stream
            monitor_path=run_dir / "monitor.csv",
            penalty_weight=cfg.get("penalty_weight") if spec.algo == "ppo-penalty" else None,
            append_monitor=ckpt is not None,
        )
        if ckpt is not None:
            model = ALGO_CLASSES[spec.algo].load(str(ckpt[1]), env=env, device="cpu", tensorboard_log=str(run_dir / "tb"))
        else:
            model = build_model(spec.algo, env, cfg, instance, spec.obs_mode, spec.seed, tensorboard_log=run_dir / "tb")
            save_model_atomic(model, run_dir / "checkpoints" / "model_0_steps.zip")
        saver = AtomicCheckpointCallback(max(cfg["checkpoint_freq"] // cfg["n_envs"], 1), run_dir, manifest)
        stop = threading.Event()
        callbacks = CallbackList(
            [
                saver,
                StopOnSignal(stop),
                TqdmCallback(cfg["n_timesteps"] - steps_done, f"{spec.algo}/{spec.seed}", spec.position, disable=not spec.progress),
            ]
        )
        started = time.perf_counter()
        remaining = max(cfg["n_timesteps"] - steps_done, 0)
        status = "done"
        try:
            with sigint_sets(stop):
                if remaining > 0:
                    model.learn(
                        total_timesteps=remaining,
                        callback=callbacks,
                        tb_log_name="run",
                        progress_bar=False,
                        reset_num_timesteps=ckpt is None,
                    )
        except KeyboardInterrupt:  # SIGINT before the handler was installed, or off the main thread
            stop.set()
        if stop.is_set():
            status = "interrupted"
            if saver.model is None:  # interrupted before learn() set the callbacks up
                saver.init_callback(model)
            saver.save()
        seconds = time.perf_counter() - started
        if status == "done":
            save_model_atomic(model, run_dir / "model.zip")
        env.close()
        manifest.update(status=status, steps_done=int(model.num_timesteps))
        write_manifest(run_dir, manifest)
        summary = {
            "algo": spec.algo,
            "seed": spec.seed,
            "run_dir": str(run_dir),
            "timesteps": int(model.num_timesteps),
            "seconds": seconds,
            "status": status,
        }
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
    others (see :func:`baselines.ray_backend.run_tasks`); a tqdm bar counts finished runs.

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
