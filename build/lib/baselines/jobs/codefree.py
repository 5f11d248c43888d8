"""Reading run folders without running code from them: a code-free state format and weights-only model loading.

A run folder may come from someone else, so nothing read from it may execute code. Two readers:

* :func:`dump_tree` / :func:`load_tree`: a tree of plain values (``None``, bools, ints, floats,
  strings, lists, tuples, dicts with any of those as keys, numpy arrays and scalars, torch tensors)
  as a numpy ``.npz`` archive: the structure is one JSON document (``__tree__``), every array a
  member of its own, loaded with ``allow_pickle=False`` (an object array is refused).
* :func:`zip_weights`: the ``*.pth`` members of an SB3 model zip (``policy.pth``,
  ``policy.optimizer.pth``: torch state dicts) read with ``torch.load(..., weights_only=True)``;
  the zip's ``data`` member, which SB3 fills with cloudpickled objects, is never read.

A file that can only be read by unpickling (an SB3 zip of another algorithm, a resume state from
before this format) is refused with :class:`PickleRefused` unless the caller passed
``--trust-pickles``.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

#: Largest ``*.pth`` member read from a model zip (bytes): a zip bomb is refused before it is inflated.
MAX_WEIGHTS_BYTES = 256 * 2**20
#: Largest state file read (bytes).
MAX_STATE_BYTES = 1024 * 2**20
_TREE = "__tree__"
TRUST_HINT = "it could run code; pass --trust-pickles only for a folder you trust"


class PickleRefused(ValueError):
    """A file that could only be read by unpickling it (one line naming the file and why)."""


def sha256_file(path: str | Path) -> str:
    """The SHA-256 of a file, hex.

    :param path: the file.
    """
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ---- code-free trees ----------------------------------------------------------------------------


def _encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    """``value`` as JSON data; arrays go to ``arrays`` under fresh names."""
    import torch

    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, torch.Tensor):
        key = f"a{len(arrays)}"
        arrays[key] = value.detach().cpu().numpy().copy()
        return {"$": "tensor", "k": key}
    if isinstance(value, (np.ndarray, np.generic)):
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError("an object array cannot be stored code-free")
        key = f"a{len(arrays)}"
        arrays[key] = arr.copy()
        return {"$": "ndarray" if isinstance(value, np.ndarray) else "scalar", "k": key}
    if isinstance(value, list):
        return [_encode(v, arrays) for v in value]
    if isinstance(value, tuple):
        return {"$": "tuple", "v": [_encode(v, arrays) for v in value]}
    if isinstance(value, dict):
        return {"$": "dict", "v": [[_encode(k, arrays), _encode(v, arrays)] for k, v in value.items()]}
    raise TypeError(f"{type(value).__name__} cannot be stored code-free")


def _decode(value: Any, arrays: Any, where: str) -> Any:
    """Inverse of :func:`_encode` (every tag and member name checked)."""
    import torch

    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, list):
        return [_decode(v, arrays, where) for v in value]
    if not isinstance(value, dict) or not isinstance(value.get("$"), str):
        raise ValueError(f"{where}: malformed state (unexpected {type(value).__name__})")
    tag = value["$"]
    if tag in ("tensor", "ndarray", "scalar"):
        key = value.get("k")
        if not isinstance(key, str) or key not in arrays.files:
            raise ValueError(f"{where}: malformed state (array {key!r} missing)")
        arr = arrays[key]
        if tag == "tensor":
            return torch.from_numpy(arr.copy())
        return arr.copy() if tag == "ndarray" else arr[()]
    items = value.get("v")
    if not isinstance(items, list):
        raise ValueError(f"{where}: malformed state ({tag} without items)")
    if tag == "tuple":
        return tuple(_decode(v, arrays, where) for v in items)
    if tag == "dict":
        out = {}
        for pair in items:
            if not isinstance(pair, list) or len(pair) != 2:
                raise ValueError(f"{where}: malformed state (dict item)")
            key = _decode(pair[0], arrays, where)
            if isinstance(key, (dict, list)):
                raise ValueError(f"{where}: malformed state (unhashable key)")
            out[key] = _decode(pair[1], arrays, where)
        return out
    raise ValueError(f"{where}: malformed state (unknown tag {tag!r})")


def dump_tree(tree: Any) -> bytes:
    """``tree`` as ``.npz`` bytes (module docstring).

    :param tree: plain values, arrays and tensors.
    :raises TypeError: a value of another type (an object with behaviour).
    """
    arrays: dict[str, np.ndarray] = {}
    doc = json.dumps(_encode(tree, arrays))
    buf = io.BytesIO()
    members: dict[str, Any] = {_TREE: np.frombuffer(doc.encode("utf-8"), dtype=np.uint8), **arrays}
    np.savez(buf, **members)
    return buf.getvalue()


def is_codefree(path: str | Path) -> bool:
    """Whether ``path`` is in :func:`dump_tree`'s format (an ``.npz``, i.e. a zip), judged by its first bytes.

    :param path: the file.
    """
    try:
        with Path(path).open("rb") as fh:
            return fh.read(2) == b"PK"
    except OSError:
        return False


def load_tree(path: str | Path, trust_pickles: bool = False) -> Any:
    """Read :func:`dump_tree`'s file; an older pickled state only with ``trust_pickles``.

    :param path: the file.
    :param trust_pickles: unpickle a file that is not in the code-free format (it can run code).
    :raises PickleRefused: a pickle, without ``trust_pickles``.
    :raises ValueError: anything else wrong with the file (one line).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_STATE_BYTES:
            raise ValueError(f"{path}: {size} bytes, more than the {MAX_STATE_BYTES} a state file may hold")
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or type(exc).__name__})") from None
    if not data.startswith(b"PK"):
        if not trust_pickles:
            raise PickleRefused(f"{path}: not in the code-free state format (a pickle from an older version?); {TRUST_HINT}")
        import pickle

        return pickle.loads(data)  # only with --trust-pickles
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
            doc = json.loads(bytes(arrays[_TREE]).decode("utf-8"))
            return _decode(doc, arrays, str(path))
    except (ValueError, KeyError, OSError, zipfile.BadZipFile, UnicodeDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: unreadable state file ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


# ---- SB3 zips -----------------------------------------------------------------------------------


def zip_weights(path: str | Path, members: tuple[str, ...] = ("policy.pth",)) -> dict[str, Any]:
    """The named ``*.pth`` members of an SB3 zip, each read with torch's weights-only loader.

    :param path: the ``.zip``.
    :param members: member names; a missing one is an error.
    :raises ValueError: not a zip, a member missing, too large, or not a plain state dict (one line).
    """
    import torch

    path = Path(path)
    out: dict[str, Any] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            for name in members:
                if name not in names:
                    raise ValueError(f"{path.name}: no {name} in the zip")
                info = zf.getinfo(name)
                if info.file_size > MAX_WEIGHTS_BYTES:
                    raise ValueError(f"{path.name}: {name} holds {info.file_size} bytes, more than {MAX_WEIGHTS_BYTES}")
                raw = zf.read(name)
                try:
                    out[name] = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
                except Exception as exc:  # noqa: BLE001 - torch raises UnpicklingError/RuntimeError on anything else
                    raise ValueError(f"{path.name}: {name} is not a plain weights file ({type(exc).__name__}); {TRUST_HINT}") from None
    except (OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path.name}: not a readable zip ({type(exc).__name__})") from None
    return out


def zip_members(path: str | Path) -> tuple[str, ...]:
    """The member names of a zip (``()``: unreadable).

    :param path: the ``.zip``.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            return tuple(zf.namelist())
    except (OSError, zipfile.BadZipFile):
        return ()
