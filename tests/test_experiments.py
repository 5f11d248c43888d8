"""The paper reproduction (``python -m sddc_gym.experiments.paper``): quick end-to-end run and its building blocks."""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from sddc_gym.arm import LoopConfig
from sddc_gym.certificate import SafetyConstants
from sddc_gym.channel import paper_channel
from sddc_gym.experiments import cli as experiments_cli
from sddc_gym.experiments import paper
from sddc_gym.experiments.common import Item, oracle_instance
from sddc_gym.experiments.montecarlo import (
    TrialOutcome,
    WindowStats,
    converge_test,
    necessary_mati,
    settle_test,
    window_stats,
)
from sddc_gym.forklift import paper_two_state, stay_policy
from sddc_gym.simulation import simulate_paths

VERDICTS = ("holds", "does not hold", "partly holds", "differs because", "not run")


# the module fixture below (the quick run, 135 s at load 9) counts towards whichever of these tests comes first
QUICK_RUN_LIMIT = pytest.mark.timeout(300)
# its three tests run on one xdist worker (`--dist loadgroup`), so the quick run is made once, not once per worker
QUICK_RUN_WORKER = pytest.mark.xdist_group("paper_quick_run")


@dataclass
class Recorded:
    """What one item's four functions got and returned in the quick run (filled in as the run calls them).

    :param tables: a copy of what ``data`` returned.
    :param settings: the settings ``data`` got.
    :param out: the folder ``plot`` got.
    :param figures: what ``plot`` returned.
    :param claims: what ``claims`` returned.
    :param body: what ``body`` returned.
    """

    tables: dict[str, Any] = field(default_factory=dict)
    settings: paper.Settings | None = None
    out: Path | None = None
    figures: list[str] = field(default_factory=list)
    claims: list[Any] = field(default_factory=list)
    body: str = ""


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, Recorded]]:
    """One ``--quick`` run with ``--docs`` into a temporary folder (the test suite's run); also what each item's
    ``data``, ``plot``, ``claims`` and ``body`` got and returned in it (``{item key: Recorded}``)."""
    root = tmp_path_factory.mktemp("paper")
    out, docs = root / "out", root / "docs" / "paper-reproduction.md"
    seen: dict[str, Recorded] = {}

    def recording(item: Item) -> Item:
        rec = seen.setdefault(item.key, Recorded())

        def data(settings: paper.Settings, progress: bool, shared: dict[str, Any]) -> dict[str, Any]:
            tables = item.data(settings, progress, shared)
            rec.tables, rec.settings = dict(tables), settings
            return tables

        def plot(tables: dict[str, Any], settings: paper.Settings, folder: Path) -> list[str]:
            rec.out, rec.figures = folder, item.plot(tables, settings, folder)
            return rec.figures

        def claims(tables: dict[str, Any], settings: paper.Settings) -> list[Any]:
            rec.claims = item.claims(tables, settings)
            return rec.claims

        def body(tables: dict[str, Any], settings: paper.Settings) -> str:
            rec.body = item.body(tables, settings)
            return rec.body

        return replace(item, data=data, plot=plot, claims=claims, body=body)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(experiments_cli, "ITEMS", tuple(recording(item) for item in experiments_cli.ITEMS))
        assert paper.main(["--quick", "--out", str(out), "--docs", str(docs), "--no-progress"]) == 0
    return out, docs, seen


@pytest.fixture(scope="module")
def quick_run(quick: tuple[Path, Path, dict[str, Recorded]]) -> tuple[Path, Path]:
    """The quick run's output folder and its docs copy."""
    return quick[0], quick[1]


@QUICK_RUN_LIMIT
@QUICK_RUN_WORKER
def test_quick_run_writes_figures_csvs_and_report(quick_run: tuple[Path, Path]) -> None:
    out, docs = quick_run
    report = (out / "paper-reproduction.md").read_text()
    pngs = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", report)
    assert len(pngs) >= 8
    for name in pngs:
        assert (out / name).stat().st_size > 5000, name
    for name in re.findall(r"`([a-z0-9_]+\.csv)`", report):
        assert (out / name).stat().st_size > 0, name
    for needed in ("fig3a_sinusoid.png", "fig3b_mati.png", "disturbance.png", "fig4_bounds.png", "fig5_policies.png"):
        assert needed in pngs
    # the docs copy references its figures by relative path, and they exist there
    doc_text = docs.read_text()
    for name in re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", doc_text):
        assert not name.startswith("/") and name.startswith("figures/paper/")
        assert (docs.parent / name).is_file()


