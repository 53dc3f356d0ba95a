"""Statistics and table cells shared by the reports.

Functions:
    * :func:`ci` - mean and 95% bootstrap CI over seeds, with ``n``.
    * :func:`per_variant` - :func:`ci` of one result key per group of records.
    * :func:`percent` - a group's statistics in percent.
    * :func:`failure_by_kappa_bin` - Fig. 2(c): failure rate in quantile bins of kappa.
    * :func:`error_bars` - error-bar lengths that are never negative.
    * :func:`fmt`, :func:`of`, :func:`step`, :func:`share` - table cells.
    * :func:`pinned_cell`, :func:`removed_cell`, :func:`in_zone_cell` - cells of the
      controller's end state and of the lure measure in a summary.
    * :func:`md_table` - a markdown section holding one table.
    * :func:`write_csv` - rows of dicts as a CSV file.
    * :func:`pyplot` - matplotlib's pyplot on the Agg backend.

Every mean is over seeds with a 95% bootstrap confidence interval over seeds
(:func:`gdc_wrappers.core.metrics.bootstrap_ci`, B = 2000).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...core.metrics import bootstrap_ci

__all__ = [
    "ci",
    "error_bars",
    "failure_by_kappa_bin",
    "fmt",
    "in_zone_cell",
    "md_table",
    "of",
    "per_variant",
    "percent",
    "pinned_cell",
    "pyplot",
    "removed_cell",
    "share",
    "step",
    "write_csv",
]


def ci(values: Sequence[float]) -> dict[str, float]:
    """``{mean, low, high, n}``: the mean of ``values`` with its 95% bootstrap CI.

    Example:
        >>> ci([1.0, 1.0])["mean"], ci([1.0, 1.0])["n"]
        (1.0, 2)
    """
    mean, low, high = bootstrap_ci(np.asarray(values, dtype=np.float64))
    return {"mean": mean, "low": low, "high": high, "n": len(values)}


def per_variant(
    records: Sequence[dict[str, Any]],
    key: Callable[[dict[str, Any]], float],
    group: Callable[[dict[str, Any]], str] = lambda r: r["job"]["variant"],
) -> dict[str, dict[str, float]]:
    """``group -> {mean, low, high, n}`` of ``key(result)`` over the group's seeds."""
    groups: dict[str, list[float]] = {}
    for r in records:
        groups.setdefault(group(r), []).append(float(key(r["result"])))
    return {g: ci(v) for g, v in groups.items()}


def percent(stats: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """Every group's ``mean``, ``low`` and ``high`` times 100 (``n`` unchanged)."""
    return {k: {m: (v[m] * 100 if m != "n" else v[m]) for m in v} for k, v in stats.items()}


def failure_by_kappa_bin(
    kappa: Sequence[float], fails: Sequence[bool], bins: int = 8
) -> dict[str, Any]:
    """Failure rate in quantile bins of kappa, with Wilson 95% intervals, and Spearman's rho."""
    from scipy.stats import spearmanr

    from gdc_envs.calibration import wilson_interval

    k = np.asarray(kappa, dtype=np.float64)
    f = np.asarray(fails, dtype=bool)
    ok = np.isfinite(k)
    k, f = k[ok], f[ok]
    if k.size < 2 * bins:
        return {"bins": [], "n": int(k.size), "spearman": None}
    edges = np.unique(np.quantile(k, np.linspace(0.0, 1.0, bins + 1)))
    idx = np.clip(np.searchsorted(edges, k, side="right") - 1, 0, len(edges) - 2)
    rows = []
    for b in range(len(edges) - 1):
        sel = idx == b
        n = int(sel.sum())
        if n == 0:
            continue
        p = float(f[sel].mean())
        ci_low, ci_high = wilson_interval(int(f[sel].sum()), n)
        rows.append(
            {
                "kappa_low": float(edges[b]),
                "kappa_high": float(edges[b + 1]),
                "kappa_median": float(np.median(k[sel])),
                "n": n,
                "failure_rate": p,
                "ci_low": ci_low,
                "ci_high": ci_high,
            }
        )
    rho = spearmanr(k, f.astype(float)).statistic if f.any() and not f.all() else float("nan")
    return {"bins": rows, "n": int(k.size), "spearman": float(rho)}


def error_bars(
    mid: Sequence[float], low: Sequence[float], high: Sequence[float]
) -> list[list[float]]:
    """Error-bar lengths, never negative (an interval may exclude its centre by rounding)."""
    return [
        [max(0.0, m - lo) for m, lo in zip(mid, low, strict=True)],
        [max(0.0, h - m) for m, h in zip(mid, high, strict=True)],
    ]


def fmt(stats: dict[str, float] | None, digits: int = 1) -> str:
    """``"mean [low, high]"``, or ``"-"`` when missing.

    Example:
        >>> fmt({"mean": 1.0, "low": 0.5, "high": 1.5})
        '1.0 [0.5, 1.5]'
    """
    if not stats:
        return "-"
    return f"{stats['mean']:.{digits}f} [{stats['low']:.{digits}f}, {stats['high']:.{digits}f}]"


def of(k: Any, n: int) -> str:
    """``"k of n"``, or ``"-"`` when ``k`` is missing."""
    return "-" if k is None else f"{k} of {n}"


def step(x: Any) -> str:
    """A step count with thousands separators, or ``"-"`` when missing."""
    return "-" if x is None else f"{x:,.0f}"


def share(x: Any) -> str:
    """A fraction in [0, 1] as a percentage with one decimal (``"-"`` when missing)."""
    return "-" if x is None else f"{100.0 * float(x):.1f}%"


def pinned_cell(pinned: dict[str, dict[str, Any]], row: str, missing: str = "-") -> str:
    """``"k/n"``: the seeds of ``row`` whose kappa0 ended at its cap (``missing`` if none)."""
    return f"{pinned[row]['pinned']}/{pinned[row]['n']}" if row in pinned else missing


def removed_cell(removed: dict[str, dict[str, float]], row: str) -> str:
    """The mean share of positive reward removed for ``row``, as a percentage, or ``"-"``."""
    return share(removed[row]["mean"]) if row in removed else "-"


def in_zone_cell(lure: dict[str, Any] | None) -> str:
    """``"k/n"``: the seeds whose median evaluation episode enters the zone, or ``"-"``."""
    if not lure or lure.get("in_zone") is None:
        return "-"
    return f"{lure['in_zone']}/{lure['n']}"


def md_table(title: str, columns: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """A ``### title`` section holding one markdown table (a blank line after it)."""
    lines = [f"### {title}\n", "| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return [*lines, ""]


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """``rows`` as a CSV file with the first row's keys as header (nothing without rows)."""
    if not rows:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def pyplot() -> Any:
    """matplotlib's ``pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
