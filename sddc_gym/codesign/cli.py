"""Command line of the oracle (docs/model.md, section 7).

``python -m sddc_gym.codesign solve INSTANCE.json [--gap G] [--method auto|mccormick|ggp|scip] [--progress] [--no-progress]
[--checkpoint FILE [--checkpoint-every S]] [--resume FILE] [--workers K [--address A]] [--profile P] [--json]``
``python -m sddc_gym.codesign separation INSTANCE.json [--profile P] [--json]``
``python -m sddc_gym.codesign evaluate INSTANCE.json POLICY.json [--profile P] [--json]``

``--profile P`` fills in what the instance file leaves out (safety constants, norm, ``T``, bound
level, safe radius). A file that *sets* one of those keys (or its own ``"profile"``) to a value other
than the profile's is refused with one line naming the keys (:func:`profile_conflicts`): the two
inputs disagree on what "certified" means, and solving either one silently answers a question the
user did not ask. Without ``--profile`` the file keeps its meaning. The JSON output of every command
carries the ``profile`` and ``norm`` actually used.
Exit codes of ``solve``: 0 a certified pair was found (``optimal``, or ``limit`` with the gap open:
``stop_reason`` says why), 3 infeasible (no certified pair exists), 4 stopped at a limit without a
feasible pair, 2 bad input (and an unwritable stdout; one line on stderr), 1 a worker of ``--workers`` ended
during the solve (one line; the last checkpoint is kept). ``separation`` and
``evaluate`` exit 0 or 2.

Without ``--json``, ``--no-progress`` or ``--progress`` (the tqdm bar), ``solve`` prints a progress line on
stderr at most every :data:`PROGRESS_EVERY` seconds of B&B (nodes, open nodes, incumbent, bound, gap,
elapsed). ``--checkpoint FILE`` saves the node queue every ``--checkpoint-every`` seconds and at the end;
``--resume FILE`` continues from it (docs/oracle.md, "Budget, progress and resuming"). ``--workers K`` (K >= 2)
expands open nodes on K workers: this process and K - 1 spawned processes of this machine, or K - 1 actors of the
Ray cluster at ``--address`` (McCormick only, :mod:`sddc_gym.codesign.parallel`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ..certificate import PROFILE_NAMES, get_profile
from ..certificate.core import CERT_TOL
from ..cli_support import checked
from ..files import read_json
from ..model import CodesignInstance
from .checkpoint import Checkpoint, ProgressPrinter, load_checkpoint
from .pools import WorkerLost
from .separation import separation
from .solver import SOLVE_METHODS, CodesignResult, solve


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage + message otherwise)
        sys.stderr.write(f"error: {message}\n")
        raise SystemExit(2)


#: ``argparse`` types of the limits: the message names the rule and the text given.
_finite_nonneg = checked(float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")
_nonneg_int = checked(int, lambda v: v >= 0, "an integer >= 0")
_positive = checked(float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")
_positive_int = checked(int, lambda v: v >= 1, "an integer >= 1")

#: Least seconds between two progress lines of ``solve``.
PROGRESS_EVERY = 5.0


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m sddc_gym.codesign", description="Co-design oracle for the SDDC forklift/arm problem.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("solve", help="globally optimal forklift and power policies")
    s.add_argument("instance", type=Path)
    s.add_argument("--gap", type=_finite_nonneg, default=1e-4, help="relative optimality gap (default 1e-4)")
    s.add_argument("--abs-gap", type=_finite_nonneg, default=1e-6, help="absolute optimality gap (default 1e-6)")
    s.add_argument(
        "--method",
        choices=SOLVE_METHODS,
        default="auto",
        help="auto (default: the fastest certified method for the size), mccormick, ggp, scip",
    )
    s.add_argument("--time-limit", type=_finite_nonneg, default=600.0, help="seconds (covers every stage)")
    s.add_argument("--max-nodes", type=_nonneg_int, default=200_000)
    s.add_argument("--progress", action="store_true", help="progress bar on stderr with the lower and upper bounds as they move")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--no-progress", action="store_true", help=f"no progress line on stderr (else one every {PROGRESS_EVERY:g} s of B&B)")
    s.add_argument("--checkpoint", type=Path, default=None, metavar="FILE", help="save the B&B node queue to FILE (.npz) periodically")
    s.add_argument("--checkpoint-every", type=_positive, default=30.0, metavar="S", help="seconds between checkpoint saves (default 30)")
    s.add_argument("--resume", type=Path, default=None, metavar="FILE", help="continue the B&B from a checkpoint FILE")
    s.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        help="B&B workers: this process and K - 1 processes, or Ray actors with --address (McCormick; default 1: sequential)",
    )
    s.add_argument(
        "--address", default=None, help="the Ray cluster of --workers (default: processes of this machine; an opt-in to the network)"
    )
    e = sub.add_parser("separation", help="separation designs (worst case and sequential)")
    e.add_argument("instance", type=Path)
    e.add_argument("--json", action="store_true")
    v = sub.add_parser("evaluate", help="cost and kappa of a given policy pair")
    v.add_argument("instance", type=Path)
    v.add_argument("policy", type=Path)
    v.add_argument("--json", action="store_true")
    for sp in (s, e, v):
        sp.add_argument(
            "--profile",
            choices=PROFILE_NAMES,
            default=None,
            help="fill in what the instance file leaves out (a file key set to another value is refused)",
        )
    return p


def _clean(obj: Any) -> Any:
    """JSON-safe: NaN/inf become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


