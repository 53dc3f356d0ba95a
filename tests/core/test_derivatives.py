"""The estimator interface: which estimator a config picks, shapes, and what each returns."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.derivatives import (
    ActionDerivatives,
    ExactAutodiff,
    SoftplusAutodiff,
    SoftplusClosedForm,
    SteinFirstOrder,
    SteinZeroOrder,
    estimator_for,
)
from gdc_wrappers.core.mollifier import bandwidth
from gdc_wrappers.core.surrogate import parse_chain

F64 = torch.float64


def _relu_chain(ds: int, da: int, seed: int):
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(ds + da, 12), nn.ReLU(), nn.Linear(12, 1)).double()
    return lambda s, a: net(torch.cat([s, a], 1))


def _relu_residual(ds: int, da: int, seed: int):
    torch.manual_seed(seed)
    l1, l2, out = nn.Linear(ds + da, 8).double(), nn.Linear(8, 8).double(), nn.Linear(8, 1).double()

    def q(s, a):
        h = torch.relu(l1(torch.cat([s, a], 1)))
        return out(h + torch.relu(l2(h)))

    return q


def _tanh(ds: int, da: int, seed: int):
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(ds + da, 12), nn.Tanh(), nn.Linear(12, 1)).double()
    return lambda s, a: net(torch.cat([s, a], 1))


def _data(batch: int, ds: int, da: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, ds, generator=g, dtype=F64), torch.randn(
        batch, da, generator=g, dtype=F64
    )


CRITICS = {"relu": _relu_chain, "residual": _relu_residual, "tanh": _tanh}


@pytest.mark.parametrize(
    ("critic", "config", "need", "dim", "expected", "curvature"),
    [
        ("tanh", {}, True, 3, ExactAutodiff, "exact"),
        ("tanh", {}, True, 9, ExactAutodiff, "lanczos"),  # auto: d > lanczos_steps
        ("tanh", {"curvature_method": "lanczos"}, True, 3, ExactAutodiff, "lanczos"),
        ("tanh", {"curvature_method": "exact"}, True, 9, ExactAutodiff, "exact"),
        ("tanh", {}, False, 3, ExactAutodiff, "none"),
        ("relu", {}, True, 9, SoftplusClosedForm, "exact"),  # the full Hessian at any d
        ("relu", {"curvature_method": "lanczos"}, True, 3, SoftplusClosedForm, "lanczos"),
        ("relu", {}, False, 3, SoftplusAutodiff, "none"),  # no curvature: no parse
        ("residual", {}, True, 3, SoftplusAutodiff, "exact"),  # not a chain
        ("residual", {}, True, 9, SoftplusAutodiff, "lanczos"),
        ("relu", {"mollifier": "none"}, True, 3, ExactAutodiff, "exact"),
        ("relu", {"mollifier": "gaussian"}, True, 3, SteinFirstOrder, "exact"),
        ("relu", {"mollifier": "gaussian"}, True, 9, SteinFirstOrder, "lanczos"),
        ("tanh", {"mollifier": "gaussian_zero_order"}, False, 3, SteinZeroOrder, "none"),
    ],
)
def test_estimator_for_picks_the_estimator_and_curvature_form_once(
    critic, config, need, dim, expected, curvature
):
    q = CRITICS[critic](2, 3, seed=0)
    s, a = _data(4, 2, 3)
    cfg = GDCConfig(lanczos_steps=8, **config)
    est = estimator_for(
        q, s, a, cfg, need_curvature=need, subspace_dim=dim, generator=torch.Generator()
    )
    assert type(est) is expected
    assert est.curvature == curvature
    out = est(s, a)
    assert isinstance(out, ActionDerivatives)
    assert out.gradient.shape == (4, 3) and out.finite.shape == (4,)
    assert (out.hessian is not None) == (curvature == "exact")
    assert (out.hvp is not None) == (curvature == "lanczos")


def test_auto_with_a_parsed_chain_takes_the_closed_form_without_probing():
    q = _relu_chain(2, 3, seed=1)
    s, a = _data(4, 2, 3)
    chain = parse_chain(q, s, a)

    def refuses(s, a):  # would fail any evaluation: the chain alone must decide
        raise AssertionError("evaluated")

    cfg = GDCConfig()
    est = estimator_for(
        refuses,
        s,
        a,
        cfg,
        need_curvature=True,
        subspace_dim=3,
        generator=torch.Generator(),
        chain=chain,
    )
    assert type(est) is SoftplusClosedForm
    torch.testing.assert_close(
        est(s, a).hessian, SoftplusClosedForm(q, torch.tensor(1e-3, dtype=F64))(s, a).hessian
    )


def _stacked_quadratic(n_seeds: int, d: int):
    """``S`` quadratic critics ``Q_i(o, a) = 0.5 a^T A_i a + sum(o) b_i . a``: the stacked
    critic on ``(S, B, ...)`` and each seed's own critic on ``(B, ...)``."""
    g = torch.Generator().manual_seed(3)
    m = torch.randn(n_seeds, d, d, generator=g, dtype=F64)
    hess = m + m.transpose(1, 2)
    lin = torch.randn(n_seeds, d, generator=g, dtype=F64)

    def stacked(o, a):
        quad = 0.5 * torch.einsum("sbi,sij,sbj->sb", a, hess, a)
        return quad + o.sum(-1) * torch.einsum("sbi,si->sb", a, lin)

    def seed(i):
        return lambda o, a: (
            0.5 * torch.einsum("bi,ij,bj->b", a, hess[i], a) + o.sum(-1) * (a @ lin[i])
        )

    return stacked, [seed(i) for i in range(n_seeds)], hess


