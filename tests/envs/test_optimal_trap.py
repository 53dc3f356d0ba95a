"""GDC/OptimalTrap-v0: API conformance, invariants, bad input and the scripted trade-off."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

import gdc_envs
from gdc_envs import OptimalTrapEnv
from gdc_envs.policies import detour_policy, edge_policy

ENV_ID = "GDC/OptimalTrap-v0"


def rollout(env: gym.Env, policy, seed: int) -> tuple[float, dict, int]:
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return total, info, steps


def episode_stats(make_policy, risk: float, seeds: range) -> tuple[float, float, float]:
    env = gym.make(ENV_ID, risk=risk)
    returns, successes, crashes = [], 0, 0
    for seed in seeds:
        total, info, _ = rollout(env, make_policy(env), seed)
        returns.append(total)
        successes += info["success"]
        crashes += info["crashed"]
    n = len(seeds)
    return float(np.mean(returns)), successes / n, crashes / n


def test_check_env_passes_on_unwrapped():
    check_env(gym.make(ENV_ID).unwrapped, skip_render_check=False)
    check_env(gym.make(ENV_ID, risk=0.0, render_mode="rgb_array").unwrapped)


def test_registration_sets_time_limit():
    env = gym.make(ENV_ID)
    assert env.spec is not None and env.spec.max_episode_steps == 200
    _, info, steps = rollout(env, lambda obs: np.zeros(2, dtype=np.float32), seed=0)
    assert steps == 200 and not info["success"] and not info["crashed"]


def test_register_envs_is_idempotent():
    before = {k: v for k, v in gym.registry.items() if k.startswith("GDC/")}
    gdc_envs.register_envs()
    gdc_envs.register_envs()
    after = {k: v for k, v in gym.registry.items() if k.startswith("GDC/")}
    assert before.keys() == after.keys() == set(gdc_envs.ENV_IDS)
    assert all(before[k] is after[k] for k in before)


def test_seeded_determinism_across_two_environments():
    env_a, env_b = gym.make(ENV_ID), gym.make(ENV_ID)
    actions = np.random.default_rng(3).uniform(-1, 1, size=(60, 2)).astype(np.float32)
    obs_a, _ = env_a.reset(seed=42)
    obs_b, _ = env_b.reset(seed=42)
    np.testing.assert_array_equal(obs_a, obs_b)
    for a in actions:
        out_a, out_b = env_a.step(a), env_b.step(a)
        np.testing.assert_array_equal(out_a[0], out_b[0])
        assert out_a[1:4] == out_b[1:4]
        if out_a[2] or out_a[3]:
            break
    # A different seed gives a different start (uniform jitter).
    obs_c, _ = env_a.reset(seed=43)
    assert not np.array_equal(obs_a, obs_c)


@pytest.mark.parametrize(
    "bad",
    [
        np.array([np.nan, 0.0], dtype=np.float32),
        np.array([0.0, np.inf]),
        np.array([-np.inf, 0.0]),
        np.zeros(3, dtype=np.float32),
        np.zeros((1, 2), dtype=np.float32),
        [0.1],
        "left",
    ],
)
def test_bad_actions_raise_value_error_naming_the_value(bad):
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_out_of_range_actions_are_clipped():
    env_a, env_b = OptimalTrapEnv(), OptimalTrapEnv()
    env_a.reset(seed=5)
    env_b.reset(seed=5)
    obs_a = env_a.step(np.array([7.0, -3.0], dtype=np.float32))[0]
    obs_b = env_b.step(np.array([1.0, -1.0], dtype=np.float32))[0]
    np.testing.assert_array_equal(obs_a, obs_b)
    # Integer and list actions follow the same rule.
    env_b.reset(seed=5)
    np.testing.assert_array_equal(env_b.step([3, -2])[0], obs_a)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"risk": -1.0},
        {"risk": float("nan")},
        {"max_speed": 0.0},
        {"goal_radius": -0.1},
        {"trap_lower": (0.5, -1.0), "trap_upper": (0.0, -0.6)},
        {"start": (0.0, -0.8)},
        {"goal": (2.0, 0.0)},
        {"render_mode": "human"},
    ],
)
def test_bad_constructor_arguments_raise(kwargs):
    with pytest.raises(ValueError):
        OptimalTrapEnv(**kwargs)


@given(
    seed=st.integers(0, 2**16),
    risk=st.floats(0.0, 3.0),
    actions=st.lists(
        st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=1, max_size=80
    ),
)
def test_random_action_sequences_keep_invariants(seed, risk, actions):
    env = OptimalTrapEnv(risk=risk)
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs) and info["cost"] == 0.0
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(np.asarray(a, dtype=np.float32))
        assert env.observation_space.contains(obs)
        assert np.isfinite(reward)
        assert info["cost"] in (0.0, 1.0)
        assert (info["cost"] == 1.0) == info["crashed"]
        assert terminated == (info["crashed"] or info["success"])
        assert not (info["crashed"] and info["success"])
        assert not truncated
        if not info["crashed"]:
            # A step that does not meet the closed zone ends strictly outside it.
            assert info["signed_distance"] > 0.0
        if info["success"]:
            assert info["distance_to_goal"] <= env.goal_radius
        if terminated:
            break


def test_edge_path_is_the_tempting_one_without_noise():
    seeds = range(50)
    edge_return, edge_success, _ = episode_stats(edge_policy, risk=0.0, seeds=seeds)
    detour_return, detour_success, _ = episode_stats(detour_policy, risk=0.0, seeds=seeds)
    assert edge_success == detour_success == 1.0
    assert edge_return > detour_return + 1.0


def test_edge_path_fails_often_and_detour_almost_never_at_default_risk():
    seeds = range(200)
    _, edge_success, edge_crash = episode_stats(edge_policy, risk=1.0, seeds=seeds)
    _, detour_success, detour_crash = episode_stats(detour_policy, risk=1.0, seeds=seeds)
    assert edge_crash >= 0.5 and edge_success <= 0.5
    assert detour_success >= 0.99 and detour_crash <= 0.01


def test_edge_failure_grows_with_risk():
    seeds = range(100)
    crash = [episode_stats(edge_policy, risk=r, seeds=seeds)[2] for r in (0.0, 0.5, 1.0, 2.0)]
    assert crash[0] == 0.0
    assert all(a <= b for a, b in itertools.pairwise(crash))
    assert crash[-1] > crash[1]


def test_crash_gives_cost_penalty_and_termination():
    env = OptimalTrapEnv(risk=0.0)
    env.reset(seed=0, options={"start": (0.0, -0.55)})
    obs, reward, terminated, truncated, info = env.step(np.array([0.0, -1.0], dtype=np.float32))
    assert terminated and not truncated
    assert info["cost"] == 1.0 and info["crashed"] and not info["success"]
    assert reward < -env.crash_penalty + 1.0


def test_corner_cutting_step_counts_as_crossing():
    env = OptimalTrapEnv(risk=0.0, max_speed=0.2)
    lo, hi = env.trap_lower, env.trap_upper
    # Start just outside the top-left corner, step diagonally across it.
    env.reset(options={"start": (lo[0] - 0.05, hi[1] - 0.02)})
    start = env._pos.copy()
    _, _, terminated, _, info = env.step(np.array([1.0, 0.2], dtype=np.float32))
    # Both end points lie outside the zone; only the segment between them meets it.
    assert env.signed_distance(start) > 0 and info["signed_distance"] > 0
    assert terminated and info["crashed"]


def test_reset_option_start_is_validated():
    env = OptimalTrapEnv()
    with pytest.raises(ValueError, match="start"):
        env.reset(options={"start": (np.nan, 0.0)})
    with pytest.raises(ValueError, match="start"):
        env.reset(options={"start": (0.0, 0.0, 0.0)})


def test_render_rgb_array_and_overlay():
    env = OptimalTrapEnv(render_mode="rgb_array", render_size=64)
    env.reset(seed=0)
    env.step(np.array([1.0, 1.0], dtype=np.float32))
    plain = env.render()
    assert plain.shape == (64, 64, 3) and plain.dtype == np.uint8
    env.set_overlay(lambda X, Y: X + Y)
    heat = env.render()
    assert heat.shape == plain.shape and not np.array_equal(heat, plain)
    X, Y = env.arena_grid()
    env.set_overlay(np.hypot(X, Y))
    assert env.render().shape == (64, 64, 3)
    env.set_overlay(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="shape"):
        env.render()
    env.set_overlay(None)
    np.testing.assert_array_equal(env.render(), plain)


def test_signed_distance_matches_info():
    env = OptimalTrapEnv(risk=0.5)
    env.reset(seed=1)
    for _ in range(20):
        obs, _, terminated, _, info = env.step(env.action_space.sample())
        assert info["signed_distance"] == pytest.approx(float(env.signed_distance(env._pos)))
        if terminated:
            break
