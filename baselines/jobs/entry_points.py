"""Console scripts ``sddc-train`` and ``sddc-evaluate`` (``[project.scripts]`` of pyproject.toml).

``train.py`` and ``evaluate.py`` stay the repository's top-level scripts (their ``main`` is the whole
CLI, unchanged); these functions import that ``main`` from the checkout the package was installed from
(a source tree or an editable install, where the scripts sit next to the ``baselines`` folder) and run
it with the same arguments, so ``sddc-evaluate --runs runs`` is ``python evaluate.py --runs runs``. From
a wheel without the scripts they stop with one line saying so. ``sddc-solve`` is the oracle's CLI,
:func:`sddc_gym.codesign.cli.main`, directly.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path

#: The checkout root: the folder holding ``baselines/`` (and, in a source tree, ``train.py``).
ROOT = Path(__file__).resolve().parents[2]


def _script_main(name: str) -> Callable[[list[str] | None], int]:
    """The ``main`` of the top-level script ``<ROOT>/<name>.py``.

    :param name: ``"train"`` or ``"evaluate"``.
    """
    path = ROOT / f"{name}.py"
    if not path.is_file():
        sys.exit(f"sddc-{name}: error: {path} not found; the console script needs a source checkout (pip install -e .)")
    spec = importlib.util.spec_from_file_location(f"_sddc_{name}_script", path)
    assert spec is not None and spec.loader is not None  # a .py file path always has a loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def train(argv: list[str] | None = None) -> int:
    """``sddc-train``: ``python train.py``.

    :param argv: arguments (``None``: ``sys.argv[1:]``).
    """
    return _script_main("train")(argv)


def evaluate(argv: list[str] | None = None) -> int:
    """``sddc-evaluate``: ``python evaluate.py``.

    :param argv: arguments (``None``: ``sys.argv[1:]``).
    """
    return _script_main("evaluate")(argv)
