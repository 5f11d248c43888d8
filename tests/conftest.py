"""Shared fixtures and statistical helpers for the test suite."""

from __future__ import annotations

import numpy as np
import pytest


def binomial_halfwidth(p: float, n: int, z: float = 4.0) -> float:
    """Half-width of a ``z``-sigma normal interval for a binomial proportion (z=4: ~6e-5 two-sided)."""
    return z * np.sqrt(p * (1.0 - p) / n)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def inst_file(tmp_path):
    """The paper instance (T = 0.05, paper profile) as a JSON file, for the oracle CLI's tests."""
    from sddc_gym.codesign import paper_instance

    p = tmp_path / "inst.json"
    paper_instance(T=0.05, profile="paper").to_json(p)
    return p
