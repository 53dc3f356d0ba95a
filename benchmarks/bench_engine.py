"""Per-seed update throughput of the seed-batched engine against SB3's ``SAC.train``.

For each network (``[64, 64]`` and ``[256, 256]`` ReLU actor and twin critics, batch 256,
``GDC/OptimalTrap-v0``'s sizes: 2-D observations and actions) and each number of seeds
S = 1, 10, 30, the script times, interleaved round by round in this one process with one
torch thread:

* SB3: one ``SAC`` model's ``train(1, 256)`` on a replay buffer of random transitions
  (the time of one seed's update);
* the engine's SAC: one :meth:`~gdc_wrappers.batched.sac.StackedSAC.update` of S seeds,
  including the minibatch gather from ``(S, N, ...)`` buffers and the per-seed noise
  draws;
* the engine's A-GDC: one :meth:`~gdc_wrappers.batched.agdc.StackedAGDC.update_gdc` at
  the lab's GDC settings (the softplus surrogate's closed form, adaptive controller), with
  the risk on the stacked path (one core call for all seeds, the default) and on the
  per-seed path (one core call per seed), and on the stacked path with the closed form
  through ``torch.compile`` (``compile_risk=True``; its one-time compile is printed apart).

It prints per-seed updates per second, the engine/SB3 ratio per seed and the engine's
A-GDC/SAC ratio (both risk paths), each a median over the rounds (each round a block of updates). The
machine's load moves the absolute numbers; the ratios come from the same rounds.

Then whole training, as the lab runs it (``--train-steps``, default 12,000: Table 3's
budget): one seed group of ``--train-seeds`` (10) seeds on the engine
(:func:`~gdc_wrappers.lab.runner.engine.train_batched`) against ``--sb3-runs`` (2) of the
same seeds trained one by one on SB3 (:func:`~gdc_wrappers.lab.runner.train.train`), for
SAC and A-GDC at Table 3's settings; per-seed env steps per second (the engine's group
time divided by its seeds), alternating engine and SB3 runs. Every SB3 run of a setting
does the same operations, so a few stand for all ten; ``--train-steps 0`` skips it.

Run: ``python benchmarks/bench_engine.py`` (``--quick``: fewer rounds and 3,000 training
steps; ``--device cuda`` adds the engine's update rows on a GPU when one is present).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

import gdc_envs  # noqa: F401
from gdc_wrappers.batched import StackedAGDC, StackedBatch, StackedSAC
from gdc_wrappers.lab.runner.agents import DEFAULT_CONFIG

__all__ = ["main"]

BATCH, N_ROWS = 256, 5000


def _sb3_model(arch: list[int]) -> SAC:
    env = gym.make("GDC/OptimalTrap-v0")
    model = SAC(
        "MlpPolicy",
        env,
        seed=0,
        batch_size=BATCH,
        learning_rate=1e-3,
        policy_kwargs={"net_arch": arch},
        device="cpu",
    )
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    buf = model.replay_buffer
    for _ in range(N_ROWS):
        obs = rng.uniform(-1, 1, (1, 2)).astype(np.float32)
        buf.add(
            obs,
            obs,
            rng.uniform(-1, 1, (1, 2)).astype(np.float32),
            rng.standard_normal(1).astype(np.float32),
            np.zeros(1),
            [{}],
        )
    return model


class _Buffers:
    """``(S, N, ...)`` random transitions and a sampler that gathers one minibatch per seed."""

    def __init__(self, n_seeds: int, device: torch.device) -> None:
        g = torch.Generator().manual_seed(0)
        self.obs = (torch.rand(n_seeds, N_ROWS, 2, generator=g) * 2 - 1).to(device)
        self.actions = (torch.rand(n_seeds, N_ROWS, 2, generator=g) * 2 - 1).to(device)
        self.rewards = torch.randn(n_seeds, N_ROWS, 1, generator=g).to(device)
        self.dones = torch.zeros(n_seeds, N_ROWS, 1, device=device)
        self.costs = (torch.rand(n_seeds, N_ROWS, generator=g) < 0.01).float().to(device)
        self.gens = [torch.Generator().manual_seed(s) for s in range(n_seeds)]
        self.n_seeds, self.device = n_seeds, device

    def sample(self) -> tuple[StackedBatch, torch.Tensor, torch.Tensor, torch.Tensor]:
        rows = torch.stack([torch.randint(0, N_ROWS, (BATCH,), generator=g) for g in self.gens])
        noise = torch.stack([torch.randn(2, BATCH, 2, generator=g) for g in self.gens], dim=1)
        rows, noise = rows.to(self.device), noise.to(self.device)

        def take(x: torch.Tensor) -> torch.Tensor:
            index = rows.reshape(*rows.shape, *([1] * (x.ndim - 2))).expand(-1, -1, *x.shape[2:])
            return torch.gather(x, 1, index)

        obs = take(self.obs)
        batch = StackedBatch(obs, take(self.actions), obs, take(self.dones), take(self.rewards))
        return batch, noise[0], noise[1], take(self.costs)


def _timer(fn: Callable[[], object], n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def _rows(arch: list[int], n_seeds: int, rounds: int, device: torch.device) -> dict[str, float]:
    model = _sb3_model(arch)
    sac = StackedSAC(n_seeds, 2, 2, arch).to(device)
    config = DEFAULT_CONFIG.replace(warmup_steps=0)
    agdc = StackedAGDC(n_seeds, 2, 2, arch, gdc_config=config, risk_path="stacked").to(device)
    per_seed = StackedAGDC(n_seeds, 2, 2, arch, gdc_config=config, risk_path="per_seed")
    per_seed = per_seed.to(device)
    compiled = StackedAGDC(
        n_seeds, 2, 2, arch, gdc_config=config, risk_path="stacked", compile_risk=True
    ).to(device)
    buffers = _Buffers(n_seeds, device)

    def sac_step() -> None:
        batch, noise, next_noise, _ = buffers.sample()
        sac.update(batch, noise, next_noise)

    def agdc_step() -> None:
        batch, noise, next_noise, costs = buffers.sample()
        agdc.update_gdc(batch, noise, next_noise, costs)

    def per_seed_step() -> None:
        batch, noise, next_noise, costs = buffers.sample()
        per_seed.update_gdc(batch, noise, next_noise, costs)

    def compiled_step() -> None:
        batch, noise, next_noise, costs = buffers.sample()
        compiled.update_gdc(batch, noise, next_noise, costs)

    def sb3_step() -> None:
        model.train(gradient_steps=1, batch_size=BATCH)

    start = time.perf_counter()
    compiled_step()  # the first call compiles the closed form for this shape
    compile_s = time.perf_counter() - start
    for fn in (sb3_step, sac_step, agdc_step, per_seed_step, compiled_step):  # warm-up
        _timer(fn, 2)
    times: dict[str, list[float]] = {
        "sb3": [],
        "sac": [],
        "agdc": [],
        "per_seed": [],
        "compiled": [],
    }
    block = max(2, 20 // n_seeds)
    for _ in range(rounds):
        times["sb3"].append(_timer(sb3_step, 10))
        times["sac"].append(_timer(sac_step, block))
        times["agdc"].append(_timer(agdc_step, block))
        times["per_seed"].append(_timer(per_seed_step, block))
        times["compiled"].append(_timer(compiled_step, block))
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    sync()
    speedups = [b * n_seeds / e for b, e in zip(times["sb3"], times["sac"], strict=True)]
    gdc_ratio = [a / e for a, e in zip(times["agdc"], times["sac"], strict=True)]
    per_seed_ratio = [a / e for a, e in zip(times["per_seed"], times["sac"], strict=True)]
    compiled_ratio = [a / e for a, e in zip(times["compiled"], times["sac"], strict=True)]
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "sb3_per_s": 1.0 / med["sb3"],
        "sac_per_s": n_seeds / med["sac"],
        "agdc_per_s": n_seeds / med["agdc"],
        "speedup": statistics.median(speedups),
        "agdc_over_sac": statistics.median(gdc_ratio),
        "per_seed_over_sac": statistics.median(per_seed_ratio),
        "compiled_over_sac": statistics.median(compiled_ratio),
        "compile_s": compile_s,
    }


def _training_rows(steps: int, n_seeds: int, sb3_runs: int) -> None:
    """Whole-training per-seed steps per second: one engine seed group against SB3 runs."""
    from gdc_wrappers.lab.experiments import trap_setting
    from gdc_wrappers.lab.runner.engine import train_batched
    from gdc_wrappers.lab.runner.jobs import trap_spec
    from gdc_wrappers.lab.runner.train import train
    from gdc_wrappers.lab.settings import BUDGETS

    setting = trap_setting(BUDGETS["small"], steps=steps)
    print(
        f"\nwhole training, {steps:,} steps at Table 3's settings: engine S={n_seeds} "
        f"against {sb3_runs} SB3 run(s) of the same seeds, per-seed env steps/s"
    )
    print(f"{'variant':8} {'engine steps/s/seed':>20} {'SB3 steps/s':>12} {'x SB3':>6}")
    for variant in ("sac", "agdc"):
        specs = [trap_spec(variant, seed, setting) for seed in range(n_seeds)]
        start = time.perf_counter()
        train_batched(specs)
        engine = n_seeds * steps / (time.perf_counter() - start)
        sb3 = []
        for spec in specs[:sb3_runs]:
            start = time.perf_counter()
            train(spec)
            sb3.append(steps / (time.perf_counter() - start))
        median = statistics.median(sb3)
        print(f"{variant:8} {engine:>20.1f} {median:>12.1f} {engine / median:>6.2f}", flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 rounds instead of 7")
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    parser.add_argument("--seeds", default="1,10,30", help="comma-separated S values")
    parser.add_argument(
        "--train-steps", type=int, default=None, help="whole-training steps (12000; 0 skips)"
    )
    parser.add_argument("--train-seeds", type=int, default=10, help="the engine's seed group")
    parser.add_argument("--sb3-runs", type=int, default=2, help="SB3 runs to compare with")
    parser.add_argument("--skip-updates", action="store_true", help="only the whole-training rows")
    args = parser.parse_args(argv)
    train_steps = (
        args.train_steps if args.train_steps is not None else (3000 if args.quick else 12000)
    )
    torch.set_num_threads(1)
    rounds = 3 if args.quick else 7
    devices = [torch.device("cpu")]
    if args.device == "cuda" and torch.cuda.is_available():
        devices.append(torch.device("cuda"))
    print(f"torch {torch.__version__}, 1 thread, batch {BATCH}, {rounds} rounds, medians")
    print(
        f"{'device':6} {'net':>10} {'S':>3} {'SB3 upd/s':>10} {'engine SAC upd/s/seed':>22} "
        f"{'x SB3':>6} {'engine A-GDC upd/s/seed':>24} {'A-GDC/SAC':>9} "
        f"{'per-seed risk A-GDC/SAC':>23} {'compiled risk A-GDC/SAC':>23} {'compile s':>9}"
    )
    for device in devices if not args.skip_updates else []:
        for arch in ([64, 64], [256, 256]):
            for n_seeds in [int(x) for x in args.seeds.split(",")]:
                r = _rows(arch, n_seeds, rounds, device)
                print(
                    f"{device.type:6} {arch!s:>10} {n_seeds:>3} {r['sb3_per_s']:>10.1f} "
                    f"{r['sac_per_s']:>22.1f} {r['speedup']:>6.2f} {r['agdc_per_s']:>24.1f} "
                    f"{r['agdc_over_sac']:>9.2f} {r['per_seed_over_sac']:>23.2f} "
                    f"{r['compiled_over_sac']:>23.2f} {r['compile_s']:>9.1f}",
                    flush=True,
                )
    if train_steps > 0:
        _training_rows(train_steps, args.train_seeds, args.sb3_runs)


if __name__ == "__main__":
    main()
