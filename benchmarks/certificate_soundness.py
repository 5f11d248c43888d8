"""Soundness of the certificate, measured (docs/certificate.md, section 7).

For each profile over a grid of transmission intervals ``T``: the oracle, the reference policies and
a few hundred random policies on the paper instance. Per policy: certified or not, the ultimate bound
``B`` (sound norms), the measured late mean ``E|x|_inf`` (time average over the last 2 s of 8 s
episodes, mean over episodes, 95 % interval) and the fraction of episodes that leave the safe set.

Writes ``OUT/soundness.csv`` (every row), ``OUT/summary.json`` (per profile and ``T``: the certified
policies' worst violation rate, worst ``E|x| late / B``, and the conservatism factor) and
``OUT/soundness.png``. A profile/T already in ``OUT/soundness.csv`` is skipped (resume); rows are
appended atomically per ``T``.

    python benchmarks/certificate_soundness.py --out results/soundness            # full run
    python benchmarks/certificate_soundness.py --random 20 --paths 50 --out /tmp/s  # smoke

``--ladder V`` measures the factory rungs of ladder version ``V`` instead (docs/factory.md), each at its own
``T``, under the profile the version is calibrated with; the ``profile`` column then reads
``factory-v{V}/N{n}``, and the oracle is the incumbent of a solve limited to ``--solve-seconds``:

    python benchmarks/certificate_soundness.py --ladder 1 --random 20 --paths 40 --ref-paths 1000 --out results/ladder_v1
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sddc_gym.arm import LoopConfig
from sddc_gym.certificate import PROFILE_NAMES, get_profile
from sddc_gym.codesign import paper_instance, separation, solve
from sddc_gym.codesign.exact import least_kappa
from sddc_gym.factory import RUNGS, rung_instance
from sddc_gym.factory.rungs import VERSIONS
from sddc_gym.files import atomic_write_text
from sddc_gym.policies import optimal_forklift_policy, shadow_parked_policy
from sddc_gym.simulation import simulate_statistics

#: ``T`` grid per profile. ``proven`` (the lifted proof) certifies at its proven intervals only; the
#: rest of its grid shows where the uncertified policies (and the default oracle's fixed pair) start failing.
T_GRID = {
    "proven": (0.005, 0.0075, 0.01, 0.0125, 0.015, 0.02, 0.03, 0.04, 0.05),
    "proven-emulation": (0.003, 0.005, 0.0075, 0.01, 0.015),
    "paper": (0.01, 0.02, 0.03, 0.05, 0.07, 0.09),
}
FIELDS = (
    "profile",
    "T",
    "policy",
    "kappa",
    "threshold",
    "certified",
    "bound",
    "ex_late",
    "ex_late_ci",
    "violation_rate",
    "violation_ci",
    "episodes",
)


def reference_policies(inst: Any, profile: str | None = None, time_limit: float | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The oracle (where feasible), the separation designs, always-high-power, uniform, the free optimum at low power
    and ``shadow-parked-low-power`` (parked in the shadow state at the lowest power: the worst reference).

    With ``profile``, also ``default_oracle``: the oracle of the profile at its default ``T``, run at
    ``inst.T`` (where the certified default pair starts failing). ``time_limit`` bounds the oracle's solve
    (its incumbent is certified whether or not the gap closed)."""
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if least_kappa(inst)[0] <= inst.threshold:
        res = solve(inst) if time_limit is None else solve(inst, time_limit=time_limit)
        if res.forklift_policy is not None and res.power_policy is not None:
            out["oracle"] = (res.forklift_policy, res.power_policy)
    if profile is not None:
        res = solve(paper_instance(profile=profile))
        if res.forklift_policy is not None and res.power_policy is not None:
            out["default_oracle"] = (res.forklift_policy, res.power_policy)
    sep = separation(inst)
    for name, design in (("separation_worst_case", sep.worst_case), ("separation_sequential", sep.sequential)):
        if design.forklift_policy is not None and design.power_policy is not None:
            out[name] = (design.forklift_policy, design.power_policy)
    pi_free = optimal_forklift_policy(inst.mdp, inst.alpha)
    high = np.zeros((n, lv))
    high[:, -1] = 1.0
    low = np.zeros((n, lv))
    low[:, 0] = 1.0
    out["always_high_power"] = (pi_free, high)
    out["unconstrained"] = (pi_free, low)
    out["uniform"] = (np.full((n, m), 1.0 / m), np.full((n, lv), 1.0 / lv))
    parked = shadow_parked_policy(inst)
    out[parked.name] = (parked.forklift_policy, parked.power_policy)
    return out


