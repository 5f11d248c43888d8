"""Monte Carlo tests of the paper reproduction (Fig. 3a, Fig. 3b, Theorems 3.3/3.4).

The paths themselves come from :func:`sddc_gym.simulation.simulate_paths` (the one Monte Carlo path,
through the native vector env). Here: :func:`settle_test` and :func:`converge_test`, the two
documented "the paths still behave" tests used by the search for the empirical ("necessary") MATI,
:func:`necessary_mati`.

Everything here is a pure function of its arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

# --- tests on a bundle of paths ------------------------------------------------------------------


@dataclass(frozen=True)
class WindowStats:
    """Statistics of ``|x(t_k)|_inf`` over the last window and the window before it.

    :param finite: every path finite over the whole horizon.
    :param max_last: max over paths and times in the last window ``[t_end - w, t_end]``.
    :param max_prev: the same over ``[t_end - 2w, t_end - w)``.
    :param mean_last: mean over paths and times in the last window.
    :param mean_prev: the same over the window before.
    :param frac_unsafe_last: fraction of paths with ``|x|_inf > r_safe`` somewhere in the last window.
    """

    finite: bool
    max_last: float
    max_prev: float
    mean_last: float
    mean_prev: float
    frac_unsafe_last: float


def window_stats(time: np.ndarray, norm: np.ndarray, window: float, r_safe: float = 0.5) -> WindowStats:
    """Summarise ``norm`` (``|x|_inf``, shape ``(P, K + 1)``, ``inf`` once non-finite) over the two last windows.

    :param time: sample times ``t_k``, shape ``(K + 1,)``.
    :param norm: per-path error norms.
    :param window: window length in seconds, ``> 0`` and at most half the horizon.
    :param r_safe: safe-set radius used for ``frac_unsafe_last``.
    """
    t_end = float(time[-1])
    if not (window > 0 and 2 * window <= t_end + 1e-9):
        raise ValueError(f"window: must lie in (0, horizon/2] = (0, {t_end / 2:g}], got {window!r}")
    last = time >= t_end - window - 1e-12
    prev = (time >= t_end - 2 * window - 1e-12) & ~last
    finite = bool(np.all(np.isfinite(norm)))
    with np.errstate(invalid="ignore"):
        return WindowStats(
            finite=finite,
            max_last=float(np.max(norm[:, last])),
            max_prev=float(np.max(norm[:, prev])),
            mean_last=float(np.mean(norm[:, last])),
            mean_prev=float(np.mean(norm[:, prev])),
            frac_unsafe_last=float(np.mean(np.max(norm[:, last], axis=1) > r_safe)),
        )


@dataclass(frozen=True)
class TrialOutcome:
    """Result of a convergence / settling test at one ``T``.

    :param T: the transmission interval.
    :param passed: the verdict.
    :param stats: the window statistics it was based on.
    :param reason: the first failed criterion (empty when passed).
    """

    T: float
    passed: bool
    stats: WindowStats
    reason: str = ""


def settle_test(
    time: np.ndarray, norm: np.ndarray, T: float, window: float = 2.0, r_safe: float = 0.5, growth: float = 1.1
) -> TrialOutcome:
    """Boundedness test for the moving (sinusoidal) reference, where ``x`` cannot converge to 0.

    Passes iff (1) every path stays finite, (2) the maximum over all paths of ``|x|_inf`` over the
    last ``window`` seconds is at most ``r_safe`` (every path is inside the safe set at the end),
    and (3) the mean over paths of ``|x|_inf`` over the last window is at most ``growth`` times its
    value over the window before (the residual has settled, it does not grow).

    :param time: sample times.
    :param norm: ``|x|_inf`` per path and time.
    :param T: the interval (recorded in the outcome).
    :param window: window length (s).
    :param r_safe: safe-set radius.
    :param growth: allowed growth factor of the window mean.
    """
    st = window_stats(time, norm, window, r_safe)
    if not st.finite:
        return TrialOutcome(T, False, st, "a path diverged")
    if st.max_last > r_safe:
        return TrialOutcome(T, False, st, f"max |x| over last {window:g} s = {st.max_last:.3g} > r_safe")
    if st.mean_last > growth * st.mean_prev:
        return TrialOutcome(T, False, st, f"mean |x| grows ({st.mean_last:.3g} > {growth:g} x {st.mean_prev:.3g})")
    return TrialOutcome(T, True, st)


def converge_test(time: np.ndarray, norm: np.ndarray, T: float, window: float = 2.0, tol: float = 0.01) -> TrialOutcome:
    """Convergence-to-zero test for a constant reference (where ``x -> 0`` is meaningful).

    Passes iff (1) every path stays finite, (2) the maximum over all paths of ``|x|_inf`` over the
    last ``window`` seconds is at most ``tol``, and (3) it is below the maximum over the window
    before (still decaying).

    :param time: sample times.
    :param norm: ``|x|_inf`` per path and time.
    :param T: the interval (recorded in the outcome).
    :param window: window length (s).
    :param tol: absolute tolerance on the final maximum.
    """
    st = window_stats(time, norm, window)
    if not st.finite:
        return TrialOutcome(T, False, st, "a path diverged")
    if st.max_last > tol:
        return TrialOutcome(T, False, st, f"max |x| over last {window:g} s = {st.max_last:.3g} > {tol:g}")
    if st.max_last >= st.max_prev:
        return TrialOutcome(T, False, st, f"max |x| not decaying ({st.max_last:.3g} >= {st.max_prev:.3g})")
    return TrialOutcome(T, True, st)


@dataclass(frozen=True)
class SearchResult:
    """Outcome of :func:`necessary_mati`.

    :param T_necessary: the largest tested ``T`` passing before the first failure (0 if the first fails).
    :param first_failure: the smallest tested ``T`` that failed (``inf`` if none did up to ``T_max``).
    :param outcomes: every tested ``T`` in order.
    """

    T_necessary: float
    first_failure: float
    outcomes: list[TrialOutcome] = field(default_factory=list)


def necessary_mati(
    evaluate: Callable[[float], TrialOutcome],
    T_start: float,
    T_step: float,
    T_refine: float,
    T_max: float,
    progress: Callable[[], None] | None = None,
) -> SearchResult:
    """Empirical MATI by increasing ``T`` until the test fails (the paper's search), then refining.

    Coarse pass: ``T = T_start, T_start + T_step, ...`` up to ``T_max``, stopping at the first
    failure. Fine pass: from the last pass in steps of ``T_refine`` up to the first failure, again
    stopping at the first failure. With common random numbers (``evaluate`` reusing one seed)
    the result is deterministic.

    :param evaluate: maps ``T`` to a :class:`TrialOutcome`.
    :param T_start: first interval tested, ``> 0``.
    :param T_step: coarse step, ``> 0``.
    :param T_refine: fine step, ``0 < T_refine <= T_step``.
    :param T_max: largest interval tested.
    :param progress: called once per evaluation (progress bar hook).
    """
    if not (T_start > 0 and T_step > 0 and 0 < T_refine <= T_step and T_max >= T_start):
        raise ValueError(f"search grid: need 0 < T_start <= T_max and 0 < T_refine <= T_step, got {T_start}, {T_step}, {T_refine}, {T_max}")
    outcomes: list[TrialOutcome] = []

    def run(T: float) -> bool:
        out = evaluate(round(T, 10))
        outcomes.append(out)
        if progress is not None:
            progress()
        return out.passed

    last_pass, first_fail = 0.0, float("inf")
    n_coarse = int(np.floor((T_max - T_start) / T_step + 1e-9)) + 1
    for i in range(n_coarse):
        T = T_start + i * T_step
        if run(T):
            last_pass = T
        else:
            first_fail = T
            break
    if np.isfinite(first_fail) and T_refine < T_step:
        lo = last_pass if last_pass > 0 else 0.0
        n_fine = int(np.floor((first_fail - lo) / T_refine - 1e-9))
        for j in range(1, n_fine + 1):
            T = lo + j * T_refine
            if first_fail - 1e-12 <= T:
                break
            if run(T):
                last_pass = T
            else:
                first_fail = T
                break
    outcomes.sort(key=lambda o: o.T)
    return SearchResult(
        T_necessary=round(last_pass, 10), first_failure=round(first_fail, 10) if np.isfinite(first_fail) else first_fail, outcomes=outcomes
    )


def bar(total: int | None, desc: str, enabled: bool) -> tqdm:
    """A tqdm progress bar (disabled when ``enabled`` is false).

    :param total: number of steps (``None``: unknown).
    :param desc: label.
    :param enabled: show it.
    """
    return tqdm(total=total, desc=desc, disable=not enabled, leave=True, dynamic_ncols=True)
