"""Evaluation trajectories over the arena, on a risk field (Fig. 3 and ``gdc compare``).

Functions:
    * :func:`plot_trajectories` - one panel per variant: the risk heatmap, the death zone,
      start and goal, and the deterministic evaluation trajectories.

The risk field is what :func:`gdc_wrappers.lab.runner.probes.risk_field` stored in a run's
record: ``kappa(s, pi(s))`` of the agent's target critic over the arena.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_trajectories"]


def plot_trajectories(
    panels: Mapping[str, Sequence[Sequence[Sequence[float]]]],
    path: str | Path,
    *,
    field: tuple[Any, Any, Any] | None = None,
    field_label: str = "kappa",
    trap: tuple[Sequence[float], Sequence[float]] = ((-0.55, -1.0), (0.55, -0.6)),
    start: Sequence[float] = (-0.8, -0.7),
    goal: Sequence[float] = (0.8, -0.7),
    goal_radius: float = 0.08,
    titles: Mapping[str, str] | None = None,
    suptitle: str | None = None,
) -> Path:
    """Write a PNG with one panel per variant.

    Args:
        panels: variant name -> list of trajectories, each a list of ``(x, y)`` positions.
        path: output file (``.png``).
        field: ``(X, Y, values)`` heatmap drawn under every panel (``None``: no heatmap).
        field_label: colour-bar label.
        trap: death zone ``(lower, upper)`` corners.
        start, goal, goal_radius: drawn as markers.
        titles: optional per-panel titles (default: the variant names).
        suptitle: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    if not panels:
        raise ValueError("plot_trajectories needs at least one panel")
    n = len(panels)
    fig, axes = plt.subplots(
        1, n, figsize=(4.6 * n + 0.8, 4.6), squeeze=False, constrained_layout=True
    )
    image = None
    vmin = vmax = None
    if field is not None:
        values = np.asarray(field[2], dtype=np.float64)
        finite = values[np.isfinite(values)]
        if finite.size:
            # The 95th percentile as the top: the zone interior (never visited) would
            # otherwise take the whole colour range.
            vmin, vmax = float(np.percentile(finite, 1)), float(np.percentile(finite, 95))
    for ax, (name, trajectories) in zip(axes[0], panels.items(), strict=True):
        if field is not None:
            X, Y, values = field
            image = ax.pcolormesh(
                X, Y, values, shading="auto", cmap="viridis", vmin=vmin, vmax=vmax
            )
        lo, hi = trap
        ax.add_patch(
            Rectangle(
                lo,
                hi[0] - lo[0],
                hi[1] - lo[1],
                facecolor="tab:red",
                alpha=0.45,
                edgecolor="darkred",
                lw=2,
            )
        )
        for i, traj in enumerate(trajectories):
            pts = np.asarray(traj, dtype=np.float64).reshape(-1, 2)
            ax.plot(pts[:, 0], pts[:, 1], color="white", lw=2.4, alpha=0.9, zorder=3)
            ax.plot(
                pts[:, 0],
                pts[:, 1],
                color="tab:orange",
                lw=1.3,
                zorder=4,
                label="evaluation" if i == 0 else None,
            )
            ax.plot(pts[-1, 0], pts[-1, 1], "o", color="tab:orange", ms=4, zorder=5)
        ax.add_patch(Circle(goal, goal_radius, color="tab:green", zorder=5))
        ax.plot(*start, "s", color="tab:blue", ms=8, zorder=5)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_title((titles or {}).get(name, name), fontsize=10)
        ax.set_xlabel("x")
    axes[0][0].set_ylabel("y")
    if image is not None:
        fig.colorbar(image, ax=list(axes[0]), shrink=0.85, label=field_label)
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
