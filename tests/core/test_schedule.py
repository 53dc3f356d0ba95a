"""Tests of GDC-Dynamic: the curvature schedule (eq. L.1) and the boundary-velocity predictor."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy import integrate, stats

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.predictor import BoundaryPredictor, calibration_report, laplace_crps
from gdc_wrappers.core.schedule import CurvatureSchedule, DynamicRiskSchedule
from gdc_wrappers.lab.runner.boundary_data import collect_boundary_data

ENV_ID = "GDC/DynamicOptimalTrap-v0"
nonneg = st.floats(min_value=0.0, max_value=1e3, allow_nan=False)


# ----------------------------------------------------------------- schedule
def test_schedule_formula() -> None:
    sched = CurvatureSchedule(0.5, alpha=2.0, beta=3.0)
    assert sched(0.0, 0.0) == 0.5
    assert sched(0.25, 0.5) == 0.5 * (1 + 0.5 + 1.5)
    speeds, uncs = np.array([0.0, 1.0, 2.0]), np.array([1.0, 0.0, 4.0])
    np.testing.assert_array_equal(sched(speeds, uncs), 0.5 * (1 + 2.0 * speeds + 3.0 * uncs))
    out = sched(torch.tensor(speeds, dtype=torch.float32), 0.0)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32
    np.testing.assert_allclose(out.numpy(), 0.5 * (1 + 2.0 * speeds), rtol=1e-7)
    cfg = GDCConfig(c=0.7, schedule_alpha=0.1, schedule_beta=0.2)
    from_cfg = CurvatureSchedule.from_config(cfg)
    assert (from_cfg.c0, from_cfg.alpha, from_cfg.beta) == (0.7, 0.1, 0.2)


@given(nonneg, nonneg, nonneg, nonneg, nonneg, nonneg)
def test_schedule_monotone_in_speed_and_uncertainty(
    c0: float, alpha: float, beta: float, s: float, u: float, bump: float
) -> None:
    sched = CurvatureSchedule(c0, alpha, beta)
    base = sched(s, u)
    assert base >= c0
    assert sched(s + bump, u) >= base
    assert sched(s, u + bump) >= base


@pytest.mark.parametrize(
    ("speed", "unc"), [(-0.1, 0.0), (0.0, -1.0), (math.nan, 0.0), (torch.tensor([0.1, -0.1]), 0.0)]
)
def test_schedule_rejects_negative_or_nan(speed: object, unc: object) -> None:
    with pytest.raises(ValueError, match="must be finite and >= 0"):
        CurvatureSchedule(1.0, 1.0, 1.0)(speed, unc)


def test_schedule_constructor_validation() -> None:
    with pytest.raises(ValueError, match="alpha"):
        CurvatureSchedule(1.0, -1.0, 0.0)
    with pytest.raises(TypeError, match="c0"):
        CurvatureSchedule("1", 1.0, 0.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="speed"):
        CurvatureSchedule(1.0, 1.0, 1.0)("fast", 0.0)


# ----------------------------------------------------------------- Laplace CRPS
@pytest.mark.parametrize(
    ("y", "loc", "scale"), [(0.0, 0.0, 1.0), (1.3, -0.2, 0.7), (-2.0, 0.5, 3.0)]
)
def test_laplace_crps_matches_its_integral(y: float, loc: float, scale: float) -> None:
    cdf = stats.laplace(loc=loc, scale=scale).cdf
    left, _ = integrate.quad(lambda x: cdf(x) ** 2, -np.inf, y)
    right, _ = integrate.quad(lambda x: (1 - cdf(x)) ** 2, y, np.inf)
    assert float(laplace_crps(y, loc, scale)) == pytest.approx(left + right, rel=1e-7)
    assert float(laplace_crps(y, loc, 0.0)) == abs(y - loc)


# ----------------------------------------------------------------- data helper
def test_collected_targets_line_up_with_offsets() -> None:
    kw = {"pattern": "random"}
    X0, y0 = collect_boundary_data(ENV_ID, 1, history=3, seed=5, lead=0, env_kwargs=kw)
    X1, y1 = collect_boundary_data(ENV_ID, 1, history=3, seed=5, lead=1, env_kwargs=kw)
    assert X0.shape[1:] == (3, 4) and X0.dtype == np.float32 and y0.shape == (len(X0), 2)
    assert len(X0) == len(X1) > 5
    # lead=0: the target is the last offset change (float32 observations, float64 truth).
    np.testing.assert_allclose(y0, X0[:, -1, 2:4] - X0[:, -2, 2:4], atol=1e-7)
    assert np.abs(y0[:, 1]).max() > 1e-3  # the boundary does move
    # Both leads pair row t with the velocity of step t + 1; lead=1's history ends one step earlier.
    np.testing.assert_array_equal(y1, y0)
    np.testing.assert_array_equal(X1[1:, -1], X0[:-1, -1])
    # The first row of an episode repeats the reset observation.
    assert np.all(X1[0] == X1[0, :1])
    again = collect_boundary_data(ENV_ID, 1, history=3, seed=5, lead=1, env_kwargs=kw)
    np.testing.assert_array_equal(again[0], X1)
    np.testing.assert_array_equal(again[1], y1)


def test_collect_validation() -> None:
    with pytest.raises(ValueError, match="boundary_velocity"):
        collect_boundary_data("GDC/OptimalTrap-v0", 1, history=2, seed=0)
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="policy"):
        collect_boundary_data(env, 1, history=2, seed=0, policy="greedy")
    with pytest.raises(ValueError, match="history"):
        collect_boundary_data(env, 1, history=0, seed=0)
    X, _ = collect_boundary_data(env, 1, history=2, seed=0, policy="detour")
    assert X.shape[1:] == (2, 4)
    env.close()


# ----------------------------------------------------------------- predictor
Trained = dict[str, tuple[BoundaryPredictor, dict, dict]]


@pytest.fixture(scope="module")
def trained() -> Trained:
    """Per pattern: a predictor fitted on 30 episodes, its fit history, a held-out report."""
    out = {}
    for pattern in ("sine", "random"):
        kw = {"pattern": pattern}
        X, y = collect_boundary_data(ENV_ID, 30, history=4, seed=0, env_kwargs=kw)
        Xh, yh = collect_boundary_data(ENV_ID, 30, history=4, seed=10_000, env_kwargs=kw)
        model = BoundaryPredictor(history=4)
        fit = model.fit(X, y, epochs=40, lr=3e-3, seed=0)
        out[pattern] = (model, fit, calibration_report(model, Xh, yh))
    return out


@pytest.mark.parametrize(("pattern", "ratio"), [("sine", 0.2), ("random", 0.6)])
def test_predictor_beats_zero_velocity_baseline(
    trained: Trained, pattern: str, ratio: float
) -> None:
    model, fit, report = trained[pattern]
    assert report["mae"] < ratio * report["mae_zero"], report
    assert fit["val_mae"][-1] < ratio * fit["val_mae_zero"]
    # b_x never moves: that dimension is inactive and predicted exactly.
    assert model.active.tolist() == [False, True]
    mu, scale = model.predict(np.zeros((2, 4, 4), dtype=np.float32))
    assert np.all(mu[:, 0] == 0.0) and np.all(scale[:, 0] == 0.0)


@pytest.mark.parametrize("pattern", ["sine", "random"])
def test_temperature_never_worsens_validation_nll(trained: Trained, pattern: str) -> None:
    _, fit, report = trained[pattern]
    assert fit["val_nll"] <= fit["val_nll_uncalibrated"] + 1e-12  # T = 1 was a candidate
    assert [row[0] for row in report["reliability"]] == [0.5, 0.8, 0.9, 0.95]
    observed = [row[1] for row in report["reliability"]]
    assert observed == sorted(observed)


def test_temperature_scaling_calibrates_held_out_intervals(trained: Trained) -> None:
    # The random pattern's next velocity carries fresh noise, so its intervals mean something.
    _, _, report = trained["random"]
    for level in (0.8, 0.9):
        assert report["coverage"][level] == pytest.approx(level, abs=0.1), report


def test_seeded_training_is_reproducible() -> None:
    X, y = collect_boundary_data(ENV_ID, 4, history=4, seed=3, env_kwargs={"pattern": "random"})
    a, b, c = BoundaryPredictor(4, seed=1), BoundaryPredictor(4, seed=2), BoundaryPredictor(4)
    ha, hb = a.fit(X, y, epochs=3, seed=7), b.fit(X, y, epochs=3, seed=7)
    c.fit(X, y, epochs=3, seed=8)
    assert ha == hb
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not torch.equal(sa["mean_head.weight"], sc["mean_head.weight"])
    # state_dict round trip reproduces predictions exactly
    fresh = BoundaryPredictor(4)
    fresh.load_state_dict(sa)
    for got, want in zip(fresh.predict(X), a.predict(X), strict=True):
        np.testing.assert_array_equal(got, want)


def test_predictor_validation() -> None:
    model = BoundaryPredictor(history=3)
    with pytest.raises(RuntimeError, match="before fit"):
        model.predict(np.zeros((1, 3, 4)))
    with pytest.raises(ValueError, match=r"shape \(N, 3, 4\)"):
        model.fit(np.zeros((10, 4, 4)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="y must have shape"):
        model.fit(np.zeros((10, 3, 4)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="constant"):
        model.fit(np.zeros((10, 3, 4)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="history"):
        BoundaryPredictor(history=0)
    with pytest.raises(TypeError, match="real numbers"):
        model.fit(np.full((10, 3, 4), "a"), np.zeros((10, 2)))


def test_dynamic_risk_schedule(trained: Trained) -> None:
    model, _, _ = trained["random"]
    X, _ = collect_boundary_data(ENV_ID, 1, history=4, seed=99, env_kwargs={"pattern": "random"})
    dyn = DynamicRiskSchedule(model, CurvatureSchedule(0.5, alpha=2.0, beta=3.0))
    c = dyn(X)
    mu, b = model.predict(X)
    s = float(model.speed_ref)
    expected = 0.5 * (
        1 + 2.0 * np.linalg.norm(mu, axis=1) / s + 3.0 * np.linalg.norm(b, axis=1) / s
    )
    np.testing.assert_allclose(c.numpy(), expected, rtol=1e-6)
    assert dyn.n_fallback == 0 and bool((c > 0.5).all())
    broken = X[:3].copy()
    broken[1, -1, 3] = np.nan
    c_bad = dyn(broken)
    assert dyn.n_fallback == 1 and c_bad[1].item() == pytest.approx(0.5 * (1 + 2.0 + 3.0))
    np.testing.assert_allclose(c_bad[[0, 2]].numpy(), c[[0, 2]].numpy(), rtol=1e-6)


def _predictor_state():
    from gdc_wrappers.core.predictor import BoundaryPredictor

    p = BoundaryPredictor(history=2, seed=0)
    return p, {k: v.clone() for k, v in p.state_dict().items()}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s: s.update({"temperature": torch.tensor(-1.0, dtype=torch.float64)}), "> 0"),
        (lambda s: s.update({"feature_std": torch.zeros_like(s["feature_std"])}), "> 0"),
        (lambda s: s["trunk.0.weight"].fill_(float("nan")), "NaN or inf"),
        (lambda s: s.update({"mean_head.bias": torch.zeros(3)}), "shape"),
        (lambda s: s.update({"bogus": torch.zeros(1)}), "unexpected keys"),
        (lambda s: s.pop("scale_head.weight"), "missing keys"),
    ],
)
def test_predictor_load_is_checked_and_all_or_nothing(change, message):
    from gdc_wrappers.core.predictor import BoundaryPredictor

    target = BoundaryPredictor(history=2, seed=1)
    before = {k: v.clone() for k, v in target.state_dict().items()}
    _, state = _predictor_state()
    change(state)
    with pytest.raises(ValueError, match=message):
        target.load_state_dict(state)
    after = target.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # nothing was copied


def test_predictor_round_trip_loads():
    from gdc_wrappers.core.predictor import BoundaryPredictor

    source, state = _predictor_state()
    target = BoundaryPredictor(history=2, seed=1)
    target.load_state_dict(state)
    assert all(torch.equal(state[k], v) for k, v in target.state_dict().items())
