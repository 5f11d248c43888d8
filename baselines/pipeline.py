"""Score every run and the reference policies on the same episodes (what ``evaluate.py`` calls)."""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from .envs import certifiable, check_obs_mode, make_instance
from .evaluation import SB3Scorable, monte_carlo_cost, score
from .references import build_references
from .registry import load_model
from .report import plot_costs, plot_learning_curves, write_csv, write_json
from .runs import find_runs


def check_writable(out: Path) -> None:
    """Create ``out`` and check a file can be written there, before any work.

    :param out: the output folder.
    :raises ValueError: one line naming ``--out``.
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out: {out} is not writable ({exc.strerror or type(exc).__name__})") from None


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
) -> dict[str, Any]:
    """Evaluate, write ``summary.json``, ``summary.csv``, ``costs.png`` and ``learning_curves.png``.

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
    :return: the summary object (``problems``: one line per run that could not be scored; ``complete``:
        false in the incremental ``summary.json`` written after every policy).
    """
    started = time.perf_counter()
    check_obs_mode(obs_mode)
    out = Path(out)
    check_writable(out)
    instance = make_instance(T, constants, profile, norm)
    T = float(instance.T)
    ok, T_max = certifiable(instance)
    if not ok:
        warnings.warn(
            f"T = {T:g} s: the {profile} certificate certifies no policy (largest certifiable T {T_max:.6g} s); no oracle, certified is false for all",
            stacklevel=2,
        )
    refs = build_references(instance)
    oracle_cost = refs.oracle_cost
    rows: list[dict[str, Any]] = []
    problems: list[str] = []
    runs = find_runs(runs_dir, problems)
    todo: list[tuple[Any, str, dict[str, Any]]] = [(p, obs_mode, {"kind": "reference"}) for p in refs.policies]
    scorable = []
    for run in runs:
        if abs(float(run.config.get("T", T)) - T) > 1e-12:
            warnings.warn(f"{run.name}: trained at T={run.config.get('T')}, evaluated at T={T}", stacklevel=2)
        trained = (run.config.get("profile", "paper"), run.config.get("norm", "aggregated"))  # runs from before profiles: the paper's
        if trained != (profile, instance.norm):
            warnings.warn(
                f"{run.name}: trained under profile {trained[0]} / norm {trained[1]}, evaluated under {profile} / {instance.norm}",
                stacklevel=2,
            )
        try:
            model = load_model(run.algo, run.model_path)
        except Exception as exc:  # noqa: BLE001 - a corrupt or foreign zip must not stop the others
            problems.append(
                f"{run.name}: skipped, cannot load {run.model_path.name} ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
            )
            continue
        extra = {
            "kind": "run",
            "algo": run.algo,
            "seed": run.seed,
            "obs_mode": run.obs_mode,
            "status": run.status,
            "model": run.model_path.name,
        }
        todo.append((SB3Scorable(run.name, model, instance.n_states, run.obs_mode), run.obs_mode, extra))
        scorable.append(run)
    curves: dict[str, Any] = {}

    def summary_now(done: bool) -> dict[str, Any]:
        return {
            "profile": profile,
            "norm": instance.norm,
            "T": T,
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
            "problems": problems,
            "complete": done,
            "seconds": time.perf_counter() - started,
        }

    for pol, mode, extra in tqdm(todo, desc="evaluate", disable=not progress, leave=False):
        rows.append(score(pol, instance, oracle_cost, mode, episodes, seed, batch, extra=extra).to_dict())
        write_json(summary_now(False), out / "summary.json")  # incremental: a crash keeps the rows so far
    if curve_episodes > 0:
        for run in tqdm(scorable, desc="learning curves", disable=not progress, leave=False):
            ts, means, halves = [], [], []
            for steps, path in run.checkpoints():
                try:
                    ckpt_model = load_model(run.algo, path)
                except Exception as exc:  # noqa: BLE001
                    problems.append(f"{run.name}: checkpoint {path.name} skipped ({type(exc).__name__})")
                    continue
                m, h = monte_carlo_cost(
                    SB3Scorable(run.name, ckpt_model, instance.n_states, run.obs_mode), instance, run.obs_mode, curve_episodes, seed, batch
                )
                ts.append(steps)
                means.append(m)
                halves.append(h)
            if ts:
                curves[run.name] = {"timesteps": ts, "cost_mean": means, "cost_ci95": halves}
    summary = summary_now(True)
    write_json(summary, out / "summary.json")
    write_csv(summary, out / "summary.csv")
    plot_costs(summary, out / "costs.png")
    if curves:
        plot_learning_curves(summary, out / "learning_curves.png")
    return summary
