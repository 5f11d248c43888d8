"""``evaluate.py --policy NAME=SPEC``: what a SPEC is, checked before any scoring (one line per rejection).

A SPEC is, in this order of detection:

* an existing **file** ending in ``.zip``: an SB3 model of any algorithm. SB3 does not store the algorithm's
  class in the zip; it is read from the zip's ``data`` member (JSON) without unpickling anything: the
  module of the saved policy class (its name in the pickle, read with :mod:`pickletools`, never loaded)
  names DQN, SAC, TD3, QRDQN, TQC, RecurrentPPO, MaskablePPO, ARS, CrossQ; the actor-critic policy that
  PPO, A2C and TRPO share is told apart by the hyperparameters only that algorithm saves (``cg_max_steps``:
  TRPO, ``clip_range``: PPO, else A2C). ``--algo`` overrides the detection.
* an existing **folder** with a ``config.yaml``: a ``train.py`` run (``<out>/<algo>/<seed>``);
* an existing **folder** laid out by RL Zoo: an experiment ``<algo>/<env_id>_<n>/`` (model ``<env_id>.zip``,
  else ``best_model.zip``, else the newest ``rl_model_<steps>_steps.zip``; settings ``<env_id>/config.yml``),
  or a log root holding ``<algo>/<env_id>_<n>/`` (the newest ``n`` for ``--env`` and ``--algo``, as
  ``rl_zoo3.enjoy`` picks it);
* ``package.module:attribute``: a Python callable (:mod:`.adapters`, :func:`~.adapters.load_callable`).

Loading an SB3 zip with its algorithm's ``load`` unpickles its ``data`` (a pickle can run any code), so a zip
or a zoo folder needs ``--trust-pickles``; a ``train.py`` run is read weights-only (docs/security.md).
"""

from __future__ import annotations

import base64
import importlib
import json
import pickletools
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

#: Canonical SB3 / sb3-contrib algorithm name -> ``"module:Class"``.
ALGORITHMS: dict[str, str] = {
    "A2C": "stable_baselines3:A2C",
    "DDPG": "stable_baselines3:DDPG",
    "DQN": "stable_baselines3:DQN",
    "PPO": "stable_baselines3:PPO",
    "SAC": "stable_baselines3:SAC",
    "TD3": "stable_baselines3:TD3",
    "ARS": "sb3_contrib:ARS",
    "CrossQ": "sb3_contrib:CrossQ",
    "MaskablePPO": "sb3_contrib:MaskablePPO",
    "QRDQN": "sb3_contrib:QRDQN",
    "RecurrentPPO": "sb3_contrib:RecurrentPPO",
    "TQC": "sb3_contrib:TQC",
    "TRPO": "sb3_contrib:TRPO",
}
#: RL Zoo's folder names for the algorithms whose name differs from the class's (``rl_zoo3.utils.ALGOS``).
ZOO_ALIASES = {"ppo_lstm": "RecurrentPPO", "ppo_mask": "MaskablePPO"}
#: Module prefix of the saved policy class -> algorithm (the actor-critic policies are told apart by their data).
POLICY_MODULES = (
    ("stable_baselines3.dqn.", "DQN"),
    ("stable_baselines3.sac.", "SAC"),
    ("stable_baselines3.td3.", "TD3"),
    ("sb3_contrib.qrdqn.", "QRDQN"),
    ("sb3_contrib.tqc.", "TQC"),
    ("sb3_contrib.common.recurrent.", "RecurrentPPO"),
    ("baselines.learners.recurrent_ppo.", "RecurrentPPO"),  # recurrent-ppo's zips: sb3-contrib's LSTM policy, subclassed
    ("sb3_contrib.common.maskable.", "MaskablePPO"),
    ("sb3_contrib.ars.", "ARS"),
    ("sb3_contrib.crossq.", "CrossQ"),
)
#: Largest ``data`` member read from a zip (the JSON is a few kB; a bigger one is not an SB3 zip).
MAX_DATA_BYTES = 16 * 2**20
#: ``package.module:attribute``.
CALLABLE_SPEC = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
TRUST = "loading it unpickles the zip's data, which can run code; pass --trust-pickles only for a file you trust"


@dataclass(frozen=True)
class PolicySpec:
    """One ``--policy`` input, resolved (every field a plain value, so it pickles to any worker).

    :param name: the report label (``NAME``).
    :param kind: ``"zip"``, ``"zoo"``, ``"callable"`` or ``"run"``.
    :param target: the model zip, the run folder, or ``"module:attribute"``.
    :param algo: the SB3 algorithm (``None`` for a callable; the baseline name for a run).
    :param trained_env: the env id the policy's metadata names (``None``: none recorded).
    :param normalize: the zoo's ``vecnormalize.pkl`` (``None``: no observation normalisation).
    :param extra: further keys of the report row.
    """

    name: str
    kind: str
    target: str
    algo: str | None = None
    trained_env: str | None = None
    normalize: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def split_policy_arg(text: str) -> tuple[str, str]:
    """``NAME=SPEC`` -> ``(NAME, SPEC)``.

    :param text: one ``--policy`` value.
    :raises ValueError: no ``=``, or an empty side (one line).
    """
    name, sep, spec = text.partition("=")
    if not sep or not name.strip() or not spec.strip():
        raise ValueError(f"--policy {text!r}: expected NAME=SPEC (SPEC: a .zip, an RL Zoo or train.py folder, or module:callable)")
    return name.strip(), spec.strip()


