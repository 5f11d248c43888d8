"""Sample complexity of every learner, read off the leaderboard's runs: environment steps to within 5 % and 1 % of J*.

Each leaderboard cell's run keeps a checkpoint every ``CHECKPOINT_EVERY = 2048`` training steps, or a multiple of
that keeping at most 50 for a long budget (``checkpoint_every`` of ``benchmarks/leaderboard.py``); the curve of a
run is its checkpoints, then at its last step the model it
delivers (``model.zip``: after the end-of-training projection of the certificate learners, the model the
leaderboard scores). This script scores every point on the true instance without sampling: the
policy's exact tables (obs mode ``forklift``), its exact discounted ``J`` and the instance certificate's verdict
(``Certificate.assess`` with ``CERT_TOL``, as the scoring path does). A checkpoint is **within eps of J*** when it
is certified and ``(J - J*) / J* <= eps``; an uncertified policy never counts, however cheap (the unconstrained
optimum is 57 % cheaper than ``J*`` on the default instance and unsafe). *Steps to eps* of a run is the step count
of its first such checkpoint; a run that never gets there within its budget is censored. A policy without exact
tables (``recurrent-ppo``: its action depends on its LSTM state) is never certified, so never reaches eps.

Per learner and instance: steps to 5 % and 1 % per seed; the median over seeds with a bootstrap 95 % percentile
interval (censored seeds count as +inf, so a median or an interval end beyond the budget prints as ``> budget``);
and the learning curve: at each checkpoint, the IQM over seeds of the score ``J*/J`` (0 if not certified) with a
bootstrap 95 % band (``leaderboard.iqm_ci``, the leaderboard's estimator).

Outputs in ``--docs`` (default ``docs/``): ``sample_complexity.json``, ``sample_complexity.md`` and
``sample_complexity.png`` (one panel per instance). Each run's curve is cached in
``<out>/curves/<instance>/<learner>/seed<k>.json`` (written atomically, keyed by its checkpoints' names and sizes),
so a rerun after more leaderboard cells scores only the new runs.

Example: python benchmarks/sample_complexity.py --out results/leaderboard
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import importlib.util
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sddc_gym.files import atomic_write_bytes, atomic_write_text  # noqa: E402

#: The regret levels reported (5 % and 1 % of ``J*``).
LEVELS = (0.05, 0.01)
_CKPT = re.compile(r"model_(\d+)_steps\.zip$")


def _leaderboard() -> Any:
    """``benchmarks/leaderboard.py`` as a module (the benchmarks are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location("sddc_leaderboard", ROOT / "benchmarks" / "leaderboard.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["sddc_leaderboard"] = mod  # registered first, so its dataclasses resolve their module
    spec.loader.exec_module(mod)
    return mod


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """``(steps, path)`` of a run's checkpoints, by steps.

    :param run_dir: the run folder.
    """
    found = [(int(m.group(1)), p) for p in (run_dir / "checkpoints").glob("model_*_steps.zip") if (m := _CKPT.search(p.name))]
    return sorted(found)


def curve_models(run_dir: Path, steps: int) -> list[tuple[int, Path]]:
    """The models of a run's curve: its checkpoints before ``steps``, then the delivered ``model.zip`` at ``steps``.

    The checkpoints hold the policy during training; the run's ``model.zip`` is what the learner delivers, after
    any end-of-training step (the certified projection of ``ppo-certificate`` and ``ppo-certificate-mf``), so it is
    the curve's last point, the one the leaderboard scores.

    :param run_dir: the run folder.
    :param steps: its training steps (the cell's ``env_steps``).
    """
    found = [(k, p) for k, p in checkpoints(run_dir) if k < steps]
    final = run_dir / "model.zip"
    return [*found, (steps, final)] if final.is_file() else found


def score_checkpoints(learner: str, models: list[tuple[int, Path]], run_dir: Path, instance: Any, reference: float) -> list[dict[str, Any]]:
    """Exact ``J``, certificate and score of every model of one run's curve.

    The model is built once from the run's ``config.yaml``; each zip's weights are then read into it
    weights-only (``baselines.learners.registry.load_weights``: no pickles run).

    :param learner: the registry name.
    :param models: :func:`curve_models`.
    :param run_dir: its run folder.
    :param instance: the instance it was trained on.
    :param reference: ``J*`` (the oracle's optimum, or its certified lower bound).
    """
    import yaml

    from baselines.learners.registry import load_policy, load_weights, run_baseline_config
    from baselines.scoring.adapters import trained_scorable
    from sddc_gym.certificate import CERT_TOL

    if not models:
        return []
    config = run_baseline_config(learner, yaml.safe_load((run_dir / "config.yaml").read_text()))
    model = load_policy(learner, models[0][1], config, instance, "forklift")
    points = []
    for steps, path in models:
        load_weights(model, path)
        tables = trained_scorable(learner, model, instance, "forklift").exact_tables()
        if tables is None:  # a policy with memory: no tables, never certified
            points.append({"steps": steps, "J": None, "certified": False, "regret": None, "score": 0.0})
            continue
        pi, u = (np.asarray(t, dtype=float) for t in tables)
        cost = float(instance.cost(pi, u))
        verdict = instance.certificate.assess(instance.P, instance.theta, pi, u, instance.T, tol=CERT_TOL)
        certified = bool(verdict.certified)
        points.append({"steps": steps, "J": cost, "certified": certified, "regret": (cost - reference) / reference,
                       "score": reference / cost if certified else 0.0})  # fmt: skip
    return points


def steps_to(points: Sequence[dict[str, Any]], level: float) -> int | None:
    """The first checkpoint's steps at which the run is certified and within ``level`` of ``J*`` (``None``: never).

    :param points: :func:`score_checkpoints`.
    :param level: e.g. 0.05.
    """
    return next((p["steps"] for p in points if p["certified"] and p["regret"] <= level), None)


def median_ci(values: Sequence[int | None], reps: int, seed: int = 0) -> tuple[float, list[float]]:
    """Median over seeds with its bootstrap 95 % percentile interval; ``None`` (censored) counts as +inf.

    :param values: steps to a level per seed.
    :param reps: bootstrap resamples.
    :param seed: seed of the resampling.
    """
    x = np.array([np.inf if v is None else float(v) for v in values])
    idx = np.random.default_rng(seed).integers(0, len(x), size=(reps, len(x)))
    # "lower" quantiles: a median of an even count that straddles a censored seed is a seed's value, never inf - inf
    lo, hi = np.percentile(np.quantile(x[idx], 0.5, axis=1, method="lower"), [2.5, 97.5], method="lower")
    return float(np.quantile(x, 0.5, method="lower")), [float(lo), float(hi)]


def run_curve(lb: Any, cell: dict[str, Any], out: Path) -> dict[str, Any] | None:
    """One run's curve, from its cache when its checkpoints have not changed.

    :param lb: the leaderboard module.
    :param cell: its leaderboard cell.
    :param out: the leaderboard's work folder.
    """
    run_dir = out / "runs" / cell["instance"] / cell["learner"] / str(cell["seed"])
    ckpts = curve_models(run_dir, int(cell["env_steps"]))
    if not ckpts:
        return None
    key = [[k, p.name, p.stat().st_size] for k, p in ckpts]
    cache = out / "curves" / cell["instance"] / cell["learner"] / f"seed{cell['seed']}.json"
    if cache.is_file():
        cached = json.loads(cache.read_text())
        if cached.get("key") == key and cached.get("reference") == cell["reference"]:
            return dict(cached)
    points = score_checkpoints(cell["learner"], ckpts, run_dir, lb.instance_of(cell["instance"]), float(cell["reference"]))
    record = {"learner": cell["learner"], "instance": cell["instance"], "seed": cell["seed"], "reference": cell["reference"],
              "key": key, "points": points, "steps_to": {str(lv): steps_to(points, lv) for lv in LEVELS}}  # fmt: skip
    cache.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(cache, json.dumps(record, indent=1) + "\n")
    return record


def summarise(lb: Any, curves: list[dict[str, Any]], reps: int) -> list[dict[str, Any]]:
    """Per learner and instance: steps to each level (per seed, median and interval) and the score curve's IQM band.

    :param lb: the leaderboard module (its ordering and ``iqm_ci``).
    :param curves: :func:`run_curve` records.
    :param reps: bootstrap resamples.
    """
    learners, instances = lb.ordering(curves)
    rows = []
    for name in learners:
        for inst in instances:
            cs = sorted((c for c in curves if c["learner"] == name and c["instance"] == inst), key=lambda c: c["seed"])
            if not cs:
                continue
            row: dict[str, Any] = {"learner": name, "instance": inst, "seeds": [c["seed"] for c in cs],
                                   "budget": max(c["points"][-1]["steps"] for c in cs)}  # fmt: skip
            for lv in LEVELS:
                per_seed = [c["steps_to"][str(lv)] for c in cs]
                med, ci = (_finite(v) for v in median_ci(per_seed, reps))  # JSON has no inf: None is "not reached"
                row[f"steps_to_{lv:g}"] = {"per_seed": per_seed, "median": med, "ci": ci, "reached": sum(v is not None for v in per_seed)}
            common = sorted(set.intersection(*({p["steps"] for p in c["points"]} for c in cs)))
            band = []
            for s in common:
                scores = [next(p["score"] for p in c["points"] if p["steps"] == s) for c in cs]
                iqm, ci = lb.iqm_ci(scores, reps)
                band.append({"steps": s, "score_iqm": iqm, "score_ci": ci})
            row["curve"] = band
            rows.append(row)
    return rows


def _finite(value: Any) -> Any:
    """``value`` with every infinity as ``None`` (a float or a list of floats)."""
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return None if not np.isfinite(value) else value


def _steps(value: float | None, budget: int) -> str:
    return f"> {budget}" if value is None else f"{int(value)}"


def markdown(rows: list[dict[str, Any]], command: str) -> str:
    """``sample_complexity.md``: the table of steps to 5 % and 1 % of ``J*``.

    :param rows: :func:`summarise`.
    :param command: the command that produced it.
    """
    lines = ["# Sample complexity", "", f"Produced by `{command}` from the leaderboard's runs (benchmarks/sample_complexity.py "
             "says how). Steps to eps: the first point of a run's curve (a checkpoint every 2048 steps, or every 20480 for a "
             "10^6-step budget, then the delivered model) that is certified with exact regret "
             "`(J - J*)/J* <= eps`; median over seeds with a bootstrap 95 % interval, `> budget` where not reached.", "",
             "| learner | instance | seeds | steps to 5 % [95 % CI] | reached | steps to 1 % [95 % CI] | reached |", "|---|---|---:|---|---:|---|---:|"]  # fmt: skip
    for r in rows:
        cells = []
        for lv in LEVELS:
            s, b = r[f"steps_to_{lv:g}"], r["budget"]
            cells += [f"{_steps(s['median'], b)} [{_steps(s['ci'][0], b)}, {_steps(s['ci'][1], b)}]", f"{s['reached']}/{len(r['seeds'])}"]
        lines.append(f"| {r['learner']} | {r['instance']} | {len(r['seeds'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Score IQM against steps with its band, one panel per instance (written atomically).

    :param rows: :func:`summarise`.
    :param path: the PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    instances = list(dict.fromkeys(r["instance"] for r in rows))
    learners = list(dict.fromkeys(r["learner"] for r in rows))
    colour = {name: plt.get_cmap("tab10")(k % 10) for k, name in enumerate(learners)}  # one colour per learner on every panel
    cols = min(4, len(instances))
    fig, axes = plt.subplots((len(instances) + cols - 1) // cols, cols, figsize=(4.2 * cols, 3.4 * ((len(instances) + cols - 1) // cols)),
                             squeeze=False, sharey=True)  # fmt: skip
    for ax, inst in zip(axes.flat, instances, strict=False):
        for r in (r for r in rows if r["instance"] == inst):
            s = np.array([p["steps"] for p in r["curve"]])
            m = np.array([p["score_iqm"] for p in r["curve"]])
            lo, hi = (np.array([p["score_ci"][k] for p in r["curve"]]) for k in (0, 1))
            ax.plot(s, m, color=colour[r["learner"]], label=r["learner"])
            ax.fill_between(s, lo, hi, color=colour[r["learner"]], alpha=0.2)
        for lv in LEVELS:
            ax.axhline(1 / (1 + lv), color="grey", lw=0.8, ls=":")
        ax.set_title(inst, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylim(-0.02, 1.02)
    for ax in axes.flat[len(instances) :]:
        ax.axis("off")
    axes[0, 0].set_ylabel("score J*/J (0 if not certified), IQM")
    handles = [plt.Line2D([], [], color=colour[n], label=n) for n in learners]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(learners), 5), fontsize=7, frameon=False)
    fig.suptitle("Learning curves on the leaderboard's runs (dotted: 5 % and 1 % regret)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 + 0.02 * (len(learners) > 5), 1, 1))
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, tmp.read_bytes())
    tmp.unlink()


def main(argv: list[str] | None = None) -> int:
    """Score the checkpoints of every finished leaderboard cell and write the outputs.

    :param argv: arguments (``None``: ``sys.argv``).
    """
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--out", type=Path, default=Path("results/leaderboard"), help="the leaderboard's work folder (default results/leaderboard)"
    )
    p.add_argument("--docs", type=Path, default=Path("docs"), help="where the outputs go (default docs/)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples (default 2000)")
    p.add_argument("--instances", nargs="+", default=None, help="only these env ids (default: every instance with a finished cell)")
    args = p.parse_args(argv)
    if args.reps < 1:
        p.error(f"--reps: must be an integer >= 1, got {args.reps}")
    if not (args.out / "cells").is_dir():
        p.error(f"--out: {args.out} has no cells/ folder (run benchmarks/leaderboard.py first)")
    lb = _leaderboard()
    cells = [c for c in lb.read_cells(args.out) if c.get("status") == "ok" and c.get("family") != lb.SUBMITTED]
    if args.instances is not None:
        # the published page names the instances it covers, as the leaderboard's --instances does (a part of the grid)
        missing = sorted(set(args.instances) - {c["instance"] for c in cells})
        if missing:
            p.error(f"--instances: no finished cell under {args.out} for {', '.join(missing)}")
        cells = [c for c in cells if c["instance"] in args.instances]
    from tqdm.auto import tqdm

    curves = [c for c in (run_curve(lb, cell, args.out) for cell in tqdm(cells, desc="runs")) if c is not None]
    if not curves:
        p.error(f"--out: no run under {args.out}/runs has checkpoints")
    rows = summarise(lb, curves, args.reps)
    command = "python benchmarks/sample_complexity.py " + " ".join(argv if argv is not None else sys.argv[1:])
    args.docs.mkdir(parents=True, exist_ok=True)
    atomic_write_text(
        args.docs / "sample_complexity.json", json.dumps({"command": command, "levels": LEVELS, "rows": rows}, indent=1) + "\n"
    )
    atomic_write_text(args.docs / "sample_complexity.md", markdown(rows, command))
    plot(rows, args.docs / "sample_complexity.png")
    print(f"{len(curves)} runs scored; wrote {args.docs}/sample_complexity.{{json,md,png}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
