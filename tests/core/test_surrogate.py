"""The softplus surrogate: deterministic smoothing of ReLU critics (mollifier="softplus")."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.hook import min_critic
from gdc_wrappers.core.risk import geometric_risk
from gdc_wrappers.core.surrogate import (
    PEAK_MATCH,
    ParsedChain,
    UnsupportedCritic,
    chain_from_parsed,
    parse_chain,
    relu_sites,
    softplus_surrogate,
)


def _gauss_one_layer(lin1: nn.Linear, lin2: nn.Linear, s, a, eps):
    """Closed form of the Gaussian-smoothed one-hidden-layer ReLU critic (held-out oracle)."""
    ds = s.shape[1]
    W, b, w2 = lin1.weight, lin1.bias, lin2.weight[0]
    wa = W[:, ds:]
    scale = eps * wa.norm(dim=1)
    z = (torch.cat([s, a], 1) @ W.T + b) / scale
    normal = torch.distributions.Normal(0.0, 1.0)
    grad = (normal.cdf(z) * w2) @ wa
    hess = torch.einsum("hd,bh,he->bde", wa, torch.exp(normal.log_prob(z)) / scale * w2, wa)
    return grad, hess


def _one_layer(ds, da, hidden, seed):
    torch.manual_seed(seed)
    lin1, lin2 = nn.Linear(ds + da, hidden).double(), nn.Linear(hidden, 1).double()
    net = nn.Sequential(lin1, nn.ReLU(), lin2)
    return net, (lambda s, a: net(torch.cat([s, a], 1)))


class CleanRLStyle(nn.Module):
    """CleanRL's SoftQNetwork shape: cat, F.relu, three Linear layers."""

    def __init__(self, ds: int, da: int, width: int = 16) -> None:
        super().__init__()
        self.fc1 = nn.Linear(ds + da, width)
        self.fc2 = nn.Linear(width, width)
        self.fc3 = nn.Linear(width, 1)

    def forward(self, s, a):
        x = torch.cat([s, a], 1)
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(x)))))


def _cfg(**kw):
    base = dict(mollifier="softplus", eps=0.1, eps_scale="absolute", c=1.0, delta=0.0)
    base.update(kw)
    return GDCConfig(**base)


def test_one_layer_matches_its_analytic_softplus_form_exactly():
    net, q = _one_layer(3, 2, 12, seed=0)
    s, a = torch.randn(7, 3, dtype=torch.float64), torch.rand(7, 2, dtype=torch.float64)
    est = geometric_risk(q, s, a, _cfg(curvature_method="exact"))
    lin1, lin2 = net[0], net[2]
    wa = lin1.weight[:, 3:]
    beta = PEAK_MATCH / (0.1 * wa.norm(dim=1))
    sig = torch.sigmoid(beta * (torch.cat([s, a], 1) @ lin1.weight.T + lin1.bias))
    w2 = lin2.weight[0]
    grad = (sig * w2) @ wa
    hess = torch.einsum("hd,bh,he->bde", wa, beta * sig * (1 - sig) * w2, wa)
    torch.testing.assert_close(est.grad_norm, grad.norm(dim=1).detach())
    torch.testing.assert_close(est.lambda_min, torch.linalg.eigvalsh(hess)[:, 0].detach())


@pytest.mark.parametrize("da", [2, 6])
def test_close_to_the_closed_form_gaussian_smoothing(da):
    """Against the held-out closed form: kappa within a few percent, far below Stein's noise."""
    net, q = _one_layer(8, da, 64, seed=da)
    gen = torch.Generator().manual_seed(0)
    s = torch.randn(400, 8, generator=gen, dtype=torch.float64)
    a = torch.rand(400, da, generator=gen, dtype=torch.float64) * 2 - 1
    eps = 0.05
    with torch.no_grad():
        g0, h0 = _gauss_one_layer(net[0], net[2], s, a, eps)
    k0 = g0.norm(dim=1) + 0.5 * torch.clamp(-torch.linalg.eigvalsh(h0)[:, 0], min=0)
    cfg = _cfg(eps=eps, c=0.5)
    k1 = geometric_risk(q, s, a, cfg).kappa
    rel = ((k1 - k0) / k0).abs()
    assert float(rel.median()) < 0.03
    stein = geometric_risk(
        q, s, a, cfg.replace(mollifier="gaussian", n_samples=16), generator=gen
    ).kappa
    assert float(((stein - k0) / k0).abs().median()) > 3 * float(rel.median())


