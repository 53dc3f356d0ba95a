"""``gdc experiment``: run the source's proof-of-concept experiments at a named budget."""

from __future__ import annotations

import argparse

NAMES = ("table3", "sensitivity", "dynamic", "horizon", "estimator", "fig2c", "warmstart")
#: The Safety-Gymnasium tables (one shared set of runs; not part of ``all``).
SAFETY_NAMES = ("table1", "table2", "table4")
#: The engine check (SB3 against the batched engine; not part of ``all``).
ENGINE_NAMES = ("engine", "scale", "threshold", "safety-scale")


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import positive_int
    from ._options import add_progress, parse_seeds

    p = sub.add_parser(
        "experiment",
        help="reproduce Tables 1-6 and Figs. 2-5 (resumable)",
        description=(
            "Run an experiment of the source and write RESULTS/<name>.json, CSV tables "
            "and PNG figures. On the Optimal Trap: table3: Table 3, Figs. 2(c), 2(d), 3 "
            "and a Table 4-style cost line from the same runs; sensitivity: Fig. 5 and "
            "Table 6; dynamic: Table 5 and Fig. 4; horizon: success against training "
            "length (not in the source); fig2c: Fig. 2(c) from kappa rollouts at risk 2, "
            "where trained agents fail (not in the source); estimator: softplus against "
            "Stein; warmstart: A-GDC with the source's warm-up (kappa0 = 0) against one "
            "holding kappa0 = 1, beside the fixed threshold (not in the source, 30 jobs, "
            "about 1.5 h). Budgets: tiny (smoke run), small (the numbers "
            "of RESULTS.md; on 2 CPU cores about 3.5 h for table3, 3 h sensitivity, 1 h "
            "dynamic, 2.5 h horizon, estimated from finished jobs; --cached-only prints the "
            "estimate for what is left), paper (Table 8 networks, 30 seeds). On "
            "Safety-Gymnasium "
            "(one shared set of runs; Goal tasks need `gdc setup safety-gymnasium`): "
            "table1: Humanoid velocity and CarGoal1, Figs. 2(a)/(b); table2: PointGoal1 "
            "and CarGoal1; table4: time, throughput and peak memory on Humanoid; budget "
            "small = 3 seeds, 10k off-policy / 50k on-policy steps, sized for about "
            "three hours for all three on 2 CPU cores. Finished jobs are cached under "
            "RESULTS/cache/<budget>/, so an interrupted run resumes."
        ),
    )
    p.add_argument(
        "name",
        choices=[*NAMES, *SAFETY_NAMES, *ENGINE_NAMES, "all"],
        help="which experiment ('all' runs every Optimal Trap one; the Safety-Gymnasium "
        "tables table1, table2, table4 and the engine check (engine: Table 3's SAC and "
        "A-GDC and SAC on Pendulum-v1 on SB3 and on the batched engine) and scale (Table 3's "
        "sac, agdc, agdc-running and gdc-fixed rows at the source's 30 seeds, at 1x and 4x "
        "the budget's steps, on the batched engine; several CPU-hours at budget small) and "
        "threshold (what sets A-GDC's threshold: bandwidth, warm-up, cost target, running "
        "cap, 10 seeds per cell on the batched engine) and safety-scale (Tables 1/2's SAC "
        "and A-GDC rows on PointGoal1 and CarGoal1 at 10x the Safety budget's steps, on the "
        "batched engine; about 4 h on 2 cores at budget small) run by name)",
    )
    p.add_argument(
        "--budget",
        choices=["tiny", "small", "paper"],
        default="small",
        help="budget level (default: small)",
    )
    p.add_argument("--results", default="results", help="output folder (default: results)")
    p.add_argument(
        "--backend",
        choices=["serial", "process", "ray"],
        default="process",
        help="where jobs run (default: process)",
    )
    p.add_argument("--jobs", type=positive_int, default=2, help="parallel workers (default: 2)")
    p.add_argument(
        "--engine",
        choices=["sb3", "batched"],
        default="sb3",
        help="training engine of the trap and Safety-Gymnasium rows: sb3 (one Stable-Baselines3 model per job, "
        "the default) or batched (the seeds of each row train together in one process; "
        "summaries and figures go to RESULTS/batched/, rows the engine does not train stay "
        "on sb3)",
    )
    p.add_argument(
        "--group-size",
        type=positive_int,
        default=None,
        metavar="N",
        help="with --engine batched: at most N seeds train together in one group (default: "
        "every seed of a row); a killed run keeps every finished group, so smaller groups "
        "lose less",
    )
    p.add_argument(
        "--seeds",
        type=parse_seeds,
        default=None,
        help="seeds to run, e.g. 0-29 or 0,3,5 (default: the budget's)",
    )
    add_progress(p, True)
    p.add_argument(
        "--cached-only",
        action="store_true",
        help="run nothing: summarize the jobs already cached and list the missing ones",
    )
    p.set_defaults(command="experiment")


