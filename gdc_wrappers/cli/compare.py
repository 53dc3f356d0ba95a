"""``gdc compare``: train several agent variants over seeds, evaluate, tabulate, plot.

Functions:
    * :func:`add_parser` / :func:`run` - the subcommand.
    * :func:`run_one` - train and evaluate one (variant, seed) run (a process-pool job).
    * :func:`evaluate` - deterministic evaluation episodes of a trained agent
      (:func:`gdc_wrappers.lab.evaluation.evaluate`, re-exported).
    * :func:`summarize` - per-variant means over seeds with 95% bootstrap CIs.

Writes ``<out>/compare.json`` (settings, every run's per-episode results, the
summary) and ``<out>/compare.png`` (evaluation trajectories over the arena on the
risk field ``kappa(s, pi(s))`` of the first GDC variant's seed-0 critic).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..lab.evaluation import evaluate

__all__ = ["DEFAULTS", "add_parser", "evaluate", "run", "run_one", "summarize"]

#: The built-in default run: measured 468 s (7.8 min) wall on 2 CPU cores with light other
#: load (load average 2-3), and 786 s (13.1 min) while other jobs kept both cores busy (load
#: average 5-7); both runs printed identical tables (seeded).
DEFAULTS: dict[str, Any] = {
    "variants": "sac,agdc",
    "seeds": "3",
    "steps": 10_000,
    "eval_episodes": 20,
    "jobs": 2,
    "net": "quick",
    "env": "GDC/OptimalTrap-v0",
    "env_risk": 1.0,
    "out": "gdc_compare",
    "device": "cpu",
}


#: Static so that ``gdc --help`` does not import torch; :data:`gdc_wrappers.lab.agents.VARIANTS` is the truth.
VARIANT_HELP = (
    "sac (plain SB3 SAC), agdc (A-GDC-SAC, cautious controller sign), agdc-paper (eq. 2.7's "
    "printed sign, ERRATA.md item 1), agdc-running (kappa_max follows the batch 95th "
    "percentile instead of the warm-up one), gdc-grad (gradient term only, c=0), gdc-hess (curvature term only), "
    "gdc-fixed (fixed kappa0, no controller), and the constrained baselines sac-lag, pcpo, "
    "focops when gdc_wrappers.baselines provides them"
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import device, finite_nonnegative_float, positive_int

    d = DEFAULTS
    p = sub.add_parser(
        "compare",
        help="train SAC variants over seeds, evaluate, print a table with bootstrap CIs, plot",
        description=(
            "Train each variant for each seed, evaluate the deterministic policy, print success "
            "rate, violation rate and return (mean over seeds with a 95% bootstrap CI over "
            "seeds), and write <out>/compare.json and <out>/compare.png (evaluation trajectories "
            "on the risk field kappa of the A-GDC critic). The default run - plain SAC and "
            f"A-GDC-SAC on {d['env']}, {d['seeds']} seeds, {d['steps']} steps each, "
            f"[64, 64] ReLU networks, {d['eval_episodes']} evaluation episodes, {d['jobs']} "
            "parallel jobs - took 7.8 minutes on 2 CPU cores (13 minutes while other work kept "
            "both cores busy)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--variants",
        default=d["variants"],
        help="comma-separated variant names: " + VARIANT_HELP,
    )
    p.add_argument(
        "--seeds",
        default=d["seeds"],
        help="a count N (seeds 0..N-1) or a comma-separated list of seeds",
    )
    p.add_argument(
        "--steps",
        type=positive_int,
        default=d["steps"],
        help="environment steps of training per run",
    )
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=d["eval_episodes"],
        help="deterministic evaluation episodes per run (seeded, the same for every variant)",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=d["jobs"],
        help="parallel worker processes (one torch thread each); 1 runs everything in this process",
    )
    p.add_argument(
        "--net",
        default=None,
        choices=("quick", "paper"),
        help="hidden layers of actor and critics: quick = [64, 64], paper = [256, 256] (Table 8); "
        "ReLU (default: paper on the Safety-Gymnasium tasks, quick otherwise)",
    )
    p.add_argument(
        "--env", default=d["env"], help="Gymnasium id (2-D positional observations for the figure)"
    )
    p.add_argument(
        "--env-risk",
        type=finite_nonnegative_float,
        default=d["env_risk"],
        help="the Optimal Trap's risk argument (actuation noise scale)",
    )
    p.add_argument(
        "--out", default=d["out"], help="output folder for compare.json, compare.png and models/"
    )
    p.add_argument(
        "--device",
        type=device,
        default=d["device"],
        help="torch device of the agents (cpu, cuda, auto)",
    )
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.set_defaults(command="compare")


def parse_seeds(text: str) -> list[int]:
    """``"3"`` -> ``[0, 1, 2]``; ``"0,5,9"`` -> ``[0, 5, 9]``."""
    parts = [t.strip() for t in str(text).split(",") if t.strip()]
    try:
        values = [int(t) for t in parts]
    except ValueError as err:
        raise ValueError(
            f"--seeds must be a count or a comma-separated list of integers, received {text!r}"
        ) from err
    if len(values) == 1 and "," not in str(text):
        if values[0] < 1:
            raise ValueError(f"--seeds count must be >= 1, received {values[0]}")
        return list(range(values[0]))
    if any(v < 0 for v in values):
        raise ValueError(f"--seeds must be integers >= 0, received {text!r}")
    if len(set(values)) != len(values) or not values:
        raise ValueError(f"--seeds list must hold distinct integers, received {text!r}")
    return values


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """Train and evaluate one run; ``job`` holds plain values (it crosses process boundaries)."""
    import torch

    from ..config import GDCConfig
    from ..lab.agents import VARIANTS, build_agent

    torch.set_num_threads(1)
    start = time.perf_counter()
    variant = VARIANTS[job["variant"]]
    config = GDCConfig.from_dict(job["config"]) if job.get("config") else None
    env_kwargs = job.get("env_kwargs") or {}
    agent = build_agent(
        job["variant"],
        job["env"],
        job["seed"],
        config,
        job["device"],
        net=job["net"],
        env_kwargs=env_kwargs,
    )
    callback = None
    if variant.uses_gdc:
        from ..sb3 import GDCCallback

        callback = GDCCallback()
    agent.learn(total_timesteps=job["steps"], callback=callback)
    train_seconds = time.perf_counter() - start
    result: dict[str, Any] = {
        "variant": job["variant"],
        "seed": job["seed"],
        "steps": job["steps"],
        "train_seconds": train_seconds,
        "eval": evaluate(
            agent,
            job["env"],
            job["eval_episodes"],
            10_000 + 1000 * job["seed"],
            env_kwargs,
            keep_paths=job.get("keep_paths", 0),
        ),
    }
    if callback is not None and callback.history:
        result["gdc_final"] = {k: _json_float(v) for k, v in callback.history[-1].items()}
        result["gdc_config"] = agent.replay_buffer.gdc_state.config.to_dict()
    if job.get("field_size") and variant.uses_gdc:
        from ..lab.plotting import risk_field

        X, Y, kappa = risk_field(
            agent,
            agent.replay_buffer.gdc_state.config,
            agent.get_env().envs[0].unwrapped,
            size=job["field_size"],
        )
        result["field"] = {
            "X": X.tolist(),
            "Y": Y.tolist(),
            "kappa": [[_json_float(v) for v in row] for row in kappa],
        }
    if job.get("model_dir"):
        path = Path(job["model_dir"]) / f"{job['variant']}_seed{job['seed']}.zip"
        from ._checks import atomic_path, atomic_write_text

        with atomic_path(path) as tmp:
            agent.save(str(tmp))
        meta = {k: job[k] for k in ("variant", "env", "seed", "steps", "net")}
        atomic_write_text(
            path.with_suffix(".json"), json.dumps(meta, indent=1)
        )  # gdc eval reads it
        result["model"] = str(path)
    result["seconds"] = time.perf_counter() - start
    return result


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def summarize(runs: Sequence[dict[str, Any]], variants: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per variant: mean over seeds of the per-seed success rate, violation rate and return,
    with a 95% bootstrap CI over seeds (:func:`gdc_wrappers.core.metrics.bootstrap_ci`)."""
    import numpy as np

    from ..core.metrics import bootstrap_ci

    summary: dict[str, dict[str, Any]] = {}
    for name in variants:
        mine = [r for r in runs if r["variant"] == name]
        if not mine:
            continue
        per_seed = {
            "success_rate": [float(np.mean(r["eval"]["success"])) for r in mine],
            "violation_rate": [float(np.mean(r["eval"]["violation"])) for r in mine],
            "return": [float(np.mean(r["eval"]["return"])) for r in mine],
        }
        entry: dict[str, Any] = {
            "n_seeds": len(mine),
            "train_seconds": float(np.mean([r["train_seconds"] for r in mine])),
        }
        for key, values in per_seed.items():
            mean, low, high = bootstrap_ci(values, confidence=0.95, seed=0)
            entry[key] = {"mean": mean, "low": low, "high": high, "per_seed": values}
        summary[name] = entry
    return summary


