"""Theorem 3.3 on finite MDPs (gdc_theory.contraction, .mollified_risk, .lag), against oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, target
from hypothesis import strategies as st

from gdc_theory.claims.theorem33 import fixed_sigma_verdict, source_settings_verdict
from gdc_theory.contraction import (
    GDCOperator,
    certified_modulus,
    eps_needed_for_contraction,
    pair_ratio,
    random_mdp,
    search_modulus,
    theorem33_counterexample,
    tightness_pair,
)
from gdc_theory.lag import inexact_iteration, inexact_iteration_bound
from gdc_theory.mollified_risk import (
    ActionMollifier,
    L_kappa_continuum,
    L_kappa_mollified,
    sine_probe,
)
from gdc_theory.strategies import gdc_operators, q_tables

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
        # int |phi''| = 4 phi(1), int |phi'| = sqrt(2/pi): the triangle inequality both ways
        d2_l1, d1_l1 = 4 * phi(1.0), math.sqrt(2 / math.pi)
        assert (c * d2_l1 - d1_l1 * eps) / eps**2 <= exact <= (c * d2_l1 + d1_l1 * eps) / eps**2
        assert L_kappa_continuum(eps, c) == pytest.approx((c * d2_l1 + d1_l1 * eps) / eps**2)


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


def _continuum_L_by_quadrature(eps, c):
    """int |phi_eps' + c phi_eps''| = int |c x^2 - eps x - c| phi(x) dx / eps^2, by quadrature."""
    from scipy.integrate import quad

    def phi(x):
        return math.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)

    roots = sorted(np.roots([c, -eps, -c]).real)
    val = quad(lambda x: abs(c * x * x - eps * x - c) * phi(x), -14, 14, points=roots, limit=400)
    return val[0] / eps**2


@pytest.mark.parametrize(("k", "c"), [(1.0, 1.0), (5.0, 0.5)], ids=["table9", "table10"])
def test_theory_theorem33_source_settings_are_vacuous_and_not_a_contraction(k, c):
    f = theorem33_counterexample(k=k, c=c, seed=0, n_restarts=12, n_local=8)
    s = f.settings
    # (3.2) at tau = 0 with the continuum constant recomputed by quadrature: far above 1
    L_quad = _continuum_L_by_quadrature(s["eps_abs"], c)
    rho = 0.99 + k / 4 * L_quad * s["R_inf"]
    assert f.printed_rho_continuum == pytest.approx(rho, rel=1e-6)
    assert rho > 1.0 and not f.hypothesis_met
    ratio, rounding = f.witness.ratio, f.witness.rounding
    assert source_settings_verdict(rho < 1.0, ratio, rounding) == "vacuous"
    # the operator expands the witness pair beyond floating-point uncertainty: the pair would
    # refute the conclusion were the hypothesis met (the ratio recomputed from the pair)
    grid = np.linspace(-1.0, 1.0, s["grid_points"])  # the MDP theorem33_counterexample draws
    P, R = random_mdp(s["n_states"], grid, np.random.default_rng(0))
    op = GDCOperator(P, R, 0.99, grid, k=k, c=c, eps=s["eps_abs"])
    assert float(np.abs(f.witness.Q1 - f.witness.Q2).max()) > 0
    assert pair_ratio(op, f.witness.Q1, f.witness.Q2) == pytest.approx(ratio, rel=1e-9)
    assert source_settings_verdict(True, ratio, rounding) == "false"
    # with the switch frozen it is a Bellman operator: a gamma-contraction, attained by a shift
    shift, found = f.fixed_sigma_ratio_constant_shift, f.fixed_sigma_max_ratio
    assert fixed_sigma_verdict(0.99, found, f.fixed_sigma_rounding, shift) == "holds"


def test_theory_eps_needed_solves_the_printed_condition():
    eps = eps_needed_for_contraction(0.99, 1.0, 1.0, 1.0)
    assert 0.99 + 0.25 * L_kappa_continuum(eps, 1.0) == pytest.approx(1.0, rel=1e-12)
    assert math.isinf(eps_needed_for_contraction(0.99, 1.0, 1.0, 1.0, C_tau_tau=0.02))


# ------------------------------------------------------------------ lag (gdc_theory.lag)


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


def test_theory_operator_rejects_bad_input():
    grid = np.linspace(-1, 1, 5)
    with pytest.raises(ValueError, match="rows summing to 1"):
        GDCOperator(np.ones((1, 5, 1)) * 2, np.zeros((1, 5)), 0.9, grid)
    with pytest.raises(ValueError, match="gamma"):
        GDCOperator(np.ones((1, 5, 1)), np.zeros((1, 5)), 1.0, grid)
    with pytest.raises(ValueError, match="uniformly spaced"):
        ActionMollifier([0.0, 0.1, 0.5], 0.1)