#: The instance keys a profile sets, with the instance attribute each resolves to and the profile's field.
PROFILE_KEYS: tuple[tuple[str, str, str], ...] = (
    ("profile", "profile", "name"),
    ("safety", "safety", "constants"),
    ("norm", "norm", "norm"),
    ("T", "T", "T"),
    ("bound_level", "bound_level", "bound_level"),
    ("r_safe", "r_safe", "r_safe"),
)


def profile_conflicts(data: Any, inst: CodesignInstance, profile: str) -> list[str]:
    """The keys the instance file sets to a value other than ``profile``'s, each as ``key (file X, profile Y)``.

    Equal values are no conflict (the answer is the same either way); ``safety`` is compared as
    parsed constants, so a file that spells out the profile's own constants passes.

    :param data: the parsed instance file.
    :param inst: the instance built from it (its resolved values: a key the file sets is the file's).
    :param profile: the ``--profile`` name.
    """
    prof = get_profile(profile)
    out = []
    for key, attr, field in PROFILE_KEYS:
        if not isinstance(data, dict) or key not in data:
            continue
        mine, theirs = getattr(inst, attr), getattr(prof, field)
        if mine != theirs:
            if key == "safety":
                out.append("safety (file's constants differ from the profile's)")
            else:
                out.append(f"{key} (file {mine!r}, profile {theirs!r})")
    return out


def _load_instance(path: Path, profile: str | None) -> CodesignInstance:
    """Read the instance file; with ``profile``, refuse a file whose own keys contradict it.

    :param path: the instance file.
    :param profile: the ``--profile`` name, or ``None``.
    :raises ValueError: bad file, or the conflicting keys (one line).
    """
    data = read_json(path, "instance", "an instance file")
    inst = CodesignInstance.from_json(data, profile=profile)
    if profile is not None:
        clash = profile_conflicts(data, inst, profile)
        if clash:
            raise ValueError(
                f"--profile {profile}: the instance file sets {', '.join(clash)}; remove those keys from the file to use the "
                "profile, or drop --profile to solve the file as written"
            )
    return inst


def _used(inst: CodesignInstance) -> dict[str, Any]:
    """The ``profile`` and ``norm`` the command actually used (for the JSON output)."""
    return {"profile": inst.profile, "norm": inst.norm}


def _load_policy(path: Path) -> tuple[Any, Any]:
    data = read_json(path, "policy", "a policy file")
    if not isinstance(data, dict) or "forklift_policy" not in data or "power_policy" not in data:
        raise ValueError("policy: must be a JSON object with keys forklift_policy and power_policy")
    return data["forklift_policy"], data["power_policy"]


def _table(title: str, rows: list[tuple[str, Any]]) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(title), show_header=False)
    t.add_column("field", style="bold")
    t.add_column("value")
    for k, v in rows:
        if isinstance(v, (np.ndarray, list)):
            v = np.array2string(np.asarray(v, dtype=float), precision=6, suppress_small=True)
        elif isinstance(v, float):
            v = f"{v:.10g}"
        t.add_row(escape(k), "-" if v is None else escape(str(v)))
    Console().print(t)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code.

    :param argv: arguments (default ``sys.argv[1:]``).
    """
    args = _parser().parse_args(argv)
    try:
        code = _run(args)
        sys.stdout.flush()
    except OSError as exc:  # stdout unwritable (e.g. /dev/full, closed pipe)
        try:  # later flushes (at exit) must not print a traceback either
            fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(fd, sys.stdout.fileno())
            os.close(fd)
        except (OSError, ValueError):  # pragma: no cover
            pass
        sys.stderr.write(f"error: cannot write the output: {exc.strerror or exc}\n")
        return 2
    return code


def _infeasible_line(inst: CodesignInstance, res: CodesignResult) -> str:
    """The one line of an infeasible solve (a norm proven at finitely many ``T`` names them).

    :param inst: the instance solved.
    :param res: its result.
    """
    return (
        f"infeasible: no policy pair is certified at T = {inst.T:g} (least kappa {res.least_kappa:.6g} > threshold "
        f"{res.threshold:.6g}); the largest certifiable T is {res.largest_feasible_T:.6g}{inst.certificate.form.intervals_note()}"
    )


def _parallel_options(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """The method and the ``workers`` / ``address`` options: McCormick's, so only passed when asked for."""
    if args.workers == 1 and args.address is None:
        return args.method, {}
    if args.method not in ("auto", "mccormick"):
        raise ValueError(f"--workers/--address: only method mccormick runs on several workers, got --method {args.method}")
    return "mccormick", {"workers": args.workers, "address": args.address}


