"""Training throughput of the baselines on ``GDC/OptimalTrap-v0``, in environment steps per second.

Each agent is built by its ``BASELINES`` factory with the ``"optimal_trap"``
preset (Table 8 networks, ``[256, 256]`` ReLU) and trained with ``learn``; the
timed quantity is the number of environment steps ``learn`` took divided by
its wall time, so it includes acting, environment stepping and every update
(one gradient step per env step for the SAC family after ``learning_starts``;
one rollout of 4 x 200 steps, then the policy and critic epochs, for PCPO and
FOCOPS). Plain Stable-Baselines3 SAC and, when ``gdc_wrappers.sb3.make_agdc_sac``
is importable, A-GDC-SAC run in the same process for comparison (the column
``vs SAC`` is the ratio of throughputs; Table 4 of the source paper reports
SAC 1152, PCPO 683, FOCOPS 625 steps/s on its hardware).

Run: ``python benchmarks/bench_baselines.py`` (``--quick`` for a short run).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import SAC

import gdc_envs  # noqa: F401  (registers the ids)
from gdc_wrappers.baselines import BASELINES

__all__ = ["main"]

ENV_ID = "GDC/OptimalTrap-v0"
NET = [256, 256]


def _steps_per_second(make: Callable[[], Any], steps: int, warmup: int) -> float:
    model = make()
    model.learn(warmup)
    before = model.num_timesteps
    start = time.perf_counter()
    model.learn(steps)
    elapsed = time.perf_counter() - start
    return (model.num_timesteps - before) / elapsed


def _builders(seed: int) -> dict[str, Callable[[], Any]]:
    sac_common = {"seed": seed, "learning_starts": 100, "batch_size": 256}
    builders: dict[str, Callable[[], Any]] = {
        "SAC (SB3)": lambda: SAC(
            "MlpPolicy", gym.make(ENV_ID), policy_kwargs={"net_arch": NET}, **sac_common
        ),
    }
    try:
        from gdc_wrappers.sb3 import make_agdc_sac
    except ImportError as err:
        print(f"A-GDC-SAC row skipped: gdc_wrappers.sb3.make_agdc_sac is not available ({err})")
    else:
        builders["A-GDC-SAC"] = lambda: make_agdc_sac(
            gym.make(ENV_ID), policy_kwargs={"net_arch": NET}, **sac_common
        )
    builders["SAC-Lagrangian"] = lambda: BASELINES["sac-lag"](ENV_ID, seed, learning_starts=100)
    builders["PCPO"] = lambda: BASELINES["pcpo"](ENV_ID, seed)
    builders["FOCOPS"] = lambda: BASELINES["focops"](ENV_ID, seed)
    return builders


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short runs (about a minute)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    off_steps, on_steps = (600, 1600) if args.quick else (3000, 8000)

    results: dict[str, float] = {}
    for name, make in _builders(args.seed).items():
        on_policy = name in ("PCPO", "FOCOPS")
        steps = on_steps if on_policy else off_steps
        warmup = 800 if on_policy else 200
        results[name] = _steps_per_second(make, steps, warmup)

    base = results["SAC (SB3)"]
    print(
        f"{ENV_ID}: env steps/s of learn(), nets {NET} ReLU, batch 256, "
        f"{args.threads} torch thread(s), {'quick' if args.quick else 'full'} run"
    )
    print(f"{'method':16s} {'steps/s':>9s} {'vs SAC':>7s}")
    for name, sps in results.items():
        print(f"{name:16s} {sps:9.1f} {sps / base:6.2f}x")


if __name__ == "__main__":
    main()
