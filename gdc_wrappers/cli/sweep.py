"""``gdc sweep``: run a grid of (variant, seed, setting) jobs with a resumable cache."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ._options import add_json, add_progress, add_seeds, parse_seeds

__all__ = ["add_parser", "parse_assignment", "parse_seeds", "print_summary", "run"]


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_assignment(text: str) -> tuple[str, list[Any]]:
    """``"risk=0.5,1.0"`` -> ("risk", [0.5, 1.0]); values are JSON where they parse, else strings."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE[,VALUE...], received {text!r}")
    key, _, values = text.partition("=")
    key = key.strip()
    if not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE[,VALUE...], received {text!r}")
    parsed = [_value(v) for v in values.split(",")]
    if key in COUNT_KEYS:
        for v in parsed:
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise argparse.ArgumentTypeError(
                    f"{key} is a count: expected integers >= 1, received {v!r} in {text!r}"
                )
    return key, parsed


#: Setting keys that count something (episodes, steps, ...): each value must be an int >= 1.
COUNT_KEYS = frozenset(
    {
        "episodes",
        "steps",
        "eval_episodes",
        "kappa_episodes",
        "field_size",
        "batch_size",
        "learning_starts",
        "train_freq",
        "gradient_steps",
        "buffer_size",
    }
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import positive_int

    p = sub.add_parser(
        "sweep",
        help="run a grid of experiment jobs (resumable, process pool or Ray)",
        description=(
            "Run every (variant, seed, setting) job of an experiment. Each finished job is "
            "cached as JSON under CACHE/EXPERIMENT/, so a killed sweep resumes where it "
            "stopped. Prints the mean of each numeric result per variant and setting."
        ),
    )
    p.add_argument(
        "--experiment",
        default="scripted",
        help="registered job name or module:function (default: scripted)",
    )
    p.add_argument(
        "--variants", default="edge,detour", help="comma-separated variants (default: edge,detour)"
    )
    add_seeds(p, "0-2")
    p.add_argument(
        "--set",
        dest="grid",
        action="append",
        type=parse_assignment,
        default=[],
        metavar="KEY=V1,V2",
        help="a swept setting (repeatable); values are JSON where they parse",
    )
    p.add_argument(
        "--fixed",
        action="append",
        type=parse_assignment,
        default=[],
        metavar="KEY=VALUE",
        help="a setting held fixed in every job (repeatable)",
    )
    p.add_argument("--cache", default="results/cache", help="cache folder (default: results/cache)")
    p.add_argument(
        "--backend",
        choices=["serial", "process", "ray"],
        default="process",
        help="where jobs run (default: process)",
    )
    p.add_argument(
        "--jobs", type=positive_int, default=None, help="parallel workers (default: all CPUs)"
    )
    add_json(p, "all records")
    add_progress(p, True)
    p.set_defaults(command="sweep")


def run(args: argparse.Namespace) -> int:
    from gdc_wrappers.lab.runner.sweep import make_grid, resolve_job_function, run_sweep

    from ._checks import (
        UsageError,
        atomic_write_text,
        check_output_dir,
        check_output_file,
        check_variants,
    )

    fixed: dict[str, Any] = {}
    for key, values in args.fixed:
        if len(values) != 1:
            raise UsageError(f"--fixed {key}: expected one value, received {values}")
        fixed[key] = values[0]
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    if not variants:
        raise UsageError(f"--variants {args.variants!r}: expected one or more variant names")
    twice = sorted({v for v in variants if variants.count(v) > 1})
    if twice:
        raise UsageError(f"--variants {args.variants!r}: variant {twice[0]!r} given twice")
    try:
        resolve_job_function(args.experiment)
    except (ValueError, ImportError, AttributeError) as err:
        raise UsageError(f"--experiment {args.experiment!r}: {err}") from None
    check_output_dir(args.cache, "--cache")
    if args.json_out:
        check_output_file(args.json_out, "--json")
    jobs = make_grid(args.experiment, variants, args.seeds, dict(args.grid), fixed=fixed)
    from gdc_wrappers.lab.settings import SETTINGS, SettingError, parse_setting

    if args.experiment in SETTINGS:  # a built-in job kind: its variants and settings are typed
        if args.experiment == "scripted":
            from gdc_envs.calibration import SCRIPTED_POLICIES as known
        else:
            from gdc_wrappers.lab.runner.agents import VARIANTS as known
        check_variants(args.variants, sorted(known))
        for job in jobs:
            try:
                parse_setting(job.experiment, job.setting)
            except SettingError as err:
                raise UsageError(f"--fixed/--grid: {err}") from None
    records = run_sweep(
        jobs, args.cache, backend=args.backend, max_workers=args.jobs, progress=args.progress
    )
    print_summary(records)
    if args.json_out:
        atomic_write_text(args.json_out, json.dumps(records, indent=1, sort_keys=True))
    return 0


def print_summary(records: list[dict[str, Any]]) -> None:
    """Mean (and a 95% bootstrap CI over seeds) of every numeric result, per variant and setting."""
    from gdc_wrappers.core.metrics import bootstrap_ci

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        setting = json.dumps(r["job"]["setting"], sort_keys=True)
        groups.setdefault((r["job"]["variant"], setting), []).append(r["result"])
    for (variant, setting), results in sorted(groups.items()):
        parts = []
        for key in sorted(results[0]):
            values = [res[key] for res in results if isinstance(res.get(key), int | float)]
            if len(values) == len(results) and not isinstance(results[0][key], bool):
                mean, low, high = bootstrap_ci(values)
                parts.append(f"{key}={mean:.3g} [{low:.3g}, {high:.3g}]")
        print(f"{variant:12s} {setting}  n={len(results)}  " + "  ".join(parts))
