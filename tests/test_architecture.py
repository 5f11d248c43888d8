"""Dependencies point one way: the library (sddc_gym) imports nothing from the application (baselines),
its modules import each other without cycles, and none reaches into another's private names."""

from __future__ import annotations

import ast
import os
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


def package_modules() -> dict[str, Path]:
    """``module name -> file`` of every module of ``sddc_gym``."""
    return {module_name(p): p for p in sorted((ROOT / "sddc_gym").rglob("*.py")) if "__pycache__" not in p.parts}


def imports_of(path: Path, name: str) -> list[tuple[str, str | None, int]]:
    """``(module, imported name or None, line)`` of every import in the file, function-level ones included.

    :param path: the file.
    :param name: its module name (relative imports resolve against its package).
    """
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: list[tuple[str, str | None, int]] = []
    for node in ast.walk(ast.parse(path.read_text())):  # ast.walk: imports inside functions count too
        if isinstance(node, ast.Import):
            out += [(alias.name, None, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out += [(module, alias.name, node.lineno) for alias in node.names]
    return out


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """``module -> package modules it imports``; ``from pkg import sub`` points at ``pkg.sub`` when that is a module.

    The implicit import of a parent package (``import a.b`` runs ``a/__init__``) is not an edge: it is
    not a dependency the importing module chose.
    """
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        graph[name] = set()
        for module, imported, _ in imports_of(path, name):
            if imported is not None and f"{module}.{imported}" in modules:
                graph[name].add(f"{module}.{imported}")
            elif module in modules:
                graph[name].add(module)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (or a self-import), each sorted (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = [stack.pop()]
            while component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


#: Subpackages whose ``_`` helpers are shared by their own modules (private to the subpackage, not to
#: one file): an import of a private name is allowed when importer and owner both sit inside one of them.
PRIVATE_WITHIN: dict[str, str] = {
    "sddc_gym.certificate.validated": "one interval-arithmetic proof split over files (box, jacobian, gain, bnb, "
    "witness, prove); its _ helpers are the proof's internals, re-exported by its __init__ for the tests",
}
#: ``(importer, owner) -> reason`` for the remaining imports of private names across modules.
PRIVATE_ALLOW: dict[tuple[str, str], str] = {}


def private_imports(modules: dict[str, Path]) -> dict[tuple[str, str], list[str]]:
    """``(importer, owner) -> private names`` a module imports from another module of the package.

    Private *modules* (``from . import _common``, ``from .._validation import check_x``) are the package's
    internal modules and fine; a private *name* defined in another module is not.
    """
    out: dict[tuple[str, str], list[str]] = {}
    for name, path in modules.items():
        for module, imported, line in imports_of(path, name):
            if module not in modules or module == name or imported is None or f"{module}.{imported}" in modules:
                continue
            if imported.startswith("_") and not imported.startswith("__"):
                out.setdefault((name, module), []).append(f"{imported} (line {line})")
    return out


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_no_import_cycles_in_the_library():
    """Function-level imports count, so a local import cannot hide a cycle."""
    assert cycles(import_graph(package_modules())) == []


def test_no_private_names_imported_across_modules():
    found = private_imports(package_modules())
    offenders = {
        pair: names
        for pair, names in found.items()
        if pair not in PRIVATE_ALLOW and not any(within(pair[0], p) and within(pair[1], p) for p in PRIVATE_WITHIN)
    }
    assert offenders == {}
    stale = [pair for pair in PRIVATE_ALLOW if pair not in found]
    assert stale == [], f"exceptions no longer needed, drop them: {stale}"


def test_cycles_and_private_imports_are_found(tmp_path):
    """The helpers themselves, on a tiny package: a cycle through a local import, a private name, a private module."""
    pkg = tmp_path / "sddc_gym"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "_util.py").write_text("def helper():\n    pass\n")
    (pkg / "a.py").write_text("from .b import g\nfrom ._util import helper\nfrom . import _util\n")
    (pkg / "b.py").write_text("def g():\n    from .a import _hidden\n    return _hidden\n")
    (pkg / "c.py").write_text("import sddc_gym.a\n")
    modules = {".".join(p.relative_to(tmp_path).with_suffix("").parts).removesuffix(".__init__"): p for p in sorted(pkg.glob("*.py"))}
    graph = import_graph(modules)
    assert graph["sddc_gym.a"] == {"sddc_gym.b", "sddc_gym._util"}
    assert cycles(graph) == [["sddc_gym.a", "sddc_gym.b"]]
    assert private_imports(modules) == {("sddc_gym.b", "sddc_gym.a"): ["_hidden (line 2)"]}


def test_the_library_does_not_import_the_application():
    offenders = []
    for path in sorted((ROOT / "sddc_gym").rglob("*.py")):
        name = module_name(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        if any(m == "baselines" or m.startswith("baselines.") for m in imported_modules(path, package)):
            offenders.append(name)
    assert offenders == []


def test_imported_module_names_resolve_relative_imports():
    """The helper itself: ``from ..certificate import x`` in ``sddc_gym.model.instance`` is ``sddc_gym.certificate``."""
    path = ROOT / "sddc_gym" / "model" / "instance.py"
    assert "sddc_gym.certificate" in imported_modules(path, "sddc_gym.model")


#: ``package -> packages it must not import``: the model sits below both of its users (the env and
#: the oracle), and the env does not depend on the oracle (the env's instance type is the model's).
LAYERS: dict[str, tuple[str, ...]] = {
    "sddc_gym.envs": ("sddc_gym.codesign",),
    "sddc_gym.model": ("sddc_gym.envs", "sddc_gym.codesign", "sddc_gym.factory", "sddc_gym.experiments"),
}


def layer_violations(modules: dict[str, Path], layers: dict[str, tuple[str, ...]]) -> list[str]:
    """``"importer -> imported (line n)"`` for every import (function-level ones included) that crosses a forbidden layer."""
    out = []
    for name, path in modules.items():
        for package, forbidden in layers.items():
            if not within(name, package):
                continue
            for module, imported, line in imports_of(path, name):
                target = f"{module}.{imported}" if imported is not None else module
                if any(within(module, f) or within(target, f) for f in forbidden):
                    out.append(f"{name} -> {target} (line {line})")
    return out


def test_the_env_and_the_model_do_not_import_the_oracle():
    """``sddc_gym.envs`` imports nothing from ``sddc_gym.codesign``; ``sddc_gym.model`` imports none of its users."""
    assert layer_violations(package_modules(), LAYERS) == []


def test_layer_violations_are_found(tmp_path):
    """The helper itself, on a tiny package: a function-level import and a ``from pkg import sub`` both count."""
    pkg = tmp_path / "sddc_gym"
    for sub in ("envs", "codesign"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "codesign" / "problem.py").write_text("X = 1\n")
    (pkg / "envs" / "a.py").write_text("def f():\n    from ..codesign.problem import X\n    return X\n")
    (pkg / "envs" / "b.py").write_text("from .. import codesign\n")
    (pkg / "envs" / "c.py").write_text("from . import a\n")
    modules = {".".join(p.relative_to(tmp_path).with_suffix("").parts).removesuffix(".__init__"): p for p in sorted(pkg.rglob("*.py"))}
    found = layer_violations(modules, {"sddc_gym.envs": ("sddc_gym.codesign",)})
    assert found == ["sddc_gym.envs.a -> sddc_gym.codesign.problem.X (line 2)", "sddc_gym.envs.b -> sddc_gym.codesign (line 1)"]


#: Folders that are not the repository's content (a fresh clone's `make test` has its .venv inside the root).
NOT_CONTENT = {".venv", ".git", "results", "runs", "logs", "__pycache__"}


def repository_files(root: Path) -> list[Path]:
    """Every file under ``root`` outside :data:`NOT_CONTENT` folders, which are pruned, not walked: ``rglob`` went
    through the whole ``.venv`` (tens of thousands of files, about 6 s of a fresh clone's suite) before filtering.

    :param root: the repository root.
    """
    files = []
    for folder, subfolders, names in os.walk(root):
        subfolders[:] = [d for d in subfolders if d not in NOT_CONTENT]
        files += [Path(folder) / name for name in names if (Path(folder) / name).is_file()]
    return files


def test_the_repository_stands_alone():
    """Nothing in code, docs or configs points outside the repository (the model is docs/model.md)."""
    outside = ("MODEL.md", "shared/spec", "../shared")
    hits = []
    for path in sorted(repository_files(ROOT)):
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
