"""SCIP on a co-design instance, for the benchmarks: a thin wrapper of the package backend ``solve(method="scip")``.

The model itself lives in ``sddc_gym/codesign/scip.py`` (docs/oracle.md, "The SCIP backend"). The
*independent* SCIP model used as a cross-check (occupation form, certificate rows written directly in
``(pi, u)``, no package code) is the one in ``tests/test_codesign_solver.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sddc_gym.codesign import solve


def scip_instance(
    inst: Any, rel_gap: float = 1e-4, time_limit: float = 600.0
) -> tuple[float | None, float, np.ndarray | None, np.ndarray | None, int, float, str]:
    """``solve(inst, method="scip")`` in the old tuple form.

    :param inst: a :class:`sddc_gym.codesign.CodesignInstance`.
    :param rel_gap: relative gap.
    :param time_limit: seconds (the whole call).
    :return: ``(cost, lower_bound, pi, u, nodes, seconds, status)``; cost/pi/u ``None`` when infeasible.
    """
    res = solve(inst, method="scip", rel_gap=rel_gap, time_limit=time_limit)
    lb = float("inf") if res.lower_bound is None else res.lower_bound
    return res.cost, lb, res.forklift_policy, res.power_policy, res.nodes, res.seconds, str(res.info.get("scip_status", res.status))
