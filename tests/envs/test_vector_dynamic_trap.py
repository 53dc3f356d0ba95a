"""The natively batched DynamicOptimalTrapVectorEnv against the single environment."""

from __future__ import annotations

from copy import deepcopy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import (
    check_reset_options,
    check_reset_return_type,
    check_reset_seed_determinism,
    data_equivalence,
)
from gymnasium.utils.passive_env_checker import data_shares_objects
from gymnasium.vector import AutoresetMode
from hypothesis import given
from hypothesis import strategies as st

from gdc_envs.dynamic_trap import _fold
from gdc_envs.dynamic_vector import DynamicOptimalTrapVectorEnv
from gdc_envs.policies import detour_policy, edge_policy

ENV_ID = "GDC/DynamicOptimalTrap-v0"
ZERO = np.zeros((4, 2), dtype=np.float32)


def assert_step_matches(got, want, i: int) -> None:
    """Sub-environment ``i`` of a vector step ``got`` equals the single-env step ``want``."""
    obs, reward, terminated, truncated, info = got
    w_obs, w_reward, w_terminated, w_truncated, w_info = want
    np.testing.assert_allclose(obs[i], w_obs, rtol=0, atol=1e-6)
    assert reward[i] == pytest.approx(w_reward, rel=1e-9, abs=1e-9)
    assert (terminated[i], truncated[i]) == (w_terminated, w_truncated)
    assert info.keys() == w_info.keys()
    for key, value in w_info.items():
        if isinstance(value, bool | np.bool_):
            assert info[key][i] == value, key
        else:
            np.testing.assert_allclose(info[key][i], value, rtol=1e-9, atol=1e-12, err_msg=key)


def test_make_vec_defaults_to_the_native_batch():
    envs = gym.make_vec(ENV_ID, num_envs=3, pattern="random", v_max=0.02)
    assert isinstance(envs, DynamicOptimalTrapVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.max_episode_steps == 200 and envs.template.v_max == 0.02
    single = gym.make(ENV_ID)
    assert envs.single_observation_space == single.observation_space
    assert envs.observation_space.shape == (3, 4) and envs.action_space.shape == (3, 2)
    sync = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync")
    assert not isinstance(sync, DynamicOptimalTrapVectorEnv)


@pytest.mark.parametrize("start_jitter", [0.0, 0.02])
def test_noise_free_sine_matches_single_envs_step_for_step(start_jitter):
    """With ``risk=0`` the sine pattern is deterministic: the batch equals n single envs.

    The four sub-environments end in different ways (goal, crash, time limit),
    so the comparison runs across several next-step autoresets. With a start
    jitter the single envs are placed where the batch drew its starts.
    """
    n, horizon, kwargs = 4, 60, {"risk": 0.0, "pattern": "sine", "start_jitter": start_jitter}
    envs = gym.make_vec(ENV_ID, num_envs=n, max_episode_steps=horizon, **kwargs)
    singles = [gym.make(ENV_ID, max_episode_steps=horizon, **kwargs) for _ in range(n)]
    policies = [detour_policy(singles[0]), edge_policy(singles[0])]

    def single_reset(i: int):
        options = {"start": envs.unwrapped._pos[i].copy()} if start_jitter else None
        return singles[i].reset(seed=i, options=options)

    obs, info = envs.reset(seed=0)
    for i in range(n):
        w_obs, w_info = single_reset(i)
        assert_step_matches(
            (obs, np.zeros(n), [False] * n, [False] * n, info),
            (w_obs, 0.0, False, False, w_info),
            i,
        )
    done = np.zeros(n, dtype=bool)
    ends = {"success": 0, "crashed": 0, "truncated": 0}
    for _ in range(260):
        for i in np.flatnonzero(done[:2]):
            policies[i].reset()
        # 0: the detour (goal), 1: the edge, 2: straight into the zone (crash), 3: rest (time limit).
        actions = np.stack([policies[0](obs[0]), policies[1](obs[1]), (1.0, 0.0), (0.0, 0.0)])
        step = envs.step(actions.astype(np.float32))
        for i in range(n):
            if done[i]:
                w_obs, w_info = single_reset(i)
                want = (w_obs, 0.0, False, False, w_info)
            else:
                want = singles[i].step(actions[i].astype(np.float32))
            assert_step_matches(step, want, i)
        obs, _, terminated, truncated, info = step
        done = terminated | truncated
        ends["success"] += int(info["success"].sum())
        ends["crashed"] += int(info["crashed"].sum())
        ends["truncated"] += int(truncated.sum())
    assert min(ends.values()) >= 2, ends  # every kind of episode end, and its autoreset


@given(
    seed=st.integers(0, 2**16),
    v_max=st.floats(0.0, 0.05),
    amplitude=st.floats(0.0, 0.3),
    accel_scale=st.floats(0.0, 2.0),
)
def test_random_offsets_stay_in_range_with_bounded_speed(seed, v_max, amplitude, accel_scale):
    envs = DynamicOptimalTrapVectorEnv(
        num_envs=4,
        max_episode_steps=15,
        pattern="random",
        risk=0.0,
        v_max=v_max,
        amplitude=amplitude,
        accel_scale=accel_scale,
    )
    obs, info = envs.reset(seed=seed)
    previous, restarted = info["boundary_offset"], np.ones(4, dtype=bool)
    done, restarts = np.zeros(4, dtype=bool), 0
    for _ in range(40):
        offset = info["boundary_offset"]
        assert np.all(np.abs(offset[:, 1]) <= amplitude + 1e-12)
        assert np.all(info["boundary_speed"] <= v_max + 1e-12)
        np.testing.assert_array_equal(info["v_max"], v_max)
        np.testing.assert_array_equal(offset[:, 0], 0.0)
        np.testing.assert_allclose(obs[:, 3], offset[:, 1], atol=1e-6)
        moved = ~restarted
        np.testing.assert_allclose(
            (offset - previous)[moved], info["boundary_velocity"][moved], atol=1e-12
        )
        np.testing.assert_array_equal(info["boundary_velocity"][restarted], 0.0)
        previous = offset
        obs, _, terminated, truncated, info = envs.step(ZERO)
        restarted, done = done, terminated | truncated  # next-step autoreset
        restarts += int(restarted.sum())
        assert not terminated.any()  # the resting agent is left of the zone
    assert restarts == 8  # the time limit restarted every walk twice


@given(
    b=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=8),
    amplitude=st.sampled_from([0.0, 1e-3, 0.25, 0.3]),
)
def test_batched_fold_agrees_with_the_scalar_fold(b, amplitude):
    folded, direction = _fold(np.array(b), amplitude)
    for k, value in enumerate(b):
        assert (folded[k], direction[k]) == _fold(value, amplitude)
        assert abs(folded[k]) <= amplitude