def run(args: argparse.Namespace) -> int:
    from gdc_wrappers.lab.experiments import run_experiment

    from ._checks import UsageError, check_output_dir

    check_output_dir(args.results, "--results")

    names = NAMES if args.name == "all" else (args.name,)
    for name in names:
        try:
            summary = run_experiment(
                name,
                args.budget,
                args.results,
                backend=args.backend,
                max_workers=args.jobs,
                progress=args.progress,
                cached_only=args.cached_only,
                engine=args.engine,
                seeds=args.seeds,
                group_size=args.group_size,
            )
        except ValueError as err:
            if not args.cached_only:
                raise
            raise UsageError(f"--cached-only: {err}") from None
        missing = summary.get("missing_by_row") or {}
        print(
            f"== {name} (budget {args.budget}): {summary['n_jobs']} jobs, {summary['n_cached']} cached"
            + (f"; missing {missing}" if missing else "")
        )
        if missing:
            left = summary.get("missing_job_seconds_estimate") or 0.0
            unknown = summary.get("missing_rows_without_estimate") or []
            borrowed = summary.get("missing_rows_estimated_per_step") or []
            print(
                f"  left: about {left / 3600:.1f} job-hours"
                + (f" plus rows with no finished job yet ({', '.join(unknown)})" if unknown else "")
                + f"; about {left / 3600 / args.jobs:.1f} h at --jobs {args.jobs}"
                " (medians of each row's finished jobs"
                + (
                    f"; rows with none from their variant's seconds per step: {', '.join(borrowed)}"
                    if borrowed
                    else ""
                )
                + ")"
            )
        headline = {
            k: v
            for k, v in summary.items()
            if k in ("table3", "table5", "table6", "fig5", "horizon_success_pct", "warmstart")
        }
        for key, value in headline.items():
            block = value.get("success_pct", value) if isinstance(value, dict) else value
            for group, stats in block.items():
                if isinstance(stats, dict) and "mean" in stats:
                    print(
                        f"  {key.removesuffix('_success_pct'):7s} {group:14s} success {stats['mean']:6.1f}%  [{stats['low']:.1f}, {stats['high']:.1f}]  n={stats['n']}"
                    )
        if "kappa_risks" in summary:  # fig2c: kappa against failure at the rollouts' risk
            for row, res in (summary.get("fig2c") or {}).items():
                rho = res.get("spearman")
                print(
                    f"  fig2c   {row:14s} Spearman "
                    + ("undefined" if rho is None or rho != rho else f"{rho:.2f}")
                    + f" over {res['n']} states, {res['n_states_failing_soon']} failing soon"
                )
        for task, entry in (summary.get("tasks") or {}).items():  # the Safety tables
            for variant, e in entry.items():
                r, c = e["return"], e["violations_per_1000"]
                print(
                    f"  {task:26s} {variant:7s} return {r['mean']:9.1f} [{r['low']:.1f}, "
                    f"{r['high']:.1f}]  violations/1k {c['mean']:6.1f} [{c['low']:.1f}, "
                    f"{c['high']:.1f}]  n={r['n']}"
                )
        if summary.get("sb3_rows"):
            print(
                f"  rows the batched engine does not train ran on sb3: {', '.join(summary['sb3_rows'])}"
            )
        where = args.results if args.engine == "sb3" else f"{args.results}/{args.engine}"
        print(f"  files: {', '.join(summary.get('files', []))} -> {where}/")
    return 0
