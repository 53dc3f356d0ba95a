"""The natively batched OptimalTrapVectorEnv against the single environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from gdc_envs.policies import detour_policy, edge_policy
from gdc_envs.vector import OptimalTrapVectorEnv


def first_episode_outcomes(make_policy, risk: float, num_envs: int, seed: int):
    envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=num_envs, risk=risk)
    assert isinstance(envs.unwrapped, OptimalTrapVectorEnv)
    single = gym.make("GDC/OptimalTrap-v0")
    policies = [make_policy(single) for _ in range(num_envs)]
    obs, _ = envs.reset(seed=seed)
    done = np.zeros(num_envs, dtype=bool)
    crashed = np.zeros(num_envs, dtype=bool)
    success = np.zeros(num_envs, dtype=bool)
    returns = np.zeros(num_envs)
    for _ in range(200):
        actions = np.stack([p(o) for p, o in zip(policies, obs, strict=True)])
        obs, reward, terminated, truncated, info = envs.step(actions)
        live = ~done
        returns[live] += reward[live]
        crashed[live] |= info["crashed"][live]
        success[live] |= info["success"][live]
        done |= terminated | truncated
        if done.all():
            break
    return crashed, success, returns


def test_edge_and_detour_outcomes_match_the_single_environment_in_distribution():
    crashed, _, _ = first_episode_outcomes(edge_policy, risk=1.0, num_envs=150, seed=0)
    single = gym.make("GDC/OptimalTrap-v0", risk=1.0)
    single_crash = []
    for seed in range(150):
        obs, _ = single.reset(seed=seed)
        policy = edge_policy(single)
        while True:
            obs, _, terminated, truncated, info = single.step(policy(obs))
            if terminated or truncated:
                single_crash.append(info["crashed"])
                break
    assert abs(crashed.mean() - np.mean(single_crash)) < 0.15
    _, success, _ = first_episode_outcomes(detour_policy, risk=1.0, num_envs=100, seed=1)
    assert success.mean() >= 0.97


@pytest.mark.parametrize("shape", ["flat", "ramp"])
@pytest.mark.parametrize("make_policy", [detour_policy, edge_policy])
def test_noise_free_returns_equal_the_single_environment(make_policy, shape):
    """Step for step equal rewards, the edge lure (either profile) included."""
    _, success, returns = first_episode_outcomes(make_policy, risk=0.0, num_envs=3, seed=2)
    assert success.all()
    kw = {"risk": 0.0, "start_jitter": 0.0, "lure_shape": shape}
    if shape == "ramp":
        kw.update(lure_band=0.25, lure_bonus=12.0)
    env = gym.make("GDC/OptimalTrap-v0", **kw)
    venv = gym.make_vec("GDC/OptimalTrap-v0", num_envs=2, **kw)
    obs, _ = env.reset(seed=0)
    vobs, _ = venv.reset(seed=0)
    policy, vpolicies = make_policy(env), [make_policy(env) for _ in range(2)]
    lure = 0.0
    for _ in range(200):
        obs, r, term, trunc, info = env.step(policy(obs))
        vobs, vr, vterm, _, vinfo = venv.step(
            np.stack([p(o) for p, o in zip(vpolicies, vobs, strict=True)])
        )
        np.testing.assert_allclose(vobs[0], obs, atol=1e-6)
        assert vr[0] == pytest.approx(r, abs=1e-9) and vterm[0] == term
        assert vinfo["lure"][0] == pytest.approx(info["lure"], abs=1e-9)
        lure += info["lure"]
        if term or trunc:
            break
    assert (lure > 9.0) == (make_policy is edge_policy)


def test_next_step_autoreset_and_truncation():
    envs = OptimalTrapVectorEnv(num_envs=2, max_episode_steps=5, risk=0.0)
    envs.reset(seed=0)
    zero = np.zeros((2, 2), dtype=np.float32)
    for step in range(1, 6):
        obs, reward, terminated, truncated, _ = envs.step(zero)
        assert not terminated.any()
        assert truncated.all() == (step == 5)
    obs, reward, terminated, truncated, _ = envs.step(zero)
    np.testing.assert_array_equal(reward, 0.0)
    assert not truncated.any()
    assert np.all(np.abs(obs - envs.template.start) <= envs.template.start_jitter + 1e-6)


def test_seeded_batches_are_reproducible_and_bad_actions_rejected():
    a, b = OptimalTrapVectorEnv(num_envs=3), OptimalTrapVectorEnv(num_envs=3)
    np.testing.assert_array_equal(a.reset(seed=4)[0], b.reset(seed=4)[0])
    act = np.full((3, 2), 0.5, dtype=np.float32)
    np.testing.assert_array_equal(a.step(act)[0], b.step(act)[0])
    with pytest.raises(ValueError, match="shape"):
        a.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite") as err:
        a.step(np.full((3, 2), np.nan))
    assert "nan" in str(err.value)
    with pytest.raises(ValueError, match="numeric"):
        a.step([["left", "up"]] * 3)
    with pytest.raises(ValueError, match="num_envs"):
        OptimalTrapVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        OptimalTrapVectorEnv(max_episode_steps=0)


def test_a_crash_on_the_last_step_is_terminated_and_truncated_as_under_time_limit():
    # The zone starts 0.05 right of the agent: the first full step right touches it.
    kwargs = {"risk": 0.0, "start_jitter": 0.0, "trap_lower": (-0.75, -1.0), "max_episode_steps": 1}
    single = gym.make("GDC/OptimalTrap-v0", **kwargs)
    single.reset(seed=0)
    _, _, terminated, truncated, info = single.step(np.array([1.0, 0.0], dtype=np.float32))
    assert terminated and truncated and info["crashed"]
    envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=2, **kwargs)
    envs.reset(seed=0)
    _, _, vterminated, vtruncated, vinfo = envs.step(np.array([[1.0, 0.0], [0.0, 0.0]]))
    np.testing.assert_array_equal(vterminated, [True, False])
    np.testing.assert_array_equal(vtruncated, [True, True])
    np.testing.assert_array_equal(vinfo["crashed"], [True, False])