def test_exact_autodiff_takes_a_leading_seed_dimension():
    n_seeds, batch, d = 3, 5, 4
    stacked, seeds, hess = _stacked_quadratic(n_seeds, d)
    g = torch.Generator().manual_seed(4)
    obs = torch.randn(n_seeds, batch, 2, generator=g, dtype=F64)
    act = torch.randn(n_seeds, batch, d, generator=g, dtype=F64)
    est = ExactAutodiff(stacked)
    dense = est.gradient_and_hessian(obs, act)
    assert dense.gradient.shape == (n_seeds, batch, d) and dense.finite.shape == (n_seeds, batch)
    torch.testing.assert_close(dense.hessian, hess[:, None].expand(n_seeds, batch, d, d))
    torch.testing.assert_close(est.gradient(obs, act).gradient, dense.gradient, rtol=0, atol=0)
    for i, q in enumerate(seeds):  # each seed's slice is what that seed's critic gives alone
        alone = ExactAutodiff(q).gradient_and_hessian(obs[i], act[i])
        torch.testing.assert_close(dense.gradient[i], alone.gradient)
        torch.testing.assert_close(dense.hessian[i], alone.hessian)
    v = torch.randn(n_seeds, batch, d, generator=g, dtype=F64)
    hvp = est.gradient_and_hvp(obs, act).hvp
    torch.testing.assert_close(hvp(v), torch.einsum("sij,sbj->sbi", hess, v))
    # restricted to a basis (..., d, k): U^T H U and U^T H U w
    basis = torch.linalg.qr(torch.randn(n_seeds, batch, d, 2, generator=g, dtype=F64)).Q
    expected = basis.transpose(-1, -2) @ hess[:, None] @ basis
    torch.testing.assert_close(est.gradient_and_hessian(obs, act, basis).hessian, expected)
    w = torch.randn(n_seeds, batch, 2, generator=g, dtype=F64)
    torch.testing.assert_close(
        est.gradient_and_hvp(obs, act, basis).hvp(w), (expected @ w[..., None])[..., 0]
    )


def test_a_critic_output_of_the_wrong_shape_names_the_batch_shape():
    stacked, _, _ = _stacked_quadratic(2, 3)
    obs, act = torch.zeros(2, 4, 1, dtype=F64), torch.zeros(2, 4, 3, dtype=F64)
    with pytest.raises(ValueError, match=r"must return shape \(2, 4\) or \(2, 4, 1\)"):
        ExactAutodiff(lambda o, a: stacked(o, a).sum(0)).gradient(obs, act)


@pytest.mark.parametrize("stein", [SteinFirstOrder, SteinZeroOrder])
def test_stein_hvp_reuses_one_draw_and_matches_the_dense_estimate(stein):
    q = _relu_chain(2, 3, seed=5)
    s, a = _data(6, 2, 3, seed=5)
    sigma = torch.full((3,), 0.2, dtype=F64)

    def make():
        return stein(q, sigma, 8, torch.Generator().manual_seed(11))

    dense = make().gradient_and_hessian(s, a)
    product = make().gradient_and_hvp(s, a)
    torch.testing.assert_close(product.gradient, dense.gradient, rtol=0, atol=0)
    v = torch.randn(6, 3, generator=torch.Generator().manual_seed(0), dtype=F64)
    first = product.hvp(v)
    assert torch.equal(product.hvp(v), first)  # the same samples for every product
    torch.testing.assert_close(first, (dense.hessian @ v[..., None])[..., 0])
    # a second call draws fresh samples
    est = make()
    assert not torch.equal(est.gradient(s, a).gradient, est.gradient(s, a).gradient)


def test_closed_form_agrees_with_autodiff_of_the_surrogate():
    q = _relu_chain(2, 3, seed=6)
    s, a = _data(5, 2, 3, seed=6)
    sigma = bandwidth(0.1, "absolute", None, 3, dtype=F64, device=torch.device("cpu"))
    closed = SoftplusClosedForm(q, sigma).gradient_and_hessian(s, a)
    auto = SoftplusAutodiff(q, sigma).gradient_and_hessian(s, a)
    torch.testing.assert_close(closed.gradient, auto.gradient)
    torch.testing.assert_close(closed.hessian, auto.hessian)
    v = torch.randn(5, 3, generator=torch.Generator().manual_seed(1), dtype=F64)
    lanczos = SoftplusClosedForm(q, sigma, curvature="lanczos")(s, a)
    torch.testing.assert_close(lanczos.hvp(v), (closed.hessian @ v[..., None])[..., 0])


def test_closed_form_refuses_a_critic_that_is_not_a_chain():
    s, a = _data(3, 2, 3)
    with pytest.raises(TypeError, match="plain MLP chain"):
        SoftplusClosedForm(_relu_residual(2, 3, seed=0), torch.tensor(0.1)).gradient(s, a)
