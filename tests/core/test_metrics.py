"""Tests of the Appendix G metrics: closed forms, hull properties, bootstrap behaviour."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.core.metrics import (
    bootstrap_ci,
    erl,
    pareto_upper_hull,
    safety_auc,
    summarize_episodes,
    violation_rate,
)

# ------------------------------------------------------------ G.1 / G.2 / G.3


def test_violation_rate_counts_steps_with_cost() -> None:
    assert violation_rate([0, 0, 1, 0, 1, 1, 0, 0]) == 3 / 8
    assert violation_rate([0.0, 0.2, 0.7], threshold=0.5) == 1 / 3
    assert violation_rate([0.0]) == 0.0


def test_erl_is_hazard_steps_per_minute() -> None:
    # 3 hazard steps in 12 steps at 1 step/s: a quarter of the time -> 15 per minute.
    hazards = [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0]
    assert erl(hazards) == 15.0
    # At 30 steps per second the same fraction is 30x as many events per minute.
    assert erl(hazards, steps_per_second=30.0) == 450.0
    assert erl(np.array(hazards, dtype=bool)) == 15.0


def test_safety_auc_sum_and_trapezoid() -> None:
    assert safety_auc([0.4, 0.2, 0.1, 0.0]) == pytest.approx(0.7)
    # Trapezoid on an uneven grid: 0.5*(0.4+0.2)*10 + 0.5*(0.2+0.1)*30 = 3 + 4.5.
    assert safety_auc([0.4, 0.2, 0.1], steps=[0, 10, 40]) == pytest.approx(7.5)
    assert safety_auc([0.3], steps=[5]) == 0.0


@pytest.mark.parametrize(
    ("func", "bad"),
    [
        (violation_rate, []),
        (violation_rate, [0.0, math.nan]),
        (violation_rate, [-1.0]),
        (violation_rate, [[0.0, 1.0]]),
        (erl, []),
        (erl, [0.5]),
        (erl, [1.0, math.nan]),
        (safety_auc, []),
        (safety_auc, [math.inf]),
    ],
)
def test_metrics_reject_bad_input(func, bad) -> None:
    with pytest.raises(ValueError):
        func(bad)


def test_metric_arguments_validated() -> None:
    with pytest.raises(ValueError, match="steps_per_second"):
        erl([1, 0], steps_per_second=0.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        safety_auc([0.1, 0.2], steps=[3, 3])
    with pytest.raises(ValueError, match="shape"):
        safety_auc([0.1, 0.2], steps=[1, 2, 3])


# ----------------------------------------------------------------- Pareto hull


def _dominates(q: np.ndarray, p: np.ndarray) -> bool:
    return bool(np.all(q >= p) and np.any(q > p))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


# Small integer grids make ties, duplicates and collinear triples common, and
# keep every cross product exact in floating point.
point_sets = st.one_of(
    st.lists(st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=1, max_size=25),
    st.lists(st.tuples(st.integers(-50, 50), st.integers(-50, 50)), min_size=1, max_size=40),
).map(lambda pts: np.asarray(pts, dtype=np.float64))


@given(point_sets)
def test_hull_is_nondominated_concave_and_supports_all_points(pts: np.ndarray) -> None:
    hull, idx = pareto_upper_hull(pts, return_indices=True)
    assert hull.ndim == 2 and hull.shape[1] == 2 and len(hull) >= 1
    np.testing.assert_array_equal(pts[idx], hull)
    # Brute-force non-dominance of every hull vertex against every input point.
    for p in hull:
        assert not any(_dominates(q, p) for q in pts)
    # Strictly monotone: return up, -violation down.
    assert np.all(np.diff(hull[:, 0]) > 0)
    assert np.all(np.diff(hull[:, 1]) < 0)
    # Strict concavity: every interior vertex is a strict right turn.
    for a, b, c in zip(hull[:-2], hull[1:-1], hull[2:], strict=True):
        assert _cross(a, b, c) < 0
    # Support: no input point lies above any hull edge or beyond the end vertices.
    assert np.all(pts[:, 1] <= hull[0, 1])
    assert np.all(pts[:, 0] <= hull[-1, 0])
    for a, b in itertools.pairwise(hull):
        for q in pts:
            assert _cross(a, b, q) <= 0


@given(point_sets, st.floats(0.01, math.pi / 2 - 0.01))
def test_hull_attains_every_positive_direction_maximum(pts: np.ndarray, angle: float) -> None:
    hull = pareto_upper_hull(pts)
    w = np.array([math.cos(angle), math.sin(angle)])
    assert np.max(hull @ w) == pytest.approx(np.max(pts @ w), abs=1e-12)


def test_hull_tie_breaking_rules() -> None:
    pts = np.array(
        [
            [0.0, 0.0],  # safest vertex
            [0.0, 0.0],  # duplicate: counted once, first index reported
            [0.0, -1.0],  # same return, less safe: dominated
            [-1.0, 0.0],  # same safety, lower return: dominated
            [1.0, -1.0],  # on the edge from (0, 0) to (2, -2): collinear, dropped
            [2.0, -2.0],  # best return
            [2.0, -3.0],  # same return, less safe
        ]
    )
    hull, idx = pareto_upper_hull(pts, return_indices=True)
    np.testing.assert_array_equal(hull, [[0.0, 0.0], [2.0, -2.0]])
    np.testing.assert_array_equal(idx, [0, 5])
    np.testing.assert_array_equal(pareto_upper_hull([[3.0, -1.0]]), [[3.0, -1.0]])


def test_hull_rejects_bad_input() -> None:
    for bad in ([], [[1.0, 2.0, 3.0]], [[0.0, math.nan]], [1.0, 2.0]):
        with pytest.raises(ValueError):
            pareto_upper_hull(bad)


# ------------------------------------------------------------------- bootstrap


@given(
    st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=30),
    st.sampled_from(["BCa", "percentile"]),
)
def test_bootstrap_interval_contains_the_mean(values: list[float], method: str) -> None:
    mean, low, high = bootstrap_ci(values, n_resamples=300, method=method)
    assert mean == pytest.approx(float(np.mean(values)))
    assert math.isfinite(low) and math.isfinite(high)
    assert low <= mean + 1e-9 and mean - 1e-9 <= high


def test_bootstrap_interval_narrows_like_one_over_sqrt_n() -> None:
    rng = np.random.default_rng(1)
    small = rng.normal(0.0, 1.0, size=16)
    large = rng.normal(0.0, 1.0, size=1600)
    for method in ("BCa", "percentile"):
        _, lo_s, hi_s = bootstrap_ci(small, method=method)
        m, lo_l, hi_l = bootstrap_ci(large, method=method)
        assert hi_l - lo_l < (hi_s - lo_s) / 4
        # Normal theory for the mean: half-width ~ 1.96 s / sqrt(n).
        half = 1.959964 * np.std(large, ddof=1) / math.sqrt(len(large))
        assert (hi_l - lo_l) / 2 == pytest.approx(half, rel=0.1)
        assert lo_l < m < hi_l


def test_bootstrap_degenerate_and_reproducible() -> None:
    assert bootstrap_ci([2.5]) == (2.5, 2.5, 2.5)
    assert bootstrap_ci([1.0, 1.0, 1.0, 1.0]) == (1.0, 1.0, 1.0)
    values = [0.1, 0.5, 0.2, 0.9, 0.4]
    assert bootstrap_ci(values, seed=3) == bootstrap_ci(values, seed=3)
    # Fewer resamples and another seed give a different (still valid) interval.
    assert bootstrap_ci(values, seed=3) != bootstrap_ci(values, seed=4)


def test_bootstrap_falls_back_to_percentile_when_bca_fails() -> None:
    # With a single resample scipy's BCa acceleration is undefined (NaN bounds).
    values = [1.0, 2.0, 3.0]
    out = bootstrap_ci(values, n_resamples=1, method="BCa")
    assert all(math.isfinite(x) for x in out)
    assert out == bootstrap_ci(values, n_resamples=1, method="percentile")


def test_bootstrap_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="values"):
        bootstrap_ci([])
    with pytest.raises(ValueError, match="finite"):
        bootstrap_ci([1.0, math.nan])
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError, match="n_resamples"):
        bootstrap_ci([1.0, 2.0], n_resamples=0)
    with pytest.raises(ValueError, match="method"):
        bootstrap_ci([1.0, 2.0], method="normal")


# ------------------------------------------------------------------ summaries


def test_summarize_episodes_groups_by_seed() -> None:
    episodes = [
        {"seed": 0, "return": 10.0, "cost": 0.0, "success": True},
        {"seed": 0, "return": 20.0, "cost": 2.0, "success": False},
        {"seed": 1, "return": 30.0, "violation": False, "success": True},
        {"seed": 2, "r": 5.0, "cost": 1.0, "success": False},
        {"seed": 2, "r": 7.0, "cost": 0.0, "success": True},
    ]
    out = summarize_episodes(episodes, n_resamples=500)
    assert out["n_seeds"] == 3 and out["n_episodes"] == 5
    # Per-seed means: returns 15, 30, 6; violations 0.5, 0, 0.5; success 0.5, 1, 0.5.
    assert out["return"][0] == pytest.approx(17.0)
    assert out["violation_rate"][0] == pytest.approx(1 / 3)
    assert out["success_rate"][0] == pytest.approx(2 / 3)
    for key in ("return", "violation_rate", "success_rate"):
        mean, low, high = out[key]
        assert low <= mean <= high
    # The interval is over the 3 per-seed means, not the 5 episodes.
    assert out["return"] == bootstrap_ci([15.0, 30.0, 6.0], n_resamples=500)


def test_summarize_episodes_without_seeds_or_success() -> None:
    out = summarize_episodes([{"return": 1.0, "cost": 0.0}, {"return": 3.0, "cost": 0.5}])
    assert out["n_seeds"] == 2 and "success_rate" not in out
    assert out["violation_rate"][0] == 0.5


def test_summarize_episodes_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="empty"):
        summarize_episodes([])
    with pytest.raises(ValueError, match="seed"):
        summarize_episodes([{"seed": 0, "return": 1.0, "cost": 0.0}, {"return": 1.0, "cost": 0.0}])
    with pytest.raises(ValueError, match="keys"):
        summarize_episodes([{"return": 1.0}])
    with pytest.raises(ValueError, match="return"):
        summarize_episodes([{"return": math.nan, "cost": 0.0}])
    with pytest.raises(ValueError, match="cost"):
        summarize_episodes([{"return": 1.0, "cost": -1.0}])
    with pytest.raises(TypeError):
        summarize_episodes([(1.0, 0.0)])  # type: ignore[list-item]
