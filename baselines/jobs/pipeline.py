"""Score every run and the reference policies on the same episodes (what ``evaluate.py`` calls).

Split like SB3's ``collect_rollouts`` / ``train``: :func:`discover_jobs` turns the runs on disk into
scoring tasks (:func:`run_job`, scored by :func:`~baselines.scoring.evaluation.score_run_job`),
:class:`SummaryWriter` folds the outcomes into the summary table (rewritten after every policy, so a
crash keeps the rows so far) and :func:`evaluate_all` wires them together and writes the final files.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from sddc_gym.model import CodesignInstance

from ..cli import check_writable
from ..config.envs import certifiable, check_obs_mode
from ..scoring.adapters import PolicyJob, score_policy_job
from ..scoring.aggregate import add_scores, plot_performance_profile
from ..scoring.envs import env_instance
from ..scoring.evaluation import RunJob, score, score_run_job
from ..scoring.outside import PolicySpec
from ..scoring.references import References, build_references
from ..scoring.report import curve_bands, plot_costs, plot_learning_curves, write_csv, write_json
from ..scoring.resolve import find_run
from .ray_backend import TaskOutcome, check_backend, run_tasks
from .runs import Run, find_runs


def warn_if_uncertifiable(instance: CodesignInstance, profile: str) -> tuple[bool, float]:
    """Warn when the certificate certifies no policy at the instance's ``T``.

    :param instance: the evaluation instance.
    :param profile: its certificate profile (for the message).
    :return: ``(certifiable, largest certifiable T)``.
    """
    ok, T_max = certifiable(instance)
    if not ok:
        warnings.warn(
            f"T = {float(instance.T):g} s: the {profile} certificate certifies no policy (largest certifiable T {T_max:.6g} s); no oracle, certified is false for all",
            stacklevel=3,
        )
    return ok, T_max


def mismatches(run: Run, instance: CodesignInstance, profile: str) -> list[str]:
    """Why a run's training setting differs from the evaluation's (``T``, profile, norm); empty if it does not.

    :param run: a run found on disk.
    :param instance: the evaluation instance.
    :param profile: the evaluation certificate profile.
    """
    out = []
    T_eval = float(instance.T)
    if abs(float(run.config.get("T", T_eval)) - T_eval) > 1e-12:
        out.append(f"{run.name}: trained at T={run.config.get('T')}, evaluated at T={T_eval}")
    trained = (run.config.get("profile", "paper"), run.config.get("norm", "aggregated"))  # runs from before profiles: the paper's
    if trained != (profile, instance.norm):
        out.append(f"{run.name}: trained under profile {trained[0]} / norm {trained[1]}, evaluated under {profile} / {instance.norm}")
    return out


def run_job(run: Run, **scoring: Any) -> RunJob:
    """The scoring task of one run.

    :param run: a run found on disk.
    :param scoring: the remaining :class:`~baselines.scoring.evaluation.RunJob` fields (``T``, ``constants``,
        ``profile``, ``norm``, ``oracle_cost``, ``episodes``, ``seed``, ``batch``, ``curve_episodes``).
    """
    extra = {
        "kind": "run",
        "algo": run.algo,
        "seed": run.seed,
        "obs_mode": run.obs_mode,
        "status": run.status,
        "model": run.model_path.name,
    }
    return RunJob(
        name=run.name,
        algo=run.algo,
        model_path=str(run.model_path.resolve()),
        obs_mode=run.obs_mode,
        extra=extra,
        checkpoints=tuple((int(n), str(p.resolve())) for n, p in run.checkpoints()),
        run_config=dict(run.config),
        **scoring,
    )


def discover_jobs(runs_dir: str | Path | None, instance: CodesignInstance, problems: list[str], **scoring: Any) -> list[RunJob]:
    """The scoring tasks of the runs in ``runs_dir``, in their order; warns about runs trained under another setting.

    :param runs_dir: ``train.py``'s output folder (missing/empty: no runs).
    :param instance: the evaluation instance.
    :param problems: runs that cannot be loaded are appended here.
    :param scoring: the :class:`~baselines.scoring.evaluation.RunJob` scoring fields (``profile`` among them).
    """
    jobs = []
    for run in find_runs(runs_dir, problems):
        for message in mismatches(run, instance, scoring["profile"]):
            warnings.warn(message, stacklevel=3)  # points at evaluate_all's caller
        jobs.append(run_job(run, **scoring))
    return jobs


def score_job(job: RunJob | PolicyJob) -> dict[str, Any]:
    """The task of one input: a run (:func:`~baselines.scoring.evaluation.score_run_job`) or an outside policy
    (:func:`~baselines.scoring.adapters.score_policy_job`).

    :param job: the task.
    """
    return score_policy_job(job) if isinstance(job, PolicyJob) else score_run_job(job)


def policy_jobs(policies: Sequence[tuple[PolicySpec, str]], taken: set[str], **scoring: Any) -> list[RunJob | PolicyJob]:
    """The tasks of the ``--policy`` inputs: a ``train.py`` run is a run task under its ``NAME``, the rest policy tasks.

    :param policies: ``(spec, obs mode)`` from :func:`~baselines.scoring.resolve.resolve_policy`.
    :param taken: report names already used (references, runs); a ``NAME`` among them is an error.
    :param scoring: the :class:`~baselines.scoring.evaluation.RunJob` scoring fields.
    :raises ValueError: a name used twice (one line).
    """
    jobs: list[RunJob | PolicyJob] = []
    for spec, obs_mode in policies:
        if spec.name in taken:
            raise ValueError(f"--policy {spec.name}: the name is used twice (a reference policy, a run or another --policy)")
        taken.add(spec.name)
        if spec.kind == "run":
            job = run_job(find_run(Path(spec.target)), **scoring)
            jobs.append(replace(job, name=spec.name, extra={**job.extra, "kind": "run", "policy": spec.name}))
            continue
        keys = ("env_id", "T", "constants", "profile", "norm", "oracle_cost", "episodes", "seed", "batch")
        jobs.append(PolicyJob(name=spec.name, spec=spec, obs_mode=obs_mode, extra=dict(spec.extra),
                              curve_episodes=scoring.get("curve_episodes", 0), **{k: scoring[k] for k in keys}))  # fmt: skip
    return jobs


class SummaryWriter:
    """The summary table, built from the reference rows and the run outcomes so far.

    :param out: output folder (``summary.json`` is rewritten there by :meth:`write`).
    :param header: the summary's fixed fields (instance, settings), in output order.
    :param jobs: the run and ``--policy`` tasks, in the runs' order then the inputs'.
    :param problems: problems found before scoring (runs that could not be loaded).
    :param started: ``time.perf_counter()`` at the start of the evaluation (``seconds`` counts from it).
    """

    def __init__(self, out: Path, header: dict[str, Any], jobs: Sequence[RunJob | PolicyJob], problems: list[str], started: float) -> None:
        self.out = out
        self.header = header
        self.jobs = jobs
        self.problems = problems
        self.ref_rows: list[dict[str, Any]] = []
        self.outcomes: dict[int, TaskOutcome] = {}
        self.started = started

    def summary(self, done: bool) -> dict[str, Any]:
        """The summary object now: the runs in their own order whatever order the tasks finished in,
        checkpoint problems last.

        :param done: every task has finished (``complete``).
        """
        rows, curves, run_problems, later = list(self.ref_rows), {}, [], []
        for i, job in enumerate(self.jobs):
            o = self.outcomes.get(i)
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
            **self.header,
            "policies": rows,
            "learning_curves": curves,
            "problems": self.problems + run_problems + later,
            "complete": done,
            "seconds": time.perf_counter() - self.started,
        }

    def write(self, done: bool = False) -> dict[str, Any]:
        """Write ``summary.json`` (incremental while ``done`` is false) and return the summary.

        :param done: every task has finished.
        """
        summary = self.summary(done)
        write_json(summary, self.out / "summary.json")
        return summary

    def add_reference(self, row: dict[str, Any]) -> None:
        """Record a reference policy's row and rewrite the summary.

        :param row: the policy's :meth:`~baselines.scoring.evaluation.PolicyScore.to_dict`.
        """
        self.ref_rows.append(row)
        self.write()

    def run_done(self, i: int, outcome: TaskOutcome) -> None:
        """Record run task ``i``'s outcome and rewrite the summary (``run_tasks``'s ``on_done``).

        :param i: index into :attr:`jobs`.
        :param outcome: the task's outcome.
        """
        self.outcomes[i] = outcome
        self.write()


def summary_header(instance: CodesignInstance, refs: References, profile: str, constants: str, **settings: Any) -> dict[str, Any]:
    """The summary's fixed fields, in output order.

    :param instance: the evaluation instance.
    :param refs: the reference policies (for the oracle cost).
    :param profile: certificate profile.
    :param constants: certificate constants.
    :param settings: ``certifiable``, ``largest_certifiable_T``, ``episodes``, ``seed``, ``obs_mode``, ``env_id``.
    """
    return {
        "env_id": settings.get("env_id"),
        "profile": profile,
        "norm": instance.norm,
        "T": float(instance.T),
        "r_safe": float(instance.r_safe),
        "threshold": float(instance.threshold),
        "bound_level": instance.bound_level,
        "sound": bool(instance.certificate.sound),
        "constants": constants,
        "certifiable": bool(settings["certifiable"]),
        "largest_certifiable_T": float(settings["largest_certifiable_T"]),
        "xi": float(instance.xi),
        "oracle_cost": refs.oracle_cost,
        "alpha": float(instance.alpha),
        "episodes": int(settings["episodes"]),
        "seed": int(settings["seed"]),
        "obs_mode": settings["obs_mode"],
    }


def write_outputs(summary: dict[str, Any], out: Path, plots: bool = True) -> None:
    """Write the final ``summary.json`` (with the scores and the learning curves' bands), ``summary.csv``, ``costs.png``
    and (with curves) ``learning_curves.png``.

    :param summary: the complete summary.
    :param out: output folder.
    :param plots: draw the PNG figures (``False``: only ``summary.json`` and ``summary.csv``, the same numbers).
    """
    add_scores(summary)  # the headline score and its aggregate (docs/benchmark.md)
    summary["learning_curve_bands"] = curve_bands(summary)
    write_json(summary, out / "summary.json")
    write_csv(summary, out / "summary.csv")
    if not plots:
        return
    plot_performance_profile(summary, out / "performance_profile.png")
    plot_costs(summary, out / "costs.png")
    if summary["learning_curves"]:
        plot_learning_curves(summary, out / "learning_curves.png")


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
    trust_pickles: bool = False,
    env_id: str | None = None,
    policies: Sequence[tuple[PolicySpec, str]] = (),
    plots: bool = True,
) -> dict[str, Any]:
    """Evaluate, write ``summary.json``, ``summary.csv``, ``costs.png`` and ``learning_curves.png``.

    The references are scored here; every run (its row and learning curve) is one
    :func:`~baselines.scoring.evaluation.score_run_job` task on ``backend`` (in this process, one after the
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
    :param profile: certificate profile, ``"proven"`` (default), ``"proven-emulation"`` or ``"paper"``.
    :param norm: certificate norm (``None``: the profile's).
    :param backend: where the runs are scored, ``"process"`` or ``"ray"`` (see :func:`~baselines.jobs.ray_backend.run_tasks`).
    :param address: Ray cluster address (``None``: a local Ray); only with ``"ray"``.
    :param workers: runs scored at a time (processes, or CPUs of the local Ray).
    :param trust_pickles: load the runs' zips with SB3's ``load`` (unpickles objects: can run code); by
        default each policy is rebuilt from its run's ``config.yaml`` and only its weights are read.
    :param env_id: the env scored on (:mod:`baselines.scoring.envs`; ``None``: the paper instance under ``profile``).
    :param policies: the resolved ``--policy`` inputs, ``(spec, obs mode)`` (:func:`~baselines.scoring.resolve.resolve_policy`).
    :param plots: draw the PNG figures (``False``: ``summary.json`` and ``summary.csv`` only).
    :return: the summary object (``problems``: one line per run that could not be scored; ``complete``:
        false in the incremental ``summary.json`` written after every policy).
    """
    started = time.perf_counter()
    check_obs_mode(obs_mode)
    check_backend(backend, address)
    out = Path(out)
    check_writable(out)
    instance = env_instance(env_id, T, constants, profile, norm)
    ok, T_max = warn_if_uncertifiable(instance, profile)
    refs = build_references(instance)
    problems: list[str] = []
    scoring = dict(
        profile=profile,
        T=T,
        constants=constants,
        norm=norm,
        oracle_cost=refs.oracle_cost,
        episodes=episodes,
        seed=seed,
        batch=batch,
        curve_episodes=curve_episodes,
        trust_pickles=trust_pickles,
        env_id=env_id,
    )
    jobs: list[RunJob | PolicyJob] = list(discover_jobs(runs_dir, instance, problems, **scoring))
    jobs += policy_jobs(policies, {p.name for p in refs.policies} | {j.name for j in jobs}, **scoring)
    settings = dict(certifiable=ok, largest_certifiable_T=T_max, episodes=episodes, seed=seed, obs_mode=obs_mode, env_id=env_id)
    header = summary_header(instance, refs, profile, constants, **settings)
    writer = SummaryWriter(out, header, jobs, problems, started)
    for pol in tqdm(refs.policies, desc="evaluate", disable=not progress, leave=False):
        writer.add_reference(score(pol, instance, refs.oracle_cost, obs_mode, episodes, seed, batch, extra={"kind": "reference"}).to_dict())
    run_tasks(
        score_job,
        jobs,
        [j.name for j in jobs],
        backend=backend,
        workers=workers,
        address=address,
        desc="evaluate runs",
        progress=progress,
        on_done=writer.run_done,
    )
    summary = writer.summary(True)
    write_outputs(summary, out, plots)
    return summary
