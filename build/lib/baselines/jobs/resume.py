"""Exact resume: what a checkpoint must carry beyond SB3's ``model.save`` so that training
continued from it is bit-identical to a run that was never stopped.

A *resume point* is taken at a rollout boundary (after ``train()``, before the next rollout's
first step) and is a pair under ``<run>/resume/``: ``model_<steps>_steps.zip`` (SB3 save: policy,
optimizer, ``num_timesteps``, ``_n_updates``, schedules, ...) and ``model_<steps>_steps.state``
(:func:`capture_state`: the continuation's inputs SB3 does not save or that its ``load``
overwrites, in the code-free format of :mod:`baselines.jobs.codefree`: an ``.npz`` with a JSON
tree, no pickles). The manifest lists the complete pairs (``resume_points``, with the
monitor CSV's byte size and the TensorBoard step at that moment); a pair missing either file is
ignored.

Resuming never unpickles: the model is rebuilt from the run's config and seed (as a new run is)
and the zip's ``policy.pth`` / ``policy.optimizer.pth`` are read with torch's weights-only loader
(:func:`load_resume_model`); everything else SB3's ``load`` would take from the zip's pickled
``data`` member is in the state file. A state file of version 1 (a pickle) is read only with
``trust_pickles``.

What :func:`capture_state` holds:

* ``_last_obs``, ``_last_episode_starts``, ``_last_original_obs`` (``load`` discards the first),
  ``ep_info_buffer``/``ep_success_buffer``, ``_episode_num``, ``num_timesteps``, ``_n_updates``;
* the global RNG states (torch, numpy, ``random``) and the action space's generator (``load``
  calls ``_setup_model``, which reseeds all of them with the run's seed);
* every layer of the VecEnv stack (monitor counters and episode sums, the cost wrapper's running
  cost, pending seeds, and the native vector env's arrays: arm ``q``/``qd``, held measurement,
  forklift state, step counters, packet age, ... and its ``np_random`` bit-generator state), taken
  generically as each layer's plain attributes, so the env itself is unchanged;
* the logger's pending values (``train/*`` recorded by the last update, dumped at the next
  iteration), so the TensorBoard rows match too;
* algorithm state that ``_setup_model`` rebuilds (multipliers, extra critics and their
  optimizers), through the :class:`Resumable` protocol.
"""

from __future__ import annotations

import copy
import io
import random
import re
import struct
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from stable_baselines3.common.logger import TensorBoardOutputFormat

from sddc_gym.files import atomic_write_bytes

from .codefree import dump_tree, load_tree
from .runs import unvouch, vouch, write_manifest

STATE_VERSION = 2
#: State versions :func:`restore_state` reads (1: the pickled format, read only with ``trust_pickles``).
READABLE_VERSIONS = (1, 2)
RESUME_DIR = "resume"
_STEPS = re.compile(r"model_(\d+)_steps\.")
_MODEL_ATTRS = ("num_timesteps", "_n_updates", "_episode_num", "_last_episode_starts", "_last_original_obs", "_current_progress_remaining")


