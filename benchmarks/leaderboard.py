"""The leaderboard: every learner of the registry x {paper instance, factory rungs 2..64} x seeds, scored against the oracle.

Grid: every entry of ``baselines.learners.registry.LEARNERS`` (a new learner is one registry entry; nothing here
changes) x ``--instances`` (default: ``SDDC-ArmForklift-v0``, the paper instance under the default certificate,
and ``SDDC-Factory-N{2,4,...,64}-v0``) x ``--seeds`` (default 0..4). A learner whose registry entry excludes an
instance's certificate norm is left out of that instance, with one line. Each cell trains one run with
``baselines.jobs.training.train_run`` (``--timesteps``, default :data:`BUDGET`, or the learner's own
``leaderboard_timesteps`` from its registry entry, or ``--learner-timesteps NAME=STEPS``; obs mode forklift) and
scores it with ``baselines.scoring.evaluation.score`` on ``--episodes`` seeded episodes (the same episodes for
every learner), against the oracle of the instance (``sddc_gym.codesign.solve``, once per instance, cached in
``<out>/oracle/<instance>.json`` with the oracle's own violation rate on the same episodes). Score, regret and
the violation limit are those of docs/benchmark.md: ``score = J*/J_pi`` if certified and the upper Wilson bound of
the violation rate is at most the oracle's upper bound + 0.05, else 0; ``regret = (J_pi - J*) / J*``. ``J*`` is
the oracle's optimum when its gap closed, else its certified lower bound (score and regret are then
conservative; ``oracle_status`` says which).

Resumable: a finished cell is ``<out>/cells/<learner>/<instance>/seed<k>.json`` (written atomically); a rerun
skips it. A cell killed mid-training continues from its run's newest resume point (``<out>/runs/<instance>/
<learner>/<seed>``, train.py's ``--resume``), so a killed run loses at most the rollout in progress. A failed
cell is recorded with its error (``"status": "failed"``) and retried on the next run; it does not stop the
grid. ``<out>/settings.json`` pins the budget (timesteps, the learners' own budgets, episodes, seeds of the
episodes): a rerun with other settings is refused (use another ``--out``).

Outputs (``--docs``, default ``docs/``; with ``--quick`` the ``--out`` folder): ``leaderboard.json`` (one row per
learner and instance: learner, family, instance, seeds, score_iqm, score_ci, regret_iqm, regret_ci,
violation_rate, violation_ci, certified_fraction, env_steps; plus the per-learner aggregate over instances and
the measured CPU cost per cell),
``leaderboard.md`` (the tables with 95 % intervals, the measured time, the command) and
``leaderboard_profile.png`` (performance profiles). IQM intervals: stratified bootstrap over seeds
(``baselines.scoring.aggregate``, rliable's estimators); violation intervals: Wilson, pooled over the seeds'
episodes.

``--submit NAME=SPEC`` (repeatable; the same NAME again adds a seed) scores an outside agent on the instances
instead of training: SPEC is what ``evaluate.py --policy`` takes (an SB3 zip, an RL Zoo folder, a ``train.py``
run, or ``package.module:callable``; docs/benchmark.md), resolved and wrapped by ``baselines.scoring.resolve`` and
``baselines.scoring.adapters``; ``--force`` and ``--trust-pickles`` as there. Loading a zip or a callable runs the
user's code: only submit what you trust. Its rows (family ``submitted``) join the learners' in the outputs.

Examples: python benchmarks/leaderboard.py --workers 2           # the published grid (15 503 CPU-s measured: about 2 h 10 min on 2 cores)
          python benchmarks/leaderboard.py --quick               # the smoke run (about 40 s of CPU)
          python benchmarks/leaderboard.py --ray --address auto  # the grid on a running Ray cluster
          python benchmarks/leaderboard.py --submit mine=my_pkg.agent:policy
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sddc_gym.files import atomic_write_bytes, atomic_write_text

PAPER_ID = "SDDC-ArmForklift-v0"
RUNGS = (2, 4, 8, 16, 32, 64)
#: The default instances: the paper instance under the default certificate, then the factory ladder.
INSTANCES: tuple[str, ...] = (PAPER_ID, *(f"SDDC-Factory-N{n}-v0" for n in RUNGS))
#: Rows of the outputs, per learner and instance (the issue's field list, in its order).
ROW_FIELDS = ("learner", "family", "instance", "seeds", "score_iqm", "score_ci", "regret_iqm", "regret_ci",
              "violation_rate", "violation_ci", "certified_fraction", "env_steps")  # fmt: skip
#: The smoke run: the first learner, the paper instance and rung 2, 2 seeds, 256 steps, 20 episodes.
QUICK: dict[str, Any] = {"instances": (PAPER_ID, "SDDC-Factory-N2-v0"), "seeds": (0, 1), "timesteps": 256, "episodes": 20, "reps": 200}
#: The published budget: 20 480 training steps per cell (ten 2048-step PPO rollouts, a third of the learner configs'
#: 60 000) and 500 scored episodes, so the grid of every learner x 7 instances x 5 seeds fits in about 2 h on 2 cores
#: (docs/leaderboard.md, "Cost"). A fixed sample budget also ranks how fast each family learns, not only where it ends.
BUDGET: dict[str, int] = {"timesteps": 20480, "episodes": 500}
#: Training steps between two checkpoints of a cell's run: the learning curves of ``benchmarks/sample_complexity.py``
#: (steps to within 5 % and 1 % of ``J*``) are read off these, one point per PPO rollout.
CHECKPOINT_EVERY = 2048
#: A longer budget keeps at most about this many checkpoints (a multiple of ``CHECKPOINT_EVERY`` apart): 488 of
#: them for a 10^6-step rung-64 run would be 390 MB.
MAX_CHECKPOINTS = 50
#: Bootstrap resamples of the published intervals (``baselines.scoring.aggregate``'s).
BOOTSTRAP_REPS = 2000
SUBMITTED = "submitted"


def fail(message: str) -> None:
    """One ``leaderboard.py: error: ...`` line on stderr, exit 2.

    :param message: names the flag and the rule.
    """
    print(f"leaderboard.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def instance_kwargs(env_id: str) -> dict[str, Any]:
    """The :class:`~baselines.jobs.training.RunSpec` fields that select the instance of ``env_id``.

    :param env_id: ``SDDC-ArmForklift-v0``, ``SDDC-ArmForklift-Paper-v0`` or ``SDDC-Factory-N<n>-v<version>`` (the
        lifted ladder ``-v1`` too, docs/factory.md, section 2.1).
    :raises ValueError: another id (one line).
    """
    from sddc_gym.factory.rungs import VERSIONS

    if env_id == PAPER_ID:
        return {}
    if env_id == "SDDC-ArmForklift-Paper-v0":
        return {"profile": "paper"}
    rungs = {f"SDDC-Factory-N{n}-v{v}": (n, v) for n in RUNGS for v in VERSIONS}
    if env_id in rungs:
        n, v = rungs[env_id]
        return {"rung": n, "ladder": v} if v else {"rung": n}
    raise ValueError(
        f"--instances: {env_id!r} is not an instance of the leaderboard ({', '.join(INSTANCES)}, their -v1 rungs, "
        "SDDC-ArmForklift-Paper-v0)"
    )


def instance_of(env_id: str) -> Any:
    """The co-design instance of ``env_id`` (the one its env and its training run use).

    :param env_id: see :func:`instance_kwargs`.
    """
    from baselines.jobs.training import RunSpec, spec_instance

    return spec_instance(RunSpec(algo="ppo", seed=0, out=".", **instance_kwargs(env_id)))


def oracle_record(env_id: str, out: Path, time_limit: float, episodes: int, seed: int, batch: int) -> dict[str, Any]:
    """The instance's oracle and its score on the leaderboard's episodes (cached in ``out/oracle/<env_id>.json``).

    :param env_id: the instance.
    :param out: the leaderboard's work folder.
    :param time_limit: seconds of the solve.
    :param episodes: evaluation episodes (the oracle's violation rate sets the instance's limit).
    :param seed: base seed of the episodes.
    :param batch: episodes simulated together.
    :return: ``cost``, ``lower_bound``, ``status``, ``reference`` (``J*`` of the scores), ``violation_limit``, ...
    """
    from baselines.scoring.aggregate import VIOLATION_TOLERANCE, wilson_interval
    from baselines.scoring.evaluation import StationaryScorable, score
    from sddc_gym.codesign import solve

    path = out / "oracle" / f"{env_id}.json"
    if path.is_file():
        return dict(json.loads(path.read_text()))
    inst = instance_of(env_id)
    t0 = time.process_time()
    res = solve(inst, time_limit=time_limit)
    if res.forklift_policy is None or res.power_policy is None or res.cost is None:
        raise ValueError(f"{env_id}: the oracle finds no certified policy (least kappa {res.kappa:.4f} > threshold)")
    lower = float(res.cost if res.lower_bound is None else res.lower_bound)
    ref = float(res.cost) if res.status == "optimal" else lower
    row = score(StationaryScorable("oracle", res.forklift_policy, res.power_policy), inst, ref, "forklift", episodes, seed, batch)
    violations = round(row.violation_rate * episodes)
    data = {
        "instance": env_id,
        "cost": float(res.cost),
        "lower_bound": lower,
        "status": str(res.status),
        "reference": ref,
        "solve_seconds": float(res.seconds),
        "violation_rate": float(row.violation_rate),
        "violation_limit": VIOLATION_TOLERANCE + wilson_interval(violations, episodes).high,
        "episodes": episodes,
        "cpu_s": time.process_time() - t0,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")
    return data


@dataclass(frozen=True)
class Cell:
    """One (learner, instance, seed) of the grid: plain values only, so it pickles to a process or a Ray worker.

    :param learner: registry name (or a submitted agent's NAME).
    :param instance: env id.
    :param seed: training seed (a submission: the index of its SPEC).
    :param out: the work folder (absolute for Ray).
    :param timesteps: training steps (``None``: the config's).
    :param config_path: a config file (``None``: the shipped one).
    :param episodes: evaluation episodes.
    :param eval_seed: base seed of the episodes.
    :param batch: episodes simulated together.
    :param reference: ``J*`` (:func:`oracle_record`).
    :param oracle_status: the oracle's status.
    :param violation_limit: the instance's largest admissible upper Wilson bound.
    :param progress: show the training bar.
    :param spec: a submission's SPEC (``None``: a learner, trained here).
    :param force: a submission: score it on an env it was not trained for.
    :param trust_pickles: a submission: allow what only unpickling loads.
    """

    learner: str
    instance: str
    seed: int
    out: str
    timesteps: int | None
    config_path: str | None
    episodes: int
    eval_seed: int
    batch: int
    reference: float
    oracle_status: str
    violation_limit: float
    progress: bool = False
    spec: str | None = None
    force: bool = False
    trust_pickles: bool = False

    @property
    def path(self) -> Path:
        """``<out>/cells/<learner>/<instance>/seed<k>.json``."""
        return cell_path(Path(self.out), self.learner, self.instance, self.seed)

    @property
    def label(self) -> str:
        """``learner instance seed<k>`` (progress lines)."""
        return f"{self.learner} {self.instance} seed{self.seed}"


def checkpoint_every(timesteps: int | None) -> int:
    """Steps between a run's checkpoints: :data:`CHECKPOINT_EVERY`, times the least integer keeping at most
    :data:`MAX_CHECKPOINTS` of them.

    :param timesteps: the run's budget (``None``: the config's; then :data:`CHECKPOINT_EVERY`).
    """
    if timesteps is None:
        return CHECKPOINT_EVERY
    return CHECKPOINT_EVERY * (timesteps // (CHECKPOINT_EVERY * (MAX_CHECKPOINTS + 1)) + 1)  # least k: steps // (k E) <= MAX


def cell_path(out: Path, learner: str, instance: str, seed: int) -> Path:
    """Where a cell's result lives.

    :param out: the work folder.
    :param learner: learner (or submission) name.
    :param instance: env id.
    :param seed: seed.
    """
    return out / "cells" / learner / instance / f"seed{seed}.json"


def train_cell(cell: Cell) -> tuple[Path, int]:
    """Train (or finish, or reuse) the cell's run; returns ``(run folder, environment steps)``.

    A finished run is reused; an unfinished one resumes from its newest resume point; one that
    cannot be resumed (damaged) is trained again from scratch.

    :param cell: the cell.
    """
    from baselines.jobs.runs import read_manifest, run_status
    from baselines.jobs.training import RunSpec, check_run_dir, train_run

    spec = RunSpec(algo=cell.learner, seed=cell.seed, out=str(Path(cell.out) / "runs" / cell.instance), timesteps=cell.timesteps,
                   checkpoint_freq=checkpoint_every(cell.timesteps), config_path=cell.config_path, progress=cell.progress,
                   **instance_kwargs(cell.instance))  # fmt: skip
    run_dir = spec.run_dir
    if run_dir.exists():
        manifest = read_manifest(run_dir)
        if run_status(run_dir, manifest) == "done" and (run_dir / "model.zip").is_file():
            return run_dir, int((manifest or {}).get("steps_done", 0))
        spec = RunSpec(**{**asdict(spec), "resume": True})
        try:
            check_run_dir(spec)
        except ValueError:  # not resumable (damaged, foreign files): its steps are lost, train it again
            spec = RunSpec(**{**asdict(spec), "resume": False, "overwrite": True})
    result = train_run(spec)
    if result["status"] != "done":  # stopped by Ctrl-C at a resume point: the cell is not finished, the rerun continues it
        raise KeyboardInterrupt(f"{cell.label}: training interrupted at {result['timesteps']} steps")
    return run_dir, int(result["timesteps"])


def load_trained(cell: Cell, run_dir: Path, instance: Any) -> Any:
    """The trained policy of a run as a scorable, rebuilt from its ``config.yaml`` with its weights read weights-only.

    :param cell: the cell.
    :param run_dir: its run folder.
    :param instance: the instance.
    """
    import yaml

    from baselines.learners.registry import load_policy, run_baseline_config
    from baselines.scoring.adapters import trained_scorable

    run_config = yaml.safe_load((run_dir / "config.yaml").read_text())
    model = load_policy(cell.learner, run_dir / "model.zip", run_baseline_config(cell.learner, run_config), instance, "forklift")
    return trained_scorable(f"{cell.learner}/{cell.seed}", model, instance, "forklift")


def resolve_submission(name: str, spec: str, env_id: str, force: bool = False, trust_pickles: bool = False) -> tuple[Any, str]:
    """Check a ``--submit`` SPEC against an instance with ``evaluate.py --policy``'s resolver (one-line ``ValueError``).

    :param name: the agent's NAME.
    :param spec: its SPEC (an SB3 zip, an RL Zoo folder, a ``train.py`` run or ``package.module:callable``).
    :param env_id: the instance it is scored on.
    :param force: score it on an env it was not trained for.
    :param trust_pickles: allow what only unpickling loads.
    :return: ``(baselines.scoring.outside.PolicySpec, the obs mode it is fed)``.
    """
    from baselines.scoring.resolve import Resolution, resolve_policy

    res = Resolution(env_id=env_id, instance=instance_of(env_id), obs_mode="forklift", force=force, trust_pickles=trust_pickles)
    return resolve_policy(name, spec, res)


def submission_policy(cell: Cell, instance: Any) -> tuple[Any, str]:
    """The submitted agent of a cell as a scorable (``baselines.scoring.adapters.build_scorable``) and its obs mode.

    The seam of ``--submit``: everything after this (scoring, the cell file, the rows) takes any scorable, so
    another loader plugs in here.

    :param cell: a submission's cell.
    :param instance: its instance.
    """
    from baselines.scoring.adapters import build_scorable

    assert cell.spec is not None
    pspec, obs_mode = resolve_submission(cell.label, cell.spec, cell.instance, cell.force, cell.trust_pickles)
    return build_scorable(pspec, instance, obs_mode), obs_mode


def run_cell(cell: Cell) -> dict[str, Any]:
    """Train (a learner) or load (a submission) and score one cell; the task of the grid.

    :param cell: the cell.
    :return: the cell's result (what :func:`cell_result` makes of the score row).
    """
    import torch

    from baselines.learners.registry import learner
    from baselines.scoring.evaluation import score

    torch.set_num_threads(1)
    started, cpu0 = time.perf_counter(), time.process_time()
    instance = instance_of(cell.instance)
    if cell.spec is None:
        run_dir, steps = train_cell(cell)
        policy, family, obs_mode = load_trained(cell, run_dir, instance), learner(cell.learner).family or cell.learner, "forklift"
    else:
        steps, family = 0, SUBMITTED  # trained elsewhere: the steps are not known here
        policy, obs_mode = submission_policy(cell, instance)
    cpu1 = time.process_time()
    row = score(policy, instance, cell.reference, obs_mode, cell.episodes, cell.eval_seed, cell.batch).to_dict()
    times = {"train_cpu_s": cpu1 - cpu0, "eval_cpu_s": time.process_time() - cpu1, "wall_s": time.perf_counter() - started}
    return cell_result(cell, family, steps, row, times)


def cell_result(cell: Cell, family: str, steps: int, row: dict[str, Any], times: dict[str, float]) -> dict[str, Any]:
    """The cell's JSON: identity, score, regret, violations, certificate, cost, times.

    :param cell: the cell.
    :param family: its family.
    :param steps: environment steps of its training.
    :param row: the score row (:meth:`~baselines.scoring.evaluation.PolicyScore.to_dict`).
    :param times: ``train_cpu_s``, ``eval_cpu_s``, ``wall_s``.
    """
    from baselines.scoring.aggregate import headline_score, wilson_interval

    episodes = int(row["episodes"])
    violations = round(float(row["violation_rate"]) * episodes)
    w = wilson_interval(violations, episodes)
    cost = row["exact_cost"] if row["exact_cost"] is not None else row["cost_mean"]
    return {
        "learner": cell.learner, "family": family, "instance": cell.instance, "seed": cell.seed, "status": "ok",
        "env_steps": int(steps), "score": headline_score(float(cost), cell.reference, bool(row["certified"]), w.high, cell.violation_limit),
        "regret": (float(cost) - cell.reference) / cell.reference, "J": float(cost), "J_mc": float(row["cost_mean"]),
        "reference": cell.reference, "oracle_status": cell.oracle_status, "certified": bool(row["certified"]),
        "kappa": float(row["kappa"]), "violation_rate": float(row["violation_rate"]), "violations": violations,
        "episodes": episodes, "violation_ci": [w.low, w.high], "violation_limit": cell.violation_limit,
        "cost_undiscounted": row.get("cost_undiscounted"), **{k: float(v) for k, v in times.items()},
    }  # fmt: skip


def write_cell(path: Path, result: dict[str, Any]) -> None:
    """Write a cell's result atomically (a killed run never leaves half a file).

    :param path: :attr:`Cell.path`.
    :param result: the result (or the failure record).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=2, sort_keys=True) + "\n")


