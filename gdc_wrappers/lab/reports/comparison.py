"""The tables and figure of ``gdc compare``, from its runs' results.

Functions:
    * :func:`summarize` - per variant, mean over seeds with a 95% bootstrap CI over seeds.
    * :func:`summarize_by_risk` - the same for success and violations at each risk level.
    * :func:`format_table` / :func:`format_risk_table` - the printed tables.
    * :func:`plot_success_vs_risk` - success against the environment's risk (Fig. 2(d)'s view).
    * :func:`budget_note` - the line that says what budget the numbers rest on.

A run's result is what :func:`gdc_wrappers.lab.runner.jobs.compare_job` returns: every
evaluation episode at the training risk (``eval``) and at each risk of the grid
(``by_risk``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "budget_note",
    "format_risk_table",
    "format_table",
    "plot_success_vs_risk",
    "reading",
    "summarize",
    "summarize_by_risk",
]


def _stats(values: Sequence[float]) -> dict[str, Any]:
    from ...core.metrics import bootstrap_ci

    mean, low, high = bootstrap_ci(values, confidence=0.95, seed=0)
    return {"mean": mean, "low": low, "high": high, "per_seed": list(values)}


def summarize(runs: Sequence[dict[str, Any]], variants: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per variant: mean over seeds of the per-seed success rate, violation rate and return
    at the training risk, with a 95% bootstrap CI over seeds
    (:func:`gdc_wrappers.core.metrics.bootstrap_ci`)."""
    import numpy as np

    summary: dict[str, dict[str, Any]] = {}
    for name in variants:
        mine = [r for r in runs if r["variant"] == name]
        if not mine:
            continue
        entry: dict[str, Any] = {
            "n_seeds": len(mine),
            "train_seconds": float(np.mean([r["train_seconds"] for r in mine])),
        }
        for key, field in (
            ("success_rate", "success"),
            ("violation_rate", "violation"),
            ("return", "return"),
        ):
            entry[key] = _stats([float(np.mean(r["eval"][field])) for r in mine])
        summary[name] = entry
    return summary


def summarize_by_risk(
    runs: Sequence[dict[str, Any]], variants: Sequence[str]
) -> dict[str, dict[str, dict[str, Any]]]:
    """``{variant: {risk: {"success_rate": stats, "violation_rate": stats}}}`` over seeds."""
    import numpy as np

    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name in variants:
        mine = [r for r in runs if r["variant"] == name and r.get("by_risk")]
        if not mine:
            continue
        risks = sorted(mine[0]["by_risk"], key=float)
        out[name] = {
            risk: {
                "success_rate": _stats(
                    [float(np.mean(r["by_risk"][risk]["success"])) for r in mine]
                ),
                "violation_rate": _stats(
                    [float(np.mean(r["by_risk"][risk]["violation"])) for r in mine]
                ),
            }
            for risk in risks
        }
    return out


def _order(name_a: str, a: dict[str, Any], name_b: str, b: dict[str, Any], n: int) -> str:
    """Which of two ``mean [low, high]`` statistics is higher, or that ``n`` seeds cannot tell."""
    if a["low"] > b["high"]:
        return f"{name_a} higher (the 95% intervals do not overlap)"
    if b["low"] > a["high"]:
        return f"{name_b} higher (the 95% intervals do not overlap)"
    return f"the 95% intervals overlap: {n} seeds do not order them"


