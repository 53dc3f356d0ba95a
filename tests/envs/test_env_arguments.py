"""Bad environment arguments and reset options get one clear error, never NaN observations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gdc_envs  # noqa: F401

IDS = ["GDC/OptimalTrap-v0", "GDC/DynamicOptimalTrap-v0"]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("name", ["start", "goal", "trap_lower", "trap_upper"])
def test_non_finite_points_are_refused(env_id, name):
    with pytest.raises(ValueError, match=f"{name} must be a finite point"):
        gym.make(env_id, **{name: (float("nan"), 0.0)})
    with pytest.raises(ValueError, match=name):
        gym.make(env_id, **{name: (0.0, 0.0, 0.0)})


@pytest.mark.parametrize("env_id", IDS)
def test_unknown_reset_options_are_refused(env_id):
    env = gym.make(env_id)
    with pytest.raises(ValueError, match=r"unknown reset options \['strat'\]"):
        env.reset(seed=0, options={"strat": (0.0, 0.5)})
    venv = gym.make_vec(env_id, num_envs=2)
    with pytest.raises(ValueError, match=r"unknown reset options \['strat'\]"):
        venv.reset(seed=0, options={"strat": (0.0, 0.5)})


@pytest.mark.parametrize("env_id", IDS)
def test_vector_reset_places_the_agents_as_the_single_env_does(env_id):
    venv = gym.make_vec(env_id, num_envs=3)
    obs, _ = venv.reset(seed=0, options={"start": (0.1, 0.5)})
    single_obs, _ = gym.make(env_id).reset(seed=0, options={"start": (0.1, 0.5)})
    np.testing.assert_allclose(obs[:, :2], np.tile(single_obs[:2], (3, 1)))
    rows = np.array([[0.0, 0.5], [0.2, 0.6], [-0.3, 0.9]])
    obs, _ = venv.reset(seed=0, options={"start": rows})
    np.testing.assert_allclose(obs[:, :2], rows, atol=1e-6)
    for bad in ((2.0, 0.0), np.zeros((2, 2)), (np.nan, 0.0)):
        with pytest.raises(ValueError, match=r"options\['start'\]"):
            venv.reset(seed=0, options={"start": bad})


def test_complex_actions_are_refused():
    env = gym.make("GDC/OptimalTrap-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be real"):
        env.step(np.array([0.5 + 1j, 0.0]))
