"""Steps per second of the GDC traps against Pendulum-v1, measured in one run.

Prints medians over repeats for single environments (through ``gym.make``, with
Gymnasium's default wrappers), for ``gym.make_vec``'s default vectorisation (the
natively batched ``OptimalTrapVectorEnv`` and ``DynamicOptimalTrapVectorEnv``;
Pendulum has none and gets ``SyncVectorEnv``) and for ``SyncVectorEnv``
everywhere, and the ratio trap / Pendulum. The last column names the class
that ran. Goal: ratio >= 1.0 single and vectorised.

Then the Safety-Gymnasium tasks (``gdc_envs.safety``), medians over the same
repeats: the native ``SafetyHumanoidVelocity-v1`` against raw ``Humanoid-v5``
(interleaved; goal ratio >= 0.9), and the bridged ``SafetyPointGoal1-v0`` and
``SafetyCarGoal1-v0`` against stock Safety-Gymnasium in-process on Python 3.10
(``tests/envs/data/safety_inprocess.py time`` under the worker's interpreter;
goal ratio >= 0.8). Goal-task steps/s exclude resets; the reset column is the
median reset time (the bridge's worker uses the render-only fast reset, stock
does not). Rows that need MuJoCo or the 3.10 interpreter say so when skipped.

Usage:
    python benchmarks/bench_env.py [--steps 20000] [--repeats 5] [--num-envs 8] [--goal-steps 2000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import gdc_envs  # noqa: F401  (registers the GDC ids)

IDS = ("Pendulum-v1", "GDC/OptimalTrap-v0", "GDC/DynamicOptimalTrap-v0")


def single_rate(env_id: str, steps: int, seed: int) -> tuple[float, str]:
    env = gym.make(env_id)
    name = type(env.unwrapped).__name__
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps, *env.action_space.shape)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed, name


def vector_rate(
    env_id: str, steps: int, num_envs: int, seed: int, mode: str | None
) -> tuple[float, str]:
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode)
    name = type(envs.unwrapped).__name__
    envs.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n_calls = max(1, steps // num_envs)
    actions = rng.uniform(-1, 1, size=(n_calls, *envs.action_space.shape)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        envs.step(a)
    elapsed = time.perf_counter() - start
    envs.close()
    return n_calls * num_envs / elapsed, name


INPROCESS = Path(__file__).resolve().parents[1] / "tests" / "envs" / "data" / "safety_inprocess.py"
GOAL_IDS = ("SafetyPointGoal1-v0", "SafetyCarGoal1-v0")


def goal_rate(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    """Bridged steps/s (resets excluded) and the time of one seeded reset."""
    env = gym.make(env_id)
    start = time.perf_counter()
    env.reset(seed=seed)
    reset_s = time.perf_counter() - start
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps, *env.action_space.shape))
    elapsed = 0.0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            elapsed += time.perf_counter() - start
            env.reset()
            start = time.perf_counter()
    elapsed += time.perf_counter() - start
    env.close()
    return steps / elapsed, reset_s


def stock_goal_rate(python: str, env_id: str, steps: int, repeats: int) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run(
        [python, str(INPROCESS), "time", env_id, "--steps", str(steps), "--repeats", str(repeats)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def safety_rows(steps: int, goal_steps: int, repeats: int) -> None:
    print()
    print(
        f"{'task':28s} {'steps/s (median)':>18s} {'baseline':>28s} {'steps/s':>10s} {'ratio':>7s}"
    )
    try:
        import mujoco  # noqa: F401
    except ImportError:
        print("velocity rows skipped: mujoco is not installed")
    else:
        ours, raw = [], []
        for r in range(repeats):
            ours.append(single_rate("SafetyHumanoidVelocity-v1", steps, seed=r)[0])
            raw.append(single_rate("Humanoid-v5", steps, seed=r)[0])
        a, b = statistics.median(ours), statistics.median(raw)
        print(
            f"{'SafetyHumanoidVelocity-v1':28s} {a:18,.0f} {'Humanoid-v5':>28s} {b:10,.0f} {a / b:7.2f}"
        )
    from gdc_envs.safety.setup import SafetyGymnasiumUnavailable, resolve_python

    try:
        python = resolve_python()
    except SafetyGymnasiumUnavailable as err:
        print(f"goal rows skipped: {err}")
        return
    for env_id in GOAL_IDS:
        runs = [goal_rate(env_id, goal_steps, seed=r) for r in range(repeats)]
        rate = statistics.median(x[0] for x in runs)
        reset_s = statistics.median(x[1] for x in runs)
        stock = stock_goal_rate(python, env_id, goal_steps, repeats)
        print(
            f"{env_id:28s} {rate:18,.0f} {'stock in-process (3.10)':>28s} "
            f"{stock['steps_per_s']:10,.0f} {rate / stock['steps_per_s']:7.2f}"
            f"   reset {reset_s * 1000:.0f} ms vs stock {stock['reset_s'] * 1000:.0f} ms"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=20000, help="environment steps per measurement"
    )
    parser.add_argument("--repeats", type=int, default=5, help="repeats; medians are reported")
    parser.add_argument(
        "--num-envs", type=int, default=8, help="sub-environments of the vector run"
    )
    parser.add_argument(
        "--goal-steps", type=int, default=2000, help="steps per Safety-Gymnasium goal-task run"
    )
    args = parser.parse_args()

    results: dict[str, dict[str, float]] = {}
    classes: dict[tuple[str, str], str] = {}
    # "vector": gym.make_vec's default (the native batched env where one is
    # registered, SyncVectorEnv otherwise); "sync": SyncVectorEnv for every id.
    for kind in ("single", "vector", "sync"):
        samples: dict[str, list[float]] = {i: [] for i in IDS}
        for r in range(args.repeats):
            for env_id in IDS:  # interleaved, so drift hits all ids alike
                if kind == "single":
                    rate, name = single_rate(env_id, args.steps, seed=r)
                else:
                    mode = None if kind == "vector" else "sync"
                    rate, name = vector_rate(env_id, args.steps, args.num_envs, seed=r, mode=mode)
                samples[env_id].append(rate)
                classes[kind, env_id] = name
        results[kind] = {i: statistics.median(v) for i, v in samples.items()}

    print(
        f"{'setting':8s} {'environment':28s} {'steps/s (median)':>18s} {'ratio vs Pendulum':>18s}"
        f"  {'class'}"
    )
    for kind, rates in results.items():
        base = rates["Pendulum-v1"]
        for env_id, rate in rates.items():
            print(
                f"{kind:8s} {env_id:28s} {rate:18,.0f} {rate / base:18.2f}  {classes[kind, env_id]}"
            )
    safety_rows(args.steps, args.goal_steps, args.repeats)


if __name__ == "__main__":
    main()