def canonical_algo(name: str) -> str:
    """The canonical name of an algorithm given as ``--algo`` or an RL Zoo folder (case and ``-``/``_`` ignored).

    :param name: e.g. ``a2c``, ``PPO``, ``ppo_lstm``, ``recurrent-ppo``.
    :raises ValueError: not a known SB3 or sb3-contrib algorithm (one line).
    """
    if name in ZOO_ALIASES:
        return ZOO_ALIASES[name]
    key = name.lower().replace("-", "").replace("_", "")
    for canon in ALGORITHMS:
        if canon.lower() == key:
            return canon
    raise ValueError(f"algorithm {name!r} is unknown; one of {', '.join(ALGORITHMS)} (or RL Zoo's {', '.join(ZOO_ALIASES)})")


def algorithm_class(algo: str) -> Any:
    """The algorithm's class (imports stable_baselines3 or sb3_contrib).

    :param algo: a canonical name (:func:`canonical_algo`).
    :raises ValueError: its package is not installed (one line).
    """
    module, cls = ALGORITHMS[algo].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError):
        raise ValueError(f"algorithm {algo} needs {module}, which is not installed (pip install {module.replace('_', '-')})") from None


def zip_data(path: Path) -> dict[str, Any]:
    """The JSON ``data`` member of an SB3 zip, parsed (nothing unpickled).

    :param path: the zip.
    :raises ValueError: not a zip, no ``data``, or not JSON (one line naming the file).
    """
    try:
        with zipfile.ZipFile(path) as zf:
            if "data" not in zf.namelist():
                raise ValueError(f"{path.name}: not an SB3 model zip (no data member)")
            if zf.getinfo("data").file_size > MAX_DATA_BYTES:
                raise ValueError(f"{path.name}: its data member is larger than {MAX_DATA_BYTES} bytes")
            data = json.loads(zf.read("data"))
    except (OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path.name}: not a readable zip ({type(exc).__name__})") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{path.name}: its data member is not SB3's JSON") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path.name}: its data member is not SB3's JSON object")
    return data


def pickled_global(entry: Any) -> str | None:
    """``module.Class`` named by a serialized class in SB3's data (read from the pickle's opcodes, not loaded).

    :param entry: a data entry ``{":serialized:": base64 pickle, ...}``.
    """
    if not isinstance(entry, dict) or not isinstance(entry.get(":serialized:"), str):
        return None
    try:
        strings = [arg for op, arg, _ in pickletools.genops(base64.b64decode(entry[":serialized:"])) if isinstance(arg, str)]
    except Exception:  # noqa: BLE001 - a malformed pickle names nothing
        return None
    return ".".join(strings[:2]) if len(strings) >= 2 else None


def detect_algo(data: dict[str, Any], where: str) -> str:
    """The algorithm of an SB3 zip's data (module docstring).

    :param data: :func:`zip_data`.
    :param where: the file, for the error.
    :raises ValueError: no known algorithm fits (one line; ``--algo`` then says it).
    """
    qual = pickled_global(data.get("policy_class")) or ""
    for prefix, algo in POLICY_MODULES:
        if qual.startswith(prefix):
            if algo == "TD3" and data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0:
                return "DDPG"  # DDPG is TD3 with no policy delay and no target-noise clip (same policy class)
            return algo
    if qual.startswith("stable_baselines3.common.policies."):
        if "cg_max_steps" in data:
            return "TRPO"
        return "PPO" if "clip_range" in data else "A2C"
    raise ValueError(f"{where}: cannot tell its algorithm (policy class {qual or 'unknown'}); pass --algo NAME")


def space_summary(data: dict[str, Any], key: str) -> tuple[str, Any]:
    """``(kind, size)`` of a space in SB3's data, from its readable fields: ``("Box", shape)``,
    ``("Discrete", n)``, ``("MultiDiscrete", nvec)`` or ``(type, None)``.

    :param data: :func:`zip_data`.
    :param key: ``"observation_space"`` or ``"action_space"``.
    """
    entry = data.get(key)
    if not isinstance(entry, dict):
        return "unknown", None
    kind = str(entry.get(":type:", "unknown"))
    if "MultiDiscrete" in kind:
        return "MultiDiscrete", [int(v) for v in str(entry.get("nvec", "")).strip("[]").split()]
    if "Discrete" in kind:
        n = entry.get("n")
        return "Discrete", int(n) if isinstance(n, (int, str)) and str(n).isdigit() else None
    if "Box" in kind:
        return "Box", tuple(entry.get("_shape") or ())
    return kind, None


