"""Lemma 3.2 (gdc_theory.mlp, .gradient_lipschitz, .hessian_lipschitz): bounds against exact oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from gdc_theory import symbolic
from gdc_theory.gradient_lipschitz import (
    lipsdp_certificate,
    lipsdp_compositional,
    lipsdp_matrix,
    sampled_gradient_lipschitz,
    spectral_norm_product,
    verify_lipsdp,
)
from gdc_theory.hessian_lipschitz import (
    gradient_lipschitz_bound,
    hessian_lipschitz_bound,
    mollified_bounds,
    relu_smoothed_hessian,
    relu_smoothed_hessian_derivative,
    sampled_hessian_lipschitz,
    sampled_hessian_norm,
    smooth_mlp_bounds,
)
from gdc_theory.mlp import Layer, layers_to_module, mlp_layers, spectral_norms

OBS, ACT = 2, 2
SLICE = slice(OBS, OBS + ACT)


def _random_layers(seed: int, widths: list[int], act: str, n_in: int = OBS + ACT) -> list[Layer]:
    rng = np.random.default_rng(seed)
    sizes = [n_in, *widths, 1]
    out = []
    for i in range(len(sizes) - 1):
        w = rng.normal(size=(sizes[i + 1], sizes[i])) / math.sqrt(sizes[i])
        b = rng.normal(size=sizes[i + 1]) * 0.5
        out.append(Layer(w, b, act if i < len(sizes) - 2 else "identity"))
    return out


def _samples(seed: int, n: int = 256) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    obs = 2.0 * torch.randn(n, OBS, generator=gen, dtype=torch.float64)
    act = 2.0 * torch.randn(n, ACT, generator=gen, dtype=torch.float64)
    return obs, act


# --------------------------------------------------------------------------- layers


def test_theory_mlp_layers_roundtrip_computes_the_same_function():
    torch.manual_seed(0)
    net = nn.Sequential(
        nn.Linear(4, 8),
        nn.Tanh(),
        nn.Sequential(nn.Linear(8, 8), nn.SiLU()),
        nn.Linear(8, 3),
        nn.Identity(),
    ).double()
    layers = mlp_layers(net)
    assert [L.activation for L in layers] == ["tanh", "silu", "identity"]
    x = torch.randn(16, 4, dtype=torch.float64)
    assert torch.allclose(layers_to_module(layers)(x), net(x), atol=1e-12)


def test_theory_mlp_layers_rejects_what_it_cannot_bound():
    with pytest.raises(TypeError, match="unsupported module Dropout"):
        mlp_layers(nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.1), nn.Linear(2, 1)))
    with pytest.raises(TypeError, match="unsupported module LayerNorm"):
        mlp_layers(nn.Sequential(nn.Linear(2, 2), nn.LayerNorm(2)))
    with pytest.raises(TypeError, match=r"nn\.Sequential"):
        mlp_layers(nn.Linear(2, 1))
    with pytest.raises(ValueError, match=r"must follow an nn\.Linear"):
        mlp_layers(nn.Sequential(nn.ReLU(), nn.Linear(2, 1)))
    with pytest.raises(ValueError, match="beta=1"):
        mlp_layers(nn.Sequential(nn.Linear(2, 2), nn.Softplus(beta=2.0), nn.Linear(2, 1)))
    with pytest.raises(ValueError, match="action_slice"):
        spectral_norms(_random_layers(0, [4], "relu"), action_slice=[7])


def test_theory_spectral_norms_match_torch_and_respect_the_action_slice():
    layers = _random_layers(1, [6, 5], "relu")
    net = layers_to_module(layers)
    ref = [
        float(torch.linalg.matrix_norm(m.weight.detach(), ord=2))
        for m in net
        if isinstance(m, nn.Linear)
    ]
    assert np.allclose(spectral_norms(layers), ref, rtol=1e-12)
    first = float(torch.linalg.matrix_norm(net[0].weight.detach()[:, SLICE], ord=2))
    assert spectral_norms(layers, SLICE)[0] == pytest.approx(first, rel=1e-12)
    assert spectral_norm_product(layers, SLICE) == pytest.approx(first * ref[1] * ref[2], rel=1e-12)


# --------------------------------------------------------------------------- LipSDP


def test_theory_lipsdp_linear_net_equals_spectral_norm():
    rng = np.random.default_rng(3)
    w = rng.normal(size=(3, 5))
    res = lipsdp_certificate([Layer(w, np.zeros(3), "identity")])
    assert res.certified
    exact = np.linalg.norm(w, 2)
    assert exact <= res.bound <= exact * (1 + 1e-8)


def test_theory_lipsdp_identity_hidden_layer_equals_norm_of_product():
    # Slopes in [1, 1]: the network is the linear map W2 W1, whose Lipschitz constant is exact.
    rng = np.random.default_rng(4)
    w1, w2 = rng.normal(size=(6, 3)), rng.normal(size=(1, 6))
    layers = [Layer(w1, np.zeros(6), "identity"), Layer(w2, np.zeros(1), "identity")]
    # Written as a hidden "identity" layer, LipSDP goes through the SDP route.
    res = lipsdp_certificate(layers)
    exact = np.linalg.norm(w2 @ w1, 2)
    assert res.certified and res.solver == "SCS" and len(res.multipliers) == 1
    assert exact * (1 - 1e-9) <= res.bound <= exact * (1 + 1e-3)


@settings(max_examples=8)
@given(
    seed=st.integers(0, 10_000),
    width=st.integers(4, 16),
    depth=st.integers(1, 2),
    act=st.sampled_from(["relu", "tanh", "sigmoid", "silu"]),
)
def test_theory_sampled_le_certified_le_product(seed, width, depth, act):
    layers = _random_layers(seed, [width] * depth, act)
    obs, acts = _samples(seed, 128)
    sampled = sampled_gradient_lipschitz(layers, obs, acts, ascent_steps=10, seed=seed)
    res = lipsdp_certificate(layers, action_slice=SLICE)
    prod = spectral_norm_product(layers, action_slice=SLICE)
    assert res.certified, res.note
    assert verify_lipsdp(layers, res.rho, res.multipliers, SLICE)[0]
    assert sampled <= res.bound * (1 + 1e-9)
    assert res.bound <= prod * (1 + 1e-6)
    comp, _, _ = lipsdp_compositional(layers, action_slice=SLICE)
    assert res.bound <= comp * (1 + 1e-6) and comp <= prod * (1 + 1e-6)


@pytest.mark.parametrize(("act", "depth"), [("relu", 2), ("silu", 2), ("sigmoid", 1)])
def test_theory_reduced_lipsdp_matches_the_full_lmi(act, depth):
    # The Schur-reduced LMI is an exact reformulation: both optima agree, both verify on the full LMI.
    # An interior-point solver, so that the optima are compared and not SCS's accuracy: with SCS
    # 3.4 the reduced problem's rho at relu-2 fails the numpy check and is raised by 1% until it
    # verifies (a valid but looser bound).
    layers = _random_layers(21 + depth, [10] * depth, act)
    full = lipsdp_certificate(layers, action_slice=SLICE, formulation="full", solver="CLARABEL")
    reduced = lipsdp_certificate(
        layers, action_slice=SLICE, formulation="reduced", solver="CLARABEL"
    )
    assert full.certified and reduced.certified
    for res in (full, reduced):
        assert verify_lipsdp(layers, res.rho, res.multipliers, SLICE)[0]
    assert reduced.bound == pytest.approx(full.bound, rel=2e-3)


def test_theory_numpy_check_rejects_a_too_small_rho():
    layers = _random_layers(7, [8, 8], "relu")
    res = lipsdp_certificate(layers, action_slice=SLICE)
    assert res.certified
    ok, eig, tol = verify_lipsdp(layers, res.rho, res.multipliers, SLICE)
    assert ok and eig <= -tol
    # Shrink rho by 1%: the same multipliers no longer certify.
    ok_small, eig_small, _ = verify_lipsdp(layers, 0.99 * res.rho, res.multipliers, SLICE)
    assert not ok_small and eig_small > 0
    # Below the sampled lower bound no multipliers at all can certify.
    obs, acts = _samples(7)
    low = sampled_gradient_lipschitz(layers, obs, acts)
    rng = np.random.default_rng(0)
    for scale in (1.0, 10.0, 0.1):
        mult = [scale * t * rng.uniform(0.5, 2.0, size=t.shape) for t in res.multipliers]
        assert not verify_lipsdp(layers, 0.999 * low**2, mult, SLICE)[0]


def test_theory_inaccurate_solve_is_repaired_or_refused():
    # A few SCS iterations give an inaccurate answer: either bisection repairs it or nothing is certified.
    layers = _random_layers(8, [10, 10], "relu")
    accurate = lipsdp_certificate(layers, action_slice=SLICE)
    rough = lipsdp_certificate(
        layers, action_slice=SLICE, solver_options={"max_iters": 40}, retries=0
    )
    assert rough.status != "optimal" or rough.bisection_steps >= 1
    if rough.certified:
        assert verify_lipsdp(layers, rough.rho, rough.multipliers, SLICE)[0]
        assert rough.rho >= rough.solver_rho
        assert rough.bound >= accurate.bound * (1 - 1e-3)
    else:
        assert rough.bound == math.inf


def test_theory_lipsdp_matrix_rejects_bad_input():
    layers = _random_layers(9, [4], "relu")
    with pytest.raises(ValueError, match="one multiplier vector per hidden layer"):
        lipsdp_matrix(layers, 1.0, [])
    with pytest.raises(ValueError, match="last layer must be linear"):
        lipsdp_certificate([Layer(np.eye(2), np.zeros(2), "relu")])


# --------------------------------------------------------------------------- smooth bounds


@pytest.mark.parametrize("act", ["tanh", "sigmoid", "softplus", "silu"])
def test_theory_smooth_bounds_hold_on_random_nets(act):
    layers = _random_layers(11, [8, 8], act)
    obs, acts = _samples(11, 128)
    bounds = smooth_mlp_bounds(layers, SLICE)
    assert sampled_gradient_lipschitz(layers, obs, acts, ascent_steps=5) <= bounds.lipschitz
    assert sampled_hessian_norm(layers, obs, acts) <= bounds.gradient_lipschitz
    assert sampled_hessian_lipschitz(layers, obs, acts) <= bounds.hessian_lipschitz


@pytest.mark.parametrize("act", ["tanh", "sigmoid", "softplus", "silu"])
def test_theory_smooth_bounds_are_tight_for_one_neuron(act):
    # f(x) = v act(w x): the bounds are |v| |w|^k sup|act^(k)|, and a fine grid reaches them.
    w, v = 1.7, -0.6
    layers = [
        Layer(np.array([[w]]), np.zeros(1), act),
        Layer(np.array([[v]]), np.zeros(1), "identity"),
    ]
    x = torch.linspace(-30.0 / w, 30.0 / w, 400_001, dtype=torch.float64).requires_grad_(True)
    y = layers_to_module(layers)(x[:, None]).sum()
    (d1,) = torch.autograd.grad(y, x, create_graph=True)
    (d2,) = torch.autograd.grad(d1.sum(), x, create_graph=True)
    (d3,) = torch.autograd.grad(d2.sum(), x)
    for bound, d in (
        (gradient_lipschitz_bound(layers), d2),
        (hessian_lipschitz_bound(layers), d3),
    ):
        grid = float(d.detach().abs().max())
        assert grid <= bound and bound - grid < 1e-6 * max(1.0, bound)


def test_theory_relu_has_no_finite_curvature_bound():
    layers = _random_layers(12, [6], "relu")
    assert gradient_lipschitz_bound(layers) == math.inf
    assert hessian_lipschitz_bound(layers) == math.inf


# --------------------------------------------------------------------------- mollified


def _stein_hessian(layers, obs, act, eps, n, seed):
    """Antithetic first-order Stein estimate of H_eps from gradients of the ReLU critic."""
    net = layers_to_module(layers)
    gen = torch.Generator().manual_seed(seed)
    u = torch.randn(n, act.shape[-1], generator=gen, dtype=torch.float64)

    def grad(a):
        a = a.clone().requires_grad_(True)
        q = net(torch.cat([obs.expand(len(a), -1), a], dim=1)).sum()
        return torch.autograd.grad(q, a)[0]

    gp, gm = grad(act + eps * u), grad(act - eps * u)
    h = (u[:, :, None] * (gp - gm)[:, None, :]).mean(0) / (2 * eps)
    return 0.5 * (h + h.T)


def test_theory_relu_smoothed_hessian_closed_form_matches_stein():
    layers = _random_layers(14, [12], "relu")
    obs = torch.tensor([[0.3, -0.2]], dtype=torch.float64)
    act = torch.tensor([[0.1, 0.4]], dtype=torch.float64)
    eps = 0.3
    exact = relu_smoothed_hessian(layers, obs.numpy(), act.numpy(), eps, action_slice=SLICE)[0]
    est = _stein_hessian(layers, obs, act[0], eps, 200_000, 0).numpy()
    assert np.abs(est - exact).max() < 0.05 * max(1.0, np.abs(exact).max())


def test_theory_mollified_hessian_norm_bound_holds_and_is_attained():
    layers = _random_layers(15, [16], "relu")
    eps = 0.2
    cert = lipsdp_certificate(layers, action_slice=SLICE)
    bound, lip_bound = mollified_bounds(cert.bound, eps)
    rng = np.random.default_rng(15)
    obs, acts = rng.normal(size=(2000, OBS)), rng.normal(size=(2000, ACT))
    h = relu_smoothed_hessian(layers, obs, acts, eps, action_slice=SLICE)
    assert np.linalg.norm(h, ord=2, axis=(1, 2)).max() <= bound
    d3 = relu_smoothed_hessian_derivative(layers, obs, acts, eps, action_slice=SLICE)
    angles = np.linspace(0, np.pi, 64)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    du = np.einsum("bikl,ul->buik", d3, dirs)
    assert np.linalg.norm(du, ord=2, axis=(2, 3)).max() <= lip_bound
    # Tightness: Q(a) = |a| (1-Lipschitz) reaches sqrt(2/pi)/eps at a = 0.
    absval = [
        Layer(np.array([[1.0], [-1.0]]), np.zeros(2), "relu"),
        Layer(np.ones((1, 2)), np.zeros(1), "identity"),
    ]
    h0 = relu_smoothed_hessian(absval, None, [[0.0]], eps)[0, 0, 0]
    assert h0 == pytest.approx(mollified_bounds(1.0, eps)[0], rel=1e-12)


def test_theory_mollified_hessian_lipschitz_sharp_constant_is_attained_and_sqrt2_is_loose():
    eps = 0.25
    # Q(a) = a - 2 clip(a, -eps, eps) is 1-Lipschitz; its smoothed Hessian moves fastest at 0.
    clip = [
        Layer(np.ones((2, 1)), np.array([eps, -eps]), "relu"),
        Layer(np.array([[-2.0, 2.0]]), np.zeros(1), "identity"),
    ]
    a = np.linspace(-3, 3, 6001)[:, None]
    d3 = np.abs(relu_smoothed_hessian_derivative(clip, None, a, eps)[:, 0, 0, 0])
    sharp = mollified_bounds(1.0, eps)[1]
    loose = mollified_bounds(1.0, eps, sharp=False)[1]
    assert d3.max() <= sharp and d3.max() == pytest.approx(sharp, rel=1e-12)
    assert loose == pytest.approx(math.sqrt(2) / eps**2, rel=1e-12)
    assert d3.max() < loose / 1.46
    # The finite difference of the closed-form Hessian agrees with the closed-form derivative.
    h = relu_smoothed_hessian(clip, None, [[-1e-5], [1e-5]], eps)[:, 0, 0]
    assert (h[1] - h[0]) / 2e-5 == pytest.approx(d3.max(), rel=1e-6)
    assert float(symbolic.mollified_hessian_lipschitz_constant()) == pytest.approx(
        sharp * eps**2, rel=1e-12
    )


def test_theory_mollified_bounds_reject_bad_input():
    with pytest.raises(ValueError, match="eps must be a positive bandwidth"):
        mollified_bounds(1.0, 0.0)
    with pytest.raises(ValueError, match="L_a"):
        mollified_bounds(-1.0, 0.1)
    with pytest.raises(ValueError, match="one-hidden-layer ReLU"):
        relu_smoothed_hessian(_random_layers(0, [4, 4], "relu"), None, [[0.0, 0.0]], 0.1)


def test_theory_lipsdp_certificate_a_hair_too_small_is_rejected():
    # relu(2x) then 3x with T = 9: M(rho) = [[-rho, 18], [18, -9]] is singular at rho = 36
    # (largest eigenvalue exactly 0) and indefinite below: the check needs room for rounding
    one = [
        Layer(np.array([[2.0]]), np.zeros(1), "relu"),
        Layer(np.array([[3.0]]), np.zeros(1), "identity"),
    ]
    t = [np.array([9.0])]
    assert np.linalg.eigvalsh(lipsdp_matrix(one, 36.0, t)).max() == pytest.approx(0.0, abs=1e-12)
    ok, eig, tol = verify_lipsdp(one, 36.0, t)
    assert not ok and eig > -tol and tol > 0
    assert not verify_lipsdp(one, 36.0 * (1 - 1e-9), t)[0]
    assert verify_lipsdp(one, 36.0 * (1 + 1e-9), t)[0]
    # a certified random critic: bisect rho (multipliers fixed) to the singular point of its
    # LMI; there the largest eigenvalue is within rounding of 0 and the check must refuse
    layers = _random_layers(7, [8, 8], "relu")
    res = lipsdp_certificate(layers, action_slice=SLICE)
    assert res.certified

    def top(rho):
        return float(np.linalg.eigvalsh(lipsdp_matrix(layers, rho, res.multipliers, SLICE)).max())

    lo, hi = 0.0, res.rho
    assert top(hi) < 0 < top(lo)  # the certificate verifies independently of verify_lipsdp
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if top(mid) <= 0 else (mid, hi)
    ok, eig, tol = verify_lipsdp(layers, hi, res.multipliers, SLICE)
    assert abs(eig) < tol and not ok
    assert not verify_lipsdp(layers, lo, res.multipliers, SLICE)[0]
    assert verify_lipsdp(layers, hi * (1 + 1e-6), res.multipliers, SLICE)[0]


@pytest.mark.parametrize("eps", [0.05, 0.5, 2.0])
def test_theory_mollified_hessian_lipschitz_bound_is_attained(eps):
    # f' = sign(x^2 - eps^2) (a 1-Lipschitz f): (f * phi_eps)''' at 0 = int |phi_eps''|,
    # by quadrature = 4 phi(1) / eps^2; the toolkit's bound is exactly that (sharp) and
    # ||H_eps|| <= sqrt(2/pi) / eps is attained by |x| at 0
    from scipy.integrate import quad

    def d2phi(x):  # phi_eps''(x) = (x^2/eps^2 - 1) phi_eps(x) / eps^2
        return (
            (x * x / eps**2 - 1)
            * math.exp(-0.5 * (x / eps) ** 2)
            / (math.sqrt(2 * math.pi) * eps**3)
        )

    third = sum(
        math.copysign(1.0, x0 * x0 - eps * eps) * quad(d2phi, a, b, limit=200)[0]
        for a, b, x0 in ((-40 * eps, -eps, -2 * eps), (-eps, eps, 0.0), (eps, 40 * eps, 2 * eps))
    )
    h, lip = mollified_bounds(1.0, eps)
    assert lip == pytest.approx(third, rel=1e-9) and lip >= third
    assert lip == pytest.approx(4 * math.exp(-0.5) / math.sqrt(2 * math.pi) / eps**2, rel=1e-12)
    assert h == pytest.approx(2 / (math.sqrt(2 * math.pi) * eps), rel=1e-12)
