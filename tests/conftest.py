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


@pytest.fixture(scope="session")
def tiny_trained_runs(tmp_path_factory):
    """A ``train.py`` runs root holding one finished :data:`TINY_RUN_ARGV` run, trained once per worker.

    Shared: copy it (``shutil.copytree``) before changing anything in it.
    """
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from _helpers import TINY_RUN_ARGV

    import train

    out = tmp_path_factory.mktemp("tiny_trained") / "runs"
    assert train.main([*TINY_RUN_ARGV, "--out", str(out)]) == 0
    return out


#: The longest tests of ``make test`` (by ``--durations``), longest first: they are handed out first. With two
#: xdist workers the suite ends when its last test does, so a long test handed out near the end would keep one
#: worker busy while the other has nothing left. Only the order changes; a renamed test merely loses its place.
LONGEST_FIRST = (
    "tests/test_experiments.py::test_quick_run",
    "tests/test_experiments.py::test_item_data",
    "tests/test_train_evaluate.py::test_train_two_seeds_with_workers_then_evaluate",
    "tests/test_certificate_validated.py::",
    # one xdist group (the session's tiny trained run and any_policy's evaluation, built once)
    "tests/test_any_policy.py::",
    "tests/test_no_code_from_data.py::",
    "tests/test_run_integrity.py::",
    "tests/test_ray_backend.py::",
    "tests/test_kernels.py::test_interval_matches_pinocchio_networked_arm",
    "tests/test_ggp_memory.py::test_predicted_compile_memory_matches_a_measurement_within_2x",
    "tests/test_codesign_solver.py::test_paper_instance_against_enumeration",
    "tests/test_codesign_next_state.py::test_paper_instance_proven_against_scip_and_grid",
    "tests/test_runs.py::test_sigint_saves_a_checkpoint_then_resume_appends_history_and_evaluate_scores_both",
    "tests/test_oracle_determinism.py::test_mccormick_result_ignores_a_non_binding_time_limit_and_the_load",
    "tests/test_ladder_smoke.py::",
)


def _rank(item: pytest.Item) -> int:
    """Place of the item's first :data:`LONGEST_FIRST` prefix; after all of them if none matches."""
    return next((i for i, prefix in enumerate(LONGEST_FIRST) if item.nodeid.startswith(prefix)), len(LONGEST_FIRST))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Move the :data:`LONGEST_FIRST` tests to the front in its order (a stable sort: the rest keep theirs).

    :param items: the collected tests, reordered in place.
    """
    items.sort(key=_rank)