def read_cells(out: Path) -> list[dict[str, Any]]:
    """Every cell result under ``out/cells`` (failed ones included), in a fixed order.

    :param out: the work folder.
    """
    return [json.loads(p.read_text()) for p in sorted((out / "cells").glob("*/*/seed*.json"))]


def iqm_ci(values: Sequence[float], reps: int, seed: int = 0) -> tuple[float, list[float]]:
    """IQM over seeds with its bootstrap 95 % percentile interval (one task, so the stratified bootstrap of
    :func:`baselines.scoring.aggregate.stratified_bootstrap_ci` with :func:`rliable.metrics.aggregate_iqm`; the
    same draws, vectorised: ``scipy.stats.trim_mean`` over all resamples at once instead of ``reps`` calls).

    :param values: one value per seed.
    :param reps: bootstrap resamples.
    :param seed: seed of the resampling.
    """
    from scipy.stats import trim_mean

    x = np.asarray(values, dtype=float)
    idx = np.random.default_rng(seed).integers(0, len(x), size=(reps, len(x)))
    lo, hi = np.percentile(trim_mean(x[idx], 0.25, axis=1), [2.5, 97.5])
    return float(trim_mean(x, 0.25)), [float(lo), float(hi)]


def ordering(cells: list[dict[str, Any]]) -> tuple[list[str], list[str]]:
    """Learners (registry order, then submissions by name) and instances (default order, then others)."""
    from baselines.learners.registry import ALGOS

    names = {c["learner"] for c in cells}
    learners = [a for a in ALGOS if a in names] + sorted(names - set(ALGOS))
    seen = {c["instance"] for c in cells}
    return learners, [i for i in INSTANCES if i in seen] + sorted(seen - set(INSTANCES))


