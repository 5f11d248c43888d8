"""``python -m sddc_gym.certificate``: the certificate's constants and their proof.

* ``constants [--profile proven|paper] [--json]`` - the profile's constants, the witnesses (largest
  values attained on the arm) and whether they are proven bounds;
* ``prove [--coarse] [--out FILE] [--json]`` - re-run the interval-arithmetic proof
  (:mod:`sddc_gym.certificate.validated`);
* ``estimate [...]`` - the sampling estimator (:mod:`sddc_gym.certificate.estimate`).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .profiles import DEFAULT_PROFILE, PROFILE_NAMES, get_profile, proven_record


def constants_report(profile: str = DEFAULT_PROFILE) -> dict[str, Any]:
    """The ``constants`` object: ``L1, L2, L3, gamma1, w_bar, w_lower, c0, proven, witness, norm, T, bound_level``.

    :param profile: a profile name.
    """
    prof = get_profile(profile)
    c = prof.constants
    rec = proven_record()["constants"]
    return {
        "profile": prof.name,
        "L1": c.L1,
        "L2": c.L2,
        "L3": c.L3,
        "gamma1": c.gamma1,
        "w_bar": c.w_bar,
        "w_lower": c.w,
        "c0": rec["c0"]["proven"],  # a fact of the arm and its reference, whatever the profile
        "proven": prof.proven,
        # The witnesses are the arm's: values attained at points the search found, whatever the profile.
        "witness": {k: rec[k]["witness"] for k in ("L1", "L2", "L3", "gamma1", "c0")},
        "norm": prof.norm,
        "T": prof.T,
        "bound_level": prof.bound_level,
        "r_safe": prof.r_safe,
    }


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "prove":
        from .validated import main as prove_main

        return int(prove_main(argv[1:]) or 0)
    if argv and argv[0] == "estimate":
        from .estimate import main as estimate_main

        return int(estimate_main(argv[1:]) or 0)
    ap = argparse.ArgumentParser(prog="python -m sddc_gym.certificate", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    cp = sub.add_parser("constants", help="print a profile's constants")
    cp.add_argument("--profile", default=DEFAULT_PROFILE, choices=PROFILE_NAMES)
    cp.add_argument("--json", action="store_true", help="one JSON object")
    sub.add_parser("prove", help="re-run the interval-arithmetic proof (see --help there)")
    sub.add_parser("estimate", help="the sampling estimator (see --help there)")
    args = ap.parse_args(argv)
    report = constants_report(args.profile)
    try:
        if args.json:
            print(json.dumps(report))
        else:
            for key, value in report.items():
                print(f"{key:12s} {value}")
    except OSError as exc:
        print(f"error: cannot write the output ({exc.strerror})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
