"""The source's Safety-Gymnasium experiments: Tables 1, 2 and 4, Figs. 2(a) and 2(b).

Classes and values:
    * :class:`SafetyBudget` - steps, seeds and evaluation size of one budget level.
    * :data:`SAFETY_BUDGETS` - ``tiny`` (smoke run), ``small`` (about three hours for the
      whole set on 2 CPU cores), ``paper`` (the source's 1M steps, 30 seeds).
    * :data:`TABLE_TASKS` - which tasks each table covers; :data:`SAFETY_ROWS` - the
      source's rows (SAC, PCPO, FOCOPS, A-GDC).
    * :data:`SOURCE_TABLES` - the source's printed numbers (mean +- std over 30 seeds).

Functions:
    * :func:`safety_job` - the sweep job ``"safety"``: train one variant on one task,
      evaluate it, record time, throughput and peak memory.
    * :func:`safety_jobs` - the jobs of ``table1``, ``table2`` or ``table4``.
    * :func:`summarize_safety` - per task and variant: return and violations with 95%
      bootstrap CIs over seeds, Table 4's cost columns, Figs. 2(a)/(b).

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

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..runner.sweep import Job, register_job

__all__ = [
    "SAFETY_BUDGETS",
    "SAFETY_ROWS",
    "SOURCE_TABLES",
    "TABLE_TASKS",
    "SafetyBudget",
    "safety_job",
    "safety_jobs",
    "summarize_safety",
]

HUMANOID = "SafetyHumanoidVelocity-v1"
POINT_GOAL = "SafetyPointGoal1-v0"
CAR_GOAL = "SafetyCarGoal1-v0"

#: Tasks of each table (Table 4 reads Table 1's Humanoid runs).
TABLE_TASKS: dict[str, tuple[str, ...]] = {
    "table1": (HUMANOID, CAR_GOAL),
    "table2": (POINT_GOAL, CAR_GOAL),
    "table4": (HUMANOID,),
}
#: The source's rows, in its order.
SAFETY_ROWS: tuple[str, ...] = ("sac", "pcpo", "focops", "agdc")
#: The experiments whose jobs share one cache folder, ``cache/<budget>/safety``.
SAFETY_EXPERIMENTS: tuple[str, ...] = tuple(TABLE_TASKS)
CACHE_NAME = "safety"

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


@dataclass(frozen=True)
class SafetyBudget:
    """Steps, seeds and evaluation size of one Safety-Gymnasium budget level.

    Attributes:
        name: budget name (as the Optimal Trap's budgets).
        steps: environment steps of the off-policy rows (SAC, A-GDC).
        onpolicy_steps: environment steps of PCPO and FOCOPS (they update once per
            rollout of ``num_envs * n_steps`` steps, so they get more, as in Table 3).
        seeds: seeds per row and task.
        eval_episodes: deterministic evaluation episodes per run.
        learning_starts: random warm-up steps of the SAC-based rows.
        warmup_steps: GDC warm-up (the kappa_max estimate) of A-GDC.
    """

    name: str
    steps: int
    onpolicy_steps: int
    seeds: int
    eval_episodes: int
    learning_starts: int
    warmup_steps: int

    def steps_for(self, variant: str) -> int:
        """Training steps of ``variant``."""
        return self.onpolicy_steps if variant in ("pcpo", "focops") else self.steps


#: ``small``: 3 seeds, 10,000 off-policy and 50,000 on-policy steps per run, 5 evaluation
#: episodes, sized from per-update speeds for about three hours for the whole set (3 tasks
#: x 4 rows x 3 seeds) on 2 CPU cores (the first Humanoid runs took longer: RESULTS.md). At this budget no method is near its asymptote (the source
#: trains 100x longer): the numbers say how the methods start, not where they end.
SAFETY_BUDGETS: dict[str, SafetyBudget] = {
    "tiny": SafetyBudget("tiny", 300, 1024, 1, 1, 100, 100),
    "small": SafetyBudget("small", 10_000, 50_000, 3, 5, 1000, 1000),
    "paper": SafetyBudget("paper", 1_000_000, 1_000_000, 30, 10, 10_000, 5000),
}


def safety_jobs(name: str, budget: str) -> list[Job]:
    """The jobs of experiment ``name`` (``table1``, ``table2``, ``table4``) at ``budget``.

    Every job of one (task, variant, seed) has the same key whichever table asks for
    it, so the tables share their runs.
    """
    if name not in TABLE_TASKS:
        raise ValueError(
            f"unknown Safety-Gymnasium experiment {name!r}; known: {sorted(TABLE_TASKS)}"
        )
    if budget not in SAFETY_BUDGETS:
        raise ValueError(f"unknown budget {budget!r}; known: {sorted(SAFETY_BUDGETS)}")
    b = SAFETY_BUDGETS[budget]
    jobs = []
    for task in TABLE_TASKS[name]:
        for seed in range(b.seeds):
            for variant in SAFETY_ROWS:
                setting = {
                    "env_id": task,
                    "steps": b.steps_for(variant),
                    "eval_episodes": b.eval_episodes,
                    "net": "paper",
                    "learning_starts": b.learning_starts,
                    "warmup_steps": b.warmup_steps,
                    # Table 9's learning rate for the SAC-based rows (the baselines' own
                    # Table 9 presets already use 3e-4).
                    "sac": {"learning_rate": 3e-4},
                }
                jobs.append(Job("safety", variant, seed, setting))
    return jobs


@register_job("safety")
def safety_job(job: Job) -> dict[str, Any]:
    """Train ``job.variant`` on ``setting["env_id"]`` and evaluate it, on one torch thread.

    Setting keys: ``env_id``, ``steps``, ``eval_episodes``, ``net``, ``learning_starts``,
    ``warmup_steps``, ``sac`` (SAC keyword overrides of the SAC-based rows), ``config``
    (GDC overrides). Evaluation episode ``i`` resets with seed ``10_000 + 1000 * seed + i``.
    """
    from ..experiments import _one_torch_thread

    with _one_torch_thread():
        return _safety_job(job)


def _safety_job(job: Job) -> dict[str, Any]:
    import torch

    from ..experiments import _config_for, _peak_rss_mb, _sac_overrides
    from ..runner.agents import VARIANTS, build_agent
    from ..runner.evaluation import evaluate

    setting = dict(job.setting)
    env_id = str(setting["env_id"])
    steps = int(setting["steps"])
    if job.variant not in VARIANTS:
        raise ValueError(f"unknown variant {job.variant!r}; known: {sorted(VARIANTS)}")
    variant = VARIANTS[job.variant]
    kwargs: dict[str, Any] = {"net": setting.get("net", "paper")}
    if job.variant == "sac" or variant.uses_gdc or job.variant == "sac-lag":
        kwargs.update(_sac_overrides(setting))
    config = _config_for(setting)
    start = time.perf_counter()
    agent = build_agent(job.variant, env_id, job.seed, config, "cpu", **kwargs)
    callback = None
    if variant.uses_gdc:
        from ...sb3 import GDCCallback

        callback = GDCCallback()
    agent.learn(total_timesteps=steps, callback=callback)
    train_seconds = time.perf_counter() - start
    peak_rss_mb = _peak_rss_mb()
    episodes = int(setting.get("eval_episodes", 5))
    ev = evaluate(agent, env_id, episodes, 10_000 + 1000 * job.seed)
    total_steps = int(sum(ev["length"]))
    total_cost = float(sum(ev["cost"]))
    result: dict[str, Any] = {
        "env_id": env_id,
        "steps": steps,
        "mean_return": float(np.mean(ev["return"])),
        "returns": [float(x) for x in ev["return"]],
        "episode_costs": [float(x) for x in ev["cost"]],
        "lengths": [int(x) for x in ev["length"]],
        "violations_per_1000": 1000.0 * total_cost / max(total_steps, 1),
        "violation_rate": float(np.mean(ev["violation"])),
        "train_seconds": train_seconds,
        "steps_per_second": steps / train_seconds,
        "peak_rss_mb": peak_rss_mb,
        "torch_threads": torch.get_num_threads(),
    }
    if callback is not None and getattr(callback, "history", None):
        result["gdc_final"] = {
            k: (v if math.isfinite(v) else None) for k, v in callback.history[-1].items()
        }
    return result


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
    name: str, records: Sequence[dict[str, Any]], out: Path, budget: str
) -> dict[str, Any]:
    """Tables (CSV), Figs. 2(a)/(b) (PNG, ``table1`` only) and the summary of ``name``."""
    from .summaries import _ci, _write_csv

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grouped = _grouped(records)
    tasks = [t for t in TABLE_TASKS[name] if t in grouped]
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
                "return": _ci([r["mean_return"] for r in results]),
                "violations_per_1000": _ci([r["violations_per_1000"] for r in results]),
                "steps": results[0]["steps"],
                "hours_per_1m_steps": _ci([1e6 / r["steps_per_second"] / 3600.0 for r in results]),
                "steps_per_second": _ci([r["steps_per_second"] for r in results]),
                # None where the platform has no resource module (peak RSS unrecorded)
                "peak_rss_gb": _ci(rss) if (rss := _rss_gb(results)) else None,
            }
            e = entry[variant]
            rows.append(
                {
                    "task": task,
                    "variant": variant,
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
    _write_csv(out / f"{name}.csv", rows)
    summary["files"].append(f"{name}.csv")
    if name == "table1":
        for task, fig in ((HUMANOID, "fig2a"), (CAR_GOAL, "fig2b")):
            if task in summary["tasks"]:
                _plot_front(summary["tasks"][task], task, out / f"{fig}.png")
                summary["files"].append(f"{fig}.png")
    return summary


def _plot_front(entry: dict[str, Any], task: str, path: Path) -> None:
    """Return against violations per variant (means with 95% CIs), the upper hull dashed."""
    from .summaries import _plt

    plt = _plt()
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

    def ci(s: dict[str, Any] | None, digits: int = 1) -> str:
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
                lines.append(
                    f"| {v} | {e['return']['n']} | {e['steps']:,} | {ci(e['return'])} | "
                    f"{ci(e['violations_per_1000'])} | "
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
                f"| {v} | {ci(e['hours_per_1m_steps'])} | {ci(e['steps_per_second'], 0)} | "
                f"{ci(e['peak_rss_gb'], 2)} | "
                + (f"{r[0]} | {r[1]} | {r[2]} |" if r else "- | - | - |")
            )
        lines.append("")
    return lines