def test_repeated_calls_agree_exactly_and_draw_nothing():
    _, q = _one_layer(3, 2, 16, seed=1)
    s, a = torch.randn(32, 3, dtype=torch.float64), torch.rand(32, 2, dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    state = gen.get_state()
    first = geometric_risk(q, s, a, _cfg(), generator=gen)
    second = geometric_risk(q, s, a, _cfg(), generator=gen)
    assert torch.equal(first.kappa, second.kappa)
    assert torch.equal(gen.get_state(), state)


def test_relu_critic_has_curvature_where_autodiff_sees_none():
    _, q = _one_layer(3, 2, 32, seed=2)
    s, a = torch.randn(64, 3, dtype=torch.float64), torch.rand(64, 2, dtype=torch.float64)
    plain = geometric_risk(q, s, a, _cfg(mollifier="none"))
    assert torch.all(plain.lambda_min == 0)
    smooth = geometric_risk(q, s, a, _cfg())
    assert bool((smooth.lambda_min < -1e-3).any())


def test_auto_picks_softplus_for_relu_and_none_for_smooth_critics():
    _, q = _one_layer(3, 2, 8, seed=3)
    s, a = torch.randn(4, 3, dtype=torch.float64), torch.rand(4, 2, dtype=torch.float64)
    assert geometric_risk(q, s, a, GDCConfig()).mollifier == "softplus"
    smooth = lambda s, a: torch.tanh(a).sum(-1) * s[:, 0]  # noqa: E731
    assert geometric_risk(smooth, s, a, GDCConfig()).mollifier == "none"
    assert GDCConfig().mollifier == "auto"


@pytest.mark.parametrize(
    "make",
    [
        lambda: CleanRLStyle(3, 2),
        lambda: nn.Sequential(
            nn.Linear(5, 8),
            nn.ReLU(inplace=True),
            nn.Linear(8, 8),
            nn.LeakyReLU(0.1),
            nn.Linear(8, 1),
        ),
    ],
    ids=["F.relu-module", "nn.ReLU-inplace-and-leaky"],
)
def test_binds_to_module_critics_without_touching_their_weights(make):
    torch.manual_seed(0)
    net = make()
    q = net if isinstance(net, CleanRLStyle) else (lambda s, a: net(torch.cat([s, a], 1)))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    s, a = torch.randn(16, 3), torch.rand(16, 2)
    est = geometric_risk(q, s, a, _cfg())
    assert est.mollifier == "softplus" and bool(torch.isfinite(est.kappa).all())
    assert bool((est.lambda_min != 0).any())
    for k, v in net.state_dict().items():
        assert torch.equal(v, before[k])
    assert all(p.grad is None for p in net.parameters())
    # the critic itself is unchanged outside the surrogate: still exactly piecewise linear
    assert torch.all(geometric_risk(q, s, a, _cfg(mollifier="none")).lambda_min == 0)


def test_sb3_twin_critic_module_is_supported():
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [16, 16]})
    critic = model.critic_target  # returns one tensor per head
    s, a = torch.randn(8, 3), torch.rand(8, 1) * 2 - 1
    assert relu_sites(critic, s, a) == 4  # two hidden layers in each of the two heads
    est = geometric_risk(min_critic(critic), s, a, _cfg())
    assert bool(torch.isfinite(est.kappa).all())


@pytest.mark.parametrize("op", [F.hardtanh, F.relu6, torch.abs], ids=["hardtanh", "relu6", "abs"])
def test_unsupported_piecewise_linear_operation_is_a_clear_error(op):
    net = nn.Linear(5, 4)
    q = lambda s, a: op(F.relu(net(torch.cat([s, a], 1)))).sum(-1)  # noqa: E731
    with pytest.raises(UnsupportedCritic, match="cannot smooth"):
        geometric_risk(q, torch.zeros(2, 3), torch.zeros(2, 2), _cfg())


def test_explicit_softplus_on_a_smooth_critic_is_a_clear_error():
    q = lambda s, a: torch.tanh(a).sum(-1)  # noqa: E731
    with pytest.raises(UnsupportedCritic, match="no ReLU"):
        geometric_risk(q, torch.zeros(2, 3), torch.zeros(2, 2), _cfg())


def test_a_critic_whose_relu_calls_change_with_the_input_is_refused():
    lin = nn.Linear(4, 4)

    def q(s, a):
        x = lin(torch.cat([s, a], 1))
        if s.shape[0] == 3:  # a different call sequence for the batch than for the probe rows
            x = F.relu(x)
        return F.relu(x).sum(-1)

    with pytest.raises(RuntimeError, match="same calls"):
        softplus_surrogate(q, torch.zeros(3, 2), torch.zeros(3, 2), torch.tensor(0.1))(
            torch.zeros(3, 2), torch.zeros(3, 2)
        )