def check_spaces(data: dict[str, Any], where: str, n: int, m: int, lv: int) -> str:
    """The obs mode a zip's observation space fits, after checking its action space fits ``MultiDiscrete([M, L])``.

    :param data: :func:`zip_data`.
    :param where: the file, for the error.
    :param n: forklift states.
    :param m: forklift actions.
    :param lv: power levels.
    :return: ``"forklift"`` (observation dimension ``N``) or ``"full"`` (``N + 6``).
    :raises ValueError: a space that does not fit (one line).
    """
    kind, shape = space_summary(data, "observation_space")
    if kind != "Box" or len(shape) != 1 or shape[0] not in (n, n + 6):
        raise ValueError(f"{where}: observation space {kind} {shape} does not fit this env (Box of dimension {n} or {n + 6})")
    akind, size = space_summary(data, "action_space")
    ok = (
        (akind == "MultiDiscrete" and size == [m, lv])
        or (akind == "Discrete" and size == m * lv)
        or (akind == "Box" and tuple(size or ()) == (2,))
    )
    if not ok:
        raise ValueError(
            f"{where}: action space {akind} {size} does not fit MultiDiscrete([{m}, {lv}]) "
            f"(also accepted: Discrete({m * lv}) as a * {lv} + l, Box of shape (2,) rounded)"
        )
    return "forklift" if shape[0] == n else "full"


class _ZooLoader(yaml.SafeLoader):
    """YAML's safe loader plus RL Zoo's one tag: ``config.yml`` is an ``OrderedDict`` dump (built as a dict, no code)."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
    args = loader.construct_sequence(node, deep=True)
    return {str(k): v for k, v in (args[0] if args else [])}


_ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)


def zoo_config(path: Path) -> dict[str, Any]:
    """RL Zoo's ``config.yml`` (hyperparameters as trained), read without running code.

    :param path: the file.
    :raises ValueError: unreadable or another tag (one line).
    """
    try:
        config = yaml.load(path.read_text(), Loader=_ZooLoader)  # a SafeLoader subclass: no code runs
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot be read safely ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    return config if isinstance(config, dict) else {}


_EXP = re.compile(r"^(?P<env>.+)_(?P<n>\d+)$")


def zoo_experiment(folder: Path, env_id: str, algo: str | None) -> Path | None:
    """The experiment folder of a zoo log folder: ``folder`` itself, or the newest ``<algo>/<env>_<n>`` under it, for
    ``env_id`` (or, if every experiment there is of one other env, that env's: the caller then reports the mismatch).

    :param folder: the SPEC folder.
    :param env_id: the evaluation env (picks the experiment in a log root).
    :param algo: ``--algo`` (``None``: the only algorithm folder holding the env).
    :raises ValueError: a log root where the choice is ambiguous (one line).
    """
    m = _EXP.match(folder.name)
    if m and (folder / m.group("env") / "config.yml").is_file():
        return folder
    found = []
    for algo_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        for exp in algo_dir.iterdir():
            me = _EXP.match(exp.name)
            if me and (exp / me.group("env")).is_dir():
                found.append((algo_dir.name, me.group("env"), int(me.group("n")), exp))
    if algo is not None:
        found = [f for f in found if f[0] in ZOO_ALIASES or f[0].lower().replace("_", "") in {a.lower() for a in ALGORITHMS}]
        found = [f for f in found if canonical_algo(f[0]) == canonical_algo(algo)]
    mine = [f for f in found if f[1] == env_id]
    if not mine and len({f[1] for f in found}) == 1:
        mine = found  # one other env: the caller says it was trained elsewhere (an error unless --force)
    algos = sorted({f[0] for f in mine})
    if len(algos) > 1:
        raise ValueError(f"{folder}: RL Zoo experiments of several algorithms ({', '.join(algos)}) for {mine[0][1]}; pass --algo")
    return max(mine, key=lambda f: f[2])[3] if mine else None


def zoo_model(exp: Path, env_id: str) -> Path | None:
    """The model zip of a zoo experiment: the final ``<env_id>.zip``, else ``best_model.zip``, else the newest checkpoint.

    :param exp: the experiment folder.
    :param env_id: its env id.
    """
    for p in (exp / f"{env_id}.zip", exp / "best_model.zip"):
        if p.is_file():
            return p
    ckpts = [(int(m.group(1)), p) for p in exp.glob("rl_model_*_steps.zip") if (m := re.search(r"_(\d+)_steps\.zip$", p.name))]
    return max(ckpts)[1] if ckpts else None
