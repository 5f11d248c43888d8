"""Score every run and the reference policies on the same episodes (what ``evaluate.py`` calls)."""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from .cli import check_writable
from .envs import certifiable, check_obs_mode, make_instance
from .evaluation import RunJob, score, score_run_job
from .ray_backend import TaskOutcome, check_backend, run_tasks
from .references import build_references
from .report import plot_costs, plot_learning_curves, write_csv, write_json
from .runs import find_runs


def evaluate_all(
    runs_dir: str | Path | None,
    out: str | Path,
    T: float | None = None,
    obs_mode: str = "forklift",
    episodes: int = 1000,
    seed: int = 0,
    curve_episodes: int = 200,
    batch: int = 1000,
    progress: bool = True,
    constants: str = "default",
    profile: str = "proven",
    norm: str | None = None,
    backend: str = "process",
    address: str | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Evaluate, write ``summary.json``, ``summary.csv``, ``costs.png`` and ``learning_curves.png``.

    The references are scored here; every run (its row and learning curve) is one
    :func:`~baselines.evaluation.score_run_job` task on ``backend`` (in this process, one after the
    other, when ``backend == "process"`` and ``workers == 1``). Same seeds on every backend, so the
    same numbers; rows and curves keep the runs' order.

    :param runs_dir: ``train.py``'s output folder (missing/empty: references only).
    :param out: output folder.
    :param T: transmission interval (``None``: the profile's).
    :param obs_mode: observation mode of the reference policies (runs use their own).
    :param episodes: Monte Carlo episodes per policy.
    :param seed: base seed of the episodes.
    :param curve_episodes: episodes per checkpoint for the learning curves (0: no curves).
    :param batch: episodes simulated together.
    :param progress: show progress bars.
    :param constants: certificate constants, ``"default"`` (the profile's) or ``"estimated"``.
    :param profile: certificate profile, ``"proven"`` (default) or ``"paper"``.
    :param norm: certificate norm (``None``: the profile's).
    :param backend: where the runs are scored, ``"process"`` or ``"ray"`` (see :func:`~baselines.ray_backend.run_tasks`).
    :param address: Ray cluster address (``None``: a local Ray); only with ``"ray"``.
    :param workers: runs scored at a time (processes, or CPUs of the local Ray).
    :return: the summary object (``problems``: one line per run that could not be scored; ``complete``:
        false in the incremental ``summary.json`` written after every policy).
    """
    started = time.perf_counter()
    check_obs_mode(obs_mode)
    check_backend(backend, address)
    out = Path(out)
    check_writable(out)
    instance = make_instance(T, constants, profile, norm)
    T_eval = float(instance.T)
    ok, T_max = certifiable(instance)
    if not ok:
        warnings.warn(
            f"T = {T_eval:g} s: the {profile} certificate certifies no policy (largest certifiable T {T_max:.6g} s); no oracle, certified is false for all",
            stacklevel=2,
        )
    refs = build_references(instance)
    oracle_cost = refs.oracle_cost
    ref_rows: list[dict[str, Any]] = []
    problems: list[str] = []
    runs = find_runs(runs_dir, problems)
    jobs: list[RunJob] = []
    for run in runs:
        if abs(float(run.config.get("T", T_eval)) - T_eval) > 1e-12:
            warnings.warn(f"{run.name}: trained at T={run.config.get('T')}, evaluated at T={T_eval}", stacklevel=2)
        trained = (run.config.get("profile", "paper"), run.config.get("norm", "aggregated"))  # runs from before profiles: the paper's
        if trained != (profile, instance.norm):
            warnings.warn(
                f"{run.name}: trained under profile {trained[0]} / norm {trained[1]}, evaluated under {profile} / {instance.norm}",
                stacklevel=2,
            )
        extra = {
            "kind": "run",
            "algo": run.algo,
            "seed": run.seed,
            "obs_mode": run.obs_mode,
            "status": run.status,
            "model": run.model_path.name,
        }
        jobs.append(
            RunJob(
                name=run.name,
                algo=run.algo,
                model_path=str(run.model_path.resolve()),
                obs_mode=run.obs_mode,
                extra=extra,
                checkpoints=tuple((int(n), str(p.resolve())) for n, p in run.checkpoints()),
                T=T,
                constants=constants,
                profile=profile,
                norm=norm,
                oracle_cost=oracle_cost,
                episodes=episodes,
                seed=seed,
                batch=batch,
                curve_episodes=curve_episodes,
            )
        )
    outcomes: dict[int, TaskOutcome] = {}

    def summary_now(done: bool) -> dict[str, Any]:
        # the runs in their own order, whatever order the tasks finished in; checkpoint problems last
        rows, curves, run_problems, later = list(ref_rows), {}, [], []
        for i, job in enumerate(jobs):
            o = outcomes.get(i)
            if o is None:
                continue
            if not o.ok:
                run_problems.append(f"{job.name}: skipped, scoring failed ({o.error})")
            elif o.result["row"] is None:
                run_problems.extend(o.result["problems"])
            else:
                rows.append(o.result["row"])
                later.extend(o.result["problems"])
                if o.result["curve"] is not None:
                    curves[job.name] = o.result["curve"]
        return {
            "profile": profile,
            "norm": instance.norm,
            "T": T_eval,
            "r_safe": float(instance.r_safe),
            "threshold": float(instance.threshold),
            "bound_level": instance.bound_level,
            "sound": bool(instance.certificate.sound),
            "constants": constants,
            "certifiable": bool(ok),
            "largest_certifiable_T": float(T_max),
            "xi": float(instance.xi),
            "oracle_cost": oracle_cost,
            "alpha": float(instance.alpha),
            "episodes": int(episodes),
            "seed": int(seed),
            "obs_mode": obs_mode,
            "policies": rows,
            "learning_curves": curves,
            "problems": problems + run_problems + later,
            "complete": done,
            "seconds": time.perf_counter() - started,
        }

    for pol in tqdm(refs.policies, desc="evaluate", disable=not progress, leave=False):
        ref_rows.append(score(pol, instance, oracle_cost, obs_mode, episodes, seed, batch, extra={"kind": "reference"}).to_dict())
        write_json(summary_now(False), out / "summary.json")  # incremental: a crash keeps the rows so far

    def run_done(i: int, outcome: TaskOutcome) -> None:
        outcomes[i] = outcome
        write_json(summary_now(False), out / "summary.json")

    run_tasks(
        score_run_job,
        jobs,
        [j.name for j in jobs],
        backend=backend,
        workers=workers,
        address=address,
        desc="evaluate runs",
        progress=progress,
        on_done=run_done,
    )
    summary = summary_now(True)
    write_json(summary, out / "summary.json")
    write_csv(summary, out / "summary.csv")
    plot_costs(summary, out / "costs.png")
    if summary["learning_curves"]:
        plot_learning_curves(summary, out / "learning_curves.png")
    return summary
