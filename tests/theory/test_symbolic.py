"""Tests of gdc_theory.symbolic: exact constants against independent numerics."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import sympy as sp
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from gdc_theory.symbolic import (
    UNIT_SYMBOLS,
    activation_derivative_info,
    activation_derivative_sup,
    activation_slope_bounds,
    correlated_product_abs_moment,
    eig2x2,
    gaussian_abs_moment,
    gaussian_norm_mean,
    mollified_hessian_lipschitz_constant,
    mollified_hessian_norm_constant,
    safety_margin_units,
    sigmoid_max_slope,
)

_TORCH_ACTS = {
    "tanh": torch.tanh,
    "sigmoid": torch.sigmoid,
    "softplus": torch.nn.functional.softplus,
    "silu": torch.nn.functional.silu,
}
_GRID = torch.linspace(-30.0, 30.0, 600_001, dtype=torch.float64)


def _torch_derivative(name: str, order: int) -> np.ndarray:
    """``act^(order)`` on the grid by nested autograd (independent of sympy)."""
    x = _GRID.clone().requires_grad_(True)
    y = _TORCH_ACTS[name](x)
    for _ in range(order):
        (y,) = torch.autograd.grad(y.sum(), x, create_graph=True)
    return y.detach().numpy()


@pytest.mark.parametrize("name", sorted(_TORCH_ACTS))
@pytest.mark.parametrize("order", [1, 2, 3])
def test_theory_sup_is_tight_against_dense_grid(name, order):
    info = activation_derivative_info(name, order)
    values = _torch_derivative(name, order)
    grid_abs, grid_max, grid_min = np.abs(values).max(), values.max(), values.min()
    sup_abs, sup, inf = float(info.sup_abs), float(info.sup), float(info.inf)
    # One-sided: no grid value exceeds the exact supremum ...
    assert grid_abs <= sup_abs + 1e-12
    assert grid_max <= sup + 1e-12 and grid_min >= inf - 1e-12
    # ... and tight: the grid comes within 1e-6 of it.
    assert sup_abs - grid_abs < 1e-6
    assert sup - grid_max < 1e-6 and grid_min - inf < 1e-6


def test_theory_closed_forms_quoted_in_the_design_notes():
    assert activation_derivative_sup("tanh", 1) == 1
    assert sp.simplify(activation_derivative_sup("tanh", 2) - 4 / (3 * sp.sqrt(3))) == 0
    assert activation_derivative_sup("sigmoid", 1) == sp.Rational(1, 4)
    assert sp.simplify(activation_derivative_sup("sigmoid", 2) - sp.sqrt(3) / 18) == 0
    assert activation_derivative_sup("softplus", 2) == sp.Rational(1, 4)
    assert activation_derivative_sup("silu", 2) == sp.Rational(1, 2)


def test_theory_silu_critical_points_are_identified():
    info = activation_derivative_info("silu", 1)
    (x_star,) = info.argmax_abs
    # SiLU' peaks where x tanh(x/2) = 2 (the positive root); the negative root is the minimum.
    with mpmath.workdps(40):
        x = mpmath.mpf(str(x_star))
        assert abs(x * mpmath.tanh(x / 2) - 2) < mpmath.mpf(10) ** -30
    kinds = {float(p) > 0: kind for p, _, kind in info.critical_points}
    assert kinds == {True: "max", False: "min"}
    assert not info.exact  # a 40-digit root, and the result says so
    # SiLU'' peaks exactly at 0 with value 1/2 (a confirmed rational critical point).
    info2 = activation_derivative_info("silu", 2)
    assert info2.argmax_abs == (0,) and info2.exact


def test_theory_relu_second_derivative_is_unbounded():
    assert activation_derivative_sup("relu", 1) == 1
    info = activation_derivative_info("relu", 2)
    assert info.sup_abs == sp.oo
    assert "Dirac" in info.note
    # Autograd's "second derivative" of ReLU is zero everywhere: the trap the note warns about.
    x = _GRID[::1000].clone().requires_grad_(True)
    (g,) = torch.autograd.grad(torch.relu(x).sum(), x, create_graph=True)
    assert float(g.detach().max()) == 1.0
    (h,) = torch.autograd.grad(g.sum(), x, allow_unused=True, materialize_grads=True)
    assert float(h.abs().max()) == 0.0


def test_theory_slope_bounds_contain_the_exact_interval():
    for name in ("tanh", "sigmoid", "softplus", "silu", "relu"):
        lo, hi = activation_slope_bounds(name)
        info = activation_derivative_info(name, 1)
        assert lo <= info.inf and hi >= info.sup
        assert info.sup - hi > -1e-15 and lo - info.inf > -1e-15
    assert activation_slope_bounds("sigmoid") == (0.0, 0.25)


def test_theory_bad_activation_input_raises():
    with pytest.raises(ValueError, match="activation must be one of"):
        activation_derivative_sup("gelu", 1)
    with pytest.raises(ValueError, match="order must be one of"):
        activation_derivative_sup("tanh", 4)
    with pytest.raises(ValueError, match="k must be positive"):
        sigmoid_max_slope(-1)


def test_theory_sigmoid_max_slope_is_k_over_4_symbolically():
    k = sp.Symbol("k", positive=True)
    assert sp.simplify(sigmoid_max_slope() - k / 4) == 0
    assert sigmoid_max_slope(sp.Rational(3, 2)) == sp.Rational(3, 8)


@settings(max_examples=25)
@given(k=st.floats(min_value=0.05, max_value=50.0))
def test_theory_sigmoid_max_slope_matches_finite_differences(k):
    x = np.linspace(-3.0, 3.0, 600_001) / k
    h = 1e-6 / k
    fd = (1 / (1 + np.exp(-k * (x + h))) - 1 / (1 + np.exp(-k * (x - h)))) / (2 * h)
    exact = float(sigmoid_max_slope(k))
    assert fd.max() <= exact * (1 + 1e-8)
    assert abs(fd.max() - exact) <= 1e-6 * max(1.0, k)


def test_theory_gaussian_moments_match_monte_carlo_and_chi_mean():
    rng = np.random.default_rng(0)
    u = rng.standard_normal((400_000, 6))
    assert float(gaussian_abs_moment()) == pytest.approx(math.sqrt(2 / math.pi), rel=1e-15)
    abs1 = np.abs(u[:, 0])
    assert abs(abs1.mean() - float(gaussian_abs_moment())) < 4 * abs1.std() / math.sqrt(len(abs1))
    for d in range(1, 7):
        exact = float(gaussian_norm_mean(d))
        assert exact == pytest.approx(stats.chi(d).mean(), rel=1e-12)
        norms = np.linalg.norm(u[:, :d], axis=1)
        assert abs(norms.mean() - exact) < 4 * norms.std() / math.sqrt(len(norms))
    with pytest.raises(ValueError, match="positive integer"):
        gaussian_norm_mean(0)


def test_theory_mollified_hessian_norm_constant_is_e_abs_u_dot_v():
    rng = np.random.default_rng(1)
    u = rng.standard_normal((400_000, 3))
    v = rng.standard_normal(3)
    v /= np.linalg.norm(v)
    proj = np.abs(u @ v)
    c = float(mollified_hessian_norm_constant())
    assert abs(proj.mean() - c) < 4 * proj.std() / math.sqrt(len(proj))


def test_theory_hessian_lipschitz_constant_sqrt2_is_valid_but_not_sharp():
    sharp = float(mollified_hessian_lipschitz_constant())
    loose = float(mollified_hessian_lipschitz_constant(sharp=False))
    assert loose == pytest.approx(math.sqrt(2), rel=1e-15)
    assert sharp == pytest.approx(4 / math.sqrt(2 * math.pi * math.e), rel=1e-12)
    cs = np.linspace(-1.0, 1.0, 21)
    values = np.array([correlated_product_abs_moment(c) for c in cs])
    # The supremum over v.w = c is reached at c = +-1 and equals the sharp constant ...
    assert values.max() == pytest.approx(sharp, rel=1e-9)
    assert set(np.flatnonzero(values >= values.max() - 1e-12)) == {0, 20}
    # ... every value respects Cauchy-Schwarz sqrt(1 + c^2) <= sqrt(2), which is loose by ~1.46.
    assert np.all(values <= np.sqrt(1 + cs**2))
    assert loose / sharp > 1.46


def test_theory_correlated_product_moment_matches_monte_carlo():
    rng = np.random.default_rng(2)
    z = rng.standard_normal((400_000, 2))
    for c in (0.0, 0.3, 0.8, 1.0):
        x = z[:, 0]
        y = c * x + math.sqrt(1 - c * c) * z[:, 1]
        sample = np.abs(x * y - c)
        assert abs(sample.mean() - correlated_product_abs_moment(c)) < 4 * sample.std() / math.sqrt(
            len(sample)
        )
    with pytest.raises(ValueError, match="correlation"):
        correlated_product_abs_moment(1.5)


@settings(max_examples=40)
@given(
    a=st.floats(-1e6, 1e6, allow_nan=False),
    b=st.floats(-1e6, 1e6, allow_nan=False),
    c=st.floats(-1e6, 1e6, allow_nan=False),
)
def test_theory_eig2x2_matches_numpy(a, b, c):
    lo, hi = eig2x2(a, b, c)
    ref = np.linalg.eigvalsh(np.array([[a, b], [b, c]]))
    scale = max(1.0, abs(a), abs(b), abs(c))
    assert lo <= hi
    assert abs(lo - ref[0]) <= 1e-12 * scale and abs(hi - ref[1]) <= 1e-12 * scale


def test_theory_eig2x2_symbolic_trace_and_determinant():
    a, b, c = sp.symbols("a b c", real=True)
    lo, hi = eig2x2(a, b, c)
    assert sp.simplify(lo + hi - (a + c)) == 0
    assert sp.simplify(sp.expand(lo * hi) - (a * c - b**2)) == 0
    with pytest.raises(TypeError, match="real numbers"):
        eig2x2("x", 1, 2)


def test_theory_printed_safety_margin_mixes_units_and_corrected_form_does_not():
    result = safety_margin_units()
    printed = result["printed"]
    assert not printed.consistent
    val, length, time_ = (UNIT_SYMBOLS[k] for k in "VLT")
    assert printed.terms["gamma*||B'||"] == length / time_
    assert sp.simplify(printed.terms["H_norm*eps_p"] - val / (length * time_)) == 0
    assert any("H_norm*eps_p" in p for p in printed.problems)
    corrected = result["corrected"]
    assert corrected.consistent and corrected.problems == []
    assert all(sp.simplify(d - length) == 0 for d in corrected.groups["right side"])
    # Assumption 4.1 makes eps_p a velocity error: then "+ eps_p" mixes units and "+ eps_p tau_a" does not.
    assert not result["corrected_as_written_velocity_error"].consistent
    assert result["corrected_velocity_error"].consistent
    with pytest.raises(ValueError, match="eps_p_units"):
        safety_margin_units("mass")
