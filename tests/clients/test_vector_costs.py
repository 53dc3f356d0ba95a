"""Per-env costs from vector-env infos in every autoreset mode, and the envs' cost dtype."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gdc_envs  # noqa: F401  (registers the GDC ids)
from gdc_wrappers.wrappers import real_next_obs, vector_costs

ENV_ID = "GDC/OptimalTrap-v0"


def _sync(mode: AutoresetMode, n: int = 4, env_id: str = ENV_ID) -> gym.vector.VectorEnv:
    return gym.make_vec(
        env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}
    )


def _random_steps(envs: gym.vector.VectorEnv, steps: int, seed: int = 0):
    envs.reset(seed=seed)
    envs.action_space.seed(seed)
    for _ in range(steps):
        yield envs.step(envs.action_space.sample())


@pytest.mark.parametrize("env_id", [ENV_ID, "GDC/DynamicOptimalTrap-v0"])
def test_same_step_costs_count_every_crash(env_id: str) -> None:
    """SAME_STEP: the crash's cost sits in infos['final_info']; reading infos['cost'] loses it."""
    envs = _sync(AutoresetMode.SAME_STEP, env_id=env_id)
    recorded = naive = crashes = 0.0
    for _, _, terminated, truncated, infos in _random_steps(envs, 750):
        costs = vector_costs(infos)
        assert costs.shape == (4,) and costs.dtype == np.float64
        recorded += costs.sum()
        naive += float(np.sum(infos["cost"]))
        if "final_info" in infos:
            ended = infos["_final_info"]
            np.testing.assert_array_equal(ended, terminated | truncated)
            crashes += float(np.sum(infos["final_info"]["crashed"][ended]))
    envs.close()
    assert crashes >= 5  # 3,000 random steps crash often enough to matter
    assert recorded == crashes
    assert naive == 0.0  # the reset's info: what the unhelped reading records


@pytest.mark.parametrize("vectorization", ["sync", "vector_entry_point"])
def test_next_step_costs_are_the_steps_own(vectorization: str) -> None:
    envs = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode=vectorization)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    recorded = crashes = 0.0
    for _, _, _, _, infos in _random_steps(envs, 500):
        recorded += vector_costs(infos).sum()
        crashes += float(np.sum(infos["crashed"]))
    envs.close()
    assert crashes >= 3 and recorded == crashes


def test_disabled_autoreset_costs() -> None:
    envs = _sync(AutoresetMode.DISABLED, n=3)
    envs.reset(seed=1)
    envs.action_space.seed(1)
    recorded = crashes = 0.0
    for _ in range(400):
        _, _, terminated, truncated, infos = envs.step(envs.action_space.sample())
        recorded += vector_costs(infos).sum()
        crashes += float(np.sum(infos["crashed"]))
        done = terminated | truncated
        if done.any():
            envs.reset(options={"reset_mask": done})
    envs.close()
    assert crashes >= 2 and recorded == crashes


def test_real_next_obs_takes_the_final_observation() -> None:
    envs = _sync(AutoresetMode.SAME_STEP, n=3)
    seen = 0
    for next_obs, _, terminated, truncated, infos in _random_steps(envs, 300, seed=2):
        real = real_next_obs(next_obs, infos)
        ended = terminated | truncated
        np.testing.assert_array_equal(real[~ended], next_obs[~ended])
        for i in np.flatnonzero(ended):
            np.testing.assert_array_equal(real[i], infos["final_obs"][i])
            assert not np.array_equal(real[i], next_obs[i])  # next_obs holds the reset's
            seen += 1
    envs.close()
    assert seen >= 3


def test_sb3_style_info_list() -> None:
    infos = [{"cost": np.float64(1.0)}, {"cost": 0.0, "x": 1}]
    np.testing.assert_array_equal(vector_costs(infos), [1.0, 0.0])
    with pytest.raises(ValueError, match=r"infos\[1\] has no 'cost'"):
        vector_costs([{"cost": 0.0}, {}])
    np.testing.assert_array_equal(vector_costs([{"cost": 0.0}, {}], default=0.5), [0.0, 0.5])
    with pytest.raises(ValueError, match=r"one dict per env \(3\), received 2"):
        vector_costs(infos, num_envs=3)