@settings(max_examples=25, deadline=None)
@given(
    eps=st.floats(0.02, 0.5),
    seed=st.integers(0, 10_000),
    shift=st.floats(-0.5, 0.5),
)
def test_surrogate_lies_above_relu_by_at_most_log2_over_beta_per_unit(eps, seed, shift):
    """softplus_beta(x) - relu(x) lies in [0, log(2)/beta]: a one-unit critic shows the gap."""
    torch.manual_seed(seed)
    lin = nn.Linear(3, 1).double()
    q = lambda s, a: F.relu(lin(torch.cat([s, a], 1)))[:, 0]  # noqa: E731
    s = torch.randn(20, 1, dtype=torch.float64)
    a = torch.rand(20, 2, dtype=torch.float64) + shift
    smooth = softplus_surrogate(q, s, a, torch.tensor(eps, dtype=torch.float64))
    gap = smooth(s, a) - q(s, a)
    beta = PEAK_MATCH / (eps * lin.weight[0, 1:].norm())
    assert bool((gap >= -1e-12).all())  # x * beta / beta rounds where softplus is linear
    assert bool((gap <= math.log(2) / beta + 1e-12).all())


# ------------------------------------------------------------------ closed-form chain path
def _autodiff_of_surrogate(q, s, a, sigma):
    from torch.func import grad, vjp, vmap

    smooth = softplus_surrogate(q, s, a, sigma)

    def total(x):
        out = smooth(s, x).reshape(-1)
        return out.sum(), out

    with torch.no_grad():
        g, hvp, v = vjp(grad(total, has_aux=True), a, has_aux=True)
        d = a.shape[1]
        eye = torch.eye(d, dtype=a.dtype).expand(a.shape[0], d, d).permute(2, 0, 1)
        h = vmap(lambda t: hvp(t)[0])(eye).permute(1, 2, 0)
    return v, g, h


@pytest.mark.parametrize(
    "layers",
    [
        lambda: [nn.Linear(7, 16), nn.ReLU(), nn.Linear(16, 1)],
        lambda: [
            nn.Linear(7, 16),
            nn.ReLU(),
            nn.Linear(16, 12),
            nn.LeakyReLU(0.1),
            nn.Linear(12, 10),
            nn.ReLU(),
            nn.Linear(10, 1),
        ],
    ],
    ids=["one-hidden", "three-hidden-leaky"],
)
def test_closed_form_chain_equals_autodiff_of_the_surrogate(layers):
    from gdc_wrappers.core.surrogate import chain_derivatives

    torch.manual_seed(0)
    net = nn.Sequential(*layers()).double()
    q = lambda s, a: net(torch.cat([s, a], 1))  # noqa: E731
    s, a = torch.randn(9, 4, dtype=torch.float64), torch.rand(9, 3, dtype=torch.float64)
    sigma = torch.tensor([0.05, 0.1, 0.2], dtype=torch.float64)
    value, grad, hess = chain_derivatives(q, s, a, sigma)
    v, g, h = _autodiff_of_surrogate(q, s, a, sigma)
    torch.testing.assert_close(value, v)
    torch.testing.assert_close(grad, g, rtol=1e-7, atol=1e-9)
    torch.testing.assert_close(hess, h, rtol=1e-6, atol=1e-8)


def test_chain_path_reads_cleanrl_and_sb3_q_networks():
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import SAC

    from gdc_wrappers.core.surrogate import chain_derivatives
    from gdc_wrappers.sb3.buffers import critic_heads

    s, a = torch.randn(8, 3), torch.rand(8, 2)
    assert chain_derivatives(CleanRLStyle(3, 2), s, a, torch.tensor(0.1)) is not None
    model = SAC("MlpPolicy", gym.make("MountainCarContinuous-v0"), policy_kwargs={"net_arch": [8]})
    heads = critic_heads(model.critic_target)
    assert len(heads) == 2
    s, a = torch.randn(8, 2), torch.rand(8, 1)
    for head in heads:
        assert chain_derivatives(min_critic(head), s, a, torch.tensor(0.1)) is not None


def test_a_critic_that_is_not_a_chain_falls_back_to_autodiff_with_the_same_answer():
    from gdc_wrappers.core.surrogate import chain_derivatives

    torch.manual_seed(1)
    lin1, lin2, out = nn.Linear(5, 8).double(), nn.Linear(8, 8).double(), nn.Linear(8, 1).double()

    def skip(s, a):  # a residual connection: not a plain chain
        h = F.relu(lin1(torch.cat([s, a], 1)))
        return out(F.relu(lin2(h)) + h)

    s, a = torch.randn(6, 3, dtype=torch.float64), torch.rand(6, 2, dtype=torch.float64)
    assert chain_derivatives(skip, s, a, torch.tensor(0.1)) is None
    est = geometric_risk(skip, s, a, _cfg(curvature_method="exact"))
    _, g, h = _autodiff_of_surrogate(skip, s, a, torch.tensor(0.1, dtype=torch.float64))
    torch.testing.assert_close(est.grad_norm, g.norm(dim=1))
    torch.testing.assert_close(est.lambda_min, torch.linalg.eigvalsh(h)[:, 0])