def test_random_pattern_is_seeded_and_follows_the_single_env_in_distribution():
    def offsets(seed: int) -> np.ndarray:
        envs = DynamicOptimalTrapVectorEnv(num_envs=200, pattern="random", risk=0.0)
        envs.reset(seed=seed)
        return np.stack(
            [envs.step(np.zeros((200, 2)))[4]["boundary_offset"][:, 1] for _ in range(30)]
        )

    a = offsets(3)
    np.testing.assert_array_equal(a, offsets(3))
    assert not np.array_equal(a, offsets(4))
    single = gym.make(ENV_ID, pattern="random", risk=0.0).unwrapped
    tracks = []
    for seed in range(200):
        single.reset(seed=seed)
        tracks.append([single.step(np.zeros(2))[4]["boundary_offset"][1] for _ in range(30)])
    # Uniform start in [-0.25, 0.25]: spread sd 0.144; 200 tracks put the sd of a mean near 0.01.
    assert abs(np.abs(a).mean() - np.abs(tracks).mean()) < 0.03
    assert abs(np.abs(np.diff(a, axis=0)).mean() - np.abs(np.diff(tracks, axis=1)).mean()) < 2e-3


@pytest.mark.parametrize("pattern", ["sine", "random"])
def test_env_checker_style_checks(pattern):
    envs = gym.make_vec(ENV_ID, num_envs=3, pattern=pattern, max_episode_steps=20)
    # Gymnasium's checks that take a vector env as they take a single one.
    check_reset_seed_determinism(envs)
    check_reset_options(envs)
    check_reset_return_type(envs)
    # Step determinism, spaces, info layout and fresh data, over several autoresets.
    single_info = gym.make(ENV_ID, pattern=pattern).reset(seed=0)[1]
    runs, calls = [], []
    for _ in range(2):
        envs.action_space.seed(5)
        obs, info = envs.reset(seed=5)
        run = [deepcopy((obs, info))]
        calls.append((obs, info))
        for _ in range(45):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            assert obs in envs.observation_space and obs.dtype == np.float32
            assert reward.shape == terminated.shape == truncated.shape == (3,)
            assert terminated.dtype == truncated.dtype == np.bool_
            assert info.keys() == single_info.keys()
            for key, value in single_info.items():
                assert info[key].shape == (3, *np.shape(value)), key
            run.append(deepcopy((obs, reward, terminated, truncated, info)))
            calls.append((obs, info))
        runs.append(run)
    assert data_equivalence(runs[0], runs[1], exact=True)
    for j, first in enumerate(calls[:46]):
        for second in calls[j + 1 : j + 4]:
            assert not data_shares_objects(first, second)
    envs.close()


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((2, 2)), "shape"),
        (np.zeros(8), "shape"),
        (np.array([[0.0, np.nan]] * 4), "finite"),
        (np.array([[np.inf, 0.0]] * 4), "finite"),
        ([["left", "up"]] * 4, "numeric"),
    ],
)
def test_bad_actions_raise_naming_the_value(bad, message):
    envs = DynamicOptimalTrapVectorEnv(num_envs=4)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=message) as err:
        envs.step(bad)
    assert repr(bad) in str(err.value)


def test_out_of_range_actions_are_clipped():
    a, b = DynamicOptimalTrapVectorEnv(num_envs=4), DynamicOptimalTrapVectorEnv(num_envs=4)
    a.reset(seed=1), b.reset(seed=1)
    big = np.tile(np.array([[7.0, -3.0]], dtype=np.float32), (4, 1))
    np.testing.assert_array_equal(a.step(big)[0], b.step(np.clip(big, -1, 1))[0])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_envs": 0},
        {"num_envs": 2.5},
        {"num_envs": True},
        {"max_episode_steps": 0},
        {"render_mode": "rgb_array"},
        {"pattern": "zigzag"},
        {"amplitude": 1.5},
        {"v_max": -0.1},
    ],
)
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError):
        DynamicOptimalTrapVectorEnv(**kwargs)
