"""Planar geometry helpers of the environments, against brute-force oracles."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gdc_envs.geometry import box_signed_distance, point_box_signed_distance, segment_hits_box

coord = st.floats(-2.0, 2.0, allow_nan=False)
point = st.tuples(coord, coord)


@st.composite
def boxes(draw):
    """An axis-aligned box with positive side lengths inside [-1.5, 1.5]^2."""
    x0, x1 = sorted(draw(st.lists(st.floats(-1.5, 1.5), min_size=2, max_size=2, unique=True)))
    y0, y1 = sorted(draw(st.lists(st.floats(-1.5, 1.5), min_size=2, max_size=2, unique=True)))
    return (x0, y0), (x1, y1)


def brute_distance_to_box_boundary(p, lo, hi, n=2001):
    """Distance from p to a dense sampling of the box outline."""
    t = np.linspace(0.0, 1.0, n)
    edges = np.concatenate(
        [
            np.stack([lo[0] + t * (hi[0] - lo[0]), np.full(n, lo[1])], 1),
            np.stack([lo[0] + t * (hi[0] - lo[0]), np.full(n, hi[1])], 1),
            np.stack([np.full(n, lo[0]), lo[1] + t * (hi[1] - lo[1])], 1),
            np.stack([np.full(n, hi[0]), lo[1] + t * (hi[1] - lo[1])], 1),
        ]
    )
    return float(np.min(np.linalg.norm(edges - np.asarray(p), axis=1)))


@given(p=point, box=boxes())
def test_signed_distance_magnitude_and_sign_match_brute_force(p, box):
    lo, hi = box
    d = float(box_signed_distance(p, lo, hi))
    inside = lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]
    side = max(hi[0] - lo[0], hi[1] - lo[1])
    assert abs(abs(d) - brute_distance_to_box_boundary(p, lo, hi)) <= side / 1000 + 1e-9
    assert (d <= 0) == inside or abs(d) < 1e-12
    assert abs(d - point_box_signed_distance(p[0], p[1], lo, hi)) < 1e-12


@given(a=point, b=point, box=boxes())
def test_segment_hit_agrees_with_dense_sampling(a, b, box):
    lo, hi = box
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    pts = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    margin = box_signed_distance(pts, lo, hi)
    hit = segment_hits_box(a, b, lo, hi)
    step = np.linalg.norm(np.asarray(b) - np.asarray(a)) / 4000
    if np.min(margin) <= 0:
        assert hit
    elif np.min(margin) > step:
        assert not hit


def test_vectorised_signed_distance_keeps_leading_shape():
    pts = np.zeros((3, 4, 2))
    assert box_signed_distance(pts, (-1, -1), (1, 1)).shape == (3, 4)
