"""Steps per second of the GDC traps against Pendulum-v1, measured in one run.

Prints medians over repeats for single environments (through ``gym.make``, with
Gymnasium's default wrappers), for ``gym.make_vec``'s default vectorisation (the
natively batched ``OptimalTrapVectorEnv`` and ``DynamicOptimalTrapVectorEnv``;
Pendulum has none and gets ``SyncVectorEnv``) and for ``SyncVectorEnv``
everywhere, and the ratio trap / Pendulum. The last column names the class
that ran. Goal: ratio >= 1.0 single and vectorised.

Usage:
    python benchmarks/bench_env.py [--steps 20000] [--repeats 5] [--num-envs 8]
"""

from __future__ import annotations

import argparse
import statistics
import time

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=20000, help="environment steps per measurement"
    )
    parser.add_argument("--repeats", type=int, default=5, help="repeats; medians are reported")
    parser.add_argument(
        "--num-envs", type=int, default=8, help="sub-environments of the vector run"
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


if __name__ == "__main__":
    main()
