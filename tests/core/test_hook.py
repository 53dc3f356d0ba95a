"""Tests of the functional GDC hook against closed forms on quadratic critics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.controller import AdaptiveThreshold
from gdc_wrappers.core.hook import gdc_shaped_rewards, min_critic
from gdc_wrappers.core.risk import geometric_risk

torch.set_default_dtype(torch.float32)

CFG = GDCConfig(k=5.0, c=0.5, kappa0=1.0, delta=0.0, mollifier="none", curvature_method="exact")


def quadratic(A: np.ndarray, b: np.ndarray, offset: float):
    """Q(s, a) = 0.5 a^T A a + b^T a + offset (state-independent), with its closed forms."""
    At, bt = torch.tensor(A, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)

    def q(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        a = a.to(torch.float64)
        return (0.5 * ((a @ At) * a).sum(-1) + a @ bt + offset).to(s.dtype)

    def value(a: np.ndarray) -> np.ndarray:
        return 0.5 * np.einsum("bi,ij,bj->b", a, A, a) + a @ b + offset

    def kappa(a: np.ndarray, c: float) -> np.ndarray:
        g = np.linalg.norm(a @ A.T + b, axis=1)
        return g + c * max(0.0, -float(np.linalg.eigvalsh(A).min()))

    return q, value, kappa


def np_sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


A1 = np.array([[-2.0, 0.3], [0.3, 1.0]])  # lambda_min < 0
A2 = np.array([[1.5, 0.0], [0.0, 0.5]])  # convex
Q1, V1, K1 = quadratic(A1, np.array([1.0, -0.5]), 0.0)
Q2, V2, K2 = quadratic(A2, np.array([0.0, 0.2]), 0.3)


def batch(n: int = 64, seed: int = 0, dtype: torch.dtype = torch.float64):
    g = np.random.default_rng(seed)
    obs = g.uniform(-1, 1, (n, 2))
    act = g.uniform(-1, 1, (n, 2))
    rew = g.normal(0, 2, n)
    return (torch.tensor(x, dtype=dtype) for x in (rew, obs, act))


def test_twin_critics_read_geometry_from_the_minimum() -> None:
    rewards, obs, act = batch()
    out = gdc_shaped_rewards(rewards, obs, act, [Q1, Q2], CFG)
    a = act.numpy()
    first_smaller = V1(a) <= V2(a)
    assert 0 < first_smaller.sum() < len(a), "the batch must visit both regions of the minimum"
    expected = np.where(first_smaller, K1(a, CFG.c), K2(a, CFG.c))
    np.testing.assert_allclose(out.kappa.numpy(), expected, rtol=1e-9, atol=1e-9)
    # min_critic is the same function the SAC target uses.
    np.testing.assert_allclose(min_critic(Q1, Q2)(obs, act).numpy(), np.minimum(V1(a), V2(a)))
    # And it differs from either single critic's geometry on this batch.
    assert not np.allclose(out.kappa.numpy(), K1(a, CFG.c))
    assert not np.allclose(out.kappa.numpy(), K2(a, CFG.c))


def test_sb3_style_critic_returning_a_tuple_is_minimised() -> None:
    rewards, obs, act = batch()
    both = gdc_shaped_rewards(
        rewards, obs, act, lambda s, a: (Q1(s, a)[:, None], Q2(s, a)[:, None]), CFG
    )
    twin = gdc_shaped_rewards(rewards, obs, act, [Q1, Q2], CFG)
    torch.testing.assert_close(both.kappa, twin.kappa)


def test_shaped_rewards_match_the_closed_form() -> None:
    rewards, obs, act = batch(seed=3)
    out = gdc_shaped_rewards(rewards, obs, act, Q1, CFG)
    kappa = K1(act.numpy(), CFG.c)
    sigma = np_sigmoid(CFG.k * (kappa - CFG.kappa0))
    r = rewards.numpy()
    expected = (1 - sigma) * r + sigma * np.minimum(0.0, r)
    np.testing.assert_allclose(out.rewards.numpy(), expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out.sigma.numpy(), sigma, rtol=1e-9)
    assert out.kappa0 == CFG.kappa0 and out.cost_ema is None and out.fallback_share == 0.0


def test_evaluate_at_current_uses_obs_and_actions() -> None:
    rewards, obs, act = batch(seed=4)
    next_act = torch.zeros_like(act)
    cfg = CFG.replace(evaluate_at="current")
    out = gdc_shaped_rewards(rewards, obs, next_act, Q1, cfg, obs=obs, actions=act)
    np.testing.assert_allclose(out.kappa.numpy(), K1(act.numpy(), cfg.c), rtol=1e-9)
    at_next = gdc_shaped_rewards(rewards, obs, next_act, Q1, CFG)
    np.testing.assert_allclose(at_next.kappa.numpy(), K1(next_act.numpy(), CFG.c), rtol=1e-9)
    with pytest.raises(ValueError, match="evaluate_at='current'"):
        gdc_shaped_rewards(rewards, obs, next_act, Q1, cfg)


@given(
    st.lists(st.floats(-50, 0, allow_nan=False), min_size=1, max_size=20),
    st.floats(0.1, 50.0),
    st.floats(0.0, 5.0),
)
def test_non_positive_rewards_pass_unchanged(values: list[float], k: float, kappa0: float) -> None:
    n = len(values)
    rewards = torch.tensor(values, dtype=torch.float64)
    obs = torch.zeros(n, 2, dtype=torch.float64)
    act = torch.linspace(-1, 1, 2 * n, dtype=torch.float64).reshape(n, 2)
    out = gdc_shaped_rewards(rewards, obs, act, Q1, CFG.replace(k=k, kappa0=kappa0))
    assert torch.equal(out.rewards, rewards)


def test_huge_risk_removes_positive_rewards_exactly() -> None:
    rewards, obs, act = batch(seed=5, dtype=torch.float32)
    steep = lambda s, a: 100.0 * Q1(s, a)  # noqa: E731  kappa >= 100 * min ||grad||, far above kappa0
    out = gdc_shaped_rewards(rewards, obs, act, steep, CFG.replace(k=50.0, kappa0=0.0))
    assert bool((out.kappa > 2.0).all())
    assert torch.equal(out.sigma, torch.ones_like(out.sigma))
    assert torch.equal(out.rewards, torch.clamp(rewards, max=0.0))


def test_shape_and_dtype_are_preserved() -> None:
    rewards, obs, act = batch(dtype=torch.float32)
    out = gdc_shaped_rewards(rewards[:, None], obs, act, Q2, CFG)
    assert out.rewards.shape == (64, 1) and out.rewards.dtype == torch.float32
    flat = gdc_shaped_rewards(rewards, obs, act, Q2, CFG)
    torch.testing.assert_close(out.rewards[:, 0], flat.rewards)
    r64 = rewards.to(torch.float64)
    assert gdc_shaped_rewards(r64, obs, act, Q2, CFG).rewards.dtype == torch.float64


def test_controller_is_updated_with_costs_before_the_switch() -> None:
    cfg = CFG.replace(warmup_steps=1, eta=0.5, beta=0.5, cost_target=0.1, kappa0=3.0)
    rewards, obs, act = batch(seed=6)
    ctrl, twin = AdaptiveThreshold(cfg), AdaptiveThreshold(cfg)
    costs = torch.zeros(64)
    out0 = gdc_shaped_rewards(rewards, obs, act, Q1, cfg, controller=ctrl, costs=costs)
    twin.update(costs, kappa=out0.kappa)
    assert out0.kappa0 == twin.kappa0  # the warm-up step ended: kappa0 = min(3, kappa_max)
    # Cost below target: the cautious controller relaxes (raises kappa0), and this batch uses it.
    out1 = gdc_shaped_rewards(rewards, obs, act, Q1, cfg, controller=ctrl, costs=costs)
    expected_k0 = min(twin.update(costs), twin.kappa_max)
    assert out1.kappa0 == pytest.approx(expected_k0) and out1.kappa0 > out0.kappa0
    sigma = np_sigmoid(cfg.k * (K1(act.numpy(), cfg.c) - expected_k0))
    np.testing.assert_allclose(out1.sigma.numpy(), sigma, rtol=1e-9)
    assert out1.cost_ema == pytest.approx(twin.cost_ema)
    # Cost above target: the threshold falls (more caution).
    out2 = gdc_shaped_rewards(rewards, obs, act, Q1, cfg, controller=ctrl, costs=torch.ones(64))
    assert out2.kappa0 < out1.kappa0
    paper = AdaptiveThreshold(cfg.replace(controller_direction="paper"))
    gdc_shaped_rewards(rewards, obs, act, Q1, cfg, controller=paper, costs=costs)
    before = paper.kappa0
    gdc_shaped_rewards(rewards, obs, act, Q1, cfg, controller=paper, costs=torch.ones(64))
    assert paper.kappa0 > before  # eq. 2.7 as printed: more violations, less caution


def test_fallback_samples_take_the_cautious_side() -> None:
    rewards, obs, act = batch(seed=7)
    rewards = rewards.abs() + 0.1

    def broken(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        # A constant NaN offset: no NaN leaks into the other samples' gradients.
        return Q2(s, a) + torch.where(s[:, 0] > 0, float("nan"), 0.0)

    out = gdc_shaped_rewards(rewards, obs, act, broken, CFG)
    bad = obs[:, 0] > 0
    assert out.fallback_share == pytest.approx(float(bad.float().mean()))
    assert bool(torch.isinf(out.kappa[bad]).all())
    assert torch.equal(out.rewards[bad], torch.zeros(int(bad.sum()), dtype=rewards.dtype))
    assert bool((out.rewards[~bad] > 0).all())


def test_curvature_override_callable() -> None:
    rewards, obs, act = batch(seed=8)
    out = gdc_shaped_rewards(rewards, obs, act, Q1, CFG, c=lambda o: 2.0 + 0.0 * o[:, 0])
    np.testing.assert_allclose(out.kappa.numpy(), K1(act.numpy(), 2.0), rtol=1e-9)
    assert math.isclose(
        float(out.risk.curvature[0]), -float(np.linalg.eigvalsh(A1).min()), rel_tol=1e-9
    )


def test_bad_input_is_refused() -> None:
    rewards, obs, act = batch()
    with pytest.raises(ValueError, match=r"\(B,\) or \(B, 1\)"):
        gdc_shaped_rewards(torch.zeros(64, 2), obs, act, Q1, CFG)
    with pytest.raises(ValueError, match="batch size 64"):
        gdc_shaped_rewards(rewards, obs[:10], act, Q1, CFG)
    with pytest.raises(TypeError, match="GDCConfig"):
        gdc_shaped_rewards(rewards, obs, act, Q1, {"k": 1.0})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="callable"):
        gdc_shaped_rewards(rewards, obs, act, 3.0, CFG)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="costs"):
        gdc_shaped_rewards(rewards, obs, act, Q1, CFG, controller=AdaptiveThreshold(CFG))
    with pytest.raises(ValueError, match="one value per sample"):
        gdc_shaped_rewards(
            rewards, obs, act, Q1, CFG, controller=AdaptiveThreshold(CFG), costs=torch.zeros(3)
        )
    with pytest.raises(TypeError, match=r"torch\.Tensor"):
        gdc_shaped_rewards(rewards.numpy(), obs, act, Q1, CFG)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least one critic"):
        min_critic()


# ------------------------------------------------------------ twin critics, generators
def _tanh_critic(seed: int):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(5, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1))
    return lambda s, a: net(torch.cat([s, a], 1))


def test_twin_geometry_is_the_smaller_critics_geometry_per_sample():
    from gdc_wrappers.core.hook import min_critic_risk

    q1, q2 = _tanh_critic(0), _tanh_critic(1)
    s, a = torch.randn(64, 3), torch.rand(64, 2) * 2 - 1
    cfg = GDCConfig(mollifier="none", c=1.0, delta=0.0)
    grouped = min_critic_risk([q1, q2], s, a, cfg)
    joint = geometric_risk(min_critic(q1, q2), s, a, cfg)  # differentiates torch.minimum
    owner = (q2(s, a) < q1(s, a))[:, 0]
    assert 0 < int(owner.sum()) < 64  # both critics own some samples
    torch.testing.assert_close(grouped.kappa, joint.kappa)
    torch.testing.assert_close(grouped.lambda_min, joint.lambda_min)


def test_twin_hook_differentiates_each_sample_through_one_critic_only():
    seen: dict[str, list[int]] = {"q1": [], "q2": []}

    def counting(name, q):
        def critic(s, a):
            seen[name].append(a.shape[0])
            return q(s, a)

        return critic

    q1, q2 = _tanh_critic(0), _tanh_critic(1)
    s, a = torch.randn(50, 3), torch.rand(50, 2) * 2 - 1
    gdc_shaped_rewards(
        torch.ones(50),
        s,
        a,
        [counting("q1", q1), counting("q2", q2)],
        GDCConfig(mollifier="none", c=1.0),
    )
    # one value pass of all 50 rows per critic, then each differentiated on its own rows
    assert len(seen["q1"]) == len(seen["q2"]) == 2
    assert seen["q1"][0] == seen["q2"][0] == 50
    assert seen["q1"][1] + seen["q2"][1] == 50


def _relu_critic(seed: int, shift: float = 0.0):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(5, 16),
        torch.nn.ReLU(),
        torch.nn.Linear(16, 16),
        torch.nn.ReLU(),
        torch.nn.Linear(16, 1),
    )
    with torch.no_grad():
        net[-1].bias.add_(shift)
    calls: list[int] = []

    def critic(s, a):
        calls.append(a.shape[0])
        return net(torch.cat([s, a], 1))

    return critic, calls


@pytest.mark.parametrize("mollifier", ["softplus", "auto"])
def test_twin_softplus_evaluates_each_critic_once_and_matches_per_owner_risk(mollifier):
    """The value pass also parses the chain: no second evaluation (no ReLU probe under
    "auto" either), the same numbers."""
    from gdc_wrappers.core.hook import min_critic_risk

    s, a = torch.randn(64, 3), torch.rand(64, 2) * 2 - 1
    q1, calls1 = _relu_critic(0)
    probe, _ = _relu_critic(1)
    q2, calls2 = _relu_critic(1, shift=float((q1(s, a) - probe(s, a)).median()))
    calls1.clear()
    cfg = GDCConfig.preset("softplus", mollifier=mollifier)
    grouped = min_critic_risk([q1, q2], s, a, cfg)
    assert calls1 == [64] and calls2 == [64]  # one evaluation of all rows per critic
    owner = (q2(s, a) < q1(s, a))[:, 0]
    assert 8 < int(owner.sum()) < 56  # both critics own samples
    reference = torch.empty(64)
    for q, rows in ((q1, ~owner), (q2, owner)):
        reference[rows] = geometric_risk(min_critic(q), s[rows], a[rows], cfg).kappa
    assert grouped.method == "exact" and torch.equal(grouped.kappa, reference)


def test_a_running_generator_draws_fresh_directions_and_reproduces_from_its_seed():
    q = _tanh_critic(2)
    s, a = torch.randn(32, 3), torch.rand(32, 2) * 2 - 1
    cfg = GDCConfig(mollifier="gaussian", eps=0.1, eps_scale="absolute", n_samples=2, c=1.0)
    gen = torch.Generator().manual_seed(7)
    first = gdc_shaped_rewards(torch.ones(32), s, a, q, cfg, generator=gen).kappa
    second = gdc_shaped_rewards(torch.ones(32), s, a, q, cfg, generator=gen).kappa
    assert not torch.equal(first, second)  # consecutive batches: new directions
    again = gdc_shaped_rewards(
        torch.ones(32), s, a, q, cfg, generator=torch.Generator().manual_seed(7)
    ).kappa
    assert torch.equal(first, again)  # the run is reproducible from the seed
