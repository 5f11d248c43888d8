"""Monte Carlo building blocks of the paper reproduction (Fig. 3a, Fig. 3b, Theorems 3.3/3.4).

* :func:`monte_carlo` samples closed-loop paths under stationary policies, through the native
  vector environment (:class:`sddc_gym.envs.vector.ArmForkliftVectorEnv`, compiled numba kernel,
  ``backend="env"``, the default) or through :func:`sddc_gym.simulation.simulate_paths` (``"numpy"``).
* :func:`settle_test` and :func:`converge_test` are the two documented "the paths still behave"
  tests used by the search for the empirical ("necessary") MATI, :func:`necessary_mati`.

Everything here is a pure function of its arguments (randomness only through ``seed``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from tqdm.auto import tqdm

from ..arm import ArmParameters, LoopConfig
from ..channel import SDDCChannel
from ..codesign.problem import CodesignInstance
from ..envs.vector import ArmForkliftVectorEnv
from ..forklift import FiniteMDP, check_policy
from ..simulation import PathBundle, sample_categorical, simulate_paths

Backend = Literal["auto", "env", "numpy"]
BACKENDS: tuple[str, ...] = ("auto", "env", "numpy")


def resolve_backend(backend: str) -> str:
    """Map ``"auto"`` to ``"env"`` (the vector env is the faster backend); validate the name.

    :param backend: one of :data:`BACKENDS`.
    :return: ``"env"`` or ``"numpy"``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    return "env" if backend == "auto" else backend


def _simulate_env(
    mdp: FiniteMDP,
    channel: SDDCChannel,
    pi: np.ndarray,
    u: np.ndarray,
    n_paths: int,
    n_steps: int,
    loop: LoopConfig,
    params: ArmParameters,
    perturbation: float,
    seed: int,
) -> PathBundle:
    """Paths through :meth:`ArmForkliftVectorEnv.advance` (no autoreset; diverging paths keep going as inf/nan)."""
    venv = ArmForkliftVectorEnv(
        num_envs=n_paths,
        instance=CodesignInstance(mdp=mdp, channel=channel, T=loop.T),
        T=loop.T,
        n_sub=loop.n_sub,
        max_episode_steps=n_steps,
        disturbance=loop.disturbance,
        init_q_noise=perturbation,
        init_qd_noise=perturbation,
        arm=params,
        divergence_bound=1e300,
        parallel=False,
    )
    env_seed, policy_seed = np.random.SeedSequence(seed).spawn(2)
    venv.reset(seed=int(env_seed.generate_state(1)[0]))
    rng = np.random.default_rng(policy_seed)
    error = np.empty((n_paths, n_steps + 1, 4))
    states = np.empty((n_paths, n_steps), dtype=np.int64)
    levels = np.empty((n_paths, n_steps), dtype=np.int64)
    flags = np.empty((n_paths, n_steps), dtype=bool)
    error[:, 0] = venv.x
    actions = np.empty((n_paths, 2), dtype=np.int64)
    with np.errstate(all="ignore"):
        for k in range(n_steps):
            s = venv.state
            actions[:, 1] = sample_categorical(u[s], rng)
            actions[:, 0] = sample_categorical(pi[s], rng)
            _, _, _, info = venv.advance(actions)
            error[:, k + 1] = info["tracking_error"]
            states[:, k], levels[:, k], flags[:, k] = info["forklift_state"], info["power_level"], info["delivered"]
    venv.close()
    return PathBundle(time=np.arange(n_steps + 1) * loop.T, error=error, forklift_state=states, power_level=levels, delivered=flags)


def monte_carlo(
    mdp: FiniteMDP,
    channel: SDDCChannel,
    forklift_policy: np.ndarray,
    power_policy: np.ndarray,
    n_paths: int,
    seconds: float,
    loop: LoopConfig,
    params: ArmParameters = ArmParameters(),
    perturbation: float = 0.05,
    seed: int = 0,
    backend: str = "auto",
) -> PathBundle:
    """Sample ``n_paths`` closed-loop paths over ``ceil(seconds / T)`` transmission intervals.

    Same model and initial condition as :func:`sddc_gym.simulation.simulate_paths` (``x(0)``
    uniform on ``[-perturbation, perturbation]^4`` around the reference, held measurement
    correct at ``t = 0``, ``s_0 ~ D0``); the two backends draw their random numbers in different
    orders, so they agree in distribution, not path by path.

    :param mdp: forklift MDP.
    :param channel: SDDC channel.
    :param forklift_policy: stationary ``pi[s][a]``.
    :param power_policy: stationary ``u[s][l]``.
    :param n_paths: number of sample paths, ``>= 1``.
    :param seconds: horizon in seconds, ``> 0``.
    :param loop: transmission interval, RK4 substeps and disturbance bound ``M_w``.
    :param params: arm and reference parameters (``frequency=0`` gives a constant reference).
    :param perturbation: half-width of the initial perturbation, ``>= 0``.
    :param seed: seed of every random draw.
    :param backend: ``"env"`` (vector env + numba kernel), ``"numpy"`` (``simulate_paths``) or ``"auto"``.
    :return: the sampled :class:`~sddc_gym.simulation.PathBundle`.
    """
    backend = resolve_backend(backend)
    if isinstance(n_paths, bool) or not isinstance(n_paths, (int, np.integer)) or n_paths < 1:
        raise ValueError(f"n_paths: must be a positive integer, got {n_paths!r}")
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds: must be > 0, got {seconds!r}")
    if backend == "numpy":
        return simulate_paths(
            mdp,
            channel,
            forklift_policy,
            power_policy,
            n_paths=int(n_paths),
            seconds=seconds,
            loop=loop,
            params=params,
            perturbation=perturbation,
            seed=seed,
        )
    pi = check_policy(forklift_policy, (mdp.n_states, mdp.n_actions), "forklift_policy")
    u = check_policy(power_policy, (mdp.n_states, channel.n_levels), "power_policy")
    n_steps = int(np.ceil(seconds / loop.T - 1e-9))
    return _simulate_env(mdp, channel, pi, u, int(n_paths), n_steps, loop, params, perturbation, seed)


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
