"""Throughput of SDDC-ArmForklift-v0 beside Gymnasium's Reacher-v5 (MuJoCo) and CartPole-v1, in one run.

Prints a markdown table (steps per second, ratios to Reacher-v5) and PPO training fps through
the SB3 adapter versus PPO on Reacher-v5 with the same hyperparameters.

Usage: ``python benchmarks/env_throughput.py [--seconds S] [--ppo-steps N] [--no-ppo]``.
The machine's load matters (numbers are wall-clock); run it on an idle machine and compare
ratios within one run. ``OMP_NUM_THREADS``/``NUMBA_NUM_THREADS`` are left as set.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import types
from collections.abc import Callable

import gymnasium as gym
import numpy as np

try:  # gymnasium.envs.mujoco imports imageio (video rendering only); pyproject's bench extra lists it
    import imageio  # noqa: F401
except ImportError:  # pragma: no cover - keep the benchmark runnable without it; nothing here renders
    sys.modules["imageio"] = types.ModuleType("imageio")

import sddc_gym  # noqa: F401  (registers SDDC-ArmForklift-v0)
from sddc_gym import kernels
from sddc_gym.arm import ArmParameters, LoopConfig, NetworkedArm
from sddc_gym.envs import ArmForkliftVectorEnv, make_sb3_vec_env
from sddc_gym.envs._pinocchio import PinocchioIntegrator


def timed(fn: Callable[[], int], seconds: float) -> float:
    """Call ``fn`` (returns steps done) repeatedly for about ``seconds``; steps per second."""
    fn()  # warm-up
    steps, t0 = 0, time.perf_counter()
    while True:
        steps += fn()
        el = time.perf_counter() - t0
        if el >= seconds:
            return steps / el


def scalar_env_rate(env_id: str, seconds: float, n: int = 200, **kwargs) -> float:
    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(n)]

    def run() -> int:
        for a in actions:
            _, _, te, tr, _ = env.step(a)
            if te or tr:
                env.reset()
        return n

    return timed(run, seconds)


def vector_rate(make: Callable[[], gym.vector.VectorEnv], seconds: float, n: int = 20) -> float:
    venv = make()
    venv.reset(seed=0)
    venv.action_space.seed(0)
    actions = [venv.action_space.sample() for _ in range(n)]

    def run() -> int:
        for a in actions:
            venv.step(a)
        return n * venv.num_envs

    return timed(run, seconds)


def sb3_rate(num_envs: int, seconds: float, n: int = 20) -> float:
    ad = make_sb3_vec_env(num_envs, seed=0)
    ad.reset()
    rng = np.random.default_rng(0)
    actions = [rng.integers(0, 2, size=(num_envs, 2)) for _ in range(n)]

    def run() -> int:
        for a in actions:
            ad.step(a)
        return n * num_envs

    return timed(run, seconds)


def arm_step_rates(seconds: float) -> tuple[float, float]:
    """Steps/s of ``NetworkedArm.step`` (readable reference) and of the env's ``PinocchioIntegrator``."""
    p, loop = ArmParameters(), LoopConfig()
    na = NetworkedArm(p, loop)
    q, qd = np.array([0.01, 0.02]), np.array([0.3, 0.3])

    def run_ref() -> int:
        for _ in range(20):
            na.step(0.3, q, qd, q, qd, True)
        return 20

    integ = PinocchioIntegrator(p, loop.T, loop.n_sub)
    integ.set_state(q, qd)

    def run_fast() -> int:
        for _ in range(50):
            integ.set_state(q, qd)
            integ.step(0.3, True)
        return 50

    return timed(run_ref, seconds), timed(run_fast, seconds)


def ppo_fps(make_env: Callable[[], object], total: int) -> float:
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    env = make_env()
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=256, n_epochs=4, seed=0, device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # no empty /tmp/SB3-<time> folder
    model.learn(total_timesteps=2048)  # warm-up (torch, kernels)
    t0 = time.perf_counter()
    model.learn(total_timesteps=total, reset_num_timesteps=False)
    return total / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="wall-clock seconds per measurement")
    ap.add_argument("--ppo-steps", type=int, default=16384, help="PPO timesteps per run (8 envs)")
    ap.add_argument("--no-ppo", action="store_true")
    args = ap.parse_args()
    S = args.seconds
    kernels.warmup()
    import numba

    print(
        f"# env throughput (cpus: {os.cpu_count()}, numba threads: {numba.config.NUMBA_NUM_THREADS}, load avg: {os.getloadavg()[0]:.2f})\n"
    )
    rows: list[tuple[str, float]] = []
    reacher = scalar_env_rate("Reacher-v5", S)
    rows.append(("Reacher-v5 (MuJoCo), scalar", reacher))
    rows.append(("CartPole-v1, scalar", scalar_env_rate("CartPole-v1", S)))
    rows.append(
        (
            "CartPole-v1, native vector env, 1024",
            vector_rate(lambda: gym.make_vec("CartPole-v1", num_envs=1024, vectorization_mode="vector_entry_point"), S),
        )
    )
    rows.append(("SDDC-ArmForklift-v0, scalar (Pinocchio RK4)", scalar_env_rate("SDDC-ArmForklift-v0", S)))
    rows.append(('SDDC-ArmForklift-v0, scalar, dynamics="compiled"', scalar_env_rate("SDDC-ArmForklift-v0", S, dynamics="compiled")))
    for B in (8, 64, 1024):
        rows.append((f"SDDC-ArmForklift-v0, vector env, {B} (serial kernel, default)", vector_rate(lambda B=B: ArmForkliftVectorEnv(B), S)))
    rows.append(
        (
            "SDDC-ArmForklift-v0, vector env, 1024 (parallel=True, 2 threads)",
            vector_rate(lambda: ArmForkliftVectorEnv(1024, parallel=True), S),
        )
    )
    for B in (8, 1024):
        rows.append((f"SDDC-ArmForklift-v0, SB3 adapter, {B}", sb3_rate(B, S)))
    ref_rate, fast_rate = arm_step_rates(S)
    rows.append(("arm.NetworkedArm.step (Pinocchio, reference code)", ref_rate))
    rows.append(("envs._pinocchio.PinocchioIntegrator.step", fast_rate))
    print("| what | steps/s | x Reacher-v5 |")
    print("|---|---:|---:|")
    for name, rate in rows:
        print(f"| {name} | {rate:,.0f} | {rate / reacher:.2f} |")
    if not args.no_ppo:
        from stable_baselines3.common.env_util import make_vec_env

        ours = ppo_fps(lambda: make_sb3_vec_env(8, seed=0), args.ppo_steps)
        theirs = ppo_fps(lambda: make_vec_env("Reacher-v5", n_envs=8, seed=0), args.ppo_steps)
        print("\n| PPO (SB3, MlpPolicy, 8 envs, n_steps 256, batch 256, 4 epochs) | fps |")
        print("|---|---:|")
        print(f"| SDDC-ArmForklift-v0 via SB3 adapter | {ours:,.0f} |")
        print(f"| Reacher-v5 via DummyVecEnv | {theirs:,.0f} |")
        print(f"| ratio ours / Reacher | {ours / theirs:.2f} |")


if __name__ == "__main__":
    main()