@runtime_checkable
class Resumable(Protocol):
    """An algorithm with state that SB3's save/load does not restore (``_setup_model`` rebuilds it)."""

    def extra_state(self) -> dict[str, Any]:
        """Picklable state (tensors, arrays, numbers) needed to continue training exactly."""
        ...

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`extra_state` returned.

        :param state: the saved state.
        """
        ...


def pair_paths(run_dir: Path, steps: int) -> tuple[Path, Path]:
    """``(model zip, state file)`` of the resume point at ``steps``.

    :param run_dir: the run folder.
    :param steps: timesteps of the resume point.
    """
    d = run_dir / RESUME_DIR
    return d / f"model_{int(steps)}_steps.zip", d / f"model_{int(steps)}_steps.state"


# ---- env stack --------------------------------------------------------------------------------


#: Env layers renamed since resume points were first written: old name -> new (same attributes).
RENAMED_LAYERS = {"EpisodeCostWrapper": "VecEpisodeCostWrapper"}


def _layers(env: Any) -> Iterator[Any]:
    """The VecEnv wrappers from the outside in, then the native env at the bottom."""
    while env is not None:
        yield env
        env = getattr(env, "venv", None)


def _plain(value: Any) -> bool:
    """Whether ``value`` is data (arrays, numbers, strings, containers of them), not an object with behaviour."""
    if value is None or isinstance(value, (bool, int, float, str, np.generic)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype != object
    if isinstance(value, (list, tuple)):
        return all(_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    return False


def env_state(env: Any) -> list[dict[str, Any]]:
    """Per layer of the env stack: its plain attributes and the states of its numpy generators.

    :param env: the training VecEnv (outermost wrapper).
    """
    out = []
    for layer in _layers(env):
        plain, gens = {}, {}
        for key, value in vars(layer).items():
            if isinstance(value, np.random.Generator):
                gens[key] = copy.deepcopy(value.bit_generator.state)
            elif _plain(value):
                plain[key] = copy.deepcopy(value)
        out.append({"type": type(layer).__name__, "attrs": plain, "generators": gens})
    return out


def set_env_state(env: Any, state: list[dict[str, Any]]) -> None:
    """Restore :func:`env_state` into an env stack built the same way.

    Arrays are copied in place where shape and dtype match (other objects may hold views of them).

    :param env: the training VecEnv (outermost wrapper).
    :param state: what :func:`env_state` returned.
    :raises ValueError: the stack's layers differ from the saved ones.
    """
    layers = list(_layers(env))
    types = [type(layer).__name__ for layer in layers]
    saved_types = [RENAMED_LAYERS.get(s["type"], s["type"]) for s in state]
    if types != saved_types:
        raise ValueError(f"resume: env stack {types} differs from the saved {saved_types}")
    for layer, saved in zip(layers, state, strict=True):
        for key, value in saved["attrs"].items():
            current = getattr(layer, key, None)
            if isinstance(current, np.ndarray) and isinstance(value, np.ndarray) and current.shape == value.shape:
                if not current.flags.writeable:
                    continue  # a read-only table (the env's constants): nothing to restore
                if current.dtype == value.dtype:
                    current[...] = value
                    continue
            setattr(layer, key, copy.deepcopy(value))
        for key, gen_state in saved["generators"].items():
            gen = getattr(layer, key, None)
            if not isinstance(gen, np.random.Generator):
                gen = np.random.Generator(getattr(np.random, gen_state["bit_generator"])())
                setattr(layer, key, gen)
            gen.bit_generator.state = copy.deepcopy(gen_state)


# ---- model ------------------------------------------------------------------------------------


def capture_state(model: Any) -> dict[str, Any]:
    """Everything the continuation of ``learn()`` reads that SB3's zip does not restore (module docstring).

    Call at a rollout boundary (or before the first ``learn``).

    :param model: the SB3 algorithm, with its training env.
    """
    logger = getattr(model, "_logger", None)
    action_rng = getattr(model.action_space, "_np_random", None)
    return {
        "version": STATE_VERSION,
        "model": {k: copy.deepcopy(getattr(model, k, None)) for k in _MODEL_ATTRS},
        "last_obs": None if model._last_obs is None else np.array(model._last_obs, copy=True),
        "ep_info_buffer": None if model.ep_info_buffer is None else list(model.ep_info_buffer),
        "ep_success_buffer": None if model.ep_success_buffer is None else list(model.ep_success_buffer),
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state(),
            "random": random.getstate(),
            "action_space": None if action_rng is None else copy.deepcopy(action_rng.bit_generator.state),
        },
        "env": env_state(model.get_env()),
        "algo": model.extra_state() if isinstance(model, Resumable) else {},
        "logger": None
        if logger is None
        else {
            "values": dict(logger.name_to_value),
            "counts": dict(logger.name_to_count),
            "excluded": dict(logger.name_to_excluded),
        },
    }


def restore_state(model: Any, state: dict[str, Any]) -> None:
    """Put :func:`capture_state` back into a model just loaded from the pair's zip (with its env).

    The logger's pending values are restored by :func:`restore_logger` once ``learn`` built the logger.

    :param model: the loaded algorithm.
    :param state: the saved state.
    :raises ValueError: the state file is of another version.
    """
    if not isinstance(state, dict) or state.get("version") not in READABLE_VERSIONS:
        version = state.get("version") if isinstance(state, dict) else None
        raise ValueError(f"resume: state version {version!r}, expected {STATE_VERSION}")
    for key, value in state["model"].items():
        setattr(model, key, copy.deepcopy(value))
    model._last_obs = None if state["last_obs"] is None else np.array(state["last_obs"], copy=True)
    window = model._stats_window_size
    model.ep_info_buffer = None if state["ep_info_buffer"] is None else deque(state["ep_info_buffer"], maxlen=window)
    model.ep_success_buffer = None if state["ep_success_buffer"] is None else deque(state["ep_success_buffer"], maxlen=window)
    set_env_state(model.get_env(), state["env"])
    if isinstance(model, Resumable):
        model.set_extra_state(state["algo"])
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["random"])
    if rng["action_space"] is not None:
        model.action_space.np_random.bit_generator.state = copy.deepcopy(rng["action_space"])


def restore_logger(model: Any, state: dict[str, Any]) -> None:
    """Put back the logger values the last update recorded but the killed run had not dumped yet.

    :param model: the algorithm, inside ``learn`` (its logger is configured).
    :param state: the saved state.
    """
    saved = state.get("logger")
    if saved:
        model.logger.name_to_value.update(saved["values"])
        model.logger.name_to_count.update(saved["counts"])
        model.logger.name_to_excluded.update(saved["excluded"])


def save_state(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically, in the code-free format (:func:`baselines.jobs.codefree.dump_tree`).

    :param path: destination.
    :param state: from :func:`capture_state`.
    """
    atomic_write_bytes(path, dump_tree(state))