@QUICK_RUN_LIMIT
@QUICK_RUN_WORKER
def test_quick_run_has_a_verdict_for_every_claim(quick_run: tuple[Path, Path]) -> None:
    report = (quick_run[0] / "paper-reproduction.md").read_text()
    rows = [ln for ln in report.splitlines() if ln.startswith("| ") and " | **" in ln]
    claims = {ln.split(" | ")[0][2:].split(".")[0].split(" ")[0] for ln in rows}
    assert {"1", "1'", "2-i", "2-ii", "2-iii", "2b-i", "2b-ii", "3", "4", "5"} <= claims, claims
    for ln in rows:
        verdict = re.search(r"\*\*([^*]+)\*\*", ln).group(1)
        assert verdict.startswith(VERDICTS), ln
    assert "QUICK settings" in report and "Wall time" in report


@QUICK_RUN_LIMIT
@QUICK_RUN_WORKER
def test_quick_run_constant_reference_converges_sinusoid_does_not(quick_run: tuple[Path, Path]) -> None:
    report = (quick_run[0] / "paper-reproduction.md").read_text()
    assert re.search(r"\| 1\. .*\| \*\*does not hold\*\*", report)
    assert re.search(r"\| 1'\. .*\| \*\*holds\*\*", report)


def test_window_stats_and_tests_on_synthetic_paths() -> None:
    t = np.linspace(0.0, 8.0, 161)
    decaying = np.tile(0.05 * np.exp(-t), (3, 1))
    settled = np.tile(0.03 + 0.01 * np.sin(2 * np.pi * t), (3, 1))
    growing = np.tile(0.01 * np.exp(0.5 * t), (3, 1))
    assert converge_test(t, decaying, 0.1).passed
    assert not converge_test(t, settled, 0.1).passed
    assert settle_test(t, settled, 0.1).passed
    out = settle_test(t, growing, 0.1)
    assert not out.passed and "r_safe" in out.reason
    diverged = decaying.copy()
    diverged[0, -1] = np.inf
    assert converge_test(t, diverged, 0.1).reason == "a path diverged"
    st = window_stats(t, settled, 2.0)
    assert isinstance(st, WindowStats) and st.finite and st.frac_unsafe_last == 0.0
    with pytest.raises(ValueError, match="window"):
        window_stats(t, settled, 5.0)


def test_necessary_mati_search_finds_the_threshold() -> None:
    def evaluate(T: float) -> TrialOutcome:
        st = WindowStats(True, 0.0, 0.0, 0.0, 0.0, 0.0)
        return TrialOutcome(T, T <= 0.1234, st)

    res = necessary_mati(evaluate, 0.01, 0.01, 0.001, 1.0)
    assert res.T_necessary == pytest.approx(0.123)
    assert res.first_failure == pytest.approx(0.124)
    assert [o.T for o in res.outcomes] == sorted(o.T for o in res.outcomes)
    never = necessary_mati(lambda T: TrialOutcome(T, True, evaluate(T).stats), 0.1, 0.1, 0.1, 0.5)
    assert never.T_necessary == pytest.approx(0.5) and never.first_failure == float("inf")
    with pytest.raises(ValueError, match="search grid"):
        necessary_mati(evaluate, 0.0, 0.01, 0.001, 1.0)


def test_backends_agree_in_distribution() -> None:
    mdp, ch = paper_two_state(), paper_channel()
    pi, u = stay_policy(0.6, 0.4), np.array([[0.0, 1.0], [0.0, 1.0]])
    stats = {}
    for backend in ("compiled", "numpy"):
        b = simulate_paths(mdp, ch, pi, u, 400, 4.0, LoopConfig(T=0.05), seed=1, backend=backend)
        assert b.error.shape == (400, 81, 4)
        stats[backend] = (window_stats(b.time, b.error_norm, 1.0).mean_last, b.delivered.mean(), (b.forklift_state == 1).mean())
    (m_env, d_env, s_env), (m_np, d_np, s_np) = stats["compiled"], stats["numpy"]
    assert m_env == pytest.approx(m_np, rel=0.1)
    assert d_env == pytest.approx(d_np, abs=0.02)
    assert s_env == pytest.approx(s_np, abs=0.03)


def test_cli_rejects_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        paper.main(["--items", "9"])
    assert exc.value.code == 2
    assert "--items" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        paper.main(["--paths", "0"])
    with pytest.raises(ValueError, match="backend"):
        simulate_paths(paper_two_state(), paper_channel(), stay_policy(0.5, 0.5), np.full((2, 2), 0.5), 2, 1.0, LoopConfig(), backend="gpu")


# --- the item modules: data -> tables, and the size limits of the package ---------------------------

