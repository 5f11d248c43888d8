"""Discover trained runs (``<runs>/<algo>/<seed>/``: ``config.yaml`` and ``model.zip`` or, for an
interrupted run, its newest checkpoint) and their checkpoints; report the folders that are not runs."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .config import ALGOS
from .envs import OBS_MODES

_CKPT = re.compile(r"model_(\d+)_steps\.zip$")


@dataclass(frozen=True)
class Run:
    """One trained run.

    :param algo: baseline name.
    :param seed: training seed.
    :param path: the run folder.
    :param config: its resolved ``config.yaml``.
    """

    algo: str
    seed: int
    path: Path
    config: dict[str, Any]
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """``algo/seed``."""
        return f"{self.algo}/{self.seed}"

    @property
    def status(self) -> str:
        """``done``, ``interrupted`` or ``running`` (the manifest's; ``done`` for runs from before manifests)."""
        return str(self.manifest.get("status", "done"))

    @property
    def model_path(self) -> Path:
        """``model.zip``, or the newest checkpoint of a run without one (interrupted)."""
        final = self.path / "model.zip"
        if final.is_file():
            return final
        ckpts = self.checkpoints()
        return ckpts[-1][1] if ckpts else final

    @property
    def obs_mode(self) -> str:
        return str(self.config.get("obs_mode", "forklift"))

    def checkpoints(self) -> list[tuple[int, Path]]:
        """``(timesteps, path)`` of the saved checkpoints, sorted by timesteps."""
        out = []
        for p in (self.path / "checkpoints").glob("model_*_steps.zip"):
            m = _CKPT.search(p.name)
            if m:
                out.append((int(m.group(1)), p))
        return sorted(out)


def config_problem(config: Any) -> str | None:
    """What is wrong with a run's ``config.yaml`` for scoring it (``None``: nothing).

    Checks the keys :func:`baselines.pipeline.evaluate_all` reads: a mapping, ``obs_mode`` one of
    the observation modes, ``T`` a positive finite number, ``profile`` and ``norm`` strings.

    :param config: the parsed YAML.
    """
    if not isinstance(config, dict):
        return f"a mapping expected, got {type(config).__name__}"
    if config.get("obs_mode", "forklift") not in OBS_MODES:
        return f"obs_mode must be one of {', '.join(OBS_MODES)}, got {config.get('obs_mode')!r}"
    T = config.get("T", 1.0)
    if isinstance(T, bool) or not isinstance(T, (int, float)) or not (math.isfinite(T) and T > 0):
        return f"T must be a positive number, got {T!r}"
    for key in ("profile", "norm"):
        if key in config and not isinstance(config[key], str):
            return f"{key} must be a string, got {config[key]!r}"
    return None


def find_runs(root: str | Path | None, problems: list[str] | None = None) -> list[Run]:
    """All scorable runs under ``root`` (missing or empty folder: none), ordered by algo then seed.

    A run is scorable with a readable ``config.yaml`` and ``model.zip`` or at least one checkpoint
    (an interrupted run is scored from its newest). Seed folders that are not (temporary folders of
    a run being created are skipped silently) are reported in ``problems``, one line each.

    :param root: the ``--out`` folder of ``train.py``.
    :param problems: a list that receives one line per folder that cannot be scored.
    """
    if root is None:
        return []
    root = Path(root)
    if not root.is_dir():
        return []
    runs = []
    for algo in ALGOS:
        d = root / algo
        if not d.is_dir():
            continue
        for sd in sorted(d.iterdir()):
            if not sd.is_dir() or sd.name.startswith(".") or not sd.name.lstrip("-").isdigit():
                continue
            name = f"{algo}/{sd.name}"
            try:
                config = yaml.safe_load((sd / "config.yaml").read_text()) or {}
            except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
                if problems is not None:
                    problems.append(f"{name}: skipped, config.yaml unreadable ({type(exc).__name__})")
                continue
            bad = config_problem(config)
            if bad is not None:
                if problems is not None:
                    problems.append(f"{name}: skipped, config.yaml malformed ({bad})")
                continue
            try:
                manifest = json.loads((sd / "manifest.json").read_text()) if (sd / "manifest.json").is_file() else {}
            except (OSError, ValueError):
                manifest = {}
            if not isinstance(manifest, dict):
                manifest = {}
            run = Run(algo=algo, seed=int(sd.name), path=sd, config=config, manifest=manifest)
            if not run.model_path.is_file():
                if problems is not None:
                    problems.append(f"{name}: skipped, no model.zip and no checkpoint (status {run.status})")
                continue
            runs.append(run)
    return sorted(runs, key=lambda r: (ALGOS.index(r.algo), r.seed))