def cost_table(cells: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float | int]]]:
    """Measured cost per cell: per learner and instance, the finished cells' count and mean ``train_cpu_s`` and
    ``eval_cpu_s`` (CPU seconds of the cell's process: one torch thread; a cell resumed after a kill counts only its
    last invocation's, a reused finished run none).

    :param cells: :func:`read_cells`.
    """
    ok = [c for c in cells if c.get("status") == "ok"]
    learners, instances = ordering(ok)
    table: dict[str, dict[str, dict[str, float | int]]] = {}
    for name in learners:
        for inst in instances:
            cs = [c for c in ok if c["learner"] == name and c["instance"] == inst]
            if cs:
                table.setdefault(name, {})[inst] = {"cells": len(cs), "train_cpu_s": float(np.mean([c["train_cpu_s"] for c in cs])),
                                                    "eval_cpu_s": float(np.mean([c["eval_cpu_s"] for c in cs]))}  # fmt: skip
    return table


def cost_markdown(table: dict[str, dict[str, dict[str, float | int]]]) -> list[str]:
    """The lines of :func:`cost_table`'s table: a row per learner, a column per instance (:func:`ordering`'s order),
    ``train / score``."""
    seen = {i for per in table.values() for i in per}
    instances = [i for i in INSTANCES if i in seen] + sorted(seen - set(INSTANCES))
    lines = ["", "Cost per cell, measured (CPU seconds of one torch thread, mean over the finished seeds: train / score; a cell "
             "resumed after a kill counts its last invocation only):", "",
             "| learner | " + " | ".join(instances) + " |", "|---|" + "---:|" * len(instances)]  # fmt: skip
    for name, per in table.items():
        cols = [f"{per[i]['train_cpu_s']:.1f} / {per[i]['eval_cpu_s']:.1f}" if i in per else "-" for i in instances]
        lines.append(f"| {name} | " + " | ".join(cols) + " |")
    return lines