EXPERIMENTS_DIR = Path(paper.__file__).resolve().parent

#: Per item: ``{table: columns it must have}`` (the CSVs and the report are built from these).
EXPECTED_COLUMNS: dict[str, dict[str, set[str]]] = {
    "1": {
        "series": {"t", "sinusoid_max_x1", "constant_min_x4", "sinusoid_mean_norm", "constant_max_norm"},
        "summary": {"reference", "env0", "env_last", "ratio", "mean_last", "ever_unsafe", "delivery", "converged"},
    },
    "2": {
        "mati": {
            "stay_s1",
            "stay_s2",
            "kappa_aggregated",
            "kappa_paper",
            "Ts_aggregated",
            "Ts_est_aggregated",
            "Tn_settle",
            "Tn_converge",
            "fail_settle",
            "fail_converge",
            "ratio_settle",
            "ratio_converge",
            "ratio_est_settle",
        },
        "search": {"stay_s1", "test", "T", "passed", "reason", "max_last", "mean_last"},
        "constants": {"L1", "L2", "gamma1", "w_bar", "n_samples"},
    },
    "2b": {
        "series": {"reference", "M_w", "t", "mean_norm", "frac_outside", "markov_bound"},
        "summary": {"reference", "M_w", "mean_last", "mean_prev", "settled", "frac_last", "markov_last", "below_markov"},
    },
    "3": {
        "bounds": {"norm", "method", "iteration", "lower_bound", "upper_bound"},
        "summary": {"norm", "method", "status", "cost", "lower_bound", "gap", "iterations", "lb_monotone", "ub_monotone"},
    },
    "4": {
        "T_sweep": {"T", "norm", "xi", "status", "cost", "stay_s2", "pH_s2", "active", "largest_feasible_T", "sep_cost"},
        "violation": {"norm", "T", "status", "kappa", "violation_rate", "late_mean"},
    },
    "5": {
        "fading": {"norm", "theta_s2_pH", "T", "status", "cost", "sep_status", "sep_cost", "seq_cost"},
        "T_sweep": {"T", "norm", "cost", "sep_cost", "seq_cost", "sep_largest_feasible_T"},
    },
}


@QUICK_RUN_LIMIT
@QUICK_RUN_WORKER
@pytest.mark.parametrize("item", paper.ITEMS, ids=lambda it: it.key)
def test_item_data_returns_the_expected_tables(item: Any, quick: tuple[Path, Path, dict[str, Recorded]]) -> None:
    """Each item's ``data`` returns its tables with the expected columns, and plot, claims and body work on them.
    All four are those of the quick run (recorded by the ``quick`` fixture): computing the tables again at smaller
    sizes cost as much as the quick run itself, and drawing the figures again about a third of it."""
    rec = quick[2][item.key]
    tables = rec.tables
    assert set(tables) >= set(item.csvs) and set(item.csvs) == set(EXPECTED_COLUMNS[item.key])
    for name, columns in EXPECTED_COLUMNS[item.key].items():
        assert isinstance(tables[name], pd.DataFrame) and len(tables[name]) > 0, name
        assert columns <= set(tables[name].columns), (name, columns - set(tables[name].columns))
    # plot, claims and body work on the tables (and plot writes into the folder it is given)
    assert rec.settings is not None and rec.out is not None
    assert rec.figures and all((rec.out / f).is_file() for f in rec.figures)
    assert rec.claims and all(v.startswith(VERDICTS) for _, v, _ in rec.claims)
    assert all("{fig:" + f + "}" in rec.body for f in rec.figures)


def test_every_oracle_instance_uses_the_paper_profile() -> None:
    for norm in ("aggregated", "paper"):
        inst = oracle_instance(0.05, norm)
        assert inst.profile == "paper" and inst.norm == norm and inst.safety == SafetyConstants()
    # and no other call site builds one without it (the project default is the proven profile)
    calls = [
        node
        for path in EXPERIMENTS_DIR.glob("*.py")
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "paper_instance"
    ]
    assert calls and all(any(k.arg == "profile" for k in c.keywords) for c in calls)


def test_experiment_modules_stay_small() -> None:
    for path in sorted(EXPERIMENTS_DIR.glob("*.py")):
        text = path.read_text()
        assert len(text.splitlines()) <= 600, f"{path.name}: {len(text.splitlines())} lines"
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                assert n <= 100, f"{path.name}:{node.lineno} {node.name} is {n} lines"


def test_no_try_around_project_imports() -> None:
    for path in sorted(EXPERIMENTS_DIR.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Try):
                imports = [n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
                assert not imports, f"{path.name}:{node.lineno}: import inside try"
