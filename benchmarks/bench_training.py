"""Overhead of A-GDC-SAC per gradient step, against plain Stable-Baselines3 SAC.

Both agents get the same networks (Table 8: ``[256, 256]`` ReLU actor and twin
critics), batch 256, and a replay buffer filled with the same random-action
transitions of ``GDC/OptimalTrap-v0``. Then ``model.train(gradient_steps, 256)``
is timed for plain SAC and for each A-GDC configuration, interleaved round by
round in this one process (after a warm-up round), and the ratios of the median
times per gradient step are printed, of CPU time (the process's own, which other
jobs on a shared machine disturb far less) and of wall time. The goal is at most 1.25x plain SAC.

The A-GDC step adds, per batch: the risk of the minimum of the twin target critics
(gradient and curvature in the action), the controller update and the shaping. The
draw ``a' ~ pi(s')`` and the target critics' values at ``(s', a')`` that the risk needs
are the ones the SAC target needs too (``AGDCSAC.train`` shares them); the row timed
with SB3's own ``SAC.train`` shows what that sharing saves. Which risk configuration is
used decides the cost; the rows show the choices (ReLU critics need smoothing for a nonzero curvature
term, ERRATA.md, item 3: the deterministic softplus surrogate, the default for them,
or the Gaussian mollifier's Stein estimators).

Run: ``python benchmarks/bench_training.py`` (``--quick`` for a short run,
``--profile`` to print where the A-GDC step spends its time).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import SAC

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.lab.runner.agents import PAPER_NET
from gdc_wrappers.sb3 import make_agdc_sac

__all__ = ["CONFIGS", "UNSHARED", "main"]

#: name -> GDC configuration timed against plain SAC.
CONFIGS: dict[str, GDCConfig] = {
    "gradient only (c=0)": GDCConfig(c=0.0, mollifier="none", warmup_steps=10),
    "exact autodiff Hessian (mollifier none)": GDCConfig(mollifier="none", warmup_steps=10),
    "softplus surrogate ('softplus' preset, default for ReLU)": GDCConfig.preset(
        "softplus", warmup_steps=10
    ),
    "Stein zero-order, 4 pairs": GDCConfig.preset(
        "relu", mollifier="gaussian_zero_order", n_samples=4, warmup_steps=10
    ),
    "Stein first-order, 4 pairs (the experiments' ablation)": GDCConfig.preset(
        "relu", n_samples=4, warmup_steps=10
    ),
    "Stein first-order, 16 pairs ('relu' preset)": GDCConfig.preset("relu", warmup_steps=10),
}
#: Rows timed with SB3's own ``SAC.train`` (``shared_target=False``): the target draws a
#: second ``a'`` and evaluates the target critics again, as before the shared target.
UNSHARED: dict[str, GDCConfig] = {
    "softplus, SB3's SAC.train (no shared target)": CONFIGS[
        "softplus surrogate ('softplus' preset, default for ReLU)"
    ],
}


def _fill(model: Any, n: int) -> Any:
    # learning_starts == n: learn() only collects random-action transitions and sets up the logger.
    model.learning_starts = n
    model.learn(n)
    return model


def _time_train(model: Any, steps: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) per gradient step."""
    wall, cpu = time.perf_counter(), time.process_time()
    model.train(gradient_steps=steps, batch_size=256)
    return (time.perf_counter() - wall) / steps, (time.process_time() - cpu) / steps


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds and steps")
    parser.add_argument(
        "--rounds", type=int, default=None, help="timed rounds (default 5; quick 2)"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="gradient steps per round (default 100; quick 30)"
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (default 1, for stable timings)"
    )
    parser.add_argument(
        "--only", default=None, help="time only the configurations whose name contains this"
    )
    parser.add_argument(
        "--profile", action="store_true", help="profile one round of each A-GDC configuration"
    )
    args = parser.parse_args(argv)
    rounds = args.rounds or (2 if args.quick else 5)
    steps = args.steps or (30 if args.quick else 100)
    torch.set_num_threads(args.threads)
    configs = {k: v for k, v in CONFIGS.items() if args.only is None or args.only in k}

    common = {
        "policy_kwargs": {"net_arch": list(PAPER_NET)},
        "batch_size": 256,
        "seed": 0,
        "verbose": 0,
    }
    fill = 2000
    models: dict[str, Any] = {
        "plain SAC": _fill(SAC("MlpPolicy", gym.make("GDC/OptimalTrap-v0"), **common), fill)
    }
    for name, cfg in configs.items():
        models[name] = _fill(make_agdc_sac(gym.make("GDC/OptimalTrap-v0"), cfg, **common), fill)
    for name, cfg in UNSHARED.items():
        if args.only is None or args.only in name:
            env = gym.make("GDC/OptimalTrap-v0")
            model = make_agdc_sac(env, cfg, shared_target=False, **common)
            models[name] = _fill(model, fill)

    for model in models.values():  # warm-up round (allocations, first-call overheads)
        _time_train(model, max(5, steps // 5))
    walls: dict[str, list[float]] = {name: [] for name in models}
    cpus: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            wall, cpu = _time_train(model, steps)
            walls[name].append(wall)
            cpus[name].append(cpu)

    base_wall = statistics.median(walls["plain SAC"])
    base_cpu = statistics.median(cpus["plain SAC"])
    print(
        f"gradient steps/s, batch 256, net {PAPER_NET} ReLU, {rounds} rounds x {steps} steps, "
        f"{args.threads} torch thread(s); medians over rounds"
    )
    print(f"{'variant':56s} {'cpu ms':>7s} {'ratio':>6s} {'wall ms':>8s} {'ratio':>6s}")
    for name in models:
        cpu, wall = statistics.median(cpus[name]), statistics.median(walls[name])
        print(
            f"{name:56s} {1e3 * cpu:7.2f} {cpu / base_cpu:5.2f}x {1e3 * wall:8.2f} "
            f"{wall / base_wall:5.2f}x"
        )
    print(
        "cpu: this process's CPU time (robust to other load on a shared machine); "
        "wall: elapsed time"
    )
    print("goal: A-GDC <= 1.25x plain SAC per update (the source reports 1.56x)")

    if args.profile:
        for name, model in models.items():
            if name == "plain SAC":
                continue
            prof = cProfile.Profile()
            prof.enable()
            model.train(gradient_steps=steps, batch_size=256)
            prof.disable()
            print(f"\n--- profile: {name} ---")
            pstats.Stats(prof).sort_stats("cumulative").print_stats(18)


if __name__ == "__main__":
    main()
