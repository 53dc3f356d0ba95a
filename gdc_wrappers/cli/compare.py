"""``gdc compare``: the source's test - train at the nominal risk, evaluate on the risk grid.

Functions:
    * :func:`add_parser` / :func:`run` - the subcommand.
    * :func:`summarize` - per-variant means over seeds with 95% bootstrap CIs
      (:func:`gdc_wrappers.lab.reports.comparison.summarize`, re-exported).
    * :func:`evaluate` - deterministic evaluation episodes of a trained agent
      (:func:`gdc_wrappers.lab.runner.evaluation.evaluate`, re-exported).

Each (variant, seed) run is a ``"compare"`` job of the sweep runner
(:func:`gdc_wrappers.lab.reports.comparison.compare_job`): its result is written to
``<out>/runs/`` as soon as it finishes, so an interrupted comparison loses no finished
run and the same command resumes it. Writes ``<out>/compare.json`` (settings, every
run's per-episode results at the training risk and at each risk of the grid, the
summaries), ``<out>/compare.png`` (evaluation trajectories over the arena on the risk
field ``kappa(s, pi(s))`` of the first GDC variant's seed-0 critic) and
``<out>/compare_risk.png`` (success against the environment's risk).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from ..lab.reports.comparison import summarize
from ..lab.runner.evaluation import evaluate

__all__ = ["DEFAULTS", "add_parser", "evaluate", "run", "summarize"]

#: The built-in default run: plain SAC and A-GDC-SAC, 3 seeds, 12,000 steps, trained at
#: the Optimal Trap's nominal risk and evaluated on the risk grid 0..2; measured 420 s
#: wall on 2 idle CPU cores (training: A-GDC runs ~147 s each, SAC ~94 s).
DEFAULTS: dict[str, Any] = {
    "variants": "sac,agdc",
    "seeds": "0-2",
    "steps": 12_000,
    "eval_episodes": 20,
    "jobs": 2,
    "net": "quick",
    "env": "GDC/OptimalTrap-v0",
    "env_risk": None,
    "out": "gdc_compare",
    "device": "cpu",
}


#: Static so that ``gdc --help`` does not import torch; :data:`gdc_wrappers.lab.runner.agents.VARIANTS` is the truth.
VARIANT_HELP = (
    "sac (plain SB3 SAC), agdc (A-GDC-SAC, cautious controller sign), agdc-paper (eq. 2.7's "
    "printed sign, ERRATA.md item 1), agdc-running (kappa_max follows the batch 95th "
    "percentile instead of the warm-up one), gdc-grad (gradient term only, c=0), gdc-hess (curvature term only), "
    "gdc-fixed (fixed kappa0, no controller), and the constrained baselines sac-lag, pcpo, "
    "focops when gdc_wrappers.baselines provides them"
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import device, finite_nonnegative_float, positive_int
    from ._options import add_env, add_seeds

    d = DEFAULTS
    p = sub.add_parser(
        "compare",
        help="train SAC variants over seeds, evaluate, print a table with bootstrap CIs, plot",
        description=(
            "Train each variant for each seed at the environment's nominal risk, evaluate the "
            "deterministic policy there and on the risk grid, print success rate, violation "
            "rate and return (mean over seeds with a 95% bootstrap CI over seeds) and success "
            "at each risk, and write <out>/compare.json, <out>/compare.png (evaluation "
            "trajectories on the risk field kappa of the A-GDC critic) and "
            "<out>/compare_risk.png (success against risk). Finished runs are kept in "
            "<out>/runs/: an interrupted comparison resumes when run again. The default run - "
            f"plain SAC and A-GDC-SAC on {d['env']}, seeds {d['seeds']}, {d['steps']} steps "
            f"each, [64, 64] ReLU networks, {d['eval_episodes']} evaluation episodes per risk, "
            f"{d['jobs']} parallel jobs - took 7 minutes (420 s) on 2 idle CPU cores."
        ),
    )
    p.add_argument(
        "--variants",
        default=d["variants"],
        help="comma-separated variant names (default: %(default)s): " + VARIANT_HELP,
    )
    add_seeds(p, d["seeds"])
    p.add_argument(
        "--steps",
        type=positive_int,
        default=d["steps"],
        help="environment steps of training per run (default: %(default)s)",
    )
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=d["eval_episodes"],
        help="deterministic evaluation episodes per run and risk level (seeded, the same for "
        "every variant; default: %(default)s)",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=d["jobs"],
        help="parallel worker processes (one torch thread each); 1 runs everything in this "
        "process (default: %(default)s)",
    )
    p.add_argument(
        "--net",
        default=None,
        choices=("quick", "paper"),
        help="hidden layers of actor and critics: quick = [64, 64], paper = [256, 256] (Table 8); "
        "ReLU (default: paper on the Safety-Gymnasium tasks, quick otherwise)",
    )
    add_env(p, d["env"], "Gymnasium id (the figures are drawn for the Optimal Traps)")
    p.add_argument(
        "--env-risk",
        type=finite_nonnegative_float,
        default=d["env_risk"],
        help="training risk of an Optimal Trap (actuation noise scale; default: its nominal "
        "risk, 0.25)",
    )
    p.add_argument(
        "--eval-risks",
        default=None,
        help="comma-separated risk levels of the evaluation (default for the Optimal Traps: "
        "0,0.25,0.5,1,1.5,2; 'none' skips it)",
    )
    p.add_argument(
        "--out",
        default=d["out"],
        help="output folder for compare.json, the figures, runs/ and models/ (default: %(default)s)",
    )
    p.add_argument(
        "--device",
        type=device,
        default=d["device"],
        help="torch device of the agents: cpu, cuda, auto (default: %(default)s)",
    )
    p.add_argument(
        "--plot",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="write the figures (default: yes; --no-plot skips them)",
    )
    p.set_defaults(command="compare")


def parse_risks(text: str | None, env_id: str) -> list[float]:
    """``--eval-risks``: ``None`` gives the Optimal Traps' grid (nothing for other envs)."""
    from gdc_envs.calibration import RISK_GRID

    if text is None:
        return list(RISK_GRID) if "OptimalTrap" in env_id else []
    if text.strip().lower() == "none":
        return []
    import math

    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        values = []
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise ValueError(
            f"--eval-risks must be a comma-separated list of finite numbers >= 0 or 'none', "
            f"received {text!r}"
        )
    if "OptimalTrap" not in env_id:
        raise ValueError(f"--eval-risks needs an Optimal Trap (a risk argument), not {env_id!r}")
    return sorted(set(values))


