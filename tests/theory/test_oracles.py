"""Continuum oracles and property tests for the theory toolkit (independent of its discretisation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings, target
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.stats import norm

from gdc_theory.contraction import algorithm1_counterexample
from gdc_theory.hessian_lipschitz import mollified_hessian_lipschitz, relu_smoothed_hessian
from gdc_theory.lag import lag_witness
from gdc_theory.mlp import Layer
from gdc_theory.mollified_risk import (
    ActionMollifier,
    L_kappa_continuum,
    L_kappa_continuum_exact,
    L_kappa_mollified,
    smoothed_sine_ratio,
)
from gdc_theory.safety_margin import corrected_bounds, static_boundary_witness


# ------------------------------------------------------------------ Gaussian-smoothed sin
@pytest.mark.parametrize("omega", [3.0, 10.0, 25.0])
def test_theory_mollifier_matches_smoothed_sine_closed_form(omega):
    # E[sin(w (a + eps u))] = sin(w a) exp(-w^2 eps^2 / 2): derivatives in closed form; the
    # discretised operator (4-eps truncation, moment corrections) is within 1 % of them
    eps = 0.05
    grid = np.linspace(-1, 1, 4001)
    mol = ActionMollifier(grid, eps)
    d1, d2 = mol.derivatives(np.sin(omega * grid))
    damp = math.exp(-0.5 * (omega * eps) ** 2)
    inner = slice(mol.m, grid.size - mol.m)
    np.testing.assert_allclose(
        d1[inner], omega * np.cos(omega * grid[inner]) * damp, atol=1e-2 * omega * damp
    )
    np.testing.assert_allclose(
        d2[inner], -(omega**2) * np.sin(omega * grid[inner]) * damp, atol=1e-2 * omega**2 * damp
    )


@given(st.floats(0.01, 1.0), st.floats(0.05, 3.0))
def test_theory_continuum_constant_matches_quadrature(eps, c):
    def phi(x):
        return math.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)

    # break the integral at the kinks of |c x^2 - eps x - c| (without them quad misses 1e-6)
    kinks = sorted(np.roots([c, -eps, -c]).real)
    integrand = lambda x: abs(c * x * x - eps * x - c) * phi(x)  # noqa: E731
    exact = quad(integrand, -14, 14, points=kinks, limit=400)[0] / eps**2
    assert L_kappa_continuum_exact(eps, c) == pytest.approx(exact, rel=1e-6)
    assert L_kappa_continuum_exact(eps, c) <= L_kappa_continuum(eps, c) * (1 + 1e-12)


@given(st.floats(0.0, 500.0), st.floats(0.02, 0.5), st.floats(0.0, 2.0, allow_subnormal=False))
def test_theory_smoothed_sine_never_beats_the_continuum_constant(omega, eps, c):
    r = smoothed_sine_ratio(omega, eps, c)
    target(r / L_kappa_continuum_exact(eps, c), label="sine / L")
    assert r <= L_kappa_continuum_exact(eps, c) * (1 + 1e-12)


def test_theory_source_settings_discrete_constant_below_continuum():
    eps = 1e-3 / math.sqrt(3)
    grid = np.linspace(-1, 1, round(2 / (eps / 2)) + 1)
    disc, cont = L_kappa_mollified(eps, 0.5, grid), L_kappa_continuum_exact(eps, 0.5)
    # two points per bandwidth: the grid constant is a few percent below the continuum one
    assert 0.9 * cont < disc < cont


# ------------------------------------------------------------------ Gaussian-smoothed ReLU
def _smoothed_relu(x, s):
    return x * norm.cdf(x / s) + s * norm.pdf(x / s)


@given(st.floats(-2, 2), st.floats(-3, 3), st.floats(-1, 1), st.floats(0.05, 0.5))
def test_theory_relu_smoothed_hessian_matches_closed_form(a, w, b, eps):
    # one neuron v relu(w a + b): Q_eps(a) = v E[relu(w a + b + eps |w| u)] in closed form
    if abs(w) < 1e-3:
        return
    layers = [
        Layer(np.array([[w]]), np.array([b]), "relu"),
        Layer(np.array([[1.5]]), np.zeros(1), "identity"),
    ]
    h = 1e-3
    s = eps * abs(w)
    f = [1.5 * _smoothed_relu(w * (a + k * h) + b, s) for k in (-1, 0, 1)]
    fd = (f[0] - 2 * f[1] + f[2]) / h**2
    exact = relu_smoothed_hessian(layers, None, [[a]], eps)[0, 0, 0]
    assert exact == pytest.approx(fd, rel=1e-3, abs=1e-3 * abs(w) / eps)


def test_theory_mollified_hessian_lipschitz_on_relu_matches_closed_form():
    rng = np.random.default_rng(0)
    layers = [
        Layer(rng.normal(size=(6, 2)), rng.normal(size=6) * 0.3, "relu"),
        Layer(rng.normal(size=(1, 6)), np.zeros(1), "identity"),
    ]
    W, b, v = layers[0].W, layers[0].b, layers[1].W[0]

    def critic(s, a):
        return torch.relu(a @ torch.as_tensor(W.T) + torch.as_tensor(b)) @ torch.as_tensor(v)

    eps, radius = 0.2, 0.05
    a = torch.zeros(1, 2, dtype=torch.float64)
    est = mollified_hessian_lipschitz(
        critic, torch.zeros(1, 0), a, eps, n_samples=20000, radius=radius, seed=3
    )
    gen = torch.Generator().manual_seed(3)
    torch.randn(1, 20000, 2, generator=gen, dtype=torch.float64)
    d = torch.randn(1, 2, generator=gen, dtype=torch.float64)
    d = (radius * d / d.norm()).numpy()
    h0 = relu_smoothed_hessian(layers, None, a.numpy(), eps)[0]
    h1 = relu_smoothed_hessian(layers, None, a.numpy() + d, eps)[0]
    exact = np.linalg.norm(h1 - h0, 2) / radius
    assert est == pytest.approx(exact, rel=0.15)


# ------------------------------------------------------------------ Theorem 3.3
def test_theory_algorithm1_ratio_grows_like_one_over_delta():
    w = algorithm1_counterexample(deltas=(1e-3, 1e-4, 1e-5, 1e-6))
    assert w.hypothesis_met and w.rho["discrete"] < 1 and w.rho["continuum"] < 1
    assert w.sup_norms == pytest.approx(w.deltas, rel=1e-12)
    r = w.operator.R[0, 0]
    # ratio * delta -> sigma_jump * r: the argmax jump, independent of delta
    for delta, ratio in zip(w.deltas[1:], w.ratios[1:], strict=True):
        assert ratio * delta == pytest.approx(w.sigma_jump * r, rel=0.02)
    assert w.ratios[-1] > 1e3


@settings(max_examples=30)
@given(st.floats(0.0, 0.89), st.floats(1e-3, 0.1), st.floats(-50, 50))
def test_theory_lag_map_meets_hypothesis_and_has_no_fixed_point(rho, b, x):
    w = lag_witness(rho, b)
    assert w.hypothesis_met == (rho + b < 1)
    T = lambda y: rho * y - 0.5 * b * (1.0 if y >= 0 else -1.0)  # noqa: E731
    assert T(x) != x
    assert not w.has_fixed_point


# ------------------------------------------------------------------ Proposition 4.1
@given(st.floats(1e-6, 1e12), st.floats(1e-6, 1e12), st.floats(0.1, 10), st.floats(0.1, 10))
def test_theory_static_boundary_breaks_eq41_for_any_constants(H, C, lam, dQ):
    from gdc_theory.safety_margin import printed_bound

    w = static_boundary_witness(constants=(C,), lam=lam, dQ=dQ)
    assert math.isfinite(w["d"]) and w["d"] == pytest.approx(math.sqrt(2 * dQ / lam))
    assert math.isinf(printed_bound(dQ, 0.0, 0.99, 0.0, H, 0.0, 0.0, 1.0, C))


def _concave_profile(G, lam_lo, lam_hi, omega):
    # -q'' = lam_lo + (lam_hi - lam_lo) (1 + sin(omega t)) / 2, in [lam_lo, lam_hi]; q(0) = 0
    k = lam_hi - lam_lo

    def drop(t):
        return (
            G * t
            + 0.5 * lam_lo * t * t
            + k * (t * t / 4 + (omega * t - math.sin(omega * t)) / (2 * omega**2))
        )

    return drop


@settings(max_examples=60)
@given(
    st.floats(0.0, 3.0),
    st.floats(0.01, 5.0),
    st.floats(0.0, 20.0),
    st.floats(0.5, 30.0),
    st.floats(0.05, 10.0),
    st.floats(0.0, 0.1),
    st.floats(0.0, 10.0),
    st.floats(-1, 1),
)
def test_theory_corrected_prop41_holds_on_non_quadratic_concave_values(
    G, lam_lo, extra, omega, dQ, V, tau, frac
):
    # a family the bound was not derived on: curvature varying between its two bounds
    lam_hi = lam_lo + extra
    drop = _concave_profile(G, lam_lo, lam_hi, omega)
    lo_t, hi_t = 0.0, 1.0
    while drop(hi_t) < dQ:
        hi_t *= 2
    for _ in range(200):
        mid = 0.5 * (lo_t + hi_t)
        lo_t, hi_t = (mid, hi_t) if drop(mid) < dQ else (lo_t, mid)
    r = 0.5 * (lo_t + hi_t)
    d = r - frac * V * tau
    lo, hi = corrected_bounds(dQ, 0.0, lam_hi, lam_lo, G, V, tau, 0.0)
    target(max(lo - d, d - hi), label="violation")
    assert lo - 1e-7 * max(1, abs(d)) <= d <= hi + 1e-7 * max(1, abs(d))
