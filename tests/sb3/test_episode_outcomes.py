"""EpisodeOutcomes: training-episode successes and crashes, read without changing training."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

import gdc_envs  # noqa: F401
from gdc_wrappers.sb3 import EpisodeOutcomes


class _Scripted(gym.Env):
    """Episodes of 3 steps whose end flags follow a fixed pattern (success, crash, none)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    PATTERN = ({"success": True}, {"crashed": True}, {})

    def __init__(self) -> None:
        self.episode, self.t = -1, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        done = self.t == 3
        info = dict(self.PATTERN[self.episode % 3]) if done else {}
        return np.zeros(1, np.float32), 0.0, done, False, info


def _sac(env, seed=0):
    return SAC("MlpPolicy", env, learning_starts=20, policy_kwargs={"net_arch": [8]}, seed=seed)


def test_counts_follow_the_episode_end_flags():
    outcomes = EpisodeOutcomes()
    _sac(_Scripted()).learn(30, callback=outcomes)  # 10 episodes: s, c, -, s, c, -, ...
    assert outcomes.summary() == {
        "episodes": 10,
        "successes": 4,
        "crashes": 3,
        "first_success_step": 3,
    }


def test_no_success_leaves_the_first_step_unset():
    outcomes = EpisodeOutcomes(success_key="never")
    _sac(_Scripted()).learn(9, callback=outcomes)
    assert outcomes.first_success_step is None and outcomes.successes == 0


def test_training_is_unchanged_by_the_callback():
    def trained(callback):
        model = _sac(gym.make("GDC/OptimalTrap-v0"), seed=3)
        model.learn(120, callback=callback)
        return torch.cat([p.detach().flatten() for p in model.policy.parameters()])

    assert torch.equal(trained(None), trained(EpisodeOutcomes()))
