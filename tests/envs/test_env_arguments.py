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


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"lure_bonus": [1, 2]}, "lure_bonus must be a finite number"),
        ({"noise_scale": "0.1"}, "noise_scale must be a finite number"),
        ({"risk": True}, "risk must be a finite number"),
        ({"max_speed": None}, "max_speed must be a finite number"),
        ({"start": "ab"}, "start must be a finite point"),
        ({"goal": (0.1, "x")}, "goal must be a finite point"),
        ({"lure_shape": ["ramp"]}, "lure_shape must be one of"),
        ({"render_size": 1.5}, "render_size must be an integer"),
    ],
)
def test_mistyped_constructor_arguments_are_one_clear_error(kwargs, named):
    with pytest.raises(ValueError, match=named) as info:
        gym.make("GDC/OptimalTrap-v0", **kwargs)
    assert "\n" not in str(info.value).split(" was raised from")[0]


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [({"amplitude": "0.2"}, "amplitude"), ({"pattern": ["sine"]}, "pattern")],
)
def test_mistyped_dynamic_trap_arguments_are_one_clear_error(kwargs, named):
    with pytest.raises(ValueError, match=f"{named} must be"):
        gym.make("GDC/DynamicOptimalTrap-v0", **kwargs)


@pytest.mark.parametrize("options", ["start", ["start"], 3])
def test_reset_options_that_are_not_a_dict_are_refused(options):
    env = gym.make("GDC/OptimalTrap-v0")
    with pytest.raises(ValueError, match="reset options must be a dict"):
        env.reset(options=options)
    with pytest.raises(ValueError, match=r"options\['start'\]"):
        env.reset(options={"start": "ab"})