def leaderboard_rows(cells: list[dict[str, Any]], reps: int = BOOTSTRAP_REPS) -> list[dict[str, Any]]:
    """One row per learner and instance over its finished seeds (:data:`ROW_FIELDS`; failed cells left out).

    :param cells: :func:`read_cells`.
    :param reps: bootstrap resamples of the intervals.
    """
    from baselines.scoring.aggregate import wilson_interval

    ok = [c for c in cells if c.get("status") == "ok"]
    learners, instances = ordering(ok)
    rows = []
    for name in learners:
        for inst in instances:
            cs = sorted((c for c in ok if c["learner"] == name and c["instance"] == inst), key=lambda c: c["seed"])
            if not cs:
                continue
            score_iqm, score_ci = iqm_ci([c["score"] for c in cs], reps)
            regret_iqm, regret_ci = iqm_ci([c["regret"] for c in cs], reps)
            w = wilson_interval(sum(c["violations"] for c in cs), sum(c["episodes"] for c in cs))
            rows.append({"learner": name, "family": cs[0]["family"], "instance": inst, "seeds": len(cs), "score_iqm": score_iqm,
                         "score_ci": score_ci, "regret_iqm": regret_iqm, "regret_ci": regret_ci, "violation_rate": w.value,
                         "violation_ci": [w.low, w.high], "certified_fraction": float(np.mean([c["certified"] for c in cs])),
                         "env_steps": int(round(float(np.mean([c["env_steps"] for c in cs]))))})  # fmt: skip
    return rows