def _run(args: argparse.Namespace) -> int:
    """The command's work; returns the exit code (ValueError -> 2 with one line)."""
    try:
        inst = _load_instance(args.instance, args.profile)
        if args.command == "solve":
            if not (math.isfinite(args.gap) and args.gap >= 0):
                raise ValueError(f"--gap: must be a finite number >= 0, got {args.gap}")
            saved = load_checkpoint(args.resume) if args.resume is not None else None
            ckpt = Checkpoint(args.checkpoint, args.checkpoint_every) if args.checkpoint is not None else None
            quiet = args.json or args.no_progress or args.progress
            method, parallel = _parallel_options(args)
            res = solve(
                inst,
                method=method,
                abs_gap=args.abs_gap,
                rel_gap=args.gap,
                max_nodes=args.max_nodes,
                time_limit=args.time_limit,
                progress=args.progress,
                on_progress=None if quiet else ProgressPrinter(sys.stderr, PROGRESS_EVERY),
                checkpoint=ckpt,
                resume=saved,
                **parallel,
            )
            out = {**res.to_json_dict(), **_used(inst)}
            if args.json:
                print(json.dumps(_clean(out)))
            elif res.status == "infeasible":
                print(_infeasible_line(inst, res))
            else:
                _table(
                    f"co-design ({res.method}, profile {inst.profile or '-'}, norm {inst.norm}, T = {inst.T:g})",
                    [
                        ("status", res.status),
                        ("cost J", res.cost),
                        ("lower bound", res.lower_bound),
                        ("gap", res.gap),
                        ("kappa", res.kappa),
                        ("xi(T)", res.xi),
                        ("threshold", res.threshold),
                        ("bound B", res.bound),
                        ("least kappa", res.least_kappa),
                        ("largest feasible T", res.largest_feasible_T),
                        ("forklift policy pi[s][a]", res.forklift_policy),
                        ("power policy u[s][l]", res.power_policy),
                        ("nodes", res.nodes),
                        ("seconds", res.seconds),
                        ("stopped in", res.stopped_in),
                        ("stop reason", res.stop_reason),
                        ("method", res.method + (f" ({res.info['auto']})" if "auto" in res.info else "")),
                        ("eps", res.eps),
                    ],
                )
        elif args.command == "separation":
            sep = separation(inst)
            out = {**sep.to_json_dict(), **_used(inst)}
            if args.json:
                print(json.dumps(_clean(out)))
            else:
                for name, d in (("worst case", sep.worst_case), ("sequential", sep.sequential)):
                    _table(
                        f"separation design: {name} (norm {inst.norm}, T = {inst.T:g})",
                        [
                            ("status", d.status),
                            ("cost J", d.cost),
                            ("kappa", d.kappa),
                            ("xi(T)", d.xi),
                            ("threshold", d.threshold),
                            ("forklift policy", d.forklift_policy),
                            ("power policy", d.power_policy),
                        ],
                    )
        else:
            pi_raw, u_raw = _load_policy(args.policy)
            pi, u = inst.check_policies(pi_raw, u_raw)
            k = inst.kappa(pi, u)
            bound = inst.bound(k)
            out = {
                "cost": inst.cost(pi, u),
                "kappa": k,
                "xi": inst.xi,
                "threshold": inst.threshold,
                "certified": inst.is_certified(pi, u, tol=CERT_TOL),
                "bound": bound if bound is not None and math.isfinite(bound) else None,
                "mati": inst.mati_of(k),
            }
            used = _used(inst)
            if args.json:
                print(json.dumps(_clean({**out, **used})))
            else:
                _table(f"policy evaluation (norm {inst.norm}, T = {inst.T:g})", list(out.items()))
    except (ValueError, WorkerLost) as exc:  # one line: bad input (exit 2), or a worker of --workers lost (exit 1)
        msg = " ".join(str(exc).split())
        sys.stderr.write(f"error: {msg}\n")
        return 1 if isinstance(exc, WorkerLost) else 2
    if args.command == "solve":
        return solve_exit_code(res.status, res.cost)
    return 0


#: ``solve``'s exit codes besides 0 (a certified pair) and 2 (bad input).
EXIT_INFEASIBLE, EXIT_LIMIT_NO_POINT = 3, 4


def solve_exit_code(status: str, cost: float | None) -> int:
    """``solve``'s exit code (module docstring).

    :param status: the result's status.
    :param cost: its cost (``None``: no pair).
    """
    if status == "infeasible":
        return EXIT_INFEASIBLE
    return EXIT_LIMIT_NO_POINT if cost is None else 0
