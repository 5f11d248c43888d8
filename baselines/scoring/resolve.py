"""Resolve every ``--policy NAME=SPEC`` before any scoring: a :class:`~.outside.PolicySpec` or one line saying why not.

What each SPEC kind is, and how it is detected: :mod:`.outside`. The env a policy was trained on is compared with
the evaluation's: an RL Zoo folder names its env id, a ``train.py`` run its profile (the arm-forklift id of
that profile) and ``T``; a zip's observation and action spaces must fit the env. A different env id or ``T``
is an error unless ``force``; spaces that do not fit are an error always (the policy cannot act).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sddc_gym.model import CodesignInstance

from .envs import profile_env_id
from .outside import (
    CALLABLE_SPEC,
    TRUST,
    PolicySpec,
    algorithm_class,
    canonical_algo,
    check_spaces,
    detect_algo,
    zip_data,
    zoo_config,
    zoo_experiment,
    zoo_model,
)


@dataclass(frozen=True)
class Resolution:
    """The settings every input is resolved against.

    :param env_id: the evaluation env id.
    :param instance: its instance.
    :param obs_mode: ``--obs-mode`` (a callable's, unless it has an ``obs_mode`` attribute).
    :param algo: ``--algo`` (``None``: detected).
    :param force: score a policy on an env it was not trained for.
    :param trust_pickles: allow loading whole SB3 zips (unpickling).
    """

    env_id: str
    instance: CodesignInstance
    obs_mode: str
    algo: str | None = None
    force: bool = False
    trust_pickles: bool = False


def _other_env(name: str, trained: str, how: str, res: Resolution) -> None:
    if trained != res.env_id and not res.force:
        raise ValueError(f"{name}: trained on {trained} ({how}), evaluated on {res.env_id}; pass --force to score it anyway")


def _zip_spec(name: str, path: Path, res: Resolution, kind: str = "zip", hint: str | None = None, **fields: Any) -> tuple[PolicySpec, str]:
    data = zip_data(path)
    given = res.algo or hint
    algo = canonical_algo(given) if given else detect_algo(data, path.name)
    algorithm_class(algo)  # installed?
    inst = res.instance
    obs_mode = check_spaces(data, path.name, inst.n_states, inst.n_actions, inst.n_levels)
    if not res.trust_pickles:
        raise ValueError(f"{path.name}: an SB3 zip of {algo}: {TRUST}")
    extra = {"kind": kind, "algo": algo, "obs_mode": obs_mode, "model": str(path)}
    return PolicySpec(name, kind, str(path.resolve()), algo=algo, extra=extra, **fields), obs_mode


def _zoo_spec(name: str, folder: Path, res: Resolution) -> tuple[PolicySpec, str]:
    exp = zoo_experiment(folder, res.env_id, res.algo)
    if exp is None:
        found = sorted({p.name for p in folder.glob("*/*_*") if p.is_dir()})
        raise ValueError(f"{folder}: no RL Zoo experiment for {res.env_id} (found {', '.join(found) or 'none'}); pick the env with --env")
    env_name = exp.name.rsplit("_", 1)[0]
    _other_env(name, env_name, "its RL Zoo folder", res)
    model = zoo_model(exp, env_name)
    if model is None:
        raise ValueError(f"{exp}: no {env_name}.zip, best_model.zip or rl_model_<steps>_steps.zip")
    config = zoo_config(exp / env_name / "config.yml")
    for key in ("env_wrapper", "frame_stack"):
        if config.get(key):
            raise ValueError(f"{exp}: config.yml sets {key}, which evaluate.py does not apply (it scores the bare env)")
    normalize = None
    if config.get("normalize"):
        pkl = exp / env_name / "vecnormalize.pkl"
        if not pkl.is_file():
            raise ValueError(f"{exp}: config.yml sets normalize but {pkl.name} is missing")
        normalize = str(pkl.resolve())
    hint = exp.parent.name if exp.parent != exp else None  # RL Zoo's algorithm folder
    try:
        canonical_algo(hint or "")
    except ValueError:
        hint = None  # not a zoo algorithm name: read the zip
    spec, obs_mode = _zip_spec(name, model, res, kind="zoo", hint=hint, trained_env=env_name, normalize=normalize)
    spec.extra.update(trained_env=env_name, zoo_experiment=str(exp))
    return spec, obs_mode


def find_run(folder: Path) -> Any:
    """The :class:`~baselines.jobs.runs.Run` in a ``train.py`` run folder ``<out>/<algo>/<seed>``.

    :param folder: the folder (holding ``config.yaml``).
    :raises ValueError: not a scorable run (one line, the reason :func:`~baselines.jobs.runs.find_runs` gives).
    """
    from ..jobs.runs import find_runs

    problems: list[str] = []
    folder = folder.resolve()
    for run in find_runs(folder.parent.parent, problems):
        if run.path.resolve() == folder:
            return run
    mine = [p for p in problems if p.startswith(f"{folder.parent.name}/{folder.name}:")]
    if mine:
        raise ValueError(mine[0])
    raise ValueError(f"{folder}: not a train.py run folder (<out>/<algo>/<seed> of a known baseline with config.yaml)")


def _run_spec(name: str, folder: Path, res: Resolution) -> tuple[PolicySpec, str]:
    run = find_run(folder)
    trained = profile_env_id(str(run.config.get("profile", "paper")))  # runs from before profiles: the paper's
    _other_env(name, trained, f"its config.yaml: profile {run.config.get('profile', 'paper')}", res)
    T_run, T_eval = float(run.config.get("T", res.instance.T)), float(res.instance.T)
    if abs(T_run - T_eval) > 1e-12 and not res.force:
        raise ValueError(
            f"{name}: trained at T={T_run:g} s (its config.yaml), evaluated at T={T_eval:g} s; pass --force to score it anyway"
        )
    spec = PolicySpec(name, "run", str(run.path.resolve()), algo=run.algo, trained_env=trained)
    return spec, run.obs_mode


def _callable_spec(name: str, target: str, res: Resolution) -> tuple[PolicySpec, str]:
    from .adapters import load_callable

    obj = load_callable(target)  # imports the user's module: it named it
    obs_mode = str(getattr(obj, "obs_mode", res.obs_mode))
    if obs_mode not in ("forklift", "full"):
        raise ValueError(f"{target}: obs_mode must be forklift or full, got {obs_mode!r}")
    return PolicySpec(name, "callable", target, extra={"kind": "callable", "callable": target, "obs_mode": obs_mode}), obs_mode


def resolve_policy(name: str, spec: str, res: Resolution) -> tuple[PolicySpec, str]:
    """Classify and check one ``--policy`` input (order of detection: :mod:`.outside`).

    :param name: ``NAME``.
    :param spec: ``SPEC``.
    :param res: the evaluation's settings.
    :return: ``(spec, obs mode it is fed)``.
    :raises ValueError: why it cannot be scored (one line).
    """
    path = Path(spec)
    if path.is_file():
        if path.suffix != ".zip":
            raise ValueError(f"{spec}: a file but not an SB3 .zip")
        return _zip_spec(name, path, res)
    if path.is_dir():
        if (path / "config.yaml").is_file():
            return _run_spec(name, path, res)
        return _zoo_spec(name, path, res)
    if CALLABLE_SPEC.match(spec):
        return _callable_spec(name, spec, res)
    raise ValueError(f"{spec}: no such file or folder, and not package.module:callable")
