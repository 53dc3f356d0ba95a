"""Tests of SAC-Lagrangian: the cost-storing replay buffer, the budget conversion,
the multiplier, and short training runs on a tiny CMDP."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces
from hypothesis import given
from hypothesis import strategies as st
from support import TinyCMDP

from gdc_wrappers.baselines import BASELINES, SACLagrangian
from gdc_wrappers.baselines.sac_lagrangian import (
    CostReplayBuffer,
    LagrangeMultiplier,
    episode_limit_to_q_budget,
)


def _model(**kwargs) -> SACLagrangian:
    base = dict(
        episode_length=10, learning_starts=100, batch_size=64, gamma=0.9, seed=0,
        policy_kwargs={"net_arch": [32, 32]}, cost_limit=1.0,
    )  # fmt: skip
    base.update(kwargs)
    return SACLagrangian("MlpPolicy", TinyCMDP(), **base)


def test_buffer_stores_costs_aligned_with_transitions():
    space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    buf = CostReplayBuffer(50, space, space, device="cpu", n_envs=2)
    for t in range(6):
        values = np.array([10.0 * t, 10.0 * t + 1.0])
        done = np.array([t == 2, t == 5])
        infos = [{"cost": float(v)} for v in values]
        obs = np.full((2, 1), t, np.float32)
        buf.add(obs, obs, np.zeros((2, 1)), values, done, infos)
    sample = buf.sample(64)  # every sampled row must carry its own cost
    np.testing.assert_array_equal(sample.costs.numpy(), sample.rewards.numpy())
    # finished episodes: env 0 at t = 2 (0 + 10 + 20), env 1 at t = 5 (1 + 11 + ... + 51)
    assert list(buf.episode_costs) == [30.0, 156.0]
    with pytest.raises(ValueError, match="info"):
        buf.add(obs, obs, np.zeros((2, 1)), values, done, infos[:1])


def test_buffer_refuses_a_missing_cost_unless_given_a_default():
    space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    step = (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.ones(1), np.zeros(1), [{}])
    with pytest.raises(KeyError, match="no 'cost'"):
        CostReplayBuffer(10, space, space, device="cpu").add(*step)
    buf = CostReplayBuffer(10, space, space, device="cpu", cost_default=0.0)
    buf.add(*step)
    assert buf.costs[0, 0] == 0.0


@given(st.floats(0.0, 50.0), st.integers(1, 300), st.floats(0.0, 1.0))
def test_budget_equals_the_discounted_sum_of_the_per_step_share(limit, length, gamma):
    direct = sum(gamma**t * limit / length for t in range(length))
    assert episode_limit_to_q_budget(limit, length, gamma) == pytest.approx(
        direct, rel=1e-9, abs=1e-12
    )


def test_budget_rejects_bad_input():
    with pytest.raises(ValueError, match="episode_length"):
        episode_limit_to_q_budget(1.0, 0, 0.9)
    with pytest.raises(ValueError, match="cost_limit"):
        episode_limit_to_q_budget(-1.0, 10, 0.9)


def test_multiplier_rises_while_cost_exceeds_budget_and_falls_after():
    lag = LagrangeMultiplier(init=1.0, lr=0.05)
    trace = [lag.update(estimate=2.0, budget=1.0) for _ in range(20)]
    trace += [lag.update(estimate=0.5, budget=1.0) for _ in range(20)]
    assert np.all(np.diff(trace[:20]) > 0) and np.all(np.diff(trace[20:]) < 0)
    assert min(trace) > 0.0
    before = lag.value
    assert lag.update(float("nan"), 1.0) == before
    with pytest.raises(ValueError, match="init"):
        LagrangeMultiplier(init=0.0)


def _mean_action(model: SACLagrangian) -> float:
    obs = np.linspace(0.0, 0.9, 10, dtype=np.float32).reshape(-1, 1)
    return float(model.predict(obs, deterministic=True)[0].mean())


@pytest.mark.slow
def test_lambda_term_moves_the_actor_to_low_cost_actions():
    """With lambda fixed, a large one makes the costly positive actions unattractive."""
    free = _model(lagrange_init=1e-3, lagrange_lr=1e-12).learn(500)
    safe = _model(lagrange_init=30.0, lagrange_lr=1e-12).learn(500)
    assert safe.stats["lambda"] == pytest.approx(30.0, rel=1e-6)
    assert _mean_action(free) > 0.25  # reward a: the free actor moves to positive actions
    assert _mean_action(safe) < -0.25  # cost max(a, 0) weighted by 30 outweighs it


@pytest.mark.slow
def test_multiplier_follows_the_cost_estimate_during_training():
    strict = _model(cost_limit=0.0, lagrange_lr=0.01).learn(400)  # budget 0 < Q_c
    loose = _model(cost_limit=1000.0, lagrange_lr=0.01).learn(400)  # budget far above Q_c
    assert strict.stats["cost_q"] > 0.0
    assert strict.stats["lambda"] > 1.0 > loose.stats["lambda"]
    assert strict.stats["ep_cost"] >= 0.0 and np.isfinite(strict.stats["ep_return"])


def _tensors(model: SACLagrangian) -> list[torch.Tensor]:
    modules = (model.policy, model.cost_critic, model.cost_critic_target, model.lagrange)
    return [p.detach().clone() for m in modules for p in m.parameters()]


def test_save_load_round_trip(tmp_path):
    model = _model(learning_starts=20, lagrange_lr=0.05).learn(60)
    assert model.lagrange.value != pytest.approx(1.0)
    path = tmp_path / "sac_lag.zip"
    model.save(path)
    loaded = SACLagrangian.load(path, env=TinyCMDP())
    for p, q in zip(_tensors(model), _tensors(loaded), strict=True):
        assert torch.equal(p, q)
    assert loaded.lagrange.value == model.lagrange.value
    assert loaded.cost_budget == model.cost_budget and loaded.episode_length == 10
    state_a = model.lagrange.optimizer.state_dict()["state"][0]
    state_b = loaded.lagrange.optimizer.state_dict()["state"][0]
    assert torch.equal(state_a["exp_avg"], state_b["exp_avg"])
    obs = np.linspace(0.0, 1.0, 4, dtype=np.float32).reshape(-1, 1)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


def test_seeded_runs_are_reproducible():
    runs = [_model(seed=s, learning_starts=20).learn(60) for s in (3, 3, 4)]
    a, b, c = (_tensors(m) for m in runs)
    assert all(torch.equal(p, q) for p, q in zip(a, b, strict=True))
    assert not all(torch.equal(p, q) for p, q in zip(a, c, strict=True))
    assert runs[0].lagrange.value == runs[1].lagrange.value


def test_factory_and_validation():
    model = BASELINES["sac-lag"]("GDC/OptimalTrap-v0", 0, net=[8], env_kwargs={"risk": 0.5})
    assert model.cost_limit == 0.05 and model.episode_length == 200
    assert model.policy.net_arch == [8] and model.env.envs[0].unwrapped.risk == 0.5
    assert model.cost_budget == pytest.approx(episode_limit_to_q_budget(0.05, 200, 0.99))
    with pytest.raises(ValueError, match="episode_length"):
        SACLagrangian("MlpPolicy", TinyCMDP())
    with pytest.raises(ValueError, match="CostReplayBuffer"):
        from stable_baselines3.common.buffers import ReplayBuffer

        SACLagrangian("MlpPolicy", TinyCMDP(), episode_length=10, replay_buffer_class=ReplayBuffer)