def _format_table(summary: dict[str, dict[str, Any]]) -> str:
    head = f"{'variant':12s} {'seeds':>5s}  {'success rate':>22s}  {'violation rate':>22s}  {'return':>24s}  {'train s':>7s}"
    lines = [head, "-" * len(head)]
    for name, e in summary.items():
        cells = []
        for key, width, fmt in (
            ("success_rate", 22, ".2f"),
            ("violation_rate", 22, ".2f"),
            ("return", 24, ".1f"),
        ):
            s = e[key]
            cells.append(f"{s['mean']:{fmt}} [{s['low']:{fmt}}, {s['high']:{fmt}}]".rjust(width))
        lines.append(
            f"{name:12s} {e['n_seeds']:5d}  {cells[0]}  {cells[1]}  {cells[2]}  {e['train_seconds']:7.0f}"
        )
    lines.append("mean over seeds [95% bootstrap CI over seeds]; violation = episode with cost > 0")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    from tqdm import tqdm

    from ..lab.agents import DEFAULT_CONFIG, VARIANTS, default_net

    if args.net is None:
        args.net = default_net(args.env)
    from ._checks import (
        UsageError,
        atomic_path,
        atomic_write_text,
        check_env,
        check_output_dir,
        check_variants,
    )

    wall = time.perf_counter()
    variants = check_variants(args.variants, list(VARIANTS))
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = check_output_dir(args.out, "--out")
    check_env(args.env)
    env_kwargs = {"risk": args.env_risk} if "OptimalTrap" in args.env else {}
    field_variant = next((v for v in variants if VARIANTS[v].uses_gdc), None)
    jobs = [
        {
            "variant": v,
            "seed": s,
            "steps": args.steps,
            "env": args.env,
            "env_kwargs": env_kwargs,
            "net": args.net,
            "device": args.device,
            "eval_episodes": args.eval_episodes,
            "config": DEFAULT_CONFIG.to_dict() if VARIANTS[v].uses_gdc else None,
            "keep_paths": min(5, args.eval_episodes) if s == seeds[0] else 0,
            "field_size": 64 if (v == field_variant and s == seeds[0] and not args.no_plot) else 0,
            "model_dir": str(out / "models"),
        }
        for v in variants
        for s in seeds
    ]
    # Slowest runs first, so that the pool does not end on one long straggler.
    jobs.sort(key=lambda j: (not VARIANTS[j["variant"]].uses_gdc, j["seed"]))
    print(
        f"gdc compare: {len(jobs)} runs ({', '.join(variants)} x seeds {seeds}), {args.steps} steps each, "
        f"net={args.net}, {args.jobs} job(s)",
        flush=True,
    )
    runs: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc="runs", unit="run")
    if args.jobs == 1:
        for job in jobs:
            runs.append(run_one(job))
            bar.update()
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with ProcessPoolExecutor(
            max_workers=min(args.jobs, len(jobs)), mp_context=get_context("spawn")
        ) as pool:
            futures = {pool.submit(run_one, job): job for job in jobs}
            for fut in as_completed(futures):
                res = fut.result()
                runs.append(res)
                bar.set_postfix_str(f"{res['variant']} seed {res['seed']}: {res['seconds']:.0f}s")
                bar.update()
    bar.close()
    runs.sort(key=lambda r: (variants.index(r["variant"]), r["seed"]))
    summary = summarize(runs, variants)
    print(_format_table(summary))

    fig_path = None
    if not args.no_plot:
        from ..lab.plotting import plot_trajectories

        field_run = next((r for r in runs if "field" in r), None)
        field = None
        if field_run is not None:
            import numpy as np

            f = field_run["field"]
            kappa = np.array(
                [[np.nan if v is None else v for v in row] for row in f["kappa"]], dtype=float
            )
            field = (np.asarray(f["X"]), np.asarray(f["Y"]), kappa)
        panels = {r["variant"]: r["eval"]["paths"] for r in runs if r["seed"] == seeds[0]}
        titles = {
            name: f"{name}: success {summary[name]['success_rate']['mean']:.2f}, "
            f"violations {summary[name]['violation_rate']['mean']:.2f}"
            for name in panels
        }
        fig_path = out / "compare.png"
        with atomic_path(fig_path) as tmp_png:
            plot_trajectories(
                panels,
                tmp_png,
                field=field,
                field_label=f"kappa(s, pi(s)) of {field_variant} (seed {seeds[0]})"
                if field
                else "kappa",
                titles=titles,
                suptitle=f"{args.env}: deterministic evaluation paths (seed {seeds[0]}, first {min(5, args.eval_episodes)} episodes)",
            )
    wall = time.perf_counter() - wall
    result = {
        "settings": {
            "variants": variants,
            "seeds": seeds,
            "steps": args.steps,
            "eval_episodes": args.eval_episodes,
            "net": args.net,
            "env": args.env,
            "env_kwargs": env_kwargs,
            "device": args.device,
            "jobs": args.jobs,
            "gdc_config": DEFAULT_CONFIG.to_dict(),
        },
        "summary": summary,
        "runs": runs,
        "wall_seconds": wall,
        "figure": None if fig_path is None else str(fig_path),
    }
    atomic_write_text(out / "compare.json", json.dumps(result, indent=1))
    print(
        f"wrote {out / 'compare.json'}"
        + (f" and {fig_path}" if fig_path else "")
        + f"; wall time {wall:.0f} s"
    )
    return 0
