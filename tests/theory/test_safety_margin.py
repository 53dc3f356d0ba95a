"""Proposition 4.1: printed bound refuted, corrected one holds (gdc_theory.safety_margin, .rollout_margin)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings, target

from gdc_theory.rollout_margin import rollout_check
from gdc_theory.safety_margin import (
    QuadraticModel,
    corrected_bounds,
    printed_bound,
    printed_monotonicity_witness,
    search_printed_violation,
)
from gdc_theory.strategies import quadratic_models


def _distance_from_scratch(m: QuadraticModel) -> float:
    """True distance: bisection for the learned boundary on q(t) = -slope t - lam t^2 / 2."""
    lo, hi = 0.0, 1.0
    while m.slope * hi + 0.5 * m.lam * hi * hi < m.dQ:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if m.slope * mid + 0.5 * m.lam * mid * mid < m.dQ:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi) - m.velocity * m.tau_a - m.pos_error


def test_theory_printed_prop41_refuted_with_witness():
    model, numbers = search_printed_violation(seed=0, n_models=300)
    assert model is not None
    assert numbers["printed_holds_fraction"] < 0.5
    # re-evaluated independently: d from bisection, the right-hand side from eq. 4.1
    d = _distance_from_scratch(model)
    speed = abs(model.velocity)
    rhs = (
        2
        * (model.dQ_measured - model.eta)
        / (
            model.gamma * speed
            + model.lam * model.eps_p
            + model.C_tau_a * model.V_max * model.tau_a
        )
    )
    assert d > 0 and d * d < rhs
    assert d == pytest.approx(model.d, rel=1e-9)


def test_theory_printed_prop41_decreases_with_boundary_speed():
    model, _ = search_printed_violation(seed=1, n_models=100)
    w = printed_monotonicity_witness(model, factor=10.0)
    assert w["printed_decreases"] and w["printed_rhs_fast"] < w["printed_rhs_slow"]
    assert w["corrected_upper_fast"] > w["corrected_upper_slow"]


def test_theory_printed_prop41_units_are_inconsistent():
    # changing the time unit (speeds x 10, lag / 10) leaves every distance unchanged but
    # moves eq. 4.1's right-hand side; the corrected bounds are invariant
    a = dict(
        dQ_min=1.0,
        eta=0.0,
        gamma=0.99,
        boundary_speed=0.01,
        H_norm=2.0,
        eps_p=0.001,
        V_max=0.02,
        tau_a=5.0,
    )
    b = {**a, "boundary_speed": 0.1, "eps_p": 0.01, "V_max": 0.2, "tau_a": 0.5}
    assert printed_bound(**a) != pytest.approx(printed_bound(**b), rel=1e-3)
    ca = corrected_bounds(1.0, 0.0, 2.0, 2.0, 0.5, 0.02, 5.0, 0.005)
    cb = corrected_bounds(1.0, 0.0, 2.0, 2.0, 0.5, 0.2, 0.5, 0.005)
    assert ca == pytest.approx(cb, rel=1e-12)


def test_theory_printed_prop41_static_boundary_claims_infinite_distance():
    assert math.isinf(printed_bound(1.0, 0.0, 0.99, 0.0, 1.0, 0.0, 0.0, 1.0))


@settings(max_examples=60)
@given(quadratic_models())
def test_theory_corrected_prop41_holds_on_exact_models(model):
    lo, hi = model.corrected()
    d = _distance_from_scratch(model)
    target(max(lo - d, d - hi), label="violation")
    tol = 1e-9 * max(1.0, abs(d))
    assert lo - tol <= d <= hi + tol


@settings(max_examples=40)
@given(quadratic_models(extreme=True))
def test_theory_corrected_prop41_lower_is_attained(model):
    # the boundary came toward the agent by the whole budget V_max tau_a + eps_pos
    toward = QuadraticModel(
        **{**model.__dict__, "velocity": model.V_max, "pos_error": model.eps_pos}
    )
    assert _distance_from_scratch(toward) == pytest.approx(
        toward.corrected()[0], rel=1e-7, abs=1e-9
    )


@given(quadratic_models(slope=False, extreme=True))
def test_theory_corrected_prop41_upper_is_attained_without_slope(model):
    away = QuadraticModel(
        **{**model.__dict__, "velocity": -model.V_max, "pos_error": -model.eps_pos}
    )
    assert _distance_from_scratch(away) == pytest.approx(away.corrected()[1], rel=1e-7, abs=1e-9)


def test_theory_corrected_bounds_reject_bad_input():
    with pytest.raises(ValueError, match="lam_lower must be <= lam_upper"):
        corrected_bounds(1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="eta"):
        corrected_bounds(1.0, -1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="velocity"):
        QuadraticModel(lam=1.0, slope=0.0, dQ=1.0, V_max=0.1, velocity=0.2)


class _QuadraticCritic(torch.nn.Module):
    """``Q(s, a) = -1/2 lam ||a - a0||^2``: exact action Hessian ``-lam I``."""

    def __init__(self, lam: float) -> None:
        super().__init__()
        self.lam = lam

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return -0.5 * self.lam * ((act - 0.1) ** 2).sum(-1) + 0.0 * obs.sum(-1)


def test_theory_rollout_check_witness_recomputed_on_dynamic_trap():
    import gymnasium as gym

    import gdc_envs  # noqa: F401

    lam, dQ_min, tau_a, gamma = 0.5, 0.05, 2.0, 0.99
    res = rollout_check(_QuadraticCritic(lam), n_episodes=1, seed=0, dQ_min=dQ_min, tau_a=tau_a)
    assert res.n_states > 10
    w = res.worst_printed
    assert w is not None  # eq. 4.1 fails somewhere on the rollout
    # the critic's action Hessian is -lam I: in position units lam / max_speed^2
    speed = res.settings["max_speed"]
    H_x = lam / speed**2
    assert w["lambda_neg_x"] == pytest.approx(H_x, rel=1e-5)
    assert w["hess_norm_x"] == pytest.approx(H_x, rel=1e-5)
    # eq. 4.1 written out here, with the environment's own V_max (eps_p = 0)
    env = gym.make("GDC/DynamicOptimalTrap-v0")
    v_max = float(env.unwrapped.v_max)
    env.close()
    eta = res.settings["eta"]
    rhs = 2 * (dQ_min - eta) / (gamma * w["boundary_speed"] + H_x * 0.0 + v_max * tau_a)
    np.testing.assert_allclose(w["printed_rhs"], rhs, rtol=1e-5)
    assert w["d"] ** 2 < rhs


@pytest.mark.parametrize("n, alpha", [(60, 0.1), (100, 0.1), (19, 0.05), (7, 0.3), (9, 0.1)])
def test_theory_conformal_quantile_is_the_exact_order_statistic(n, alpha):
    # exact oracle: for n + 1 distinct values, holding out each in turn as the test point,
    # the share covered by the quantile of the other n is exactly k / (n + 1): at least
    # 1 - alpha, less than 1 - alpha + 1 / (n + 1), with k the smallest such rank
    from gdc_theory.rollout_margin import conformal_quantile

    vals = np.random.default_rng(n).permutation(np.arange(n + 1, dtype=float)) * 0.37
    covered = 0
    for j in range(n + 1):
        q, k = conformal_quantile(np.delete(vals, j), alpha)
        rest = np.sort(np.delete(vals, j))
        assert q == (rest[k - 1] if k <= n else math.inf)
        covered += vals[j] <= q
    share = covered / (n + 1)
    assert share >= 1 - alpha - 1e-12
    assert share < 1 - alpha + 1 / (n + 1)
    # the rank is the smallest that covers: one less would not
    assert (k - 1) / (n + 1) < 1 - alpha <= k / (n + 1)


def test_theory_calibrated_margin_uses_the_conformal_rank():
    from gdc_theory.rollout_margin import calibrated_margin

    cm = calibrated_margin(alpha=0.1, n_calibration=30, n_test=10, seed=0, max_steps=60)
    assert cm.settings["k"] == math.ceil(0.9 * 31) == 28
    assert cm.q <= cm.kinematic_q + 1e-9  # a residual never exceeds the kinematic worst case


@pytest.mark.parametrize(
    "lam, dQ, V, tau, eps_pos", [(2.0, 1.0, 0.3, 2.0, 0.1), (0.5, 3.0, 1.0, 0.5, 0.0)]
)
def test_theory_corrected_bounds_are_attained_on_both_sides(lam, dQ, V, tau, eps_pos):
    # a pure quadratic (slope 0), exact drop (eta = 0): the value side is sqrt(2 dQ / lam) on
    # both sides, and the boundary's motion and the predictor error widen it by exactly
    # V tau + eps_pos each way (the learned boundary may lag either way)
    r = math.sqrt(2 * dQ / lam)
    move = V * tau + eps_pos
    lo, hi = corrected_bounds(dQ, 0.0, lam, lam, 0.0, V, tau, eps_pos)
    assert lo == pytest.approx(r - move, rel=1e-12)
    assert hi == pytest.approx(r + move, rel=1e-12)
    # the model that attains each side: the boundary moved by +-V tau, the estimate off by eps_pos
    for velocity, pos_error, side in ((V, eps_pos, lo), (-V, -eps_pos, hi)):
        m = QuadraticModel(
            lam=lam,
            slope=0.0,
            dQ=dQ,
            V_max=V,
            velocity=velocity,
            tau_a=tau,
            eps_pos=eps_pos,
            pos_error=pos_error,
        )
        assert _distance_from_scratch(m) == pytest.approx(side, rel=1e-9) == m.d