def random_policies(inst: Any, count: int, rng: np.random.Generator) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``count`` policy pairs with Dirichlet(0.5) rows (mass near the corners, where optima live)."""
    n, m, lv = inst.n_states, inst.n_actions, inst.n_levels
    return {f"random/{i}": (rng.dirichlet(np.full(m, 0.5), size=n), rng.dirichlet(np.full(lv, 0.5), size=n)) for i in range(count)}


def measure(profile: str, T: float, n_random: int, paths: int, ref_paths: int, seed: int) -> list[dict[str, Any]]:
    """All rows of one profile and ``T`` on the paper instance."""
    inst = paper_instance(T=T, profile=profile)
    return measure_instance(inst, profile, reference_policies(inst, profile), n_random, paths, ref_paths, seed)


def measure_rung(version: int, n: int, n_random: int, paths: int, ref_paths: int, seed: int, solve_seconds: float) -> list[dict[str, Any]]:
    """All rows of one factory rung at its own ``T``."""
    inst = rung_instance(n, version)
    refs = reference_policies(inst, time_limit=solve_seconds)
    return measure_instance(inst, f"factory-v{version}/N{n}", refs, n_random, paths, ref_paths, seed + n)


def measure_instance(
    inst: Any, label: str, refs: dict[str, tuple[np.ndarray, np.ndarray]], n_random: int, paths: int, ref_paths: int, seed: int
) -> list[dict[str, Any]]:
    """All rows of one instance at its ``T`` (one batched simulation: every policy's paths advance together)."""
    T, profile = inst.T, label
    rng = np.random.default_rng([seed, int(round(T * 1e6))])
    pols = {**refs, **random_policies(inst, n_random, rng)}
    names = list(pols)
    counts = [ref_paths if not name.startswith("random/") else paths for name in names]
    pi_batch = np.concatenate([np.broadcast_to(pols[k][0], (c, *pols[k][0].shape)) for k, c in zip(names, counts)])
    u_batch = np.concatenate([np.broadcast_to(pols[k][1], (c, *pols[k][1].shape)) for k, c in zip(names, counts)])
    stats = simulate_statistics(
        inst.mdp,
        inst.channel,
        pi_batch,
        u_batch,
        n_paths=len(pi_batch),
        seconds=8.0,
        late_seconds=2.0,
        loop=LoopConfig(T=T),
        seed=seed,
        progress=True,
    )
    violated = stats.violated(inst.r_safe)
    rows, start = [], 0
    for name, c in zip(names, counts):
        sl = slice(start, start + c)
        start += c
        a = inst.certificate.assess(inst.P, inst.theta, pols[name][0], pols[name][1], T)
        late = stats.late_mean[sl]
        late_ok = np.isfinite(late)
        v = float(violated[sl].mean())
        rows.append(
            {
                "profile": profile,
                "T": T,
                "policy": name,
                "kappa": a.kappa,
                "threshold": a.threshold,
                "certified": a.certified,
                "bound": a.bound,
                "ex_late": float(late[late_ok].mean()) if late_ok.all() else float("inf"),
                "ex_late_ci": float(1.96 * late.std(ddof=1) / np.sqrt(c)) if late_ok.all() else float("inf"),
                "violation_rate": v,
                "violation_ci": float(1.96 * np.sqrt(max(v * (1 - v), 1.0 / c) / c)),
                "episodes": c,
            }
        )
    return rows


def read_rows(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            out.append(
                {
                    **r,
                    "T": float(r["T"]),
                    "kappa": float(r["kappa"]),
                    "threshold": float(r["threshold"]),
                    "certified": r["certified"] == "True",
                    "bound": float(r["bound"]) if r["bound"] not in ("", "None") else None,
                    "ex_late": float(r["ex_late"]),
                    "ex_late_ci": float(r["ex_late_ci"]),
                    "violation_rate": float(r["violation_rate"]),
                    "violation_ci": float(r["violation_ci"]),
                    "episodes": int(r["episodes"]),
                }
            )
    return out


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per profile and ``T``: policies certified, the worst violation rate and ``E|x| late / B`` among them."""
    out = []
    for prof in sorted({r["profile"] for r in rows}):
        for T in sorted({r["T"] for r in rows if r["profile"] == prof}):
            rs = [r for r in rows if r["profile"] == prof and r["T"] == T]
            cert = [r for r in rs if r["certified"]]
            ratios = [r["ex_late"] / r["bound"] for r in cert if r["bound"]]
            oracle = next((r for r in rs if r["policy"] == "oracle"), None)
            out.append(
                {
                    "profile": prof,
                    "T": T,
                    "policies": len(rs),
                    "certified": len(cert),
                    "worst_certified_violation_rate": max((r["violation_rate"] for r in cert), default=None),
                    "worst_late_over_bound": max(ratios, default=None),
                    "conservatism_factor": (1.0 / max(ratios)) if ratios else None,
                    "violation_rate_uncertified_max": max((r["violation_rate"] for r in rs if not r["certified"]), default=None),
                    "oracle_certified": oracle["certified"] if oracle else None,
                    "oracle_violation_rate": oracle["violation_rate"] if oracle else None,
                    "oracle_ex_late": oracle["ex_late"] if oracle else None,
                    "oracle_bound": oracle["bound"] if oracle else None,
                }
            )
    return out


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    profiles = sorted({r["profile"] for r in rows})
    fig, axes = plt.subplots(2, len(profiles), figsize=(6.2 * len(profiles), 8), squeeze=False)
    for j, prof in enumerate(profiles):
        rs = [r for r in rows if r["profile"] == prof]
        ax = axes[0, j]
        for cert, color, label in ((False, "0.6", "not certified"), (True, "tab:green", "certified")):
            sel = [r for r in rs if r["certified"] == cert and r["policy"].startswith("random/")]
            ax.scatter([r["T"] for r in sel], [r["violation_rate"] for r in sel], s=9, c=color, alpha=0.5, label=f"random, {label}")
        lines = (
            ("oracle", "o-", "tab:red", "oracle at T"),
            ("default_oracle", "s--", "darkred", "default oracle's pair"),
            ("unconstrained", "^-", "tab:blue", "unconstrained optimum"),
            ("shadow-parked-low-power", "v-", "black", "shadow-parked-low-power"),
            ("always_high_power", "d-", "tab:purple", "always high power"),
        )
        for name, style, color, label in lines:
            pts = sorted((r for r in rs if r["policy"] == name), key=lambda r: r["T"])
            if pts:
                ax.plot([r["T"] for r in pts], [r["violation_rate"] for r in pts], style, c=color, ms=4, label=label)
        certified_T = [r["T"] for r in rs if r["certified"]]
        if certified_T:
            ax.axvline(max(certified_T), c="tab:green", ls=":", lw=1.5, label=f"largest certified T = {max(certified_T):g} s")
        ax.set(xlabel="T (s)", ylabel="episodes leaving the safe set", title=f"profile {prof}: violation rate")
        ax.legend(fontsize=8)
        ax = axes[1, j]
        sel = [r for r in rs if r["certified"] and r["bound"]]
        if sel:
            ax.scatter([r["bound"] for r in sel], [r["ex_late"] for r in sel], s=9, c="tab:green", alpha=0.6, label="certified policies")
            lim = [min(r["ex_late"] for r in sel) * 0.8, max(r["bound"] for r in sel) * 1.2]
            ax.plot(lim, lim, "k--", lw=1, label="measured = bound")
            ax.set(
                xscale="log",
                yscale="log",
                xlabel="ultimate bound B",
                ylabel="measured late E|x|_inf",
                title=f"profile {prof}: bound vs measured",
            )
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no bound: the printed norm implies none", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    from sddc_gym.files import atomic_write_bytes

    atomic_write_bytes(path, buf.getvalue())


def plot_ladder(rows: list[dict[str, Any]], path: Path) -> None:
    """Per rung (at its own ``T``): the violation rate of the named policies, certified ones hatched."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted({r["profile"] for r in rows}, key=lambda s: int(s.rsplit("N", 1)[1]))
    names = (
        ("oracle", "tab:red"),
        ("unconstrained", "tab:blue"),
        ("uniform", "tab:orange"),
        ("always_high_power", "tab:purple"),
        ("shadow-parked-low-power", "black"),
    )
    fig, ax = plt.subplots(figsize=(10, 4.2))
    width = 0.8 / len(names)
    for j, (name, color) in enumerate(names):
        for i, lab in enumerate(labels):
            r = next((r for r in rows if r["profile"] == lab and r["policy"] == name), None)
            if r is None:
                continue
            ax.bar(
                i + (j - len(names) / 2 + 0.5) * width,
                max(r["violation_rate"], 2e-4),
                width,
                color=color,
                hatch="//" if r["certified"] else None,
                edgecolor="white",
                label=name if i == 0 else None,
            )
    Ts = [next(r["T"] for r in rows if r["profile"] == lab) for lab in labels]
    ax.set_xticks(range(len(labels)), [f"{lab.split('/')[1]}\nT={T:g}" for lab, T in zip(labels, Ts)])
    ax.set(
        yscale="log",
        ylim=(1e-4, 1.5),
        ylabel="episodes leaving the safe set",
        title=f"{labels[0].split('/')[0]}: violation rate per rung at its own T (hatched: certified; stub at 2e-4: none seen)",
    )
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    from sddc_gym.files import atomic_write_bytes

    atomic_write_bytes(path, buf.getvalue())


LADDER_NAMED = ("oracle", "unconstrained", "uniform", "always_high_power", "shadow-parked-low-power")


def ladder_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per rung, the named policies' violation rate (late ``E|x|``; ``c`` where certified) and the random ones'."""
    labels = sorted({r["profile"] for r in rows}, key=lambda s: int(s.rsplit("N", 1)[1]))
    head = "| rung | T (s) | threshold | " + " | ".join(LADDER_NAMED) + " | random: certified, worst violation uncertified |"
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for lab in labels:
        rs = {r["policy"]: r for r in rows if r["profile"] == lab}
        cells = []
        for name in LADDER_NAMED:
            r = rs.get(name)
            cells.append("-" if r is None else f"{r['violation_rate']:.3f} ({r['ex_late']:.4f}){' c' if r['certified'] else ''}")
        rnd = [r for n, r in rs.items() if n.startswith("random/")]
        unc = [r["violation_rate"] for r in rnd if not r["certified"]]
        some = next(iter(rs.values()))
        out.append(
            f"| {lab} | {some['T']:g} | {some['threshold']:.4f} | "
            + " | ".join(cells)
            + f" | {sum(r['certified'] for r in rnd)} of {len(rnd)}, {max(unc, default=float('nan')):.3f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", nargs="+", default=list(PROFILE_NAMES), choices=list(PROFILE_NAMES))
    ap.add_argument("--T", nargs="+", type=float, default=None, help="T grid (default: per profile, see T_GRID)")
    ap.add_argument("--random", type=int, default=200, help="random policies per profile and T")
    ap.add_argument("--paths", type=int, default=100, help="episodes per random policy")
    ap.add_argument("--ref-paths", type=int, default=2000, help="episodes per reference policy and the oracle")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/soundness"))
    ap.add_argument("--ladder", type=int, choices=VERSIONS, default=None, help="measure the factory rungs of this ladder version")
    ap.add_argument("--rungs", type=int, nargs="+", choices=RUNGS, default=list(RUNGS), help="with --ladder: the rungs")
    ap.add_argument("--solve-seconds", type=float, default=120.0, help="with --ladder: the oracle's time limit per rung")
    args = ap.parse_args(argv)
    for name in ("random", "paths", "ref_paths"):
        if getattr(args, name) < (0 if name == "random" else 2):
            print(f"error: --{name.replace('_', '-')} must be an integer >= {0 if name == 'random' else 2}", file=sys.stderr)
            return 2
    if args.T is not None and any(not np.isfinite(t) or t <= 0 for t in args.T):
        print("error: --T values must be finite and > 0", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path = args.out / "soundness.csv"
    rows = read_rows(csv_path)
    done = {(r["profile"], r["T"]) for r in rows}
    if args.ladder is not None:
        if not (np.isfinite(args.solve_seconds) and args.solve_seconds > 0):
            print("error: --solve-seconds must be a finite number > 0", file=sys.stderr)
            return 2
        for n in args.rungs:
            label, T = f"factory-v{args.ladder}/N{n}", rung_instance(n, args.ladder).T
            if (label, T) in done:
                print(f"{label}: already measured, skipped")
                continue
            t0 = time.perf_counter()
            rows += measure_rung(args.ladder, n, args.random, args.paths, args.ref_paths, args.seed, args.solve_seconds)
            write_rows(csv_path, rows)
            print(f"{label} T={T:g}: {time.perf_counter() - t0:.1f} s", flush=True)
    for prof in [] if args.ladder is not None else args.profiles:
        get_profile(prof)
        for T in args.T or T_GRID[prof]:
            if (prof, T) in done:
                print(f"{prof} T={T:g}: already measured, skipped")
                continue
            t0 = time.perf_counter()
            rows += measure(prof, T, args.random, args.paths, args.ref_paths, args.seed)
            write_rows(csv_path, rows)
            print(f"{prof} T={T:g}: {time.perf_counter() - t0:.1f} s")
    summary = summarise(rows)
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    if args.ladder is not None:
        plot_ladder(rows, args.out / "ladder.png")
        table = ladder_table(rows)
        atomic_write_text(args.out / "ladder.md", table + "\n")
        print(table)
    else:
        plot(rows, args.out / "soundness.png")
    print(
        f"{'profile':16s} {'T':>7s} {'cert':>5s} {'worst viol':>10s} {'late/B':>7s} {'oracle viol':>11s} {'oracle late':>11s} {'oracle B':>8s}"
    )
    for s in summary:

        def f(v: Any, fmt: str) -> str:
            return format(v, fmt) if isinstance(v, float) else "-"

        print(
            f"{s['profile']:16s} {s['T']:7g} {s['certified']:5d} {f(s['worst_certified_violation_rate'], '10.4f')} "
            f"{f(s['worst_late_over_bound'], '7.4f')} {f(s['oracle_violation_rate'], '11.4f')} {f(s['oracle_ex_late'], '11.4f')} "
            f"{f(s['oracle_bound'], '8.4f')}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