def load_state(path: Path, trust_pickles: bool = False) -> dict[str, Any]:
    """Read a state file; nothing in it can run code (a version-1 pickle only with ``trust_pickles``).

    :param path: the ``.state`` file.
    :param trust_pickles: unpickle a state file of the old format.
    :raises ValueError: unreadable or malformed (:class:`baselines.jobs.codefree.PickleRefused`: a pickle).
    """
    state = load_tree(path, trust_pickles)
    if not isinstance(state, dict):
        raise ValueError(f"{path}: malformed state (a mapping expected)")
    return state


def load_resume_model(algo: str, path: Path, env: Any, config: Any, instance: Any, obs_mode: str, seed: int, tensorboard_log: Path) -> Any:
    """The model of a resume pair without unpickling: built as the run built it, weights and optimizer read weights-only.

    :param algo: the baseline.
    :param path: the pair's ``.zip``.
    :param env: the training env.
    :param config: the run's :class:`~baselines.config.schema.BaselineConfig`.
    :param instance: the run's co-design instance.
    :param obs_mode: observation mode.
    :param seed: the run's seed.
    :param tensorboard_log: the run's ``tb/`` folder.
    :raises ValueError: one line naming the zip.
    """
    from ..learners.registry import build_learner, load_weights

    model = build_learner(algo, env, config, instance, obs_mode, seed, tensorboard_log=tensorboard_log)
    load_weights(model, path, optimizer=True)
    return model


def flush_tensorboard(model: Any) -> None:
    """Flush the TensorBoard writer, so every event up to now is on disk at the resume point.

    :param model: the algorithm.
    """
    logger = getattr(model, "_logger", None)
    for fmt in getattr(logger, "output_formats", []):
        if isinstance(fmt, TensorBoardOutputFormat):
            fmt.writer.flush()


# ---- history files ----------------------------------------------------------------------------