def test_full_hessian_beats_lanczos_below_the_action_dimension():
    """The closed form gives lambda_min exactly at d > m, where m-step Lanczos under-reports."""
    torch.manual_seed(2)
    net = nn.Sequential(nn.Linear(12, 32), nn.ReLU(), nn.Linear(32, 1)).double()
    q = lambda s, a: net(torch.cat([s, a], 1))  # noqa: E731
    s, a = torch.randn(32, 2, dtype=torch.float64), torch.rand(32, 10, dtype=torch.float64)
    est = geometric_risk(q, s, a, _cfg(lanczos_steps=3))
    assert est.method == "exact"
    _, _, h = _autodiff_of_surrogate(q, s, a, torch.tensor(0.1, dtype=torch.float64))
    torch.testing.assert_close(est.lambda_min, torch.linalg.eigvalsh(h)[:, 0])


@pytest.mark.parametrize("horizontal", [False, True])
def test_explicit_lanczos_runs_lanczos_on_the_closed_form_hessian(horizontal):
    """``curvature_method="lanczos"`` is honoured: ``m`` steps, not the closed form's eigvalsh.

    Its Ritz value lies at or above the exact ``lambda_min`` (above it somewhere at ``m``
    below the dimension) and reaches it at ``m = d``.
    """

    class Critic(nn.Module):  # horizontal=True reads the MLP off an nn.Module critic
        def __init__(self) -> None:
            super().__init__()
            self.net = nn.Sequential(nn.Linear(8, 32), nn.ReLU(), nn.Linear(32, 1)).double()

        def forward(self, s, a):
            return self.net(torch.cat([s, a], -1))

    torch.manual_seed(3)
    q = Critic()
    s, a = torch.randn(32, 2, dtype=torch.float64), torch.rand(32, 6, dtype=torch.float64)
    base = _cfg(horizontal=horizontal)
    exact = geometric_risk(q, s, a, base.replace(curvature_method="exact"))
    short = geometric_risk(q, s, a, base.replace(curvature_method="lanczos", lanczos_steps=1))
    full = geometric_risk(q, s, a, base.replace(curvature_method="lanczos", lanczos_steps=6))
    assert exact.method == "exact" and short.method == full.method == "lanczos"
    assert torch.all(short.lambda_min >= exact.lambda_min - 1e-9)
    assert torch.any(short.lambda_min > exact.lambda_min + 1e-6)
    torch.testing.assert_close(full.lambda_min, exact.lambda_min, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("widths", [[8], [8, 6], [5, 7, 4]])
def test_a_stacked_chain_is_each_member_computed_as_its_own_chain(widths):
    """S critics of one shape as one stacked ParsedChain ((S, out, in) weights) give, member
    by member, what chain_from_parsed gives for each critic parsed alone."""
    torch.manual_seed(3)
    n_members, batch, n_obs, d = 3, 5, 3, 2
    nets = []
    for _ in range(n_members):
        layers, width = [], n_obs + d
        for w in widths:
            layers += [torch.nn.Linear(width, w), torch.nn.ReLU()]
            width = w
        nets.append(torch.nn.Sequential(*layers, torch.nn.Linear(width, 1)))
    obs, actions = torch.randn(n_members, batch, n_obs), torch.rand(n_members, batch, d) * 2 - 1
    sigma = torch.tensor([0.05, 0.1])
    singles = [
        chain_from_parsed(parse_chain(lambda s, a, n=n: n(torch.cat([s, a], 1)), o, a), sigma)
        for n, o, a in zip(nets, obs, actions, strict=True)
    ]
    linears = [[m for m in n if isinstance(m, torch.nn.Linear)] for n in nets]
    stacked_layers = []
    for i in range(len(linears[0])):
        weight = torch.stack([ls[i].weight.detach() for ls in linears])
        bias = torch.stack([ls[i].bias.detach() for ls in linears])
        stacked_layers.append((weight, bias, 0.0 if i < len(linears[0]) - 1 else None))
    x0 = torch.cat([obs, actions], dim=-1)
    values = torch.stack([s[0] for s in singles])
    stacked = chain_from_parsed(ParsedChain(values, x0, n_obs, d, stacked_layers), sigma)
    assert stacked[0].shape == (n_members, batch)
    assert stacked[2].shape == (n_members, batch, d, d)
    for part, single in zip(stacked, zip(*singles, strict=True), strict=True):
        torch.testing.assert_close(part, torch.stack(single), rtol=1e-5, atol=1e-6)
    # members differ, so a mix-up of members would show
    assert not torch.allclose(stacked[2][0], stacked[2][1])
