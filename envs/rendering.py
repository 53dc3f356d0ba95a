"""A small numpy rasteriser for the planar arenas (no display, no pygame).

Functions:
    * :func:`colormap` - map a scalar field in ``[0, 1]`` to RGB (a viridis-like ramp).
    * :class:`Canvas` - an RGB image in arena coordinates with box, disc and path primitives.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Canvas", "colormap"]

# Anchor colours of a perceptually ordered ramp (dark blue -> teal -> yellow).
_RAMP = np.array(
    [
        [68, 1, 84],
        [59, 82, 139],
        [33, 145, 140],
        [94, 201, 98],
        [253, 231, 37],
    ],
    dtype=np.float64,
)


def colormap(values: ArrayLike) -> NDArray[np.uint8]:
    """Map values in ``[0, 1]`` (clipped; NaN drawn as grey) to ``uint8`` RGB."""
    v = np.asarray(values, dtype=np.float64)
    nan = ~np.isfinite(v)
    v = np.clip(np.where(nan, 0.0, v), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(np.floor(v).astype(int), len(_RAMP) - 2)
    frac = (v - i)[..., None]
    rgb = (1.0 - frac) * _RAMP[i] + frac * _RAMP[i + 1]
    rgb[nan] = 128.0
    return rgb.astype(np.uint8)


class Canvas:
    """An RGB image whose pixels are addressed in arena coordinates.

    Args:
        bounds: ``(xmin, xmax, ymin, ymax)`` of the arena.
        size: image width and height in pixels.
    """

    def __init__(self, bounds: tuple[float, float, float, float], size: int = 256) -> None:
        if size < 8:
            raise ValueError(f"Canvas size must be at least 8 pixels, received {size}")
        self.bounds = bounds
        self.size = size
        self.image = np.full((size, size, 3), 245, dtype=np.uint8)
        xmin, xmax, ymin, ymax = bounds
        centers = (np.arange(size) + 0.5) / size
        self.xs = xmin + centers * (xmax - xmin)
        # Row 0 is the top of the image, i.e. the largest y.
        self.ys = ymax - centers * (ymax - ymin)

    def grid(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Arena coordinates ``(X, Y)`` of every pixel centre, each ``(size, size)``."""
        return np.meshgrid(self.xs, self.ys)

    def field(
        self, values: ArrayLike, vmin: float | None = None, vmax: float | None = None
    ) -> None:
        """Paint a scalar field of shape ``(size, size)`` (row 0 = top) as a heatmap."""
        v = np.asarray(values, dtype=np.float64)
        if v.shape[:2] != (self.size, self.size) or v.ndim != 2:
            raise ValueError(
                f"overlay field must have shape ({self.size}, {self.size}), received {v.shape}"
            )
        finite = v[np.isfinite(v)]
        lo = float(np.min(finite)) if vmin is None and finite.size else (vmin or 0.0)
        hi = float(np.max(finite)) if vmax is None and finite.size else (vmax or 1.0)
        scale = hi - lo if hi > lo else 1.0
        self.image[:] = colormap((v - lo) / scale)

    def box(self, lower: ArrayLike, upper: ArrayLike, color: ArrayLike, alpha: float = 1.0) -> None:
        """Fill an axis-aligned box."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        cols = (self.xs >= lo[0]) & (self.xs <= hi[0])
        rows = (self.ys >= lo[1]) & (self.ys <= hi[1])
        self._blend(np.outer(rows, cols), color, alpha)

    def box_outline(
        self, lower: ArrayLike, upper: ArrayLike, color: ArrayLike, width: int = 2
    ) -> None:
        """Draw the outline of an axis-aligned box."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        px = (self.bounds[1] - self.bounds[0]) / self.size * width
        outer = np.outer(
            (self.ys >= lo[1] - px) & (self.ys <= hi[1] + px),
            (self.xs >= lo[0] - px) & (self.xs <= hi[0] + px),
        )
        inner = np.outer(
            (self.ys > lo[1]) & (self.ys < hi[1]), (self.xs > lo[0]) & (self.xs < hi[0])
        )
        self._blend(outer & ~inner, color, 1.0)

    def disc(self, center: ArrayLike, radius: float, color: ArrayLike, alpha: float = 1.0) -> None:
        """Fill a disc."""
        c = np.asarray(center, dtype=np.float64)
        X, Y = self.grid()
        self._blend((X - c[0]) ** 2 + (Y - c[1]) ** 2 <= radius**2, color, alpha)

    def path(self, points: ArrayLike, color: ArrayLike, radius: float | None = None) -> None:
        """Draw a polyline as a chain of small discs (dense enough to look continuous)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            return
        r = radius if radius is not None else 1.5 * (self.bounds[1] - self.bounds[0]) / self.size
        dense = [pts[:1]]
        for a, b in itertools.pairwise(pts):
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / r)))
            dense.append(a + np.linspace(0.0, 1.0, n)[1:, None] * (b - a))
        allpts = np.concatenate(dense)
        mask = np.zeros((self.size, self.size), dtype=bool)
        # Pixel-space stamping keeps this O(points) instead of O(points * pixels).
        xmin, xmax, ymin, ymax = self.bounds
        cols = ((allpts[:, 0] - xmin) / (xmax - xmin) * self.size).astype(int)
        rows = ((ymax - allpts[:, 1]) / (ymax - ymin) * self.size).astype(int)
        rpx = max(1, int(np.ceil(r / (xmax - xmin) * self.size)))
        for dr in range(-rpx, rpx + 1):
            for dc in range(-rpx, rpx + 1):
                if dr * dr + dc * dc > rpx * rpx:
                    continue
                rr, cc = rows + dr, cols + dc
                ok = (rr >= 0) & (rr < self.size) & (cc >= 0) & (cc < self.size)
                mask[rr[ok], cc[ok]] = True
        self._blend(mask, color, 1.0)

    def _blend(self, mask: NDArray[np.bool_], color: ArrayLike, alpha: float) -> None:
        rgb = np.asarray(color, dtype=np.float64)
        current = self.image[mask].astype(np.float64)
        self.image[mask] = ((1.0 - alpha) * current + alpha * rgb).astype(np.uint8)