def truncate_file(path: Path, size: int) -> None:
    """Cut ``path`` to its first ``size`` bytes, atomically (a file already shorter is kept).

    :param path: the monitor CSV.
    :param size: bytes to keep.
    """
    data = path.read_bytes()
    if len(data) > size:
        atomic_write_bytes(path, data[:size])


def after_event_files(tb_dir: Path) -> None:
    """Wait (at most a second) until an event file created now sorts after every existing one.

    TensorBoard reads a run's event files in name order, ``events.out.tfevents.<%010d seconds>.<host>.<pid>...``:
    a resumed file created within the same second as the killed run's would sort by pid, possibly
    first, and TensorBoard would then take the old steps for a restart and drop the new ones.

    :param tb_dir: the run's ``tb/`` folder.
    """
    stamps = [int(p.name.split(".")[3]) for p in tb_dir.rglob("events.out.tfevents.*") if p.name.split(".")[3].isdigit()]
    while stamps and int(time.time()) <= max(stamps):
        time.sleep(0.05)


def purge_tensorboard(tb_dir: Path, max_step: int) -> int:
    """Drop from every event file under ``tb_dir`` the events after ``max_step`` and a torn last record.

    TFRecord framing: ``u64 length``, ``u32 crc``, payload, ``u32 crc``; each payload is an
    ``Event`` whose ``step`` is read with TensorBoard's own proto. Kept records are copied byte
    for byte (CRCs are not checked: a record cut by a kill is detected by its length). Each file
    is rewritten atomically.

    :param tb_dir: the run's ``tb/`` folder.
    :param max_step: last step to keep (the resume point's timesteps).
    :return: number of events dropped.
    """
    from google.protobuf.message import DecodeError
    from tensorboard.compat.proto.event_pb2 import Event

    dropped = 0
    for path in sorted(tb_dir.rglob("events.out.tfevents.*")):
        data = path.read_bytes()
        kept, off = [], 0
        while off + 12 <= len(data):
            (length,) = struct.unpack("<Q", data[off : off + 8])
            end = off + 12 + length + 4
            if end > len(data):
                break
            try:
                event = Event.FromString(data[off + 12 : off + 12 + length])
            except DecodeError:  # a damaged record: nothing after it can be trusted
                break
            if event.step <= max_step:
                kept.append(data[off:end])
            else:
                dropped += 1
            off = end
        new = b"".join(kept)
        if new != data:
            atomic_write_bytes(path, new)
    return dropped


# ---- resume points on disk --------------------------------------------------------------------


def newest_resume_point(run_dir: Path, manifest: dict[str, Any] | None) -> dict[str, Any] | None:
    """The manifest's newest resume point whose two files both exist (``None``: none).

    :param run_dir: the run folder.
    :param manifest: its manifest.
    """
    points = (manifest or {}).get("resume_points") or []
    for point in sorted(points, key=lambda p: int(p["steps"]), reverse=True):
        if all(p.is_file() for p in pair_paths(run_dir, int(point["steps"]))):
            return point
    return None


def resume_refusal(run_dir: Path, manifest: dict[str, Any] | None, trust_pickles: bool = False) -> str | None:
    """Why ``--resume`` must not continue this run (one line), checked before any work: damaged, or only a pickle could.

    :param run_dir: the run folder.
    :param manifest: its manifest.
    :param trust_pickles: pickles are allowed.
    :return: ``None``: it can resume from intact, code-free files (or pickles are trusted).
    """
    from .codefree import TRUST_HINT, is_codefree
    from .runs import damage

    broken = damage(run_dir)
    if broken is not None:
        return f"--resume: {run_dir} is damaged ({broken}); only --overwrite replaces it"
    if trust_pickles:
        return None

    point = newest_resume_point(run_dir, manifest)
    if point is None:
        ckpts = sorted(p for p in (run_dir / "checkpoints").glob("model_*_steps.zip"))
        if ckpts:
            return f"--resume: {run_dir} has no resume point, only SB3's pickled checkpoint data could continue it; {TRUST_HINT}"
        return None
    state = pair_paths(run_dir, int(point["steps"]))[1]
    if not is_codefree(state):
        return f"--resume: {state}: not in the code-free state format (a pickle, from an older version?); {TRUST_HINT}"
    return None


