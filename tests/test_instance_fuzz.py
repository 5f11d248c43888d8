"""Fuzz the instance JSON of ``python -m sddc_gym.codesign solve FILE --json``: any mutation of the paper
instance either solves (exit 0, valid JSON on stdout) or is refused in one stderr line naming a field (exit 2)."""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import tempfile
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sddc_gym.codesign.cli import main

BASE = json.loads((Path(__file__).resolve().parents[1] / "sddc_gym/data/paper_instance.json").read_text())
KEYS = sorted(BASE) + sorted(BASE["safety"])

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, -1e-300, 0.5]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
)
values = st.recursive(
    scalars, lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=3), c, max_size=3)), max_leaves=8
)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


PATHS = [p for p in _paths(BASE) if p]


@st.composite
def mutated(draw: st.DrawFn) -> Any:
    doc = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        parent: Any = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            key = path[-1]
            parent[key]  # the path may be gone after an earlier mutation
        except (KeyError, IndexError, TypeError):
            continue
        if not isinstance(parent, (dict, list)):
            continue  # an earlier mutation left a string there: indexing it works, assigning to it cannot
        op = draw(st.sampled_from(["replace", "delete", "extra", "nest", "reshape"]))
        if op == "replace":
            parent[key] = draw(values)
        elif op == "delete":
            del parent[key]
        elif op == "extra" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=6))] = draw(values)
        elif op == "nest":
            parent[key] = [[[parent[key]]]]
        elif op == "reshape" and isinstance(parent[key], list):
            parent[key] = parent[key][: draw(st.integers(0, max(len(parent[key]) - 1, 0)))] or [parent[key]]
    if draw(st.integers(0, 20)) == 0:
        doc = draw(values)  # the whole document of another type
    return doc


@settings(max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_instance_solves_or_is_refused_in_one_line(doc) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "instance.json"
        f.write_text(json.dumps(doc, allow_nan=True))
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(["solve", str(f), "--json"])
    assert rc in (0, 2, 3), (rc, doc)
    if rc != 2:  # 0: a certified pair, 3: infeasible (its own exit code)
        assert (json.loads(out.getvalue())["status"] == "infeasible") == (rc == 3), (rc, doc)
    else:
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1, (err.getvalue(), doc)
        assert "Traceback" not in err.getvalue() and lines[0].startswith("error: ") and lines[0].count(": ") >= 2  # "error: <field>: ..."
