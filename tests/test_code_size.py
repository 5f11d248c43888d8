"""A codebase people can carry on: no Python file over 600 lines, no function over 100 lines.

Measured with ``ast`` over the library (``sddc_gym/``), the application (``baselines/``) and the two
entry scripts. The allow-lists are empty and should stay so; the mechanism is kept for an offender
that cannot be split at once: list it with its current size, the test then fails if it grows, and an
entry must be dropped once its code is split (:func:`test_the_allow_lists_are_current`).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 100

#: ``path -> lines`` of files still over :data:`MAX_FILE_LINES`.
FILE_ALLOW: dict[str, int] = {}
#: ``path:qualified name -> lines`` of functions still over :data:`MAX_FUNCTION_LINES`.
FUNCTION_ALLOW: dict[str, int] = {}


def python_files() -> list[Path]:
    files = sorted((ROOT / "sddc_gym").rglob("*.py")) + sorted((ROOT / "baselines").rglob("*.py"))
    files += [ROOT / name for name in ("train.py", "evaluate.py") if (ROOT / name).is_file()]
    return [f for f in files if "__pycache__" not in f.parts]


def function_sizes(tree: ast.AST) -> dict[str, int]:
    """``qualified name -> lines`` (``def`` line to last line) of every function, nested ones included."""
    out: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                out[name] = child.end_lineno - child.lineno + 1  # type: ignore[operator]
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(tree, "")
    return out


def measure() -> tuple[dict[str, int], dict[str, int]]:
    files: dict[str, int] = {}
    functions: dict[str, int] = {}
    for path in python_files():
        rel = path.relative_to(ROOT).as_posix()
        text = path.read_text()
        files[rel] = len(text.splitlines())
        for name, size in function_sizes(ast.parse(text)).items():
            functions[f"{rel}:{name}"] = size
    return files, functions


def test_the_measured_files_exist():
    rels = {p.relative_to(ROOT).as_posix() for p in python_files()}
    assert {"train.py", "evaluate.py", "sddc_gym/__init__.py", "baselines/__init__.py"} <= rels


def test_no_file_over_the_limit():
    files, _ = measure()
    over = {path: n for path, n in files.items() if n > MAX_FILE_LINES}
    grown = {path: n for path, n in over.items() if n > FILE_ALLOW.get(path, MAX_FILE_LINES)}
    assert grown == {}, f"files over {MAX_FILE_LINES} lines (or grown past their allowance): {grown}"


def test_no_function_over_the_limit():
    _, functions = measure()
    over = {name: n for name, n in functions.items() if n > MAX_FUNCTION_LINES}
    grown = {name: n for name, n in over.items() if n > FUNCTION_ALLOW.get(name, MAX_FUNCTION_LINES)}
    assert grown == {}, f"functions over {MAX_FUNCTION_LINES} lines (or grown past their allowance): {grown}"


def test_the_allow_lists_are_current():
    """An entry that no longer exceeds the limit must be dropped (keeps the lists shrinking)."""
    files, functions = measure()
    stale = [p for p in FILE_ALLOW if files.get(p, 0) <= MAX_FILE_LINES]
    stale += [f for f in FUNCTION_ALLOW if functions.get(f, 0) <= MAX_FUNCTION_LINES]
    assert stale == []


def test_function_sizes_counts_nested_and_methods():
    tree = ast.parse("class A:\n    def f(self):\n        def g():\n            pass\n        return g\n")
    assert function_sizes(tree) == {"A.f": 4, "A.f.g": 2}
