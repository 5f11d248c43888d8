"""Every ```python block of README.md and docs/*.md runs (in a cheap form: the CHEAP substitutions).

The blocks of one file run in order in one namespace (later README blocks use the first one's imports).
Files whose blocks take minutes (the four oracle backends, the 30 000-sample constant estimate) are
``slow``; every other file is in ``make test``.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ["README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))]
#: Cheap forms of the costly calls: one rollout instead of the full training, fewer envs and samples.
CHEAP = {
    ".learn(10_000)": ".learn(1)",
    ".learn(100_000)": ".learn(1)",
    "num_envs=1024": "num_envs=8",
    "num_envs=64,": "num_envs=2,",
    "n_steps=1024, batch_size=256": "n_steps=16, batch_size=16",  # the scalar (Pinocchio) env: 1024 steps take ~25 s
    "n_steps=32, batch_size=256": "n_steps=32, batch_size=64",
}
SLOW = {"docs/oracle.md", "docs/safety-constants.md"}


def _blocks(name: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / name).read_text(), re.S)


def test_cheap_substitutions_still_match_the_docs() -> None:
    text = "".join("".join(_blocks(n)) for n in DOCS)
    assert [k for k in CHEAP if k not in text] == [], "a CHEAP key no longer occurs in any snippet"


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[pytest.mark.slow, pytest.mark.timeout(900)]) if n in SLOW else n for n in DOCS if _blocks(n)]
)
def test_snippets_run(name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)  # snippets that write files write them here
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # and SB3's default logger its /tmp/SB3-<time> folder
    namespace: dict = {"__name__": "__snippet__"}
    for i, block in enumerate(_blocks(name)):
        for old, new in CHEAP.items():
            block = block.replace(old, new)
        exec(compile(block, f"{name} python block {i + 1}", "exec"), namespace)