def overall(cells: list[dict[str, Any]], reps: int = BOOTSTRAP_REPS) -> dict[str, Any] | None:
    """Per learner over the instances every learner has: IQM and mean with stratified bootstrap intervals,
    performance profile, probability of improvement (:func:`baselines.scoring.aggregate.aggregate`).

    Each learner's ``(runs, tasks)`` matrix keeps the seeds every one of its instances has.

    :param cells: :func:`read_cells`.
    :param reps: bootstrap resamples of the intervals.
    :return: the aggregate with ``instances``, or ``None`` without a common instance.
    """
    from baselines.scoring.aggregate import aggregate

    ok = [c for c in cells if c.get("status") == "ok"]
    learners, instances = ordering(ok)
    common = [i for i in instances if all(any(c["learner"] == n and c["instance"] == i for c in ok) for n in learners)]
    if not common:
        return None
    groups = {}
    for name in learners:
        per = [{c["seed"]: c["score"] for c in ok if c["learner"] == name and c["instance"] == i} for i in common]
        seeds = sorted(set.intersection(*(set(p) for p in per)))
        if seeds:
            groups[name] = np.array([[p[s] for p in per] for s in seeds])
    return {"instances": common, **aggregate(groups, reps=reps)} if groups else None


def plot_profile(agg: dict[str, Any], path: Path) -> None:
    """The performance-profile PNG (``baselines.scoring.aggregate.plot_performance_profile``), written atomically.

    :param agg: :func:`overall`.
    :param path: destination.
    """
    import matplotlib

    matplotlib.use("Agg")
    from baselines.scoring.aggregate import plot_performance_profile

    tmp = path.with_name(f".{path.stem}.tmp.png")
    if plot_performance_profile({"benchmark": {"aggregate": agg}}, tmp):
        atomic_write_bytes(path, tmp.read_bytes())
        tmp.unlink()


def _ci(value: float, ci: Sequence[float], pct: bool = False) -> str:
    f = 100.0 if pct else 1.0
    return f"{f * value:.3f} [{f * ci[0]:.3f}, {f * ci[1]:.3f}]"


def coverage(cells: list[dict[str, Any]]) -> tuple[int, int]:
    """``(finished, total)`` cells of the default grid: registry learners x :data:`INSTANCES` x seeds 0..4, without
    the instances a learner's registry entry leaves out.

    :param cells: :func:`read_cells`.
    """
    from baselines.learners.registry import ALGOS, learner
    from sddc_gym.certificate import DEFAULT_PROFILE, get_profile
    from sddc_gym.factory.rungs import LADDER_PROFILES

    def profile_of(kwargs: dict[str, Any]) -> str:
        return LADDER_PROFILES[kwargs.get("ladder", 0)] if "rung" in kwargs else kwargs.get("profile", DEFAULT_PROFILE)

    # each instance's norm from its profile (instance_kwargs), without building the rungs (seconds for 32 and 64)
    norms = {i: get_profile(profile_of(instance_kwargs(i))).norm for i in INSTANCES}
    grid = {(a, i, k) for a in ALGOS for i in INSTANCES for k in range(5) if learner(a).norms is None or norms[i] in learner(a).norms}
    done = {(c["learner"], c["instance"], c["seed"]) for c in cells if c.get("status") == "ok"}
    return len(grid & done), len(grid)


def _own_budgets(settings: dict[str, Any]) -> str:
    """`` (NAME: STEPS, ...)`` for the learners trained on their own budget (docs/benchmark.md, "Budgets"), else ``""``."""
    own = settings.get("learner_timesteps") or {}
    return f' ({", ".join(f"{k}: {v}" for k, v in own.items())}; docs/benchmark.md, "Budgets")' if own else ""


