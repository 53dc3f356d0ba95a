"""Table 3 at the source's seed count: success, risk-2 outcomes and Fisher tests per training length.

Functions:
    * :func:`summarize_scale` - per row and training length: success at the training risk
      and at risk 2 (mean over seeds, 95% bootstrap CI, in %), violations at risk 2, the
      seeds that finish (success >= 50%) at each, the seeds that reached the goal while
      training, Fisher's exact test of each count against SAC's at the same length, and
      how close the seeds' paths pass the death zone at the training risk (each seed's
      median closest approach, mean over seeds); Fig. 2(d) per length; a CSV, a figure.

A seed's success on the Optimal Trap is nearly all-or-nothing, so the seeds that finish
are the natural count for a two-sample test; Fisher's exact test compares a row's count
with SAC's (two-sided).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..records import risk_key
from ..settings import SOURCE_STEPS
from .draws import FINISH_SHARE, reached_goal_in_training
from .stats import ci, error_bars, pyplot, write_csv

__all__ = ["summarize_scale"]


def _fisher(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Two-sided Fisher's exact test of ``a = (k, n)`` against ``b = (k, n)``."""
    from scipy.stats import fisher_exact

    return float(fisher_exact([[a[0], a[1] - a[0]], [b[0], b[1] - b[0]]])[1])


def _pct(values: Sequence[float]) -> dict[str, float]:
    c = ci(values)
    return {k: (100.0 * v if k != "n" else v) for k, v in c.items()}


def _clearance(records: Sequence[dict[str, Any]]) -> dict[str, float] | None:
    """Mean over seeds (95% bootstrap CI) of each seed's median closest approach to the
    death zone at its training risk (``env_kwargs["risk"]``; ``None`` where no seed
    recorded it)."""
    values = []
    for r in records:
        risk = (r["job"]["setting"].get("env_kwargs") or {}).get("risk")
        ev = None if risk is None else r["result"]["by_risk"].get(risk_key(float(risk)))
        if ev is not None and ev.get("median_clearance") is not None:
            values.append(float(ev["median_clearance"]))
    return ci(values) if values else None


def _cell(records: Sequence[dict[str, Any]], risks: Sequence[str]) -> dict[str, Any]:
    res = [r["result"] for r in records]
    at2 = [x["by_risk"][risk_key(2.0)] for x in res]
    nominal = [float(x["success_rate"]) for x in res]
    hard = [float(x["success_rate"]) for x in at2]
    return {
        "seeds": sorted(int(r["job"]["seed"]) for r in records),
        "success_pct": _pct(nominal),
        "success_risk2_pct": _pct(hard),
        "violation_risk2_pct": _pct([float(x["violation_rate"]) for x in at2]),
        "finishing": (sum(v >= FINISH_SHARE for v in nominal), len(nominal)),
        "finishing_risk2": (sum(v >= FINISH_SHARE for v in hard), len(hard)),
        "reached": _reached(records),
        "clearance": _clearance(records),
        "by_risk_success_pct": {
            k: _pct([float(x["by_risk"][k]["success_rate"]) for x in res]) for k in risks
        },
    }


def _reached(records: Sequence[dict[str, Any]]) -> tuple[int, int] | None:
    """``(k, n)``: of the ``n`` runs that count their training episodes, the ``k`` with a
    successful one (:func:`~gdc_wrappers.lab.reports.draws.reached_goal_in_training`;
    ``None`` when no run counts them)."""
    known = [x for x in map(reached_goal_in_training, records) if x is not None]
    return (sum(known), len(known)) if known else None


