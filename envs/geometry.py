"""Planar geometry shared by the Optimal Trap environments.

Functions:
    * :func:`box_signed_distance` - signed distance from points to an axis-aligned box.
    * :func:`segment_hits_box` - whether a straight step crosses an axis-aligned box.
    * :func:`point_box_signed_distance` - scalar fast path of the signed distance.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["box_signed_distance", "point_box_signed_distance", "segment_hits_box"]


def box_signed_distance(
    points: ArrayLike, lower: ArrayLike, upper: ArrayLike
) -> NDArray[np.float64]:
    """Signed Euclidean distance from ``points`` to the box ``[lower, upper]``.

    Positive outside the box, negative inside, zero on its boundary.  Works on
    a single point of shape ``(2,)`` or on any array of shape ``(..., 2)``.

    Example:
        >>> float(box_signed_distance([0.0, 2.0], [-1.0, -1.0], [1.0, 1.0]))
        1.0
        >>> float(box_signed_distance([0.0, 0.5], [-1.0, -1.0], [1.0, 1.0]))
        -0.5
    """
    p = np.asarray(points, dtype=np.float64)
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    center = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    q = np.abs(p - center) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def segment_hits_box(start: ArrayLike, end: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> bool:
    """Whether the closed segment ``start -> end`` meets the closed box ``[lower, upper]``.

    Liang-Barsky clipping: a step that cuts through a corner of the box counts
    as a crossing even when both end points lie outside it. Scalar Python on
    purpose: it runs once per environment step, where numpy's call overhead
    would dominate.

    Example:
        >>> segment_hits_box([-2.0, 0.0], [2.0, 0.0], [-1.0, -1.0], [1.0, 1.0])
        True
        >>> segment_hits_box([-2.0, 2.0], [2.0, 2.0], [-1.0, -1.0], [1.0, 1.0])
        False
    """
    t0, t1 = 0.0, 1.0
    for p, q, lo, hi in zip(start, end, lower, upper, strict=True):
        p, d, lo, hi = float(p), float(q) - float(p), float(lo), float(hi)
        if d == 0.0:
            if p < lo or p > hi:
                return False
            continue
        ta = (lo - p) / d
        tb = (hi - p) / d
        if ta > tb:
            ta, tb = tb, ta
        if ta > t0:
            t0 = ta
        if tb < t1:
            t1 = tb
        if t0 > t1:
            return False
    return True


def point_box_signed_distance(x: float, y: float, lower: ArrayLike, upper: ArrayLike) -> float:
    """Scalar fast path of :func:`box_signed_distance` for one point ``(x, y)``."""
    cx, cy = 0.5 * (float(lower[0]) + float(upper[0])), 0.5 * (float(lower[1]) + float(upper[1]))
    hx, hy = 0.5 * (float(upper[0]) - float(lower[0])), 0.5 * (float(upper[1]) - float(lower[1]))
    qx, qy = abs(x - cx) - hx, abs(y - cy) - hy
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    return outside + min(max(qx, qy), 0.0)
