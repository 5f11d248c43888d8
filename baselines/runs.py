"""Discover trained runs (``<runs>/<algo>/<seed>/model.zip`` + ``config.yaml``) and their checkpoints."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .config import ALGOS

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

    @property
    def name(self) -> str:
        """``algo/seed``."""
        return f"{self.algo}/{self.seed}"

    @property
    def model_path(self) -> Path:
        return self.path / "model.zip"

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


def find_runs(root: str | Path | None) -> list[Run]:
    """All complete runs under ``root`` (missing or empty folder: none), ordered by algo then seed.

    :param root: the ``--out`` folder of ``train.py``.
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
        for sd in d.iterdir():
            if (sd / "model.zip").is_file() and (sd / "config.yaml").is_file() and sd.name.lstrip("-").isdigit():
                runs.append(Run(algo=algo, seed=int(sd.name), path=sd, config=yaml.safe_load((sd / "config.yaml").read_text()) or {}))
    return sorted(runs, key=lambda r: (ALGOS.index(r.algo), r.seed))