def test_missing_cost_is_a_clear_error() -> None:
    infos = {"other": np.zeros(2), "_other": np.ones(2, bool)}
    with pytest.raises(ValueError, match=r"neither 'cost' nor '_final_info'.*num_envs="):
        vector_costs(infos)
    with pytest.raises(ValueError, match=r"infos\['cost'\] is missing for env 0"):
        vector_costs(infos, num_envs=2)
    np.testing.assert_array_equal(vector_costs(infos, num_envs=2, default=0.0), [0.0, 0.0])
    # One env reports a cost, the other does not (Gymnasium's mask says which).
    partial = {"cost": np.array([1.0, 0.0]), "_cost": np.array([True, False])}
    with pytest.raises(ValueError, match=r"infos\['cost'\] is missing for env 1"):
        vector_costs(partial)
    # SAME_STEP: the ended episode's info lacks the key.
    same_step = {
        "cost": np.zeros(2),
        "_cost": np.ones(2, bool),
        "final_info": {"other": np.array([0, 3]), "_other": np.array([False, True])},
        "_final_info": np.array([False, True]),
    }
    with pytest.raises(ValueError, match=r"infos\['final_info'\]\['cost'\] is missing for env 1"):
        vector_costs(same_step)
    np.testing.assert_array_equal(vector_costs(same_step, default=0.25), [0.0, 0.25])
    np.testing.assert_array_equal(vector_costs(same_step, key="other", default=0.0), [0.0, 3.0])


@pytest.mark.parametrize(
    ("infos", "kwargs", "match"),
    [
        ({"cost": np.array([0.0, np.nan])}, {}, r"env 1 must be a finite number >= 0"),
        ({"cost": np.array([-1.0, 0.0])}, {}, r"env 0 must be a finite number >= 0"),
        ({"cost": np.zeros(3)}, {"num_envs": 2}, r"holds 3 envs, but num_envs=2"),
        ({"cost": np.zeros(2), "_cost": np.ones(3, bool)}, {}, r"shape \(2,\)"),
        ({"cost": np.zeros(2)}, {"default": -1.0}, r"default must be a finite number >= 0"),
        ({"cost": np.zeros(2)}, {"num_envs": 0}, r"num_envs must be an integer >= 1"),
        ({"cost": ["a", "b"]}, {}, r"infos\['cost'\] must hold one number per env"),
    ],
)
def test_bad_input(infos, kwargs, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        vector_costs(infos, **kwargs)


def test_bad_infos_type() -> None:
    with pytest.raises(TypeError, match="received int"):
        vector_costs(3)
    with pytest.raises(TypeError, match="infos must be"):
        real_next_obs(np.zeros((2, 2)), [{}])


@pytest.mark.parametrize("env_id", [ENV_ID, "GDC/DynamicOptimalTrap-v0"])
def test_single_env_cost_is_a_numpy_float(env_id: str) -> None:
    """info['cost'] carries a dtype (TorchRL's info reader reads ``value.dtype``)."""
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    assert type(info["cost"]) is np.float64
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(np.array([1.0, -1.0], dtype=np.float32))
        assert type(info["cost"]) is np.float64
        if terminated or truncated:
            break
    if env_id == ENV_ID:
        assert info["cost"] == 1.0  # the dive ends in the static death zone
    env.close()


@pytest.mark.parametrize("env_id", [ENV_ID, "GDC/DynamicOptimalTrap-v0"])
def test_vector_env_cost_is_float64_array(env_id: str) -> None:
    envs = gym.make_vec(env_id, num_envs=3)
    _, info = envs.reset(seed=0)
    assert info["cost"].dtype == np.float64 and info["cost"].shape == (3,)
    _, _, _, _, info = envs.step(envs.action_space.sample())
    assert info["cost"].dtype == np.float64 and info["cost"].shape == (3,)
    envs.close()