def save_model_atomic(model: Any, path: Path) -> None:
    """``model.save`` through a temporary file and a rename (a reader never sees half a zip).

    :param model: an SB3 algorithm.
    :param path: destination ``.zip``.
    """
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())


def save_resume_point(model: Any, run_dir: Path, manifest: dict[str, Any], keep: int = 2) -> int:
    """Write the resume pair at ``model.num_timesteps`` (zip, then state), then list it in the manifest.

    TensorBoard is flushed first, so every event up to this step is on disk; the monitor CSV's
    size is recorded (its writer flushes every row). Older pairs beyond ``keep`` are deleted after
    the manifest no longer lists them.

    :param model: the algorithm, at a rollout boundary.
    :param run_dir: the run folder.
    :param manifest: the manifest to update.
    :param keep: pairs kept.
    :return: the pair's timesteps.
    """
    steps = int(model.num_timesteps)
    zip_path, state_path = pair_paths(run_dir, steps)
    zip_path.parent.mkdir(exist_ok=True)
    flush_tensorboard(model)
    save_model_atomic(model, zip_path)
    save_state(state_path, capture_state(model))
    monitor = run_dir / "monitor.csv"
    point = {"steps": steps, "monitor_bytes": monitor.stat().st_size if monitor.is_file() else 0, "tb_step": steps}
    points = [p for p in manifest.get("resume_points", []) if int(p["steps"]) != steps] + [point]
    manifest["resume_points"], old = points[-keep:], points[:-keep]
    vouch(manifest, run_dir, zip_path, state_path)
    for p in old:
        unvouch(manifest, run_dir, *pair_paths(run_dir, int(p["steps"])))
    write_manifest(run_dir, manifest)
    for p in old:
        for f in pair_paths(run_dir, int(p["steps"])):
            f.unlink(missing_ok=True)
    return steps


def rewind(run_dir: Path, point: dict[str, Any], manifest: dict[str, Any]) -> None:
    """Cut the run's history back to the resume point: what the killed process wrote after it is dropped.

    Temporary files of atomic writes the kill cut short are removed, checkpoints and resume pairs
    after it are deleted, ``monitor.csv`` is truncated to its size
    then, TensorBoard events after its step are purged, and ``tb/run_1`` exists so SB3 (with
    ``reset_num_timesteps=False``) continues that run.

    :param run_dir: the run folder.
    :param point: the resume point.
    :param manifest: the new manifest (its ``resume_points`` are trimmed).
    """
    steps = int(point["steps"])
    for folder in (run_dir, run_dir / "checkpoints", run_dir / RESUME_DIR):
        for path in folder.glob(".*.tmp"):  # an atomic write the kill cut short (sddc_gym.files's temporary names)
            if path.is_file():
                path.unlink()
    for n, path in [(int(m.group(1)), p) for p in (run_dir / "checkpoints").glob("model_*_steps.zip") if (m := _STEPS.search(p.name))]:
        if n > steps:
            unvouch(manifest, run_dir, path)
            path.unlink()
    for path in (run_dir / RESUME_DIR).glob("model_*_steps.*"):
        m = _STEPS.search(path.name)
        if m and int(m.group(1)) > steps:
            unvouch(manifest, run_dir, path)
            path.unlink()
    unvouch(manifest, run_dir, run_dir / "model.zip")
    manifest["resume_points"] = [p for p in manifest.get("resume_points", []) if int(p["steps"]) <= steps]
    monitor = run_dir / "monitor.csv"
    if monitor.is_file():
        truncate_file(monitor, int(point["monitor_bytes"]))
    purge_tensorboard(run_dir / "tb", int(point["tb_step"]))
    (run_dir / "tb" / "run_1").mkdir(parents=True, exist_ok=True)
    after_event_files(run_dir / "tb")