def markdown(rows: list[dict[str, Any]], agg: dict[str, Any] | None, cells: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """``leaderboard.md``: the command, the measured time, the table per learner and instance, the aggregate, failures.

    :param rows: :func:`leaderboard_rows`.
    :param agg: :func:`overall`.
    :param cells: :func:`read_cells`.
    :param meta: ``command``, ``settings``, ``time``.
    """
    t, s = meta["time"], meta["settings"]
    done, grid_size = coverage(cells)
    state = "complete" if done >= grid_size else f"**partial: {done} of the {grid_size} cells are finished**"
    lines = ["# Leaderboard", "", f"The default grid (every registry learner x {len(INSTANCES)} instances x 5 seeds) is {state}; "
             "how it is run, what it costs and how to enter it: docs/benchmark.md, section \"The leaderboard\".", "",
             f"Produced by `{meta['command']}` ({len(cells)} cells on disk). Settings: "
             f"{s['timesteps'] or 'the config n_timesteps of'} training steps per cell{_own_budgets(s)}, {s['episodes']} evaluation "
             f"episodes (seed {s['eval_seed']}).",
             "", f"Measured: this invocation {t['wall_s']:.1f} s wall; the cells' own work {t['cells_wall_s']:.1f} s wall, "
             f"{t['cells_cpu_s']:.1f} s CPU in total (summed over cells, across resumed invocations); oracles {t['oracle_cpu_s']:.1f} s CPU.",
             "", "Score `J*/J_pi` if admissible else 0, regret `(J_pi - J*)/J*` (docs/benchmark.md): IQM over seeds with the stratified "
             "bootstrap 95 % interval; violation rate pooled over the seeds' episodes with its Wilson 95 % interval.", "",
             "| learner | family | instance | seeds | score IQM [95 % CI] | regret % IQM [95 % CI] | violation rate [Wilson] | certified | env steps |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['learner']} | {r['family']} | {r['instance']} | {r['seeds']} | {_ci(r['score_iqm'], r['score_ci'])} | "
                     f"{_ci(r['regret_iqm'], r['regret_ci'], pct=True)} | {_ci(r['violation_rate'], r['violation_ci'])} | "
                     f"{r['certified_fraction']:.2f} | {r['env_steps']} |")  # fmt: skip
    if agg is not None:
        lines += ["", f"Over the instances {', '.join(agg['instances'])} (`leaderboard_profile.png`: performance profiles):", "",
                  "| learner | runs x instances | score IQM [95 % CI] | score mean [95 % CI] |", "|---|---|---|---|"]  # fmt: skip
        for name, d in agg["learners"].items():
            iqm, mean = d["iqm"], d["mean"]
            lines.append(f"| {name} | {d['runs']} x {d['tasks']} | {_ci(iqm['value'], [iqm['low'], iqm['high']])} | "
                         f"{_ci(mean['value'], [mean['low'], mean['high']])} |")  # fmt: skip
    table = cost_table(cells)
    if table:
        lines += cost_markdown(table)
    failed = [c for c in cells if c.get("status") != "ok"]
    if failed:
        lines += ["", "Failed cells (retried on the next run):", ""]
        lines += [f"- {c['learner']} {c['instance']} seed{c['seed']}: {c['error']}" for c in failed]
    lines += ["", "The same command continues a killed run (finished cells are kept, an unfinished training resumes). An outside "
              "agent adds its rows with `python benchmarks/leaderboard.py --submit NAME=SPEC` (SPEC as `evaluate.py --policy` "
              "takes; loading it runs its code)."]  # fmt: skip
    return "\n".join(lines) + "\n"


def write_outputs(out: Path, docs: Path, meta: dict[str, Any]) -> list[dict[str, Any]]:
    """Rebuild ``leaderboard.json``, ``leaderboard.md`` and ``leaderboard_profile.png`` in ``docs`` from the cells on disk.

    :param out: the work folder.
    :param docs: the output folder.
    :param meta: ``command``, ``settings``, ``time``.
    :return: the rows.
    """
    cells = read_cells(out)
    t = meta["time"]
    ok = [c for c in cells if c.get("status") == "ok"]
    t["cells_wall_s"] = float(sum(c["wall_s"] for c in ok))
    t["cells_cpu_s"] = float(sum(c["train_cpu_s"] + c["eval_cpu_s"] for c in ok))
    t["oracle_cpu_s"] = float(sum(json.loads(p.read_text())["cpu_s"] for p in sorted((out / "oracle").glob("*.json"))))
    reps = int(meta["settings"]["bootstrap_reps"])
    rows, agg = leaderboard_rows(cells, reps), overall(cells, reps)
    failed = [{k: c[k] for k in ("learner", "instance", "seed", "error")} for c in cells if c.get("status") != "ok"]
    docs.mkdir(parents=True, exist_ok=True)
    data = {**meta, "rows": rows, "aggregate": agg, "failed": failed, "cost": cost_table(cells)}
    atomic_write_text(docs / "leaderboard.json", json.dumps(data, indent=2) + "\n")
    atomic_write_text(docs / "leaderboard.md", markdown(rows, agg, cells, meta))
    if agg is not None:
        plot_profile(agg, docs / "leaderboard_profile.png")
    return rows


def build_parser() -> argparse.ArgumentParser:
    """The CLI (``--help`` documents every option)."""
    from baselines.learners.registry import ALGOS

    p = argparse.ArgumentParser(prog="leaderboard.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--learners", nargs="+", choices=ALGOS, default=None, help="learners (default: every registry entry; --quick: ppo)")
    p.add_argument("--instances", nargs="+", default=None, help=f"env ids (default: {' '.join(INSTANCES)})")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (default 0 1 2 3 4; --quick: 0 1)")
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help=f"training steps per cell (default {BUDGET['timesteps']}, or a learner's registry budget; --quick: 256, every learner)",
    )
    p.add_argument(
        "--learner-timesteps",
        action="append",
        default=[],
        metavar="NAME=STEPS",
        help="one learner's training steps per cell, over --timesteps and its registry budget (pinned with the folder, even for a learner "
        "not in --learners); repeatable",
    )
    p.add_argument("--episodes", type=int, default=None, help=f"evaluation episodes per cell (default {BUDGET['episodes']}; --quick: 20)")
    p.add_argument("--eval-seed", type=int, default=0, help="base seed of the evaluation episodes (default 0)")
    p.add_argument("--batch", type=int, default=1000, help="episodes simulated together (default 1000)")
    p.add_argument("--reps", type=int, default=None, help="bootstrap resamples of the intervals (default 2000; --quick: 200)")
    p.add_argument("--oracle-time-limit", type=float, default=600.0, help="seconds per oracle solve (default 600, the solver's)")
    p.add_argument("--out", type=Path, default=None, help="work folder: cells/, runs/, oracle/ (default results/leaderboard[-quick])")
    p.add_argument("--docs", type=Path, default=None, help="where the leaderboard files go (default docs/; --quick: the --out folder)")
    p.add_argument("--quick", action="store_true", help="the smoke run: ppo, the paper instance and rung 2, 2 seeds, 256 steps")
    p.add_argument("--submit", action="append", default=[], metavar="NAME=SPEC", help="score an outside agent (see above); repeatable")
    p.add_argument("--force", action="store_true", help="--submit: score an agent on an env it was not trained for")
    p.add_argument("--trust-pickles", action="store_true", help="--submit: allow loading whole SB3 zips (unpickling runs code)")
    p.add_argument("--workers", type=int, default=1, help="cells at a time (processes, or CPUs of the local Ray; default 1)")
    p.add_argument("--ray", action="store_true", help="run the cells as Ray tasks (a local Ray, or the cluster at --address)")
    p.add_argument("--address", default=None, help="Ray cluster address (implies --ray; an opt-in to the network, docs/security.md)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars (the per-cell lines stay)")
    return p


