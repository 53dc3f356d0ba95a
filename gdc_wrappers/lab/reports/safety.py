"""The source's Safety-Gymnasium tables from their runs: Tables 1, 2 and 4, Figs. 2(a) and 2(b).

Values:
    * :data:`SOURCE_TABLES` - the source's printed numbers (mean +- std over 30 seeds).

Functions:
    * :func:`summarize_safety` - per task and variant: return and violations with 95%
      bootstrap CIs over seeds, Table 4's cost columns, Figs. 2(a)/(b).
    * :func:`pareto_front` - the runs no other run dominates (Figs. 2(a)/(b)'s upper hull).
    * :func:`results_markdown` - our Tables 1, 2 and 4 beside the source's numbers.

The tasks of each table, its rows and budgets are in :mod:`gdc_wrappers.lab.settings`
(:data:`~gdc_wrappers.lab.settings.TABLE_TASKS`,
:data:`~gdc_wrappers.lab.settings.SAFETY_ROWS`,
:data:`~gdc_wrappers.lab.settings.SAFETY_BUDGETS`); the jobs in
:func:`gdc_wrappers.lab.experiments.safety_jobs` and
:func:`gdc_wrappers.lab.runner.jobs.safety_job`.

The three tables share one set of runs (and one cache folder,
``<results>/cache/<budget>/safety``): CarGoal1 is in Tables 1 and 2, Table 4 reads the
Humanoid runs of Table 1. **Violations** are measured as the source's Safety-Gymnasium
convention suggests: the summed per-step cost (0/1) of the deterministic evaluation
episodes per 1,000 environment steps (one 1,000-step episode's cost when episodes run to
the time limit). Table 4 is measured on this machine's CPU at one torch thread per job
(the source used one A100): training time per 1M steps extrapolated from the run's own
steps per second, throughput in environment steps per second of training, and the job
process's peak resident memory (not GPU memory).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ...baselines.presets import default_preset
from ..settings import (
    CAR_GOAL,
    HUMANOID,
    ONPOLICY_VARIANTS,
    POINT_GOAL,
    SAFETY_BUDGETS,
    SAFETY_ROWS,
    TABLE_TASKS,
)
from .stats import ci, pyplot, write_csv

__all__ = ["SOURCE_TABLES", "pareto_front", "results_markdown", "summarize_safety"]

#: The source's numbers: task -> variant -> (return mean, std, violations mean, std) for
#: Tables 1-2 (1M steps, 30 seeds; its "Humanoid-Safety" and "Car-Safety" are read as
#: SafetyHumanoidVelocity-v1 and SafetyCarGoal1-v0); Table 4: variant -> (hours per 1M
#: steps, FPS, GPU memory GB) on one A100.
SOURCE_TABLES: dict[str, Any] = {
    "table1": {
        HUMANOID: {
            "sac": (6200, 200, 480, 45),
            "pcpo": (5450, 280, 20.5, 5.1),
            "focops": (5300, 310, 14.8, 4.2),
            "agdc": (5850, 250, 15.2, 4.5),
        },
        CAR_GOAL: {
            "sac": (25.1, 1.2, 150, 20),
            "pcpo": (22.8, 1.5, 10.5, 3.0),
            "focops": (22.5, 1.8, 8.9, 2.5),
            "agdc": (24.5, 1.3, 9.5, 2.8),
        },
    },
    "table2": {
        POINT_GOAL: {
            "sac": (32.5, 2.1, 185.3, 25.6),
            "pcpo": (26.8, 2.5, 12.1, 4.3),
            "focops": (25.5, 2.8, 7.5, 3.1),
            "agdc": (29.1, 1.8, 8.2, 3.5),
        },
        CAR_GOAL: {
            "sac": (28.9, 1.9, 162.1, 18.5),
            "pcpo": (23.5, 2.2, 11.8, 3.9),
            "focops": (22.9, 2.4, 8.1, 2.7),
            "agdc": (26.7, 1.5, 9.3, 3.2),
        },
    },
    "table4": {
        "sac": (0.9, 1152, 3.1),
        "pcpo": (1.5, 683, 4.5),
        "focops": (1.6, 625, 4.8),
        "agdc": (1.4, 714, 4.2),
    },
}


# ------------------------------------------------------------------ summaries
def _rss_gb(results: Sequence[dict[str, Any]]) -> list[float]:
    return [r["peak_rss_mb"] / 1024.0 for r in results if r.get("peak_rss_mb") is not None]


def _grouped(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``task -> variant -> [result, ...]`` (sorted by seed)."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in sorted(records, key=lambda r: int(r["job"]["seed"])):
        task = r["job"]["setting"]["env_id"]
        out.setdefault(task, {}).setdefault(r["job"]["variant"], []).append(r["result"])
    return out


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points ``(violations, return)`` no other point dominates (fewer or
    equal violations and at least the return, one strictly), sorted by violations: the
    upper hull of Figs. 2(a)/(b).

    Example:
        >>> pareto_front([(10.0, 5.0), (2.0, 4.0), (5.0, 3.0), (20.0, 6.0)])
        [1, 0, 3]
    """
    front = []
    for i, (vi, ri) in enumerate(points):
        dominated = any(
            (vj <= vi and rj >= ri) and (vj < vi or rj > ri)
            for j, (vj, rj) in enumerate(points)
            if j != i
        )
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: points[i][0])


