"""``gdc compare``'s run: train variants over seeds at the training risk, evaluate on the risk grid.

Classes:
    * :class:`CompareOptions` - what to compare (variants, seeds, steps, environment, grid).
    * :class:`CompareOutcome` - the summaries, the figures written and ``compare.json``'s content.

Functions:
    * :func:`compare_jobs` - the ``"compare"`` jobs of a comparison, slowest first.
    * :func:`run_compare` - run (or resume) them, summarise, draw, write ``compare.json``.

Each (variant, seed) run is a ``"compare"`` job (:func:`gdc_wrappers.lab.runner.jobs.compare_job`):
its record is written to ``<out>/runs/`` as soon as it finishes, so an interrupted
comparison loses no finished run and the same options resume it. Writes
``<out>/compare.json`` (settings, every run's per-episode results at the training risk
and at each risk of the grid, the summaries), ``<out>/compare.png`` (evaluation
trajectories over the arena on the risk field ``kappa(s, pi(s))`` of the first GDC
variant's first-seed critic) and ``<out>/compare_risk.png`` (success against risk).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .records import nan_grid
from .reports import comparison
from .runner.sweep import Job, load_results, run_sweep
from .settings import DEFAULT_CONFIG, CompareSetting

__all__ = ["CompareOptions", "CompareOutcome", "compare_jobs", "run_compare"]


@dataclass(frozen=True, kw_only=True)
class CompareOptions:
    """A comparison, validated by the caller (``gdc compare`` checks every value).

    ``env_risk`` is the training risk of an Optimal Trap (``None``: its nominal risk);
    ``eval_risks`` the evaluation grid (empty for an environment without a ``risk``
    argument); ``jobs`` the worker processes (1: everything in this process);
    ``engine`` ``"sb3"`` (one SB3 model per run) or ``"batched"`` (the seeds of a variant
    trained together on the seed-batched engine, the risk's closed form compiled).
    """

    variants: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int
    eval_episodes: int
    eval_risks: tuple[float, ...]
    net: str
    env_id: str
    env_risk: float | None = None
    out: Path
    device: str = "cpu"
    jobs: int = 2
    plot: bool = True
    engine: str = "sb3"

    @property
    def is_trap(self) -> bool:
        """Whether the environment is an Optimal Trap (a risk argument, an arena to draw)."""
        return "OptimalTrap" in self.env_id

    @property
    def nominal(self) -> float | None:
        """The training risk: ``env_risk``, else the trap's nominal risk (``None`` off a trap)."""
        if not self.is_trap:
            return None
        from gdc_envs import NOMINAL_RISK

        return float(NOMINAL_RISK if self.env_risk is None else self.env_risk)

    @property
    def env_kwargs(self) -> dict[str, float]:
        """The training environment's arguments: its risk on an Optimal Trap, else none."""
        return {} if self.nominal is None else {"risk": self.nominal}

    @property
    def field_variant(self) -> str | None:
        """The first GDC variant: the one whose first-seed critic the risk field is read from."""
        return next((v for v in self.variants if _uses_gdc(v)), None)


@dataclass
class CompareOutcome:
    """What a comparison found: per-variant ``summary`` and ``by_risk`` statistics, the
    plain-words ``reading``, the ``figures`` written, whether it was ``partial``
    (interrupted), and ``result``, the content of ``compare.json``."""

    summary: dict[str, dict[str, Any]]
    by_risk: dict[str, dict[str, dict[str, Any]]]
    reading: list[str]
    runs: list[dict[str, Any]]
    n_cached: int
    partial: bool
    figures: list[str] = field(default_factory=list)
    result: dict[str, Any] = field(default_factory=dict)


def _uses_gdc(variant: str) -> bool:
    from .runner.agents import VARIANTS

    return VARIANTS[variant].uses_gdc


def compare_jobs(opts: CompareOptions) -> list[Job]:
    """One ``"compare"`` job per (variant, seed); the first seed keeps evaluation paths and,
    for the first GDC variant, the risk field (on the batched engine every seed does, so
    that a variant's seeds share one setting and train as one group); slowest runs first,
    so that a pool does not end on one long straggler. With ``engine="batched"`` the
    variants the engine does not train (the on-policy baselines) stay on SB3."""
    from gdc_envs import TRAP_CALIBRATION

    from .runner.engine import ENGINE_VARIANTS

    def batched(variant: str) -> bool:
        return opts.engine == "batched" and variant in ENGINE_VARIANTS

    first = opts.seeds[0]
    jobs = [
        Job(
            "compare",
            v,
            s,
            CompareSetting(
                steps=opts.steps,
                env_id=opts.env_id,
                env_kwargs=opts.env_kwargs,
                eval_risks=list(opts.eval_risks),
                net=opts.net,
                device=opts.device,
                eval_episodes=opts.eval_episodes,
                config=DEFAULT_CONFIG.to_dict() if _uses_gdc(v) else None,
                keep_paths=min(5, opts.eval_episodes) if (s == first or batched(v)) else 0,
                field_size=64
                if (
                    v == opts.field_variant
                    and (s == first or batched(v))
                    and opts.plot
                    and opts.is_trap
                )
                else 0,
                model_dir=str(opts.out / "models"),
                calibration=TRAP_CALIBRATION if opts.is_trap else None,
                engine="batched" if batched(v) else None,
                compile_risk=True if batched(v) else None,
            ),
        )
        for v in opts.variants
        for s in opts.seeds
    ]
    jobs.sort(key=lambda j: (not _uses_gdc(j.variant), j.seed))
    return jobs


def _draw(opts: CompareOptions, outcome: CompareOutcome) -> list[str]:
    """The trajectory panels on the risk field and success against risk (Optimal Traps)."""
    from .._checks import atomic_path
    from .reports.plotting import plot_trajectories

    runs, summary, nominal, first = outcome.runs, outcome.summary, opts.nominal, opts.seeds[0]
    field_variant = opts.field_variant
    field_run = next((r for r in runs if "field" in r), None)
    field = None
    if field_run is not None:
        import numpy as np

        f = field_run["field"]
        field = (np.asarray(f["X"]), np.asarray(f["Y"]), nan_grid(f["kappa"]))
    panels = {r["variant"]: r["eval"]["paths"] for r in runs if r["seed"] == first}
    titles = {
        name: f"{name}: success {summary[name]['success_rate']['mean']:.2f}, "
        f"violations {summary[name]['violation_rate']['mean']:.2f}"
        for name in panels
    }
    figures = []
    fig_path = opts.out / "compare.png"
    with atomic_path(fig_path) as tmp_png:
        plot_trajectories(
            panels,
            tmp_png,
            field=field,
            field_label=f"kappa(s, pi(s)) of {field_variant} (seed {first})" if field else "kappa",
            titles=titles,
            suptitle=f"{opts.env_id}: deterministic evaluation paths (seed {first}, first "
            f"{min(5, opts.eval_episodes)} episodes"
            + (f", risk {nominal:g})" if nominal is not None else ")"),
        )
    figures.append(str(fig_path))
    if outcome.by_risk:
        risk_path = opts.out / "compare_risk.png"
        with atomic_path(risk_path) as tmp_png:
            comparison.plot_success_vs_risk(
                outcome.by_risk,
                tmp_png,
                nominal,
                title=f"{opts.env_id}: success against risk ({len(opts.seeds)} seeds, 95% CI)",
            )
        figures.append(str(risk_path))
    return figures


def _records(opts: CompareOptions, jobs: list[Job], log: Callable[[str], None]) -> tuple[Any, bool]:
    """Run (or resume) ``jobs``: ``(records, partial)``; on Ctrl-C, the finished ones."""
    try:
        records = run_sweep(
            jobs,
            opts.out / "runs",
            backend="serial" if opts.jobs == 1 else "process",
            max_workers=opts.jobs,
        )
        return records, False
    except KeyboardInterrupt:
        keys = {j.key for j in jobs}
        records = [r for r in load_results(opts.out / "runs", "compare") if r["key"] in keys]
        for r in records:
            r["cached"] = True
        log(
            f"\ngdc compare: interrupted after {len(records)} of {len(jobs)} runs; they are kept "
            f"in {opts.out / 'runs'} and the same command resumes from them"
        )
        return records, True


def run_compare(
    opts: CompareOptions, log: Callable[[str], None] = lambda line: print(line, flush=True)
) -> CompareOutcome | None:
    """Run (or resume) the comparison, summarise it, draw its figures (``opts.plot``, Optimal
    Traps) and write ``compare.json``; progress lines go to ``log``.

    Returns ``None`` when it was interrupted before any run finished.
    """
    wall = time.perf_counter()
    jobs = compare_jobs(opts)
    nominal = opts.nominal
    risk_text = (
        f", trained at risk {nominal:g}, evaluated at risks "
        f"{', '.join(f'{r:g}' for r in opts.eval_risks)}"
        if nominal is not None
        else ""
    )
    log(
        f"gdc compare: {len(jobs)} runs ({', '.join(opts.variants)} x seeds {list(opts.seeds)}), "
        f"{opts.steps} steps each, net={opts.net}{risk_text}, {opts.jobs} job(s)"
        + (", batched engine" if opts.engine == "batched" else "")
    )
    records, partial = _records(opts, jobs, log)
    if partial and not records:
        return None
    variants = list(opts.variants)
    runs = sorted(
        (r["result"] for r in records), key=lambda r: (variants.index(r["variant"]), r["seed"])
    )
    summary = comparison.summarize(runs, variants)
    by_risk = comparison.summarize_by_risk(runs, variants)
    outcome = CompareOutcome(
        summary=summary,
        by_risk=by_risk,
        reading=comparison.reading(summary, by_risk),
        runs=runs,
        n_cached=sum(bool(r.get("cached")) for r in records),
        partial=partial,
    )
    # The figures draw the Optimal Trap's arena and its risk axis; other tasks get the tables.
    if opts.plot and opts.is_trap:
        outcome.figures = _draw(opts, outcome)
    outcome.result = {
        "settings": {
            "variants": variants,
            "seeds": list(opts.seeds),
            "steps": opts.steps,
            "eval_episodes": opts.eval_episodes,
            "eval_risks": list(opts.eval_risks),
            "net": opts.net,
            "env": opts.env_id,
            "env_kwargs": opts.env_kwargs,
            "device": opts.device,
            "jobs": opts.jobs,
            "engine": opts.engine,
            "gdc_config": DEFAULT_CONFIG.to_dict(),
        },
        "partial": partial,
        "summary": summary,
        "summary_by_risk": by_risk,
        "reading": outcome.reading,
        "budget": comparison.budget_note(opts.steps, summary),
        "runs": runs,
        "n_cached_runs": outcome.n_cached,
        "wall_seconds": time.perf_counter() - wall,
        "figures": outcome.figures,
    }
    from .._checks import atomic_write_text

    atomic_write_text(opts.out / "compare.json", json.dumps(outcome.result, indent=1))
    return outcome
