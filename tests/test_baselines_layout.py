"""baselines/ keeps to its rooms and to sddc_gym's public API; renamed env layers still resume."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("learners", "jobs", "scoring", "config")


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_baselines_imports_nothing_private_from_sddc_gym() -> None:
    files = [*sorted((ROOT / "baselines").rglob("*.py")), ROOT / "train.py", ROOT / "evaluate.py"]
    private = {
        f"{p.relative_to(ROOT)}: {m}"
        for p in files
        for m in _imports(p)
        if m.startswith("sddc_gym") and any(part.startswith("_") for part in m.split("."))
    }
    assert not private, sorted(private)


def test_every_module_sits_in_a_room() -> None:
    top = {p.name for p in (ROOT / "baselines").glob("*.py")}
    assert top == {"__init__.py", "cli.py", "demo.py"}
    for room in ROOMS:
        assert (ROOT / "baselines" / room / "__init__.py").is_file(), room


def test_a_resume_point_written_before_the_wrapper_rename_still_restores() -> None:
    from baselines.config.envs import make_instance, make_train_env
    from baselines.jobs.resume import env_state, set_env_state

    env = make_train_env(make_instance(T=0.05, profile="paper"), 2, "forklift", seed=0)
    env.reset()
    env.step(np.zeros((2, 2), dtype=np.int64))
    state = env_state(env)
    names = [s["type"] for s in state]
    assert "VecEpisodeCostWrapper" in names
    old = [{**s, "type": "EpisodeCostWrapper" if s["type"] == "VecEpisodeCostWrapper" else s["type"]} for s in state]
    fresh = make_train_env(make_instance(T=0.05, profile="paper"), 2, "forklift", seed=1)
    set_env_state(fresh, old)
    for a, b in zip(state, env_state(fresh), strict=True):
        assert _equal(a, b), a["type"]


def _equal(a: object, b: object) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f"))
    return a == b or (a != a and b != b)  # NaN == NaN here