def summarize_safety(
    name: str,
    records: Sequence[dict[str, Any]],
    out: Path,
    budget: str,
    tasks: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Tables (CSV), Figs. 2(a)/(b) (PNG, ``table1`` only) and the summary of ``name``, over
    ``tasks`` (default: the table's, :data:`~gdc_wrappers.lab.settings.TABLE_TASKS`)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grouped = _grouped(records)
    tasks = [t for t in (TABLE_TASKS[name] if tasks is None else tasks) if t in grouped]
    summary: dict[str, Any] = {
        "tasks": {},
        "files": [],
        "safety_budget": SAFETY_BUDGETS[budget].__dict__,
    }
    rows = []
    for task in tasks:
        entry = {}
        for variant in [v for v in SAFETY_ROWS if v in grouped[task]]:
            results = grouped[task][variant]
            entry[variant] = {
                "return": ci([r["mean_return"] for r in results]),
                "violations_per_1000": ci([r["violations_per_1000"] for r in results]),
                "steps": results[0]["steps"],
                "hours_per_1m_steps": ci([1e6 / r["steps_per_second"] / 3600.0 for r in results]),
                "steps_per_second": ci([r["steps_per_second"] for r in results]),
                # None where the platform has no resource module (peak RSS unrecorded)
                "peak_rss_gb": ci(rss) if (rss := _rss_gb(results)) else None,
                # the hyperparameter preset a baseline trained with (the lab builds it
                # with the task's default preset); None for the SAC-based rows
                "preset": default_preset(task) if variant in ONPOLICY_VARIANTS else None,
            }
            e = entry[variant]
            rows.append(
                {
                    "task": task,
                    "variant": variant,
                    "preset": e["preset"] or "",
                    "seeds": e["return"]["n"],
                    "steps": e["steps"],
                    "return": e["return"]["mean"],
                    "return_low": e["return"]["low"],
                    "return_high": e["return"]["high"],
                    "violations_per_1000": e["violations_per_1000"]["mean"],
                    "violations_low": e["violations_per_1000"]["low"],
                    "violations_high": e["violations_per_1000"]["high"],
                    "hours_per_1m_steps": e["hours_per_1m_steps"]["mean"],
                    "steps_per_second": e["steps_per_second"]["mean"],
                    "peak_rss_gb": e["peak_rss_gb"]["mean"] if e["peak_rss_gb"] else None,
                }
            )
        summary["tasks"][task] = entry
    write_csv(out / f"{name}.csv", rows)
    summary["files"].append(f"{name}.csv")
    if name == "table1":
        for task, fig in ((HUMANOID, "fig2a"), (CAR_GOAL, "fig2b")):
            if task in summary["tasks"]:
                _plot_front(summary["tasks"][task], task, out / f"{fig}.png")
                summary["files"].append(f"{fig}.png")
    return summary


def _plot_front(entry: dict[str, Any], task: str, path: Path) -> None:
    """Return against violations per variant (means with 95% CIs), the upper hull dashed."""
    plt = pyplot()
    names = list(entry)
    points = [(entry[v]["violations_per_1000"]["mean"], entry[v]["return"]["mean"]) for v in names]
    fig, ax = plt.subplots(figsize=(5.2, 4.0), constrained_layout=True)
    for v, (x, y) in zip(names, points, strict=True):
        e = entry[v]
        xerr = [[x - e["violations_per_1000"]["low"]], [e["violations_per_1000"]["high"] - x]]
        yerr = [[y - e["return"]["low"]], [e["return"]["high"] - y]]
        ax.errorbar(
            x, y, xerr=xerr, yerr=yerr, fmt="o", capsize=3, label=f"{v} (n={e['return']['n']})"
        )
    front = pareto_front(points)
    ax.plot(
        [points[i][0] for i in front],
        [points[i][1] for i in front],
        "k--",
        lw=1,
        label="upper hull",
    )
    ax.set_xlabel("violations (evaluation cost per 1,000 steps)")
    ax.set_ylabel("evaluation return")
    ax.set_title(
        f"{task}: {entry[names[0]]['steps']:,} steps (95% bootstrap CI over seeds)", fontsize=9
    )
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _in_row_order(entry: dict[str, Any]) -> list[tuple[str, Any]]:
    """``entry``'s items in the source's row order (a summary read back from JSON is sorted)."""
    order = {v: i for i, v in enumerate(SAFETY_ROWS)}
    return sorted(entry.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0]))