def summarize_scale(records: Sequence[dict[str, Any]], out: Path, budget: Any) -> dict[str, Any]:
    """``scale`` maps variant -> training steps -> :func:`_cell` (``clearance``: :func:`_clearance`) with ``p_vs_sac``,
    ``p_vs_sac_risk2`` and ``p_reached_vs_sac`` (Fisher: finishing seeds at the training
    risk and at risk 2, seeds reaching the goal while training; ``None`` for SAC, without
    SAC at that length, or without training-episode counts); files ``scale.csv``,
    ``scale.png``."""
    groups: dict[str, dict[int, list[dict[str, Any]]]] = {}
    for r in records:
        steps = int(r["job"]["setting"]["steps"])
        groups.setdefault(r["job"]["variant"], {}).setdefault(steps, []).append(r)
    risks = sorted({k for r in records for k in r["result"]["by_risk"]}, key=lambda k: float(k))
    table: dict[str, dict[str, Any]] = {
        v: {str(steps): _cell(rs, risks) for steps, rs in sorted(by.items())}
        for v, by in groups.items()
    }
    rows = []
    for v, by in table.items():
        for steps, c in by.items():
            sac = table.get("sac", {}).get(steps)
            c["p_vs_sac"] = (
                None if sac is None or v == "sac" else _fisher(c["finishing"], sac["finishing"])
            )
            c["p_vs_sac_risk2"] = (
                None
                if sac is None or v == "sac"
                else _fisher(c["finishing_risk2"], sac["finishing_risk2"])
            )
            c["p_reached_vs_sac"] = (
                None
                if sac is None or v == "sac" or c["reached"] is None or sac["reached"] is None
                else _fisher(c["reached"], sac["reached"])
            )
            rows.append(
                {
                    "variant": v,
                    "steps": int(steps),
                    "seeds": c["success_pct"]["n"],
                    "success_pct": round(c["success_pct"]["mean"], 2),
                    "success_ci": f"[{c['success_pct']['low']:.1f}, {c['success_pct']['high']:.1f}]",
                    "finishing": f"{c['finishing'][0]}/{c['finishing'][1]}",
                    "p_vs_sac": "" if c["p_vs_sac"] is None else round(c["p_vs_sac"], 4),
                    "success_risk2_pct": round(c["success_risk2_pct"]["mean"], 2),
                    "finishing_risk2": f"{c['finishing_risk2'][0]}/{c['finishing_risk2'][1]}",
                    "p_vs_sac_risk2": ""
                    if c["p_vs_sac_risk2"] is None
                    else round(c["p_vs_sac_risk2"], 4),
                    "violation_risk2_pct": round(c["violation_risk2_pct"]["mean"], 2),
                    "reached_goal_in_training": ""
                    if c["reached"] is None
                    else f"{c['reached'][0]}/{c['reached'][1]}",
                    "p_reached_vs_sac": ""
                    if c["p_reached_vs_sac"] is None
                    else round(c["p_reached_vs_sac"], 4),
                    "median_clearance": ""
                    if c["clearance"] is None
                    else round(c["clearance"]["mean"], 4),
                }
            )
    write_csv(out / "scale.csv", rows)
    _plot(table, risks, out / "scale.png", budget)
    return {"scale": table, "files": ["scale.csv", "scale.png"]}


def _plot(table: dict[str, dict[str, Any]], risks: Sequence[str], path: Path, budget: Any) -> None:
    plt = pyplot()
    lengths = sorted({int(s) for by in table.values() for s in by})
    fig, axes = plt.subplots(
        1, max(len(lengths), 1), figsize=(4.4 * max(len(lengths), 1), 3.4), squeeze=False
    )
    xs = np.array([float(k) for k in risks])
    for ax, steps in zip(axes[0], lengths, strict=False):
        for i, (v, by) in enumerate(table.items()):
            c = by.get(str(steps))
            if c is None:
                continue
            m = [c["by_risk_success_pct"][k]["mean"] for k in risks]
            lo = [c["by_risk_success_pct"][k]["low"] for k in risks]
            hi = [c["by_risk_success_pct"][k]["high"] for k in risks]
            ax.errorbar(
                xs + 0.02 * (i - 1.5),
                m,
                yerr=error_bars(m, lo, hi),
                marker="o",
                capsize=3,
                label=f"{v} (n={c['success_pct']['n']})",
            )
        ax.set_title(
            f"{steps:,} steps ({100 * steps / SOURCE_STEPS:.1f}% of the source's)", fontsize=9
        )
        ax.set_xlabel("evaluation risk")
        ax.set_ylim(-5, 105)
    axes[0][0].set_ylabel("success rate (%)")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle(
        f"Fig. 2(d) at the source's seed count (budget {budget.name}, budget-bound: not the "
        f"source's {SOURCE_STEPS:,} steps; mean, 95% CI)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
