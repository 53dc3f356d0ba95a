"""GDC-Dynamic inside SB3: the buffer's curvature schedule sees [s, s'] and sets c per sample."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.hook import gdc_shaped_rewards
from gdc_wrappers.core.predictor import BoundaryPredictor
from gdc_wrappers.core.schedule import CurvatureSchedule, DynamicRiskSchedule
from gdc_wrappers.sb3 import make_agdc_sac

ENV_ID = "GDC/DynamicOptimalTrap-v0"
CFG = GDCConfig(c=0.5, warmup_steps=3, eta=0.1)
SMALL = {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 32}


def model_with(schedule, n: int = 200):
    model = make_agdc_sac(
        gym.make(ENV_ID, pattern="random"),
        CFG,
        seed=0,
        learning_starts=n,
        replay_buffer_kwargs={"curvature_schedule": schedule},
        **SMALL,
    )
    model.learn(n)
    return model


class Recording:
    """A schedule c = 1 + 100 |b'_y| that remembers the histories it was given."""

    def __init__(self) -> None:
        self.seen: list[torch.Tensor] = []

    def __call__(self, history: torch.Tensor) -> torch.Tensor:
        self.seen.append(history.clone())
        return 1.0 + 100.0 * (history[:, 1, 3] - history[:, 0, 3]).abs()


def test_schedule_gets_obs_and_next_obs_and_sets_c_per_sample():
    schedule = Recording()
    model = model_with(schedule)
    buffer = model.replay_buffer
    np.random.seed(1)  # noqa: NPY002  (SB3 samples with the global generator)
    got = buffer.sample_shaped(32)
    batch, shaped = got.samples, got.shaped
    history = schedule.seen[-1]
    torch.testing.assert_close(history[:, 0], batch.observations)
    torch.testing.assert_close(history[:, 1], batch.next_observations)
    c = schedule(history)
    assert c.std() > 0  # the boundary moved at different speeds across the batch
    # Recompute with an independent controller copy: same c per sample, same kappa.
    again = gdc_shaped_rewards(
        batch.rewards * 0 + 1.0,  # any rewards: kappa does not depend on them
        batch.next_observations,
        got.next_actions,
        model.critic_target,
        buffer.gdc_state.config,
        c=c,
    )
    torch.testing.assert_close(again.kappa, shaped.kappa)
    plain = gdc_shaped_rewards(
        batch.rewards, batch.next_observations, got.next_actions, model.critic_target, CFG
    )
    assert not torch.allclose(plain.kappa, shaped.kappa)


def test_fitted_predictor_schedule_trains_and_rejects_bad_input():
    from gdc_wrappers.lab.runner.boundary_data import collect_boundary_data

    X, y = collect_boundary_data(ENV_ID, 3, history=2, seed=0, env_kwargs={"pattern": "random"})
    predictor = BoundaryPredictor(history=2, seed=0)
    predictor.fit(X, y, epochs=2, seed=0)
    schedule = DynamicRiskSchedule(predictor, CurvatureSchedule(0.5, 1.0, 1.0))
    model = model_with(schedule, n=150)
    model.learn(20, reset_num_timesteps=False)
    assert model.gdc_state.controller.n_updates == model._n_updates > 0
    with pytest.raises(TypeError, match="curvature_schedule"):
        make_agdc_sac(
            gym.make(ENV_ID), CFG, replay_buffer_kwargs={"curvature_schedule": 3}, **SMALL
        )
