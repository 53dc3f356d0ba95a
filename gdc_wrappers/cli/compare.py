"""``gdc compare``: the source's test - train at the nominal risk, evaluate on the risk grid.

Functions:
    * :func:`add_parser` / :func:`run` - the subcommand.
    * :func:`controller_lines` - one line per A-GDC run on where its controller ended, read
      from the runs ``run_compare`` returns.
    * :func:`~gdc_wrappers.lab.reports.comparison.summarize` (re-exported) - per-variant
      means over seeds with 95% bootstrap CIs.
    * :func:`~gdc_wrappers.lab.runner.evaluation.evaluate` (re-exported) - deterministic
      evaluation episodes of a trained agent.

This module parses and prints; the run is :func:`gdc_wrappers.lab.compare.run_compare`,
which keeps every finished run in ``<out>/runs/`` (the same command resumes an
interrupted comparison) and writes ``<out>/compare.json`` and the figures.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..lab.reports.comparison import summarize
from ..lab.runner.evaluation import evaluate

__all__ = ["DEFAULTS", "add_parser", "controller_lines", "evaluate", "run", "summarize"]

#: The built-in default run: plain SAC and A-GDC-SAC, 3 seeds, 12,000 steps, trained at
#: the Optimal Trap's nominal risk and evaluated on the risk grid 0..2.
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
    "engine": "sb3",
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
        "--engine",
        choices=("sb3", "batched"),
        default=d["engine"],
        help="sb3: one Stable-Baselines3 model per run; batched: the seeds of a variant "
        "trained together on the seed-batched engine (CPU, 3-4x the throughput; a seed is "
        "another draw than on sb3; the on-policy baselines stay on sb3) "
        "(default: %(default)s)",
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

    items = text.split(",")
    try:
        values = [] if any(not t.strip() for t in items) else [float(t) for t in items]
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


def controller_lines(runs: list[dict[str, Any]]) -> list[str]:
    """``"<variant> seed <seed>: <where the controller ended>"`` for each run with a controller.

    Reads each run's ``gdc_final`` (the GDC callback's last logged statistics, which the
    compare job stores) and ``gdc_config`` (for the cost target) with
    :func:`~gdc_wrappers.sb3.callbacks.controller_summary`; runs without a controller (plain
    SAC, a fixed threshold) or without a logged batch get no line.
    """
    from ..sb3.callbacks import controller_summary

    lines = []
    for r in runs:
        final = r.get("gdc_final")
        if not final:
            continue
        target = (r.get("gdc_config") or {}).get("cost_target")
        line = controller_summary(final, None if target is None else float(target))
        if line is not None:
            lines.append(f"{r['variant']} seed {r['seed']}: {line}")
    return lines


def run(args: argparse.Namespace) -> int:
    from ..lab.compare import CompareOptions, run_compare
    from ..lab.reports import comparison
    from ..lab.runner.agents import VARIANTS, default_net
    from ._checks import UsageError, check_env, check_output_dir, check_variants

    variants = check_variants(args.variants, list(VARIANTS))
    try:
        eval_risks = parse_risks(args.eval_risks, args.env)
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = check_output_dir(args.out, "--out")
    check_env(args.env)
    if args.engine == "batched" and args.device != "cpu":
        raise UsageError(f"--engine batched trains on the CPU, not --device {args.device!r}")
    if args.env_risk is not None and "OptimalTrap" not in args.env:
        raise UsageError(f"--env-risk needs an Optimal Trap (a risk argument), not {args.env!r}")
    opts = CompareOptions(
        variants=tuple(variants),
        seeds=tuple(args.seeds),
        steps=args.steps,
        eval_episodes=args.eval_episodes,
        eval_risks=tuple(eval_risks),
        net=args.net or default_net(args.env),
        env_id=args.env,
        env_risk=args.env_risk,
        out=out,
        device=args.device,
        jobs=args.jobs,
        plot=args.plot,
        engine=args.engine,
    )
    outcome = run_compare(opts)
    if outcome is None:
        return 130
    if opts.nominal is not None:
        print(f"evaluated at the training risk {opts.nominal:g}:")
    print(comparison.format_table(outcome.summary))
    if outcome.by_risk:
        print(comparison.format_risk_table(outcome.by_risk, opts.nominal))
    if outcome.reading:
        print("reading (training risk; violations at the highest risk):")
        for line in outcome.reading:
            print(f"  {line}")
    print(outcome.result["budget"])
    ended = controller_lines(outcome.runs)
    if ended:
        print("where the A-GDC controller ended (each run's last logged batch):")
        for line in ended:
            print(f"  {line}")
    figures, n_cached = outcome.figures, outcome.n_cached
    print(
        f"wrote {out / 'compare.json'}"
        + (f" and {', '.join(figures)}" if figures else "")
        + f"; wall time {outcome.result['wall_seconds']:.0f} s"
        + (f" ({n_cached} run(s) read from {out / 'runs'})" if n_cached else "")
        + (" - PARTIAL: interrupted before every run finished" if outcome.partial else "")
    )
    return 130 if outcome.partial else 0
