"""The co-design oracle points behind items 3-5 (every instance from the ``paper`` profile, :func:`~.common.oracle_instance`)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from ..channel import SDDCChannel
from ..codesign import CodesignInstance, separation, solve
from .common import oracle_instance
from .montecarlo import bar
from .settings import NORMS, Settings


def with_fading(inst: CodesignInstance, theta_s2_high: float) -> CodesignInstance:
    """The instance with ``theta(s2, pH)`` replaced.

    :param inst: a co-design instance.
    :param theta_s2_high: new outage in the shadow region at high power, in (0, theta(s2, pL)].
    """
    outage = np.array(inst.channel.outage, dtype=float)
    outage[1, -1] = theta_s2_high
    ch = SDDCChannel(outage=outage, power_cost=inst.channel.power_cost, power_levels=inst.channel.power_levels)
    return replace(inst, channel=ch)


def solve_point(inst: CodesignInstance, settings: Settings) -> dict[str, Any]:
    """Co-design optimum and the separation designs at one instance, flattened for a table.

    :param inst: the instance.
    :param settings: gap and time limit.
    """
    res = solve(inst, rel_gap=settings.rel_gap, time_limit=settings.time_limit)
    row: dict[str, Any] = {
        "T": inst.T,
        "norm": inst.norm,
        "xi": res.xi,
        "status": res.status,
        "cost": res.cost,
        "lower_bound": res.lower_bound,
        "kappa": res.kappa,
        "least_kappa": res.least_kappa,
        "largest_feasible_T": res.largest_feasible_T,
        "nodes": res.nodes,
        "seconds": res.seconds,
    }
    if res.forklift_policy is not None:
        pi, u = np.asarray(res.forklift_policy), np.asarray(res.power_policy)
        row.update(
            {"stay_s1": pi[0, 0], "stay_s2": pi[1, 0], "pH_s1": u[0, -1], "pH_s2": u[1, -1], "active": bool(res.kappa >= res.xi - 1e-6)}
        )
        d = inst.occupation(pi)
        row.update({"d_s1": d[0], "d_s2": d[1]})
    sep = separation(inst)
    for prefix, design in (("sep", sep.worst_case), ("seq", sep.sequential)):
        row[f"{prefix}_status"] = design.status
        row[f"{prefix}_cost"] = design.cost
        row[f"{prefix}_kappa"] = design.kappa
        if design.status == "infeasible":  # kappa is then the least value the design can reach
            row[f"{prefix}_largest_feasible_T"] = inst.mati_of(design.kappa)
        if design.power_policy is not None:
            row[f"{prefix}_pH_s2"] = float(np.asarray(design.power_policy)[1, -1])
    row["mdp_cost"] = sep.mdp_cost
    return row


def T_sweep(settings: Settings, progress: bool, desc: str) -> pd.DataFrame:
    """Co-design and separation over the T sweep of every norm (one row per norm and T).

    :param settings: ``T_sweep``, gap, time limit.
    :param progress: show a progress bar.
    :param desc: its label.
    """
    rows = []
    with bar(sum(len(settings.T_sweep[n]) for n in NORMS), desc, progress) as pb:
        for norm in NORMS:
            for T in settings.T_sweep[norm]:
                rows.append(solve_point(oracle_instance(T, norm), settings))
                pb.update()
    return pd.DataFrame(rows)


def shared_T_sweep(settings: Settings, progress: bool, shared: dict[str, pd.DataFrame], desc: str) -> pd.DataFrame:
    """The T sweep, solved once for items 4 and 5 (kept in ``shared["T_sweep"]``).

    :param settings: grids.
    :param progress: show a progress bar.
    :param shared: tables shared between items.
    :param desc: progress label if it has to be solved.
    """
    if "T_sweep" not in shared:
        shared["T_sweep"] = T_sweep(settings, progress, desc)
    return shared["T_sweep"]
