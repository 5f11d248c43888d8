"""The named rungs of the factory ladder: N = 2, 4, 8, 16, 32, 64, 128, 256 joint forklift states (docs/factory.md).

Every rung lives on the same 8 x 5 floor with the AP at the left wall and the arm at the right: the
line of sight runs along row 2. Rungs differ in the forklifts and their routes:

====  ==  ==========================  ==
N     K   route lengths               M
====  ==  ==========================  ==
2     1   2                           2
4     1   4 (a 2 x 2 loop)            2
8     1   8 (a ring round a cell)     2
16    2   4, 4                        4
32    2   8, 4                        4
64    3   4, 4, 4                     8
128   3   8, 4, 4                     8
256   3   8, 8, 4                     8
====  ==  ==========================  ==

The ladder comes in versions (:data:`LADDER_PROFILES`): the same floors, each rung's ``T`` calibrated under
another certificate profile. Version 0 (ids ``SDDC-Factory-N{n}-v0``) uses the emulation proof; version 1
(``-v1``) the lifted proof, at the interval proven for the rung's target. The instance of each rung is
shipped as package data (``sddc_gym/data/factory/N{n}.json``, ``sddc_gym/data/factory/v1/N{n}.json``,
written by ``python -m sddc_gym.factory generate``); :func:`rung_instance` reads it.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from ..model import CodesignInstance
from .floor import Cell, FactoryFloor

RUNGS: tuple[int, ...] = (2, 4, 8, 16, 32, 64, 128, 256)
#: The certificate profile each ladder version's ``T`` is calibrated under (docs/factory.md, section 2).
LADDER_PROFILES: dict[int, str] = {0: "proven-emulation", 1: "proven"}
VERSIONS: tuple[int, ...] = tuple(LADDER_PROFILES)
WIDTH, HEIGHT = 8, 5
AP = (0.5, 2.35)
ARM = (7.5, 2.65)

_LOOP_A = ((1, 2), (2, 2), (2, 1), (1, 1))
_LOOP_B = ((3, 2), (4, 2), (4, 3), (3, 3))
_LOOP_C = ((5, 2), (6, 2), (6, 1), (5, 1))
_RING_A = ((1, 1), (2, 1), (3, 1), (3, 2), (3, 3), (2, 3), (1, 3), (1, 2))
_RING_B = ((3, 1), (4, 1), (5, 1), (5, 2), (5, 3), (4, 3), (3, 3), (3, 2))
_LOOP_D = ((5, 2), (6, 2), (6, 3), (5, 3))
# rungs 128 and 256: a ring round cell (2, 2) and a loop or a 2 x 4 ring in columns 4-5 cross the line of sight;
# the third route skirts it (rows 0-1 below it, or columns 6-7 above it, off the arm's cell (7, 2))
_LOOP_E = ((4, 2), (5, 2), (5, 3), (4, 3))
_LOOP_F = ((4, 1), (5, 1), (5, 0), (4, 0))
_RING_C = ((4, 0), (5, 0), (5, 1), (5, 2), (5, 3), (4, 3), (4, 2), (4, 1))
_LOOP_G = ((6, 3), (7, 3), (7, 4), (6, 4))

_ROUTES: dict[int, tuple[tuple[Cell, ...], ...]] = {
    2: (((3, 2), (3, 3)),),
    4: (_LOOP_B,),
    8: (_RING_B,),
    16: (_LOOP_A, _LOOP_D),
    32: (_RING_A, _LOOP_D),
    64: (_LOOP_A, _LOOP_B, _LOOP_C),
    128: (_RING_A, _LOOP_E, _LOOP_F),
    256: (_RING_A, _RING_C, _LOOP_G),
}


def _check_rung(n: object) -> int:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or int(n) not in RUNGS:
        raise ValueError(f"n: must be one of the rungs {RUNGS}, got {n!r}")
    return int(n)


def _check_version(version: object) -> int:
    if isinstance(version, (bool, np.bool_)) or not isinstance(version, (int, np.integer)) or int(version) not in VERSIONS:
        raise ValueError(f"version: must be one of the ladder versions {VERSIONS}, got {version!r}")
    return int(version)


def rung_floor(n: int) -> FactoryFloor:
    """The floor of rung ``n``.

    :param n: one of :data:`RUNGS`.
    :raises ValueError: ``n`` is not a rung.
    """
    n = _check_rung(n)
    return FactoryFloor(name=f"factory-N{n}", width=WIDTH, height=HEIGHT, routes=_ROUTES[n], ap=AP, arm=ARM)


def rung_file(n: int, version: int = 0) -> str:
    """The file of rung ``n`` inside the ladder's folder: ``N{n}.json`` (v0) or ``v{version}/N{n}.json``.

    :param n: one of :data:`RUNGS`.
    :param version: one of :data:`VERSIONS`.
    :raises ValueError: ``n`` is not a rung, or ``version`` not a version.
    """
    n, version = _check_rung(n), _check_version(version)
    return f"v{version}/N{n}.json" if version else f"N{n}.json"


def rung_path(n: int, version: int = 0) -> Path:
    """Path of the shipped instance JSON of rung ``n`` (``sddc_gym/data/factory/`` + :func:`rung_file`).

    :param n: one of :data:`RUNGS`.
    :param version: one of :data:`VERSIONS` (0: the folder itself).
    :raises ValueError: ``n`` is not a rung, or ``version`` not a version.
    """
    return Path(str(resources.files("sddc_gym.data").joinpath("factory"))) / rung_file(n, version)


def rung_instance(n: int, version: int = 0) -> CodesignInstance:
    """The shipped instance of rung ``n`` (read from :func:`rung_path` once; the instance is immutable).

    :param n: one of :data:`RUNGS`.
    :param version: one of :data:`VERSIONS`.
    :raises ValueError: ``n`` is not a rung, ``version`` not a version, or the file is missing or invalid (one line).
    """
    return _read_rung(_check_rung(n), _check_version(version))  # checked first: one cache entry per rung and version


@cache
def _read_rung(n: int, version: int) -> CodesignInstance:
    return CodesignInstance.from_json(rung_path(n, version))


def env_id(n: int, version: int = 0) -> str:
    """The Gymnasium id of rung ``n``: ``"SDDC-Factory-N{n}-v{version}"``.

    :param n: one of :data:`RUNGS`.
    :param version: one of :data:`VERSIONS`.
    :raises ValueError: ``n`` is not a rung, or ``version`` not a version.
    """
    return f"SDDC-Factory-N{_check_rung(n)}-v{_check_version(version)}"