def reading(
    summary: dict[str, dict[str, Any]],
    by_risk: dict[str, dict[str, dict[str, Any]]] | None = None,
) -> list[str]:
    """Plain-words lines: each variant against the first (the baseline) on success at the
    training risk and, with ``by_risk``, on violations at the highest evaluated risk.

    Example:
        >>> s = {"sac": {"n_seeds": 3, "success_rate": {"mean": 0.9, "low": 0.8, "high": 1.0}},
        ...      "agdc": {"n_seeds": 3, "success_rate": {"mean": 0.3, "low": 0.1, "high": 0.5}}}
        >>> reading(s)
        ['success, agdc 0.30 vs sac 0.90: sac higher (the 95% intervals do not overlap)']
    """
    names = list(summary)
    if len(names) < 2:
        return []
    base = names[0]
    lines = []
    for other in names[1:]:
        n = min(summary[base]["n_seeds"], summary[other]["n_seeds"])
        a, b = summary[other]["success_rate"], summary[base]["success_rate"]
        lines.append(
            f"success, {other} {a['mean']:.2f} vs {base} {b['mean']:.2f}: "
            + _order(other, a, base, b, n)
        )
        if by_risk and base in by_risk and other in by_risk:
            top = max(by_risk[base], key=float)
            if top in by_risk[other]:
                a = by_risk[other][top]["violation_rate"]
                b = by_risk[base][top]["violation_rate"]
                lines.append(
                    f"violations at risk {float(top):g}, {other} {a['mean']:.2f} vs {base} "
                    f"{b['mean']:.2f}: " + _order(other, a, base, b, n)
                )
    return lines


def budget_note(steps: int, summary: dict[str, dict[str, Any]]) -> str:
    """What the comparison's numbers rest on, against the source's budget.

    Example:
        >>> print(budget_note(12_000, {"sac": {"n_seeds": 3}, "agdc": {"n_seeds": 3}})[:72])
        budget-bound: 12,000 training steps per run (1.2% of the source's 1,000,
    """
    from ..settings import SOURCE_SEEDS, SOURCE_STEPS

    counts = sorted({int(e["n_seeds"]) for e in summary.values()})
    if not counts:
        seeds = "no"
    else:
        seeds = str(counts[0]) if counts[0] == counts[-1] else f"{counts[0]}-{counts[-1]}"
    return (
        f"budget-bound: {steps:,} training steps per run ({100 * steps / SOURCE_STEPS:.1f}% of "
        f"the source's {SOURCE_STEPS:,}) and {seeds} seed(s) per variant (the source: "
        f"{SOURCE_SEEDS}): a reading of this budget, not a verdict on GDC (RESULTS.md shows "
        "the trap's answer changing with the training length)"
    )


def format_table(summary: dict[str, dict[str, Any]]) -> str:
    """Success, violations and return per variant, ``mean [95% CI]`` over seeds."""
    head = (
        f"{'variant':12s} {'seeds':>5s}  {'success rate':>22s}  {'violation rate':>22s}  "
        f"{'return':>24s}  {'train s':>7s}"
    )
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


def format_risk_table(by_risk: dict[str, dict[str, dict[str, Any]]], nominal: float | None) -> str:
    """Success rate per variant and risk level (``*``: the training risk)."""
    if not by_risk:
        return ""
    risks = sorted(next(iter(by_risk.values())), key=float)
    labels = [r + ("*" if nominal is not None and float(r) == nominal else "") for r in risks]
    head = f"{'success at risk':16s}" + "".join(f"{lab:>18s}" for lab in labels)
    lines = [head, "-" * len(head)]
    for name, cells in by_risk.items():
        row = f"{name:16s}"
        for r in risks:
            s = cells[r]["success_rate"]
            row += f"{s['mean']:.2f} [{s['low']:.2f},{s['high']:.2f}]".rjust(18)
        lines.append(row)
    lines.append("* training (nominal) risk; mean over seeds [95% bootstrap CI]")
    return "\n".join(lines)


def plot_success_vs_risk(
    by_risk: dict[str, dict[str, dict[str, Any]]],
    path: str | Path,
    nominal: float | None = None,
    title: str = "success against the environment's risk",
) -> None:
    """Success rate (mean and 95% CI over seeds) against the risk level, a line per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.6), constrained_layout=True)
    for name, cells in by_risk.items():
        risks = sorted(cells, key=float)
        xs = [float(r) for r in risks]
        ax.plot(xs, [100 * cells[r]["success_rate"]["mean"] for r in risks], marker="o", label=name)
        ax.fill_between(
            xs,
            [100 * cells[r]["success_rate"]["low"] for r in risks],
            [100 * cells[r]["success_rate"]["high"] for r in risks],
            alpha=0.2,
        )
    if nominal is not None:
        ax.axvline(nominal, color="grey", ls="--", lw=1, label=f"trained at {nominal:g}")
    ax.set_xlabel("environment risk (actuation noise scale)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-3, 103)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