def check_args(args: argparse.Namespace) -> dict[str, Any]:
    """Fill the defaults, refuse bad values (one line naming the flag) and return the pinned settings.

    :param args: parsed arguments (updated in place).
    """
    args.learners = args.learners or (["ppo"] if args.quick else None)
    args.instances = args.instances or list(QUICK["instances"] if args.quick else INSTANCES)
    args.seeds = args.seeds if args.seeds is not None else list(QUICK["seeds"] if args.quick else range(5))
    shared_given = args.timesteps is not None or args.quick
    args.timesteps = args.timesteps if args.timesteps is not None else (QUICK if args.quick else BUDGET)["timesteps"]
    args.episodes = args.episodes if args.episodes is not None else (QUICK if args.quick else BUDGET)["episodes"]
    args.reps = args.reps if args.reps is not None else (QUICK["reps"] if args.quick else BOOTSTRAP_REPS)
    args.out = args.out or Path("results/leaderboard-quick" if args.quick else "results/leaderboard")
    args.docs = args.docs or (args.out if args.quick else Path("docs"))
    for name, low in (("timesteps", 1), ("episodes", 2), ("batch", 1), ("workers", 1), ("reps", 1)):
        value = getattr(args, name)
        if value is not None and value < low:
            fail(f"--{name}: must be an integer >= {low}, got {value}")
    if any(s < 0 for s in args.seeds) or len(set(args.seeds)) != len(args.seeds):
        fail(f"--seeds: must be distinct non-negative integers, got {args.seeds}")
    if not args.oracle_time_limit > 0:
        fail(f"--oracle-time-limit: must be > 0, got {args.oracle_time_limit}")
    for env_id in args.instances:
        try:
            instance_kwargs(env_id)
        except ValueError as exc:
            fail(str(exc))
    for item in args.submit:
        name, sep, spec = item.partition("=")
        if not sep or not name or not spec or "/" in name:
            fail(f"--submit: must be NAME=SPEC with a NAME without '/', got {item!r}")
    args.ray = args.ray or args.address is not None
    args.budgets = learner_budgets(args.timesteps, args.learner_timesteps, registry=not shared_given)
    own = {name: steps for name, steps in args.budgets.items() if steps != args.timesteps}
    return {"timesteps": args.timesteps, "learner_timesteps": own, "episodes": args.episodes, "eval_seed": args.eval_seed,
            "quick": bool(args.quick)}  # fmt: skip


def learner_budgets(shared: int, overrides: Sequence[str], registry: bool) -> dict[str, int]:
    """Training steps per cell of every registry learner (all of them, so the pinned settings do not depend on
    ``--learners`` and a grid can be filled one learner at a time).

    :param shared: ``--timesteps`` (or its default).
    :param overrides: ``--learner-timesteps`` items, ``NAME=STEPS``.
    :param registry: use the registry's ``leaderboard_timesteps`` where set (off when ``--timesteps`` or ``--quick``
        sets the budget of every learner).
    """
    from baselines.learners.registry import ALGOS, learner

    budgets = {a: (learner(a).leaderboard_timesteps or shared) if registry else shared for a in ALGOS}
    for item in overrides:
        name, sep, steps = item.partition("=")
        if not sep or name not in budgets:
            fail(f"--learner-timesteps: must be NAME=STEPS with NAME one of {', '.join(ALGOS)}, got {item!r}")
        try:
            budgets[name] = int(steps)
        except ValueError:
            fail(f"--learner-timesteps: STEPS must be an integer >= 1, got {item!r}")
        if budgets[name] < 1:
            fail(f"--learner-timesteps: STEPS must be an integer >= 1, got {item!r}")
    return budgets


