"""geometric_risk: exact oracles (quadratic and smooth MLP critics), invariances, errors, fallback."""

from __future__ import annotations

import logging
import warnings

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.risk import RiskEstimate, geometric_risk

F64 = torch.float64


# --------------------------------------------------------------------- critics
class Quadratic:
    """``Q(s, a) = 0.5 a^T A(s) a + b(s)^T a`` with ``A(s) = A0 + s_0 A1``, ``b(s) = b0 + s_1 b1``."""

    def __init__(self, d: int, seed: int, dtype: torch.dtype = F64) -> None:
        g = torch.Generator().manual_seed(seed)

        def sym() -> torch.Tensor:
            m = torch.randn(d, d, generator=g, dtype=F64)
            return (0.5 * (m + m.T)).to(dtype)

        # shifted down so that every A(s) below has a negative eigenvalue
        self.a0 = sym() - 3.0 * torch.eye(d, dtype=dtype)
        self.a1 = 0.3 * sym()
        self.b0 = torch.randn(d, generator=g, dtype=F64).to(dtype)
        self.b1 = torch.randn(d, generator=g, dtype=F64).to(dtype)

    def hessian(self, s: torch.Tensor) -> torch.Tensor:
        return self.a0 + s[:, 0, None, None] * self.a1

    def gradient(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return (self.hessian(s) @ a.unsqueeze(-1)).squeeze(-1) + self.b0 + s[:, 1:2] * self.b1

    def __call__(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        quad = 0.5 * torch.einsum("bi,bij,bj->b", a, self.hessian(s), a)
        return quad + a @ self.b0 + s[:, 1] * (a @ self.b1)


def smooth_mlp(obs_dim: int, act_dim: int, act: type[nn.Module], seed: int) -> nn.Module:
    torch.manual_seed(seed)

    class Critic(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = nn.Sequential(
                nn.Linear(obs_dim + act_dim, 16), act(), nn.Linear(16, 16), act(), nn.Linear(16, 1)
            ).double()

        def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
            return self.net(torch.cat([s, a], -1))

    return Critic()


def per_sample_oracle(critic, obs, act):
    """Gradient and smallest Hessian eigenvalue, one sample at a time (the test's oracle)."""
    grads, lams = [], []
    for s, a in zip(obs, act, strict=True):
        f = lambda x, s=s: critic(s[None], x[None]).reshape(())  # noqa: E731
        grads.append(torch.func.grad(f)(a))
        lams.append(torch.linalg.eigvalsh(torch.func.hessian(f)(a))[0])
    return torch.stack(grads), torch.stack(lams)


def _data(batch: int, obs_dim: int, d: int, seed: int = 0, dtype=F64):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(batch, obs_dim, generator=g, dtype=F64).to(dtype)
    act = torch.randn(batch, d, generator=g, dtype=F64).to(dtype)
    return obs, act


# ---------------------------------------------------------------- exact oracles
@pytest.mark.parametrize("d", [1, 2, 6, 17])
def test_quadratic_critic_exact_gradient_and_lambda_min(d):
    critic = Quadratic(d, seed=d)
    obs, act = _data(5, 2, d, seed=d)
    truth_h = critic.hessian(obs)
    true_lam = torch.linalg.eigvalsh(truth_h)[:, 0]
    assert (true_lam < 0).all()  # the oracle really has negative curvature
    true_g = critic.gradient(obs, act).norm(dim=-1)
    cfg = GDCConfig(c=1.0, delta=0.0, lanczos_steps=max(d, 1))
    est = geometric_risk(critic, obs, act, cfg)
    assert est.method == "exact"
    torch.testing.assert_close(est.lambda_min, true_lam, rtol=0, atol=1e-10)
    torch.testing.assert_close(est.grad_norm, true_g, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(est.kappa, true_g - true_lam, rtol=1e-12, atol=1e-10)
    # Lanczos with m >= d is exact as well
    lan = geometric_risk(critic, obs, act, cfg.replace(curvature_method="lanczos"))
    assert lan.method == "lanczos"
    torch.testing.assert_close(lan.lambda_min, true_lam, rtol=0, atol=1e-9)


def test_dimension_17_auto_uses_lanczos_and_short_runs_bound_from_above():
    d = 17
    critic = Quadratic(d, seed=11)
    obs, act = _data(6, 2, d, seed=5)
    true_lam = torch.linalg.eigvalsh(critic.hessian(obs))[:, 0]
    short = geometric_risk(critic, obs, act, GDCConfig(c=1.0, delta=0.0, lanczos_steps=8))
    assert short.method == "lanczos"
    assert torch.all(short.lambda_min >= true_lam - 1e-10)
    assert torch.any(short.lambda_min > true_lam + 1e-3)  # m < d really under-reports
    full = geometric_risk(critic, obs, act, GDCConfig(c=1.0, delta=0.0, lanczos_steps=17))
    assert full.method == "exact"
    torch.testing.assert_close(full.lambda_min, true_lam, rtol=0, atol=1e-10)


@pytest.mark.parametrize("act", [nn.Tanh, nn.SiLU])
@pytest.mark.parametrize("method", ["exact", "lanczos"])
def test_smooth_mlp_matches_per_sample_hessian(act, method):
    d = 4
    critic = smooth_mlp(3, d, act, seed=1)
    obs, a = _data(6, 3, d, seed=2)
    g_true, lam_true = per_sample_oracle(critic, obs, a)
    cfg = GDCConfig(c=0.7, delta=1e-3, lanczos_steps=d, curvature_method=method)
    est = geometric_risk(critic, obs, a, cfg)
    assert est.method == method
    torch.testing.assert_close(est.grad_norm, g_true.norm(dim=-1), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(est.lambda_min, lam_true - 1e-3, rtol=0, atol=1e-9)
    curv = torch.clamp(-(lam_true - 1e-3), min=0)
    torch.testing.assert_close(est.kappa, g_true.norm(dim=-1) + 0.7 * curv, rtol=1e-9, atol=1e-10)


@given(d=st.integers(1, 9), m=st.integers(1, 10), seed=st.integers(0, 1000))
def test_lanczos_risk_bounds_the_exact_risk_from_below(d, m, seed):
    """Ritz value >= lambda_min, so Lanczos kappa <= exact kappa; equal once m >= d."""
    critic = Quadratic(d, seed=seed)
    obs, a = _data(3, 2, d, seed=seed)
    cfg = GDCConfig(c=1.0, delta=0.0, lanczos_steps=m, seed=seed)
    exact = geometric_risk(critic, obs, a, cfg.replace(curvature_method="exact"))
    lan = geometric_risk(critic, obs, a, cfg.replace(curvature_method="lanczos"))
    assert torch.all(lan.lambda_min >= exact.lambda_min - 1e-9)
    assert torch.all(lan.kappa <= exact.kappa + 1e-9)
    if m >= d:
        torch.testing.assert_close(lan.kappa, exact.kappa, rtol=0, atol=1e-9)


def test_tikhonov_shift_moves_lambda_by_delta_only():
    critic = Quadratic(3, seed=0)
    obs, a = _data(4, 2, 3)
    base = geometric_risk(critic, obs, a, GDCConfig(delta=0.0))
    shifted = geometric_risk(critic, obs, a, GDCConfig(delta=0.25))
    torch.testing.assert_close(shifted.lambda_min, base.lambda_min - 0.25, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ invariances
@pytest.mark.parametrize("alpha", [0.1, 3.0, 250.0])
def test_kappa_is_positively_homogeneous_in_the_critic(alpha):
    critic = smooth_mlp(2, 3, nn.Tanh, seed=4)
    obs, a = _data(8, 2, 3, seed=4)
    for cfg in (
        GDCConfig(c=1.3, delta=0.0),
        GDCConfig(c=1.3, delta=0.0, curvature_method="lanczos", lanczos_steps=2),
        GDCConfig(c=1.3, delta=0.0, mollifier="gaussian", eps=0.2, n_samples=8),
    ):
        base = geometric_risk(critic, obs, a, cfg)
        scaled = geometric_risk(lambda s, x: alpha * critic(s, x), obs, a, cfg)
        torch.testing.assert_close(scaled.kappa, alpha * base.kappa, rtol=1e-9, atol=1e-12)


def test_squared_gradient_norm_is_lemma_a1_form():
    critic = Quadratic(2, seed=3)
    obs, a = _data(5, 2, 2)
    l2 = geometric_risk(critic, obs, a, GDCConfig(c=0.0))
    sq = geometric_risk(critic, obs, a, GDCConfig(c=0.0, grad_norm="squared"))
    torch.testing.assert_close(sq.grad_norm, l2.grad_norm**2)
    torch.testing.assert_close(sq.kappa, l2.grad_norm**2)


def test_gradient_only_and_curvature_only_ablations():
    critic = Quadratic(3, seed=5)
    obs, a = _data(5, 2, 3, seed=1)
    full = geometric_risk(critic, obs, a, GDCConfig(c=2.0, delta=0.0))
    g_only = geometric_risk(critic, obs, a, GDCConfig(c=0.0))
    assert g_only.method == "none"
    assert torch.isnan(g_only.lambda_min).all() and (g_only.curvature == 0).all()
    torch.testing.assert_close(g_only.kappa, full.grad_norm)
    h_only = geometric_risk(critic, obs, a, GDCConfig(c=2.0, delta=0.0, use_gradient=False))
    torch.testing.assert_close(h_only.kappa, 2.0 * full.curvature)


def test_per_sample_curvature_weight_tensor():
    critic = Quadratic(2, seed=6)
    obs, a = _data(4, 2, 2, seed=2)
    c = torch.tensor([0.0, 0.5, 1.0, 4.0], dtype=F64)
    est = geometric_risk(critic, obs, a, GDCConfig(c=1.0, delta=0.0), c=c)
    torch.testing.assert_close(est.kappa, est.grad_norm + c * est.curvature)
    zero = geometric_risk(critic, obs, a, GDCConfig(c=1.0), c=0.0)
    assert zero.method == "none"


# ------------------------------------------------------------ autograd hygiene
def test_runs_under_no_grad_and_leaves_parameter_grads_alone():
    critic = smooth_mlp(2, 3, nn.SiLU, seed=7)
    obs, a = _data(6, 2, 3, seed=7)
    a = a.clone().requires_grad_(True)
    cfg = GDCConfig(c=1.0, mollifier="gaussian", eps=0.1, n_samples=4)
    free = geometric_risk(critic, obs, a, cfg)
    with torch.no_grad():
        inside = geometric_risk(critic, obs, a, cfg)
        exact = geometric_risk(critic, obs, a, GDCConfig(c=1.0))
    torch.testing.assert_close(inside.kappa, free.kappa)
    assert all(p.grad is None for p in critic.parameters())
    assert a.grad is None
    for est in (free, inside, exact):
        assert not est.kappa.requires_grad and est.kappa.grad_fn is None
        assert est.kappa.dtype == F64 and est.kappa.shape == (6,)
        assert torch.isfinite(est.kappa).all()


def test_float32_path_agrees_with_float64():
    critic64 = smooth_mlp(2, 3, nn.Tanh, seed=8)
    obs, a = _data(5, 2, 3, seed=8)
    critic32 = smooth_mlp(2, 3, nn.Tanh, seed=8).float()
    for cfg in (
        GDCConfig(c=1.0),
        GDCConfig(c=1.0, curvature_method="lanczos", lanczos_steps=3),
        GDCConfig(c=1.0, mollifier="gaussian", eps=0.2, n_samples=8, lanczos_steps=2),
        GDCConfig(c=1.0, mollifier="gaussian_zero_order", eps=0.2, n_samples=8),
    ):
        e64 = geometric_risk(critic64, obs, a, cfg)
        e32 = geometric_risk(critic32, obs.float(), a.float(), cfg)
        assert e32.kappa.dtype == torch.float32
        torch.testing.assert_close(e32.kappa.double(), e64.kappa, rtol=1e-4, atol=1e-5)


def test_seeded_runs_are_reproducible_and_the_seed_matters():
    critic = smooth_mlp(2, 10, nn.Tanh, seed=9)
    obs, a = _data(6, 2, 10, seed=9)
    cfg = GDCConfig(c=1.0, mollifier="gaussian", eps=0.3, n_samples=4, lanczos_steps=3, seed=5)
    one = geometric_risk(critic, obs, a, cfg)
    two = geometric_risk(critic, obs, a, cfg)
    assert one.method == "lanczos"
    assert torch.equal(one.kappa, two.kappa)
    other = geometric_risk(critic, obs, a, cfg.replace(seed=6))
    assert not torch.equal(one.kappa, other.kappa)


# ------------------------------------------------------------------ bad input
def test_bad_inputs_raise_clear_errors():
    critic = Quadratic(2, seed=0)
    obs, a = _data(3, 2, 2)
    cfg = GDCConfig()
    bad = a.clone()
    bad[1, 0] = torch.nan
    with pytest.raises(ValueError, match="NaN"):
        geometric_risk(critic, obs, bad, cfg)
    with pytest.raises(ValueError, match="actions must have shape"):
        geometric_risk(critic, obs, a[:, 0], cfg)
    with pytest.raises(ValueError, match="obs must have shape"):
        geometric_risk(critic, obs[:2], a, cfg)
    with pytest.raises(ValueError, match=r"returned \(3, 2\)"):
        geometric_risk(lambda s, x: torch.stack([critic(s, x)] * 2, -1), obs, a, cfg)
    with pytest.raises(ValueError, match=r"returned \(1,\)"):
        geometric_risk(lambda s, x: critic(s, x).sum(0, keepdim=True), obs, a, cfg)
    with pytest.raises(ValueError, match="c must"):
        geometric_risk(critic, obs, a, cfg, c=torch.ones(2))
    with pytest.raises(ValueError, match="c must"):
        geometric_risk(critic, obs, a, cfg, c=-1.0)
    with pytest.raises(TypeError, match="GDCConfig"):
        geometric_risk(critic, obs, a, {"c": 1.0})


# -------------------------------------------------------------------- fallback
class NaNWhereFirstObsPositive(nn.Module):
    """A smooth critic that returns NaN for the samples with ``s_0 > 0``."""

    def __init__(self) -> None:
        super().__init__()
        self.inner = smooth_mlp(2, 3, nn.Tanh, seed=10)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.inner(s, a)[:, 0] * torch.sqrt(-s[:, 0])  # sqrt of a negative: NaN


@pytest.mark.parametrize(
    "cfg",
    [
        GDCConfig(c=1.0),
        GDCConfig(c=0.0),
        GDCConfig(c=1.0, curvature_method="lanczos", lanczos_steps=2),
        GDCConfig(c=1.0, mollifier="gaussian", eps=0.1, n_samples=4),
        GDCConfig(c=1.0, mollifier="gaussian_zero_order", eps=0.1, n_samples=4),
    ],
)
def test_nan_critic_samples_fall_back_to_infinite_risk(cfg, caplog):
    critic = NaNWhereFirstObsPositive()
    obs, a = _data(10, 2, 3, seed=12)
    expected = obs[:, 0] > 0
    assert 0 < int(expected.sum()) < 10
    with caplog.at_level(logging.WARNING, logger="gdc_wrappers.core.risk"):
        est = geometric_risk(critic, obs, a, cfg)
    assert isinstance(est, RiskEstimate)
    assert torch.equal(est.fallback, expected)
    assert est.n_fallback == int(expected.sum())
    assert torch.isinf(est.kappa[expected]).all()
    assert not torch.isnan(est.kappa).any()
    assert torch.isfinite(est.kappa[~expected]).all()
    if est.method != "none":
        assert torch.isnan(est.lambda_min[expected]).all()
    assert "fell back" in caplog.text or "non-finite" in caplog.text
    # the healthy samples are unaffected by their NaN neighbours
    clean = geometric_risk(critic, obs[~expected], a[~expected], cfg)
    assert clean.n_fallback == 0
    if cfg.mollifier == "none" and est.method != "lanczos":  # no per-row random draws
        torch.testing.assert_close(est.kappa[~expected], clean.kappa)


def test_a_critic_without_a_gradient_path_to_the_actions_is_reported_once(monkeypatch):
    """A .detach() inside the critic gives kappa = 0 for every sample: warned, not silent."""
    import gdc_wrappers.core.risk as risk_module

    monkeypatch.setattr(risk_module, "_ZERO_WARNING_GIVEN", False)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))

    def detached(s, a):
        return net(torch.cat([s, a.detach()], -1))

    cfg = GDCConfig(mollifier="none")
    obs, actions = torch.randn(6, 2), torch.randn(6, 2)
    with pytest.warns(RuntimeWarning, match="no gradient path to the actions"):
        est = geometric_risk(detached, obs, actions, cfg)
    assert torch.all(est.grad_norm == 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per process: no second warning
        geometric_risk(detached, obs, actions, cfg)
        # and a critic with a gradient path never warns
        monkeypatch.setattr(risk_module, "_ZERO_WARNING_GIVEN", False)
        geometric_risk(lambda s, a: net(torch.cat([s, a], -1)), obs, actions, cfg)


def test_integer_critic_output_is_refused():
    def rounded(s, a):
        return (a.sum(-1) * 10).long()

    with pytest.raises(TypeError, match="floating-point values"):
        geometric_risk(rounded, torch.zeros(3, 1), torch.zeros(3, 2), GDCConfig(mollifier="none"))


@settings(max_examples=300, deadline=None)
@given(
    st.integers(1, 3),
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=9, max_size=9),
    st.floats(1e-6, 1e6),
)
def test_min_eigenvalue_matches_eigvalsh_in_every_dimension(d, entries, scale):
    from gdc_wrappers.core.risk import min_eigenvalue

    m = torch.tensor(entries, dtype=torch.float64)[: d * d].reshape(1, d, d) * (scale / 1e6)
    sym = 0.5 * (m + m.transpose(-1, -2))
    want = torch.linalg.eigvalsh(sym)[:, 0]
    got = min_eigenvalue(sym)
    tol = 1e-12 * (1.0 + float(torch.linalg.matrix_norm(sym)))
    assert abs(float(got - want)) <= tol, (sym, got, want)
