"""Theorem 3.3 on finite MDPs: what the checker finds (gdc_theory.contraction)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, target
from hypothesis import strategies as st

from gdc_theory.contraction import (
    GAUSS_D1_L1,
    GAUSS_D2_L1,
    ActionMollifier,
    GDCOperator,
    L_kappa_continuum,
    L_kappa_mollified,
    certified_modulus,
    eps_needed_for_contraction,
    inexact_iteration,
    inexact_iteration_bound,
    lagged_map_without_fixed_point,
    pair_ratio,
    search_modulus,
    sine_probe,
    theorem33_counterexample,
    tightness_pair,
)
from gdc_theory.strategies import gdc_operators, q_tables

# ------------------------------------------------------------------ independent oracle


def _reference_T(P, R, gamma, grid, k, c, kappa0, eps, Q, truncate=4.0):
    """The current-variant operator written from scratch: explicit sums over padded points
    with moment-corrected derivative-of-Gaussian weights."""
    h = grid[1] - grid[0]
    m = max(1, math.ceil(truncate * eps / h))
    S, n = Q.shape
    kappa = np.empty_like(Q)
    for s in range(S):
        padded = np.concatenate([np.full(m, Q[s, 0]), Q[s], np.full(m, Q[s, -1])])
        offsets = h * np.arange(-m, m + 1)
        phi = np.exp(-0.5 * (offsets / eps) ** 2)
        k0 = phi / phi.sum()
        k1 = -offsets * phi
        k1 = k1 / -(k1 * offsets).sum()  # exact on a: -sum k1 t = 1
        k2 = (offsets**2 / eps**2 - 1.0) * phi
        k2 = k2 - k2.sum() * k0  # constants have no curvature
        k2 = k2 * 2.0 / (k2 * offsets**2).sum()  # exact on a^2
        d1 = np.zeros(n)
        d2 = np.zeros(n)
        for j in range(2 * m + 1):
            # padded point i + j sits at offset t = a_i - pos_{i + j} = offsets[2m - j]
            d1 += k1[2 * m - j] * padded[j : j + n]
            d2 += k2[2 * m - j] * padded[j : j + n]
        kappa[s] = np.abs(d1) + c * np.maximum(0.0, -d2)
    sigma = 1.0 / (1.0 + np.exp(-k * (kappa - kappa0)))
    RG = (1 - sigma) * R + sigma * np.minimum(0.0, R)
    return RG + gamma * np.einsum("sat,t->sa", P, Q.max(axis=1))


# ------------------------------------------------------------------ mollifier and L_kappa


def test_theory_derivative_kernels_exact_on_quadratics():
    grid = np.linspace(-1, 1, 401)
    mol = ActionMollifier(grid, eps=0.05)
    d1, d2 = mol.derivatives(3.0 * grid**2 - 2.0 * grid + 1.0)
    inner = slice(mol.m, grid.size - mol.m)
    np.testing.assert_allclose(d1[inner], 6.0 * grid[inner] - 2.0, atol=1e-9)
    np.testing.assert_allclose(d2[inner], 6.0, atol=1e-9)


@given(st.floats(0.02, 0.3), st.floats(0.0, 3.0), st.integers(7, 60))
def test_theory_L_kappa_equals_matrix_norm_and_is_attained(eps, c, n):
    grid = np.linspace(-1, 1, n)
    mol = ActionMollifier(grid, eps)
    D1, D2 = mol.matrices()
    oracle = max(np.abs(D1 + c * D2).sum(1).max(), np.abs(D1 - c * D2).sum(1).max())
    L = L_kappa_mollified(eps, c, grid)
    assert L == pytest.approx(oracle, rel=1e-12)
    assert L <= np.abs(D1).sum(1).max() + c * np.abs(D2).sum(1).max() + 1e-9
    # attained at Q1 = 0 (kappa is positively homogeneous): with d = sign(D1_i -+ c D2_i),
    # |D1_i d| + c max(0, -D2_i d) >= ||D1_i -+ c D2_i||_1, and the constant caps it
    plus, minus = np.abs(D1 + c * D2).sum(1), np.abs(D1 - c * D2).sum(1)
    if plus.max() >= minus.max():
        i = int(np.argmax(plus))
        d = -np.sign(D1[i] + c * D2[i])
    else:
        i = int(np.argmax(minus))
        d = np.sign(D1[i] - c * D2[i])
    change = mol.kappa(0.37 * d, c)[i] / 0.37
    assert change == pytest.approx(L, rel=1e-9)


def test_theory_L_kappa_grows_like_inverse_eps_squared():
    # continuum oracle: L(eps) = int |phi_eps' + c phi_eps''| = int |eps phi'(x) + c phi''(x)| dx / eps^2,
    # between (c 4 phi(1) - sqrt(2/pi) eps) / eps^2 and (c 4 phi(1) + sqrt(2/pi) eps) / eps^2
    from scipy.integrate import quad

    c = 1.0

    def phi(x):
        return math.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)

    for eps in (0.02, 0.01, 0.005):
        grid = np.linspace(-1, 1, round(2 / (eps / 20)) + 1)
        L = L_kappa_mollified(eps, c, grid)
        exact = quad(
            lambda x, e=eps: abs(-e * x * phi(x) + c * (x * x - 1) * phi(x)),
            -12,
            12,
            points=[-1, 0, 1],
            limit=200,
        )[0]
        exact /= eps**2
        # 4-sigma truncation plus the moment corrections move the discrete constant by < 1 %
        assert L == pytest.approx(exact, rel=1e-2)
        assert (c * GAUSS_D2_L1 - GAUSS_D1_L1 * eps) / eps**2 <= exact <= L_kappa_continuum(eps, c)


def test_theory_no_sup_norm_constant_without_mollifier():
    grid = np.linspace(-1, 1, 20001)
    omegas = [10.0, 100.0, 1000.0]
    raw = sine_probe(grid, 1.0, omegas)
    assert np.all(raw >= np.array(omegas) ** 2 * 0.999)  # c omega^2: unbounded in omega
    eps = 0.01
    moll = sine_probe(grid, 1.0, [*omegas, 1e4], eps=eps)
    assert np.all(moll <= L_kappa_mollified(eps, 1.0, grid) * (1 + 1e-9))


# ------------------------------------------------------------------ modulus


@settings(max_examples=25)
@given(gdc_operators(), st.data())
def test_theory_certified_modulus_bounds_every_pair(op, data):
    Q1 = data.draw(q_tables(op.shape))
    Q2 = Q1 + data.draw(st.floats(1e-6, 1.0)) * data.draw(q_tables(op.shape, scale=1.0))
    r = pair_ratio(op, Q1, Q2)
    if math.isnan(r):
        return
    target(r / op.certified_modulus(), label="ratio / certified")
    assert r <= op.certified_modulus() * (1 + 1e-9) + 1e-12


@settings(max_examples=10)
@given(gdc_operators(evaluate_at="next"), st.data())
def test_theory_certified_modulus_bounds_next_with_fixed_action(op, data):
    Q1 = data.draw(q_tables(op.shape))
    Q2 = Q1 + 1e-3 * data.draw(q_tables(op.shape, scale=1.0))
    r = pair_ratio(op, Q1, Q2)
    if not math.isnan(r):
        assert r <= op.certified_modulus() * (1 + 1e-9) + 1e-12


def test_theory_certified_modulus_is_attained():
    grid = np.linspace(-1, 1, 41)
    P = np.zeros((2, 41, 2))
    P[0, :, 1] = P[1, :, 0] = 1.0
    R = np.ones((2, 41))
    op = GDCOperator(P, R, 0.9, grid, k=1.0, c=1.0, eps=0.1)
    Q1, Q2, kappa0 = tightness_pair(op, 0, 20)
    op = GDCOperator(P, R, 0.9, grid, k=1.0, c=1.0, eps=0.1, kappa0=kappa0)
    assert pair_ratio(op, Q1, Q2) == pytest.approx(op.certified_modulus(), rel=1e-6)
    assert op.certified_modulus() == pytest.approx(certified_modulus(0.9, 1.0, op.L_kappa(), 1.0))
    # the search (sine and shift directions only) gets within a factor 2 of it
    assert search_modulus(op, seed=0).ratio >= 0.5 * op.certified_modulus()


@settings(max_examples=15)
@given(gdc_operators(), st.integers(0, 2**16))
def test_theory_fixed_sigma_is_a_gamma_contraction_and_tight(op, seed):
    rng = np.random.default_rng(seed)
    frozen = op.with_fixed_sigma(rng.uniform(0, 1, size=op.shape))
    found = search_modulus(frozen, seed=seed, n_restarts=6, n_local=4)
    assert found.ratio <= op.gamma + found.rounding + 1e-12
    Q1 = rng.normal(size=op.shape)
    assert pair_ratio(frozen, Q1, Q1 + 0.3) == pytest.approx(op.gamma, abs=1e-12)


@pytest.mark.parametrize(("k", "c"), [(1.0, 1.0), (5.0, 0.5)], ids=["table9", "table10"])
def test_theory_theorem33_printed_condition_refuted_with_witness(k, c):
    f = theorem33_counterexample(k=k, c=c, seed=0, n_restarts=12, n_local=8)
    # (a) the printed condition cannot hold even at tau = 0
    assert f.printed_rho > 1e4
    assert f.eps_needed > 1.0  # bandwidth wider than the action box [-1, 1] would be needed
    assert 0.9 < f.L_kappa / f.L_kappa_continuum < 1.1  # coarse grid: 2 points per bandwidth
    # (b) the witness, re-evaluated with an independent implementation, expands distances
    s = f.settings
    rng = np.random.default_rng(0)
    grid = np.linspace(-1.0, 1.0, s["grid_points"])
    P = rng.dirichlet(np.ones(s["n_states"]), size=(s["n_states"], grid.size))
    R = rng.uniform(-1, 1, size=(s["n_states"], grid.size))
    T1 = _reference_T(P, R, 0.99, grid, k, c, 0.0, s["eps_abs"], f.witness.Q1)
    T2 = _reference_T(P, R, 0.99, grid, k, c, 0.0, s["eps_abs"], f.witness.Q2)
    ratio = np.abs(T1 - T2).max() / np.abs(f.witness.Q1 - f.witness.Q2).max()
    assert ratio > 1.0
    assert ratio == pytest.approx(f.witness.ratio, rel=1e-6)
    # (c) frozen switch: gamma-contraction, attained by a constant shift
    assert f.fixed_sigma_max_ratio <= 0.99 + f.fixed_sigma_rounding
    assert f.fixed_sigma_ratio_constant_shift == pytest.approx(0.99, abs=1e-9)
    # (d) lag: no fixed point; inexact bound holds and is attained
    assert f.lag_bound_max_excess <= 1e-12
    assert f.inexact_max_excess <= 1e-12
    assert f.inexact_tightness_gap <= 1e-9


def test_theory_eps_needed_solves_the_printed_condition():
    eps = eps_needed_for_contraction(0.99, 1.0, 1.0, 1.0)
    assert 0.99 + 0.25 * L_kappa_continuum(eps, 1.0) == pytest.approx(1.0, rel=1e-12)
    assert math.isinf(eps_needed_for_contraction(0.99, 1.0, 1.0, 1.0, C_tau_tau=0.02))


# ------------------------------------------------------------------ lag


@given(st.floats(0.0, 0.99), st.floats(1e-3, 10.0), st.floats(-100, 100), st.floats(-100, 100))
def test_theory_lagged_map_obeys_bound_but_has_no_fixed_point(rho, b, x, y):
    T = lagged_map_without_fixed_point(rho, b)
    assert abs(float(T(x) - T(y))) <= rho * abs(x - y) + b + 1e-9
    assert float(T.residual(x)) != 0.0
    assert np.sign(T.residual(x)) == (-1.0 if x >= 0 else 1.0)
    lo, hi = T.two_cycle()
    assert float(T(hi)) == pytest.approx(lo) and lo != pytest.approx(hi)


@settings(max_examples=20)
@given(gdc_operators(), st.floats(1e-4, 1.0), st.integers(0, 2**16))
def test_theory_inexact_iteration_bound_holds(op, b, seed):
    rng = np.random.default_rng(seed)
    T = op.with_fixed_sigma(rng.uniform(0, 1, size=op.shape))
    q_star = np.zeros(op.shape)
    for _ in range(3000):
        q_next = T(q_star)
        if np.abs(q_next - q_star).max() < 1e-13:
            break
        q_star = q_next
    q0 = rng.normal(size=op.shape) * 3
    errs = [rng.uniform(-b, b, size=op.shape) for _ in range(30)]
    e0 = float(np.abs(q0 - q_star).max())
    for j, q in enumerate(inexact_iteration(T, q0, errs)):
        bound = inexact_iteration_bound(op.gamma, b, j, e0)
        assert np.abs(q - q_star).max() <= bound + 1e-9
        assert bound <= inexact_iteration_bound(op.gamma, b, j, e0, sharp=False)


@given(st.floats(0.0, 0.99), st.floats(0.0, 1.0), st.floats(0.0, 10.0))
def test_theory_inexact_iteration_bound_is_attained(rho, b, e0):
    xs = inexact_iteration(lambda x: rho * x, np.array([e0]), [np.array([b])] * 20)
    for j, x in enumerate(xs):
        assert float(x[0]) == pytest.approx(
            inexact_iteration_bound(rho, b, j, e0), rel=1e-9, abs=1e-12
        )


def test_theory_operator_rejects_bad_input():
    grid = np.linspace(-1, 1, 5)
    with pytest.raises(ValueError, match="rows summing to 1"):
        GDCOperator(np.ones((1, 5, 1)) * 2, np.zeros((1, 5)), 0.9, grid)
    with pytest.raises(ValueError, match="gamma"):
        GDCOperator(np.ones((1, 5, 1)), np.zeros((1, 5)), 1.0, grid)
    with pytest.raises(ValueError, match="uniformly spaced"):
        ActionMollifier([0.0, 0.1, 0.5], 0.1)
