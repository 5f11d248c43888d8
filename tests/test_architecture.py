"""Dependencies point one way: the library (sddc_gym) imports nothing from the application (baselines)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path, package: str) -> set[str]:
    """Absolute names of the modules a file imports (relative imports resolved against ``package``)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                out.add(".".join(base + ([node.module] if node.module else [])))
            elif node.module:
                out.add(node.module)
    return out


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_the_library_does_not_import_the_application():
    offenders = []
    for path in sorted((ROOT / "sddc_gym").rglob("*.py")):
        name = module_name(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        if any(m == "baselines" or m.startswith("baselines.") for m in imported_modules(path, package)):
            offenders.append(name)
    assert offenders == []


def test_imported_module_names_resolve_relative_imports():
    """The helper itself: ``from ..certificate import x`` in ``sddc_gym.codesign.problem`` is ``sddc_gym.certificate``."""
    path = ROOT / "sddc_gym" / "codesign" / "problem.py"
    assert "sddc_gym.certificate" in imported_modules(path, "sddc_gym.codesign")


def test_the_repository_stands_alone():
    """Nothing in code, docs or configs points outside the repository (the model is docs/model.md)."""
    outside = ("MODEL.md", "shared/spec", "../shared")
    hits = []
    for path in sorted(ROOT.rglob("*")):
        if not path.is_file() or any(part in {".venv", ".git", "results", "runs", "logs", "__pycache__"} for part in path.parts):
            continue
        if path.suffix not in {".py", ".md", ".yaml", ".yml", ".toml", ".cfg", ".txt"} and path.name not in {"Makefile", "run"}:
            continue
        text = path.read_text(errors="replace")
        hits += [f"{path.relative_to(ROOT)}: {needle}" for needle in outside if needle in text and path.name != "test_architecture.py"]
    assert hits == []
    assert (ROOT / "docs" / "model.md").is_file()


def test_shipped_proven_instance_is_the_proven_paper_instance():
    """``paper_instance_proven.json`` (profile key, no safety/norm/T) is ``paper_instance()``; the other file keeps the paper's meaning."""
    from sddc_gym.codesign import CodesignInstance, paper_instance

    proven = CodesignInstance.from_json(ROOT / "sddc_gym" / "data" / "paper_instance_proven.json")
    ref = paper_instance()
    assert (proven.norm, proven.T, proven.bound_level, proven.safety) == (ref.norm, ref.T, ref.bound_level, ref.safety)
    assert proven.threshold == ref.threshold
    paper = CodesignInstance.from_json(ROOT / "sddc_gym" / "data" / "paper_instance.json")
    assert (paper.norm, paper.T, paper.bound_level) == ("aggregated", 0.05, None)
