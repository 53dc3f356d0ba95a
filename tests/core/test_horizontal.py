"""Horizontal restriction: the near-seam null space, its oracle, and what it does to curvature."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.horizontal import find_mlp, horizontal_basis, seam_gradients
from gdc_wrappers.core.risk import geometric_risk

F64 = torch.float64


class MLPCritic(nn.Module):
    def __init__(self, net: nn.Sequential) -> None:
        super().__init__()
        self.net = net

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([s, a], -1))


def _mlp(obs_dim: int, d: int, act: type[nn.Module], seed: int, width: int = 12) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Linear(obs_dim + d, width), act(), nn.Linear(width, width), act(), nn.Linear(width, 1)
    ).double()


def test_seam_gradients_match_per_sample_jacobians():
    net = _mlp(2, 3, nn.ReLU, seed=0)
    g = torch.Generator().manual_seed(0)
    obs, act = torch.randn(4, 2, generator=g, dtype=F64), torch.randn(4, 3, generator=g, dtype=F64)
    z, jac = seam_gradients(net, obs, act)
    assert z.shape == (4, 24) and jac.shape == (4, 24, 3)

    def pre(s, a):
        x = torch.cat([s, a])
        z1 = net[0](x)
        z2 = net[2](net[1](z1))
        return torch.cat([z1, z2])

    for b in range(4):
        torch.testing.assert_close(z[b], pre(obs[b], act[b]))
        oracle = torch.func.jacrev(pre, argnums=1)(obs[b], act[b])
        torch.testing.assert_close(jac[b], oracle)


def test_near_seam_neurons_are_removed_from_the_basis():
    # first layer: 4 neurons; put the action on the seams of neurons 0 and (for sample 1) 1
    d = 4
    net = nn.Sequential(nn.Linear(d, 4), nn.ReLU(), nn.Linear(4, 1)).double()
    w = torch.randn(4, d, generator=torch.Generator().manual_seed(1), dtype=F64)
    with torch.no_grad():
        net[0].weight.copy_(w)
        net[0].bias.copy_(torch.tensor([0.0, 0.0, 5.0, -5.0]))
    # a with w0.a = 0 (both samples) and w1.a = 0 (sample 1 only)
    null01 = torch.linalg.svd(w[:2]).Vh[2:]  # directions orthogonal to w0 and w1
    a1 = null01[0]
    a0 = a1 + 0.5 * torch.linalg.svd(w[:1]).Vh[1:].sum(0)  # in w0's null space only
    act = torch.stack([a0, a1])
    obs = torch.zeros(2, 0, dtype=F64)
    hb = horizontal_basis(net, obs, act, tol=1e-6)
    assert hb.n_near_seam.tolist() == [1, 2]
    assert hb.dim.tolist() == [d - 1, d - 2]
    for b, rows in ((0, w[:1]), (1, w[:2])):
        u = hb.basis[b, :, : hb.dim[b]]
        torch.testing.assert_close(u.T @ u, torch.eye(int(hb.dim[b]), dtype=F64))
        assert (rows @ u).abs().max() < 1e-10  # near-seam pre-activations unchanged
        assert hb.basis[b, :, hb.dim[b] :].abs().max() == 0
    # tolerance 0 at a generic action: nothing is near a seam, the whole space is horizontal
    generic = horizontal_basis(net, obs, act + 0.1, tol=0.0)
    assert generic.dim.tolist() == [d, d]


def test_restricted_smooth_critic_matches_projected_hessian_oracle():
    d = 4
    critic = MLPCritic(_mlp(2, d, nn.Tanh, seed=3))
    g = torch.Generator().manual_seed(3)
    obs, act = torch.randn(5, 2, generator=g, dtype=F64), torch.randn(5, d, generator=g, dtype=F64)
    tol = 0.03  # coarse enough that some neurons count as near-seam
    hb = horizontal_basis(critic.net, obs, act, tol)
    assert (hb.dim < d).any() and (hb.dim > 0).all()
    for method in ("exact", "lanczos"):
        cfg = GDCConfig(
            c=1.0,
            delta=0.0,
            horizontal=True,
            horizontal_tol=tol,
            curvature_method=method,
            lanczos_steps=d,
        )
        est = geometric_risk(critic, obs, act, cfg)
        assert est.method == method
        assert torch.equal(est.horizontal_dim, hb.dim)
        for b in range(5):
            u = hb.basis[b, :, : hb.dim[b]]
            f = lambda x, b=b: critic(obs[b : b + 1], x[None]).reshape(())  # noqa: E731
            grad_b = torch.func.grad(f)(act[b])
            hess_b = torch.func.hessian(f)(act[b])
            lam = torch.linalg.eigvalsh(u.T @ hess_b @ u)[0]
            torch.testing.assert_close(est.grad_norm[b], (u.T @ grad_b).norm())
            torch.testing.assert_close(est.lambda_min[b], lam, rtol=0, atol=1e-9)


def test_horizontal_restriction_removes_the_seam_curvature():
    """ERRATA.md item 5, measured: a concave kink at the action carries all the mollified curvature,
    and it lies along the near-seam gradient that the horizontal subspace removes."""
    w = torch.tensor([[1.0, 0.0], [0.3, 1.0]], dtype=F64)
    net = nn.Sequential(nn.Linear(2, 2), nn.ReLU(), nn.Linear(2, 1)).double()
    with torch.no_grad():
        net[0].weight.copy_(w)
        net[0].bias.copy_(torch.tensor([0.0, 2.0]))
        net[2].weight.copy_(torch.tensor([[-2.0, 0.5]]))
        net[2].bias.zero_()
    critic = MLPCritic(net)
    obs = torch.zeros(3, 0, dtype=F64)
    act = torch.tensor([[0.0, 0.1], [0.0005, -0.2], [0.0, 0.4]], dtype=F64)
    eps = 0.05
    base = GDCConfig(
        c=1.0,
        delta=0.0,
        mollifier="gaussian",
        eps=eps,
        eps_scale="absolute",
        n_samples=2048,
        horizontal_tol=1e-3,
    )
    full = geometric_risk(critic, obs, act, base)
    restricted = geometric_risk(critic, obs, act, base.replace(horizontal=True))
    assert restricted.horizontal_dim.tolist() == [1, 1, 1]
    lanczos = geometric_risk(
        critic, obs, act, base.replace(horizontal=True, curvature_method="lanczos")
    )
    assert lanczos.method == "lanczos"
    torch.testing.assert_close(lanczos.lambda_min, restricted.lambda_min, rtol=0, atol=1e-9)
    # closed form of the kink's smoothed curvature: -2 * phi(z / eps) / eps ~ -32
    z = act[:, 0]
    kink = 2.0 * torch.exp(-0.5 * (z / eps) ** 2) / math.sqrt(2 * math.pi) / eps
    assert (full.curvature > 0.8 * kink).all()
    assert (restricted.curvature < 0.05 * kink).all()
    # mollifier "none" with the restriction: ReLU curvature is exactly 0 either way
    plain = geometric_risk(critic, obs, act, GDCConfig(c=1.0, delta=0.0, horizontal=True))
    assert torch.equal(plain.curvature, torch.zeros(3, dtype=F64))


def test_no_horizontal_direction_gives_zero_restricted_terms():
    net = nn.Sequential(nn.Linear(1, 1), nn.ReLU(), nn.Linear(1, 1)).double()
    with torch.no_grad():
        net[0].weight.fill_(1.0)
        net[0].bias.zero_()
    critic = MLPCritic(net)
    est = geometric_risk(
        critic,
        torch.zeros(2, 0, dtype=F64),
        torch.zeros(2, 1, dtype=F64),
        GDCConfig(c=1.0, delta=0.0, horizontal=True),
    )
    assert est.horizontal_dim.tolist() == [0, 0]
    assert est.grad_norm.tolist() == [0.0, 0.0] and est.lambda_min.tolist() == [0.0, 0.0]
    assert est.n_fallback == 0


def test_non_mlp_critics_are_a_type_error():
    obs, act = torch.zeros(2, 1, dtype=F64), torch.zeros(2, 2, dtype=F64)
    cfg = GDCConfig(horizontal=True)
    with pytest.raises(TypeError, match=r"nn\.Module"):
        geometric_risk(lambda s, a: a.sum(-1), obs, act, cfg)

    class Scaled(MLPCritic):  # the MLP is inside, but the critic does something else with it
        def forward(self, s, a):
            return 2.0 * super().forward(s, a) + 1.0

    with pytest.raises(TypeError, match="reproduces"):
        geometric_risk(Scaled(_mlp(1, 2, nn.ReLU, seed=0)), obs, act, cfg)
    critic = MLPCritic(_mlp(1, 2, nn.ReLU, seed=0))
    assert find_mlp(critic, obs, act) is critic.net
