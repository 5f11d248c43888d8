"""What the remainder costs the lifted bound, and whether nesting regions under one ``P`` wins it back (a study).

docs/certificate.md, section 12, "What is not" (vi). Every bound printed is solved in floats and then
checked in ``arb`` (:func:`~sddc_gym.certificate.validated.lifted.check_lmi`); only the gains below the
safe set's are not proven (the gains of the regions 0.0625 and 0.031 are estimates scaled from 0.125's).

1. ``B`` at one outage bound against the remainder's gain ``L2nd``: the safe set's proven 6.39, the region
   0.125's proven 1.34, 0.3, and 0 (the phase cells' ``delta`` only).
2. Nesting: one ``P`` (solved at one region), then per region ``j`` the least ``gamma_j`` with that ``P``, and
   ``v_j``, the ``V`` level below which an interval stays in region ``j``. An affine majorant
   ``a + b V`` of the drift ``decay V + gamma_j`` (on ``v_{j-1} < V <= v_j``) gives ``limsup E V <= a / (1 - b)``.

    python benchmarks/lifted_remainder_study.py --T 0.015 --cells 16 --kappa 0
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from sddc_gym.certificate.validated.lifted import certified_bound, check_lmi, lifted_bound, phase_cells, solve_lmi

#: Region radius -> second-order gain: 0.5, 0.25 and 0.125 proven (sddc_gym/data records); 0.0625, 0.031 estimates.
GAINS = {0.5: 6.3865, 0.25: 2.7927, 0.125: 1.3356, 0.0625: 0.67, 0.03125: 0.34}


def nested_bound(levels: list[tuple[float, float, float, float, float]], decay: float) -> tuple[float, float]:
    """``(limsup E V, B)`` of the affine majorant over nested regions ``(radius, gamma, Omega, zeta, v)``, ascending."""
    best = np.inf
    for a in sorted({lv[1] for lv in levels}):
        b = decay + max([0.0] + [max(0.0, levels[j][1] - a) / levels[j - 1][4] for j in range(1, len(levels))])
        if b < 1:
            best = min(best, a / (1 - b))
    o1, z1 = levels[0][2], levels[0][3]
    c = max(
        [0.0]
        + [
            max(0.0, levels[j][2] - o1) / np.sqrt(levels[j - 1][4]) + max(0.0, levels[j][3] - z1) / levels[j - 1][4]
            for j in range(1, len(levels))
        ]
    )
    return best, o1 * np.sqrt(best) + z1 + c * best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--T", type=float, default=0.015)
    ap.add_argument("--cells", type=int, default=16)
    ap.add_argument("--kappa", type=float, default=0.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[0.3, 0.9, 1.5, 3.0, 6.0], help="decay rates (1/s)")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", module="cvxpy")
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")  # every solution is checked in arb
    cells = phase_cells(args.T, args.cells)
    print(f"T = {args.T}, {args.cells} cells, kappa = {args.kappa}; max delta_cell {max(c.delta for c in cells):.4f}")
    for gain in (GAINS[0.5], GAINS[0.125], 0.3, 0.0):
        r = certified_bound(cells, gain, args.T, args.kappa, 0.5, tuple(args.rates))
        print(f"  L2nd {gain:6.4f}: B = {r[0].B:.4f} (decay {r[1].decay:.5f})" if r else f"  L2nd {gain:6.4f}: no checked solution")
    decay = float(np.exp(-1.5 * args.T))
    base = solve_lmi(cells, GAINS[0.5], args.T, args.kappa, decay)
    if base is None:
        print("nesting: the safe set's LMI is infeasible at decay rate 1.5")
        return 0
    levels = []
    for radius in sorted(GAINS):
        sol = solve_lmi(cells, GAINS[radius], args.T, args.kappa, decay, P_fixed=base.P)
        if sol is None or not check_lmi(cells, sol):
            print(f"  region {radius}: no checked solution with the safe set's P")
            return 0
        lb = lifted_bound(cells, sol, radius)
        levels.append((radius, sol.gamma, lb.omega_x, lb.zeta_x, lb.lambda_region))
        print(f"  region {radius:7.5f}: gamma {sol.gamma:.3e}, V level kept in it {lb.lambda_region:.3e}, alone B {lb.B:.4f}")
    v_star, B = nested_bound(levels, decay)
    print(f"nested under one P: limsup E V <= {v_star:.3e}, B = {B:.4f} (the safe set alone: {levels[-1][1] / (1 - decay):.3e})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