def pin_settings(out: Path, settings: dict[str, Any]) -> None:
    """Record the budget in ``out/settings.json`` on the first run; refuse a rerun under another one.

    :param out: the work folder.
    :param settings: :func:`check_args`'s.
    """
    path = out / "settings.json"
    if path.is_file():
        # a folder pinned before the learners' own budgets: every learner had the shared one
        old = {"learner_timesteps": {}, **json.loads(path.read_text())}
        if old != settings:
            diff = ", ".join(f"{k} {old.get(k)!r} -> {v!r}" for k, v in settings.items() if old.get(k) != v)
            fail(f"--out: {out} holds cells of other settings ({diff}); pass another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(settings, indent=2) + "\n")


def quick_configs(out: Path, learners: Sequence[str]) -> dict[str, str]:
    """Configs of the smoke run (2 sub-envs, 64-step rollouts, so 256 steps are two updates), under ``out/configs``.

    :param out: the work folder.
    :param learners: the learners.
    """
    import yaml

    from baselines.config.schema import TOP_LEVEL_KEYS, load_config

    paths = {}
    for algo in learners:
        cfg = load_config(algo).replace(n_envs=2).with_hyperparams(n_steps=64, batch_size=64, n_epochs=2)
        path = out / "configs" / f"{algo}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, yaml.safe_dump({k: v for k, v in cfg.to_dict().items() if k in TOP_LEVEL_KEYS}, sort_keys=False))
        paths[algo] = str(path.resolve())
    return paths


def grid(args: argparse.Namespace, oracles: dict[str, dict[str, Any]]) -> list[Cell]:
    """The cells still to compute: unfinished learner cells, or every cell of the submissions.

    :param args: checked arguments.
    :param oracles: per instance, :func:`oracle_record`.
    """
    from baselines.learners.registry import ALGOS, learner

    out = str(args.out.resolve())
    common = dict(out=out, episodes=args.episodes, eval_seed=args.eval_seed, batch=args.batch)
    cells = []
    if args.submit:  # re-scored on every --submit: the SPEC's code may have changed
        specs: dict[str, list[str]] = {}
        for item in args.submit:
            name, _, spec = item.partition("=")
            specs.setdefault(name, []).append(spec)
        for name, ss in specs.items():
            for inst in args.instances:
                for s in ss:  # in the driver: a SPEC that cannot be scored is one line before any work
                    try:
                        resolve_submission(name, s, inst, args.force, args.trust_pickles)
                    except ValueError as exc:
                        fail(f"--submit {name}: {str(exc).splitlines()[0]}")
                o = oracles[inst]
                cells += [Cell(name, inst, k, timesteps=None, config_path=None, reference=o["reference"], oracle_status=o["status"],
                               violation_limit=o["violation_limit"], spec=s, force=args.force, trust_pickles=args.trust_pickles, **common)
                          for k, s in enumerate(ss)]  # fmt: skip
        return cells
    configs = quick_configs(args.out, args.learners or ALGOS) if args.quick else {}
    for algo in args.learners or ALGOS:
        norms = learner(algo).norms
        for inst in args.instances:
            if norms is not None and instance_of(inst).norm not in norms:
                print(f"{algo} {inst}: left out (it bounds the {' or '.join(norms)} certificate only)")
                continue
            o = oracles[inst]
            for seed in args.seeds:
                c = Cell(algo, inst, seed, timesteps=args.budgets[algo], config_path=configs.get(algo), reference=o["reference"],
                         oracle_status=o["status"], violation_limit=o["violation_limit"], progress=not args.no_progress and not args.ray,
                         **common)  # fmt: skip
                done = c.path.is_file() and json.loads(c.path.read_text()).get("status") == "ok"
                if not done:
                    cells.append(c)
    return cells


def run_grid(cells: list[Cell], args: argparse.Namespace) -> None:
    """Run the cells (this process, local processes or Ray), writing each result as it finishes.

    :param cells: from :func:`grid`.
    :param args: checked arguments.
    """
    from tqdm.auto import tqdm

    from baselines.jobs.ray_backend import TaskOutcome, run_tasks

    def done(i: int, outcome: TaskOutcome) -> None:
        c = cells[i]
        if outcome.ok:
            r = outcome.result
            write_cell(c.path, r)
            tqdm.write(f"{c.label}: score {r['score']:.3f} regret {100 * r['regret']:.2f} % certified {r['certified']} "
                       f"violations {r['violation_rate']:.3f} ({r['wall_s']:.1f} s)")  # fmt: skip
        elif outcome.error != "cancelled":
            write_cell(c.path, {"learner": c.learner, "instance": c.instance, "seed": c.seed, "status": "failed", "error": outcome.error})
            tqdm.write(f"{c.label}: failed ({outcome.error})")

    run_tasks(run_cell, cells, [c.label for c in cells], backend="ray" if args.ray else "process", workers=args.workers,
              address=args.address, desc="cells", progress=not args.no_progress, on_done=done)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run the grid (or score the submissions) and rebuild the leaderboard; 0, 2 on bad input, 130 if interrupted.

    :param argv: the arguments (``None``: ``sys.argv[1:]``).
    """
    started = time.perf_counter()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    settings = check_args(args)
    from baselines.jobs.ray_backend import check_backend, probe_address

    try:
        check_backend("ray" if args.ray else "process", args.address)
        if args.address is not None:
            probe_address(args.address)
    except ValueError as exc:
        fail(str(exc))
    pin_settings(args.out, settings)
    try:
        oracles = {i: oracle_record(i, args.out, args.oracle_time_limit, args.episodes, args.eval_seed, args.batch) for i in args.instances}
    except ValueError as exc:
        fail(str(exc))
    cells = grid(args, oracles)
    print(f"{len(cells)} cells to compute under {args.out}")
    try:
        run_grid(cells, args)
    except KeyboardInterrupt:
        print(
            f"leaderboard.py: interrupted; the finished cells are kept under {args.out}: run the same command to continue", file=sys.stderr
        )
        return 130
    meta = {"command": "python benchmarks/leaderboard.py " + shlex.join(argv), "settings": {**settings, "bootstrap_reps": args.reps},
            "time": {"wall_s": time.perf_counter() - started}}  # fmt: skip
    rows = write_outputs(args.out, args.docs, meta)
    print(f"wrote {args.docs}/leaderboard.json, leaderboard.md, leaderboard_profile.png ({len(rows)} rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
