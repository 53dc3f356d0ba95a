"""Tests of RecordEpisodeCost on scripted Optimal Trap episodes (single and vector envs)."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import gdc_envs  # noqa: F401  (registers the ids)
from gdc_envs.policies import detour_policy, edge_policy
from gdc_wrappers.wrappers.cost import RecordEpisodeCost
from gdc_wrappers.wrappers.vector import RecordEpisodeCost as VectorRecordEpisodeCost

ENV_ID = "GDC/OptimalTrap-v0"


def _rollout(env: gym.Env, policy: Any, seed: int) -> tuple[list[dict[str, Any]], bool, bool]:
    """Run one episode with a scripted policy; the per-step infos and how it ended."""
    obs, _ = env.reset(seed=seed)
    policy.reset()
    infos = []
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        infos.append(info)
        if terminated or truncated:
            return infos, terminated, truncated


@pytest.mark.parametrize("seed", range(4))
def test_edge_policy_at_high_risk_crashes_once(seed: int) -> None:
    wrapped = RecordEpisodeCost(gym.make(ENV_ID, risk=5.0), steps_per_second=1.0)
    infos, terminated, _ = _rollout(wrapped, edge_policy(wrapped), seed)
    # Independent oracle: the same episode on an unwrapped copy.
    plain = gym.make(ENV_ID, risk=5.0)
    ref, _, _ = _rollout(plain, edge_policy(plain), seed)
    costs = [i["cost"] for i in ref]
    assert terminated and ref[-1]["crashed"]
    assert all("episode_cost" not in i for i in infos[:-1])
    stats = infos[-1]["episode_cost"]
    assert stats["cost"] == 1.0 == sum(costs)
    assert stats["violation"] is True
    assert stats["length"] == len(ref)
    assert stats["violation_steps"] == stats["hazard_steps"] == 1
    assert stats["erl"] == pytest.approx(60.0 / len(ref))


def test_detour_policy_at_low_risk_is_safe() -> None:
    env = RecordEpisodeCost(gym.make(ENV_ID, risk=1.0))
    infos, terminated, _ = _rollout(env, detour_policy(env), seed=0)
    stats = infos[-1]["episode_cost"]
    assert terminated and infos[-1]["success"]
    assert stats == {
        "cost": 0.0,
        "violation": False,
        "erl": 0.0,
        "length": len(infos),
        "violation_steps": 0,
        "hazard_steps": 0,
    }


def test_truncated_episode_and_queues() -> None:
    env = RecordEpisodeCost(gym.make(ENV_ID, risk=0.0), buffer_length=2)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(200):
            _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
            if terminated or truncated:
                break
        assert truncated and not terminated
        assert info["episode_cost"]["length"] == 200
    assert env.episode_count == 3
    assert list(env.length_queue) == [200, 200]  # buffer_length=2 keeps the last two
    assert list(env.cost_queue) == [0.0, 0.0]
    assert list(env.violation_queue) == [False, False]


def test_hazard_fn_and_time_unit() -> None:
    def near_edge(info: dict[str, Any]) -> bool:
        return info["signed_distance"] < 0.1

    env = RecordEpisodeCost(gym.make(ENV_ID, risk=1.0), hazard_fn=near_edge)
    assert env.steps_per_second == 30.0  # the env's render_fps
    infos, _, _ = _rollout(env, edge_policy(env), seed=0)
    n_near = sum(near_edge(i) for i in infos)
    stats = infos[-1]["episode_cost"]
    assert 0 < n_near < len(infos)
    assert stats["hazard_steps"] == n_near
    assert stats["erl"] == pytest.approx(60.0 * 30.0 * n_near / len(infos))


def test_reset_mid_episode_starts_a_fresh_count() -> None:
    env = RecordEpisodeCost(gym.make(ENV_ID, risk=0.0), steps_per_second=2.0)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2, dtype=np.float32))
    obs, _ = env.reset(seed=1)
    action = np.array([1.0, -1.0], dtype=np.float32)  # straight into the trap
    n = 0
    while True:
        n += 1
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["episode_cost"]["length"] == n
    assert info["episode_cost"]["erl"] == pytest.approx(60.0 * 2.0 / n)


def test_default_steps_per_second_without_render_fps() -> None:
    env = gym.make(ENV_ID).unwrapped
    env.metadata = {"render_modes": []}
    assert RecordEpisodeCost(env).steps_per_second == 1.0


def test_bad_arguments_and_missing_cost() -> None:
    with pytest.raises(ValueError, match="steps_per_second"):
        RecordEpisodeCost(gym.make(ENV_ID), steps_per_second=0.0)
    with pytest.raises(ValueError, match="buffer_length"):
        RecordEpisodeCost(gym.make(ENV_ID), buffer_length=0)
    with pytest.raises(TypeError, match="hazard_fn"):
        RecordEpisodeCost(gym.make(ENV_ID), hazard_fn=3)  # type: ignore[arg-type]
    env = RecordEpisodeCost(gym.make("Pendulum-v1"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no 'cost'"):
        env.step(np.zeros(1, dtype=np.float32))


def test_record_episode_cost_passes_check_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*different from the unwrapped")
        check_env(RecordEpisodeCost(gym.make(ENV_ID).unwrapped), skip_render_check=True)


# ------------------------------------------------------------------ vector envs

MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]


def _action_stream(n_steps: int, n_envs: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # Biased toward the lower right: many episodes end in the death zone, some at the goal.
    drift = np.array([1.0, -0.35])
    return np.clip(drift + rng.normal(0.0, 0.6, size=(n_steps, n_envs, 2)), -1, 1).astype(
        np.float32
    )


def _single_env_oracle(
    actions: np.ndarray, seed: int, mode: AutoresetMode, sps: float
) -> list[dict[str, Any]]:
    """The episodes one sub-environment sees, replayed on a single wrapped env."""
    env = RecordEpisodeCost(gym.make(ENV_ID, risk=3.0), steps_per_second=sps)
    env.reset(seed=seed)
    episodes, skip_next = [], False
    for action in actions:
        if skip_next:  # NEXT_STEP: this vector step only resets the sub-environment
            skip_next = False
            continue
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            episodes.append(info["episode_cost"])
            env.reset()
            skip_next = mode == AutoresetMode.NEXT_STEP
    return episodes


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_vector_record_episode_cost_matches_single_env(mode: AutoresetMode) -> None:
    n_envs, n_steps, seeds, sps = 3, 120, [11, 12, 13], 2.0
    actions = _action_stream(n_steps, n_envs, seed=0)
    envs = gym.make_vec(
        ENV_ID,
        num_envs=n_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        risk=3.0,
    )
    envs = VectorRecordEpisodeCost(envs, steps_per_second=sps)
    envs.reset(seed=seeds)
    got: list[list[dict[str, Any]]] = [[] for _ in range(n_envs)]
    for step_actions in actions:
        _, _, term, trunc, info = envs.step(step_actions)
        if "_episode_cost" in info:
            for i in np.flatnonzero(info["_episode_cost"]):
                got[i].append({k: v[i].item() for k, v in info["episode_cost"].items()})
        if mode == AutoresetMode.DISABLED and (term | trunc).any():
            envs.reset(options={"reset_mask": term | trunc})
    for i in range(n_envs):
        expected = _single_env_oracle(actions[:, i], seeds[i], mode, sps)
        assert len(expected) >= 2
        assert len(got[i]) == len(expected)
        for g, e in zip(got[i], expected, strict=True):
            assert g.keys() == e.keys()
            assert g["erl"] == pytest.approx(e["erl"], rel=1e-12)
            assert {k: v for k, v in g.items() if k != "erl"} == {
                k: v for k, v in e.items() if k != "erl"
            }
    assert envs.episode_count == sum(len(g) for g in got)
    assert any(ep["violation"] for g in got for ep in g)


def test_vector_record_episode_cost_hazard_fn_and_errors() -> None:
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    wrapped = VectorRecordEpisodeCost(
        envs, hazard_fn=lambda info: info["signed_distance"] < 0.1, steps_per_second=1.0
    )
    assert VectorRecordEpisodeCost(envs).steps_per_second == 30.0
    wrapped.reset(seed=0)
    n_near = np.zeros(2, dtype=int)
    for t in range(300):
        _, _, term, trunc, info = wrapped.step(np.tile([1.0, -1.0], (2, 1)).astype(np.float32))
        n_near += info["signed_distance"] < 0.1
        if "_episode_cost" in info:
            done = info["_episode_cost"]
            np.testing.assert_array_equal(info["episode_cost"]["hazard_steps"][done], n_near[done])
            assert np.all(info["episode_cost"]["length"][done] == t + 1)
            break
    else:
        pytest.fail("no episode ended")
    with pytest.raises(TypeError, match="VectorEnv"):
        VectorRecordEpisodeCost(gym.make(ENV_ID))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="steps_per_second"):
        VectorRecordEpisodeCost(envs, steps_per_second=-1.0)
    bad = VectorRecordEpisodeCost(gym.make_vec("Pendulum-v1", num_envs=2))
    bad.reset(seed=0)
    with pytest.raises(ValueError, match="no 'cost'"):
        bad.step(np.zeros((2, 1), dtype=np.float32))