def run(args: argparse.Namespace) -> int:
    from ..lab.reports import comparison as lab
    from ..lab.runner.agents import DEFAULT_CONFIG, VARIANTS, default_net
    from ..lab.runner.sweep import Job, load_results, run_sweep
    from ._checks import (
        UsageError,
        atomic_path,
        atomic_write_text,
        check_env,
        check_output_dir,
        check_variants,
    )

    if args.net is None:
        args.net = default_net(args.env)
    wall = time.perf_counter()
    variants = check_variants(args.variants, list(VARIANTS))
    seeds = list(args.seeds)
    try:
        eval_risks = parse_risks(args.eval_risks, args.env)
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = check_output_dir(args.out, "--out")
    check_env(args.env)
    trap = "OptimalTrap" in args.env
    if args.env_risk is not None and not trap:
        raise UsageError(f"--env-risk needs an Optimal Trap (a risk argument), not {args.env!r}")
    env_kwargs = {} if args.env_risk is None else {"risk": args.env_risk}
    nominal = None
    if trap:
        import gymnasium as gym

        nominal = float(gym.make(args.env, **env_kwargs).unwrapped.risk)
        env_kwargs = {"risk": nominal}
    from gdc_envs import TRAP_CALIBRATION

    field_variant = next((v for v in variants if VARIANTS[v].uses_gdc), None)
    jobs = [
        Job(
            "compare",
            v,
            s,
            {
                "steps": args.steps,
                "env": args.env,
                "env_kwargs": env_kwargs,
                "eval_risks": eval_risks,
                "net": args.net,
                "device": args.device,
                "eval_episodes": args.eval_episodes,
                "config": DEFAULT_CONFIG.to_dict() if VARIANTS[v].uses_gdc else None,
                "keep_paths": min(5, args.eval_episodes) if s == seeds[0] else 0,
                "field_size": 64
                if (v == field_variant and s == seeds[0] and args.plot and trap)
                else 0,
                "model_dir": str(out / "models"),
                **({"calibration": TRAP_CALIBRATION} if trap else {}),
            },
        )
        for v in variants
        for s in seeds
    ]
    # Slowest runs first, so that the pool does not end on one long straggler.
    jobs.sort(key=lambda j: (not VARIANTS[j.variant].uses_gdc, j.seed))
    risk_text = (
        f", trained at risk {nominal:g}, evaluated at risks {', '.join(f'{r:g}' for r in eval_risks)}"
        if nominal is not None
        else ""
    )
    print(
        f"gdc compare: {len(jobs)} runs ({', '.join(variants)} x seeds {seeds}), {args.steps} "
        f"steps each, net={args.net}{risk_text}, {args.jobs} job(s)",
        flush=True,
    )
    partial = False
    try:
        records = run_sweep(
            jobs,
            out / "runs",
            backend="serial" if args.jobs == 1 else "process",
            max_workers=args.jobs,
        )
    except KeyboardInterrupt:
        partial = True
        keys = {j.key for j in jobs}
        records = [r for r in load_results(out / "runs", "compare") if r["key"] in keys]
        for r in records:
            r["cached"] = True
        print(
            f"\ngdc compare: interrupted after {len(records)} of {len(jobs)} runs; they are kept "
            f"in {out / 'runs'} and the same command resumes from them",
            flush=True,
        )
        if not records:
            return 130
    runs = sorted(
        (r["result"] for r in records),
        key=lambda r: (variants.index(r["variant"]), r["seed"]),
    )
    n_cached = sum(bool(r.get("cached")) for r in records)
    summary = lab.summarize(runs, variants)
    by_risk = lab.summarize_by_risk(runs, variants)
    if nominal is not None:
        print(f"evaluated at the training risk {nominal:g}:")
    print(lab.format_table(summary))
    if by_risk:
        print(lab.format_risk_table(by_risk, nominal))
    lines = lab.reading(summary, by_risk)
    if lines:
        print("reading (training risk; violations at the highest risk):")
        for line in lines:
            print(f"  {line}")

    figures: list[str] = []
    # The figures draw the Optimal Trap's arena and its risk axis; other tasks get the tables.
    if args.plot and trap:
        from ..lab.reports.plotting import plot_trajectories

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
                suptitle=f"{args.env}: deterministic evaluation paths (seed {seeds[0]}, first "
                f"{min(5, args.eval_episodes)} episodes"
                + (f", risk {nominal:g})" if nominal is not None else ")"),
            )
        figures.append(str(fig_path))
        if by_risk:
            risk_path = out / "compare_risk.png"
            with atomic_path(risk_path) as tmp_png:
                lab.plot_success_vs_risk(
                    by_risk,
                    tmp_png,
                    nominal,
                    title=f"{args.env}: success against risk ({len(seeds)} seeds, 95% CI)",
                )
            figures.append(str(risk_path))
    wall = time.perf_counter() - wall
    result = {
        "settings": {
            "variants": variants,
            "seeds": seeds,
            "steps": args.steps,
            "eval_episodes": args.eval_episodes,
            "eval_risks": eval_risks,
            "net": args.net,
            "env": args.env,
            "env_kwargs": env_kwargs,
            "device": args.device,
            "jobs": args.jobs,
            "gdc_config": DEFAULT_CONFIG.to_dict(),
        },
        "partial": partial,
        "summary": summary,
        "summary_by_risk": by_risk,
        "reading": lines,
        "runs": runs,
        "n_cached_runs": n_cached,
        "wall_seconds": wall,
        "figures": figures,
    }
    atomic_write_text(out / "compare.json", json.dumps(result, indent=1))
    print(
        f"wrote {out / 'compare.json'}"
        + (f" and {', '.join(figures)}" if figures else "")
        + f"; wall time {wall:.0f} s"
        + (f" ({n_cached} run(s) read from {out / 'runs'})" if n_cached else "")
        + (" - PARTIAL: interrupted before every run finished" if partial else "")
    )
    return 130 if partial else 0