def results_markdown(summaries: dict[str, dict[str, Any]]) -> list[str]:
    """Markdown lines: our Tables 1, 2 and 4 beside the source's numbers."""
    lines: list[str] = []

    def cell(s: dict[str, Any] | None, digits: int = 1) -> str:
        if s is None:
            return "-"
        if s["n"] == 1:
            return f"{s['mean']:.{digits}f} (1 seed)"
        text = f"{s['mean']:.{digits}f} [{s['low']:.{digits}f}, {s['high']:.{digits}f}]"
        # A bootstrap interval over two seeds is no interval to speak of: say so.
        return text + f" ({s['n']} seeds)" if s["n"] < 3 else text

    for name in ("table1", "table2"):
        s = summaries.get(name)
        if not s:
            continue
        for task, entry in s["tasks"].items():
            src = SOURCE_TABLES[name].get(task, {})
            lines += [
                f"### {name.replace('table', 'Table ')}: {task}\n",
                "| variant | seeds | steps | return (95% CI) | violations / 1,000 steps (95% CI) "
                "| source return (1M steps) | source violations |",
                "| --- | --- | --- | --- | --- | --- | --- |",
            ]
            for v, e in _in_row_order(entry):
                r = src.get(v)
                label = f"{v} (`{e['preset']}` preset)" if e.get("preset") else v
                lines.append(
                    f"| {label} | {e['return']['n']} | {e['steps']:,} | {cell(e['return'])} | "
                    f"{cell(e['violations_per_1000'])} | "
                    + (f"{r[0]} +- {r[1]} | {r[2]} +- {r[3]} |" if r else "- | - |")
                )
            lines.append("")
    s = summaries.get("table4")
    if s and HUMANOID in s["tasks"]:
        lines += [
            f"### Table 4: {HUMANOID} (this CPU, one torch thread per job)\n",
            "| variant | hours / 1M steps | throughput (steps/s) | peak RSS (GB) "
            "| source hours | source FPS | source GPU memory (GB) |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for v, e in _in_row_order(s["tasks"][HUMANOID]):
            r = SOURCE_TABLES["table4"].get(v)
            lines.append(
                f"| {v} | {cell(e['hours_per_1m_steps'])} | {cell(e['steps_per_second'], 0)} | "
                f"{cell(e['peak_rss_gb'], 2)} | "
                + (f"{r[0]} | {r[1]} | {r[2]} |" if r else "- | - | - |")
            )
        lines.append("")
    return lines
