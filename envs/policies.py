"""Scripted reference policies for the Optimal Trap environments.

Classes and functions:
    * :class:`WaypointPolicy` - follows a polyline with a cross-track correcting controller.
    * :func:`edge_policy` - the tempting path: just over the death zone's top edge.
    * :func:`detour_policy` - the safe path: a wide margin above the death zone.

They make the environment's trade-off testable (the edge is shorter, the
detour safer) and serve as reference trajectories in the experiments.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["EDGE_MARGIN", "WaypointPolicy", "detour_policy", "edge_policy"]


class WaypointPolicy:
    """Follow the segments between waypoints at full speed, correcting cross-track error.

    Each step aims at the point one step ahead of the agent's projection onto
    the current segment, so a sideways push is undone within about one step.
    With ``moving=True`` (for ``GDC/DynamicOptimalTrap-v0``) the waypoints flagged in
    ``relative`` are shifted by the death zone's observed offset ``obs[2:4]``.

    Args:
        waypoints: ``(n, 2)`` points; the last one is the goal.
        max_speed: the environment's ``max_speed`` (distance per unit action).
        relative: per waypoint, whether it moves with the death zone.
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        max_speed: float,
        relative: ArrayLike | None = None,
    ) -> None:
        self.waypoints = np.asarray(waypoints, dtype=np.float64)
        if self.waypoints.ndim != 2 or self.waypoints.shape[1] != 2 or len(self.waypoints) < 1:
            raise ValueError(f"waypoints must have shape (n, 2), received {self.waypoints.shape}")
        self.max_speed = float(max_speed)
        self.relative = (
            np.zeros(len(self.waypoints), dtype=bool)
            if relative is None
            else np.asarray(relative, dtype=bool)
        )
        self.reset()

    def reset(self) -> None:
        """Start again from the first segment."""
        self._segment = 0
        self._prev: NDArray[np.float64] | None = None

    def _points(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        pts = self.waypoints.copy()
        if obs.shape[0] >= 4:
            pts[self.relative] += obs[2:4]
        return pts

    def __call__(self, obs: ArrayLike, info: dict[str, Any] | None = None) -> NDArray[np.float32]:
        o = np.asarray(obs, dtype=np.float64)
        pos = o[:2]
        if self._prev is None:
            self._prev = pos.copy()
        pts = np.vstack([self._prev[None], self._points(o)])
        step = self.max_speed
        # Advance past segments whose end is (almost) reached.
        while self._segment < len(pts) - 2 and np.linalg.norm(pts[self._segment + 1] - pos) < step:
            self._segment += 1
        a, b = pts[self._segment], pts[self._segment + 1]
        seg = b - a
        length = float(np.linalg.norm(seg))
        if length < 1e-12:
            target = b
        else:
            u = seg / length
            along = float(np.clip(np.dot(pos - a, u), 0.0, length))
            target = a + min(along + step, length) * u
        move = target - pos
        norm = float(np.linalg.norm(move))
        if norm > step:
            move *= step / norm
        return np.clip(move / self.max_speed, -1.0, 1.0).astype(np.float32)


def _trap_geometry(
    env: Any,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    base = env.unwrapped
    return base.trap_lower, base.trap_upper, base.goal, base.max_speed


#: Clearance of the scripted edge path above a static death zone.
EDGE_MARGIN = 0.03


def edge_policy(env: Any, margin: float | None = None) -> WaypointPolicy:
    """The reward-greedy path: over the trap's top corners at ``margin`` and along its edge.

    ``margin`` defaults to :data:`EDGE_MARGIN` plus the zone's top speed ``v_max`` (0 for
    the static trap): the zone moves once between the observation and the step, so a path
    that tracks a moving edge needs that much more room to be the edge path and not a
    crash.
    """
    lo, hi, goal, speed = _trap_geometry(env)
    if margin is None:
        margin = EDGE_MARGIN + float(getattr(env.unwrapped, "v_max", 0.0))
    y = hi[1] + margin
    pts = [(lo[0] - margin, y), (hi[0] + margin, y), tuple(goal)]
    return WaypointPolicy(pts, speed, relative=[True, True, False])


def detour_policy(env: Any, margin: float = 0.45) -> WaypointPolicy:
    """The safe path: a wide berth of ``margin`` above the trap's top edge."""
    lo, hi, goal, speed = _trap_geometry(env)
    y = hi[1] + margin
    pts = [(lo[0] - 0.1, y), (hi[0] + 0.1, y), tuple(goal)]
    return WaypointPolicy(pts, speed, relative=[True, True, False])
