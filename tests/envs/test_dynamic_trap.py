"""GDC/DynamicOptimalTrap-v0: the moving death zone and what it reports."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

from gdc_envs import DynamicOptimalTrapEnv

ENV_ID = "GDC/DynamicOptimalTrap-v0"


def boundary_track(env: DynamicOptimalTrapEnv, seed: int, steps: int) -> np.ndarray:
    env.reset(seed=seed, options={"start": (-0.95, 0.9)})
    offsets = []
    for _ in range(steps):
        _, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
        offsets.append(info["boundary_offset"][1])
        assert not terminated
    return np.asarray(offsets)


@pytest.mark.parametrize("pattern", ["sine", "random"])
def test_check_env_passes(pattern):
    check_env(gym.make(ENV_ID, pattern=pattern).unwrapped)


@given(
    seed=st.integers(0, 2**16),
    pattern=st.sampled_from(["sine", "random"]),
    v_max=st.floats(0.0, 0.05),
    amplitude=st.floats(0.0, 0.3),
)
def test_boundary_speed_and_range_are_bounded(seed, pattern, v_max, amplitude):
    env = DynamicOptimalTrapEnv(pattern=pattern, v_max=v_max, amplitude=amplitude, risk=0.0)
    obs, info = env.reset(seed=seed, options={"start": (-0.95, 0.9)})
    previous = info["boundary_offset"].copy()
    for _ in range(60):
        obs, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        offset, velocity = info["boundary_offset"], info["boundary_velocity"]
        assert info["boundary_speed"] <= v_max + 1e-12
        assert abs(offset[1]) <= amplitude + 1e-12
        np.testing.assert_allclose(offset - previous, velocity, atol=1e-12)
        assert obs[3] == pytest.approx(offset[1], abs=1e-6)
        previous = offset.copy()


def test_sine_pattern_is_deterministic_and_random_pattern_is_seeded():
    sine = DynamicOptimalTrapEnv(pattern="sine")
    np.testing.assert_array_equal(boundary_track(sine, 0, 50), boundary_track(sine, 99, 50))
    rand = DynamicOptimalTrapEnv(pattern="random")
    a, b = boundary_track(rand, 7, 50), boundary_track(rand, 7, 50)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, boundary_track(rand, 8, 50))


def test_sine_pattern_reaches_its_top_speed():
    env = DynamicOptimalTrapEnv(pattern="sine", v_max=0.02, amplitude=0.25)
    speeds = np.abs(np.diff(np.concatenate([[0.0], boundary_track(env, 0, 150)])))
    assert speeds.max() == pytest.approx(0.02, rel=1e-3)


def test_rising_zone_catches_a_resting_agent():
    env = DynamicOptimalTrapEnv(pattern="sine", risk=0.0, amplitude=0.25, v_max=0.02)
    env.reset(seed=0, options={"start": (0.0, -0.5)})
    for _ in range(100):
        _, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
        if terminated:
            break
    assert terminated and info["crashed"] and info["cost"] == 1.0
    assert info["boundary_offset"][1] >= 0.1 - 1e-9


@pytest.mark.parametrize(
    "kwargs",
    [{"pattern": "zigzag"}, {"amplitude": 1.5}, {"v_max": -0.1}, {"accel_scale": float("nan")}],
)
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError):
        DynamicOptimalTrapEnv(**kwargs)


def test_render_shows_the_moving_zone():
    env = DynamicOptimalTrapEnv(render_mode="rgb_array", render_size=64, risk=0.0)
    env.reset(seed=0, options={"start": (-0.95, 0.9)})
    first = env.render()
    for _ in range(30):
        env.step(np.zeros(2, dtype=np.float32))
    assert not np.array_equal(first, env.render())
