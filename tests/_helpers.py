"""Small helpers several test files share: command lines of the smoke runs, waiting for a file, the oracle CLI, the
benchmark scripts as modules."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def run_codesign(*args: object) -> subprocess.CompletedProcess:
    """``python -m sddc_gym.codesign ARGS`` run in this process: ``main(argv)`` with ``sys.stdout``/``sys.stderr``
    captured, as a :class:`subprocess.CompletedProcess` (``returncode``, ``stdout``, ``stderr``).

    Saves the 2-3 s interpreter start and imports of a subprocess per call. The CLI keeps no global state (no
    logging handlers, no cwd or warnings changes), so calls cannot leak into each other. Like the interpreter: a
    ``SystemExit`` gives its code, any other exception exit code 1 and its traceback on stderr (a test asserting
    "no traceback" sees it). :func:`run_codesign_subprocess` keeps the real ``python -m`` entry point covered.

    :param args: the command's arguments (``str()`` of each).
    """
    from sddc_gym.codesign.cli import main

    argv = [*map(str, args)]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code: object = main(argv)
        except SystemExit as exc:  # argparse errors
            code = exc.code
        except Exception:  # noqa: BLE001 - what the interpreter prints before exiting with 1
            traceback.print_exc(file=err)
            code = 1
    rc = code if isinstance(code, int) else (0 if code is None else 1)
    return subprocess.CompletedProcess(["python", "-m", "sddc_gym.codesign", *argv], rc, out.getvalue(), err.getvalue())


def run_codesign_subprocess(*args: object, **kw: Any) -> subprocess.CompletedProcess:
    """``python -m sddc_gym.codesign ARGS`` in a subprocess (text output captured, 120 s limit): the entry point's
    smoke tests, and what needs a real process (file descriptors, the exit path).

    :param args: the command's arguments (``str()`` of each).
    :param kw: more :func:`subprocess.run` keywords (``input=``, ``env=``).
    """
    return subprocess.run([sys.executable, "-m", "sddc_gym.codesign", *map(str, args)], capture_output=True, text=True, timeout=120, **kw)


#: ``train.py`` arguments of the smallest complete run: PPO, 512 steps on 2 envs, checkpoints every 256, paper profile.
TINY_RUN_ARGV = ["--algo", "ppo", "--timesteps", "512", "--n-envs", "2", "--checkpoint-freq", "256", "--no-progress", "--profile", "paper"]


def two_seed_argv(algo: str, *extra: str) -> list[str]:
    """``train.py`` arguments of the two-seed, two-worker smoke run: 1024 steps on 2 envs, checkpoints every 512, paper profile.

    :param algo: the baseline.
    :param extra: more arguments (``--out DIR``, ``--backend ray``).
    """
    size = ["--timesteps", "1024", "--n-envs", "2", "--checkpoint-freq", "512"]
    return ["--algo", algo, "--seeds", "0", "1", "--workers", "2", *size, "--no-progress", "--profile", "paper", *extra]


def pool_task_facts(item: int) -> tuple[int, int, int, str]:
    """A trivial task for the spawned process pool (module-level, so a spawned child can import it): the item, the
    child's pid, its torch threads and ``OMP_NUM_THREADS`` (what the pool's initializer set); a negative item raises.

    :param item: the task's argument.
    :raises ValueError: ``item < 0`` (a failing task).
    """
    if item < 0:
        raise ValueError(f"item {item} is negative")
    import torch  # the pool's initializer imported it already

    return item, os.getpid(), torch.get_num_threads(), os.environ.get("OMP_NUM_THREADS", "")


def evaluate_argv(runs: Path, out: Path, episodes: int, curve_episodes: int, plots: bool = False) -> list[str]:
    """``evaluate.py`` arguments scoring ``runs`` into ``out`` under the paper profile, without progress bars.

    :param runs: the train.py output root.
    :param out: the output folder.
    :param episodes: Monte Carlo episodes per policy.
    :param curve_episodes: episodes per checkpoint of the learning curves (0: none).
    :param plots: draw the figures (default ``--no-plots``: a few seconds saved where a test reads only the numbers).
    """
    counts = ["--episodes", str(episodes), "--curve-episodes", str(curve_episodes)]
    return ["--runs", str(runs), "--out", str(out), *counts, "--no-progress", *([] if plots else ["--no-plots"]), "--profile", "paper"]


def wait_for_file(path: Path, proc: subprocess.Popen, poll: float, timeout: float = 120.0) -> None:
    """Wait until ``path`` exists (a training process's checkpoint), and assert it does.

    :param path: the file.
    :param proc: the process writing it; waiting stops early if it exits.
    :param poll: seconds between looks.
    :param timeout: seconds at the most.
    """
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(poll)
    assert path.exists()


def load_benchmark(stem: str, module_name: str | None = None) -> Any:
    """``benchmarks/<stem>.py`` as a module (the benchmarks are scripts, not a package), registered in
    ``sys.modules`` before it runs so that its dataclasses and pickles resolve their module.

    :param stem: the script's file name without ``.py``.
    :param module_name: the name it is registered under (default ``<stem>_bench``).
    """
    spec = importlib.util.spec_from_file_location(module_name or f"{stem}_bench", ROOT / "benchmarks" / f"{stem}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod
