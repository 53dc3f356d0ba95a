"""The engine's training loop on the trap's vector env: storage, failures, bad input."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch

import gdc_envs  # noqa: F401
from gdc_wrappers.batched import BatchedTrainer
from gdc_wrappers.config import GDCConfig

SMALL = {"net_arch": [16, 16], "batch_size": 32, "learning_starts": 50, "buffer_size": 1000}


def _envs(n):
    return gym.make_vec("GDC/OptimalTrap-v0", num_envs=n)


def test_mismatched_seeds_and_unknown_algorithm_fail_before_any_work():
    envs = _envs(2)
    with pytest.raises(ValueError, match="num_envs=2, received 3 seeds"):
        BatchedTrainer(envs, [0, 1, 2])
    with pytest.raises(ValueError, match="algorithm must be one of"):
        BatchedTrainer(envs, [0, 1], algorithm="ppo")
    with pytest.raises(ValueError, match="horizontal=True"):
        BatchedTrainer(
            envs,
            [0, 1],
            algorithm="gdc",
            gdc_config=GDCConfig(horizontal=True, eps_scale="absolute"),
        )
    with pytest.raises(ValueError, match="feature_std"):
        BatchedTrainer(envs, [0, 1], algorithm="gdc", gdc_config=GDCConfig(eps_scale="feature_std"))


def test_gdc_run_stores_transitions_and_trains_every_seed():
    trainer = BatchedTrainer(
        _envs(2),
        [3, 4],
        algorithm="gdc",
        gdc_config=GDCConfig.preset("softplus", warmup_steps=20),
        **SMALL,
    )
    before = trainer.engine.actor_mu.weights[0].detach().clone()
    result = trainer.learn(300)
    assert result.failures == []
    replay = trainer.replay
    # 300 steps minus the NEXT_STEP reset steps after each finished episode
    for s in range(2):
        assert replay.size[s] == 300 - len(result.episode_returns[s])
    assert torch.all(replay.actions.abs() <= 1.0)
    changed = (trainer.engine.actor_mu.weights[0].detach() != before).flatten(1).any(1)
    assert changed.all()
    for ctrl in trainer.engine.controllers:
        assert ctrl.n_updates == 300 - 50


def _independent_envs(n):
    # Separate single envs (the trap's numpy-batched one is as independent per sub-env).
    return gym.vector.SyncVectorEnv([lambda: gym.make("GDC/OptimalTrap-v0")] * n)


def test_a_diverging_seed_is_reported_and_the_others_continue():
    trainer = BatchedTrainer(_independent_envs(2), [5, 6], **SMALL)
    with torch.no_grad():
        trainer.engine.critic.weights[0][0].fill_(float("nan"))  # seed 0's first critic
    reference = BatchedTrainer(_independent_envs(2), [5, 6], **SMALL)
    result = trainer.learn(80)
    ref = reference.learn(80)
    assert [f.seed_index for f in result.failures] == [0]
    assert result.failures[0].step == 50 and "non-finite" in result.failures[0].reason
    assert ref.failures == []
    for mine, theirs in zip(
        trainer.engine.parameters(), reference.engine.parameters(), strict=True
    ):
        members = mine.shape[0] // 2
        assert torch.equal(mine[members:], theirs[members:])  # seed 1 untouched by seed 0


def test_sac_lagrangian_run_trains_costs_and_moves_every_multiplier():
    envs = _envs(2)
    trainer = BatchedTrainer(
        envs,
        [7, 8],
        algorithm="sac-lag",
        lagrangian={"cost_limit": 0.0, "lagrange_lr": 0.05},
        **SMALL,
    )
    # the budget's episode length is the trap's time limit
    assert trainer.engine.episode_length == envs.spec.max_episode_steps
    result = trainer.learn(200)
    assert result.failures == []
    stats = [trainer.lagrangian_stats(s) for s in range(2)]
    # a zero budget: the multiplier can only rise while the cost estimate is positive
    for s in range(2):
        assert stats[s]["lambda"] != 1.0 and stats[s]["numerical_fallbacks"] == 0.0
    assert trainer.engine.lagrange.steps.tolist() == [150, 150]
    assert BatchedTrainer(_envs(2), [0, 1], **SMALL).lagrangian_stats(0) == {}


def test_settings_of_another_algorithm_are_refused():
    envs = _envs(2)
    with pytest.raises(ValueError, match="lagrangian settings are for algorithm='sac-lag'"):
        BatchedTrainer(envs, [0, 1], lagrangian={"cost_limit": 1.0})
    with pytest.raises(
        ValueError, match="gdc_config, compile_risk, curvature_schedules and next_action are for"
    ):
        BatchedTrainer(envs, [0, 1], algorithm="sac-lag", compile_risk=True)
    with pytest.raises(ValueError, match="pass lagrangian=\\{'episode_length': T\\}"):
        BatchedTrainer(
            gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1", max_episode_steps=None)] * 2),
            [0, 1],
            algorithm="sac-lag",
        )


def test_gdc_dynamic_schedules_reach_the_engine_and_change_the_shaping():
    config = GDCConfig.preset("softplus", warmup_steps=20)
    kw = {**SMALL, "algorithm": "gdc", "gdc_config": config}

    def high(history):
        return torch.full((history.shape[0],), 50.0)

    plain = BatchedTrainer(_envs(2), [3, 4], **kw)
    dynamic = BatchedTrainer(_envs(2), [3, 4], curvature_schedules=[high, high], **kw)
    assert dynamic.engine.curvature_schedules == [high, high]
    plain.learn(120), dynamic.learn(120)
    # a curvature weight of 50 instead of the config's raises every seed's mean kappa
    for s in range(2):
        assert dynamic.gdc_stats(s)["kappa_mean"] > plain.gdc_stats(s)["kappa_mean"]
    with pytest.raises(ValueError, match="one callable per seed \\(2\\)"):
        BatchedTrainer(_envs(2), [3, 4], curvature_schedules=[high], **kw)


def test_hard_target_copies_follow_sb3s_hard_target_sync():
    kw = {**SMALL, "tau": 0.0}
    rare = BatchedTrainer(_envs(2), [1, 2], target_period=10_000, **kw)
    start = [w.detach().clone() for w in rare.engine.critic.weights]
    rare.learn(120)
    # tau = 0 and no copy after the first: the targets are the initial critics
    assert rare.n_syncs == 1
    for w, t in zip(start, rare.engine.critic_target.weights, strict=True):
        assert torch.equal(w, t)
    assert not torch.equal(start[0], rare.engine.critic.weights[0])  # the critics trained
    # SB3's HardTargetSync(period=5) on 31 steps with 10 random ones copies 5 times
    # (gdc_wrappers.sb3.callbacks' doctest): the start, then after 5, 10, 15 and 20 updates
    often = BatchedTrainer(_envs(2), [1, 2], target_period=5, **{**kw, "learning_starts": 10})
    often.learn(31)
    assert often.n_syncs == 5 and often.engine.n_updates == 21
    with pytest.raises(ValueError, match="target_period needs tau=0"):
        BatchedTrainer(_envs(2), [1, 2], target_period=5, **SMALL)
    with pytest.raises(ValueError, match="tau must lie in \\[0, 1\\]"):
        BatchedTrainer(_envs(2), [1, 2], **{**SMALL, "tau": -0.1})
