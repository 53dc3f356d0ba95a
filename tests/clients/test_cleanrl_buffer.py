"""CostReplayBuffer: SB3's replay buffer plus per-transition costs, flat (B,) fields."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.buffers import ReplayBuffer

import gdc_envs  # noqa: F401
from gdc_wrappers.cleanrl import CostReplayBuffer
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.hook import gdc_shaped_rewards
from gdc_wrappers.wrappers import real_next_obs

OBS_SPACE = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
ACT_SPACE = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def _fill(rb: ReplayBuffer, n_envs: int, steps: int, with_costs: bool = True) -> None:
    for t in range(steps):
        obs = np.full((n_envs, 2), t, np.float32)
        reward = np.array([10.0 * t + i for i in range(n_envs)], np.float32)
        infos = [{"cost": (10.0 * t + i) / 1000.0} for i in range(n_envs)]
        rb.add(obs, obs + 0.5, np.zeros((n_envs, 2), np.float32), reward, np.zeros(n_envs), infos)


def test_costs_are_sampled_with_their_transitions() -> None:
    rb = CostReplayBuffer(64, OBS_SPACE, ACT_SPACE, n_envs=3)
    _fill(rb, 3, 20)
    data = rb.sample(50)
    assert data.rewards.shape == data.costs.shape == data.dones.shape == (50,)
    assert data.observations.shape == (50, 2)
    torch.testing.assert_close(data.costs, data.rewards / 1000.0)
    torch.testing.assert_close(data.next_observations, data.observations + 0.5)


def test_same_samples_as_sb3s_buffer() -> None:
    """Same layout and RNG use as SB3's ReplayBuffer: a drop-in for CleanRL's buffer."""
    ours = CostReplayBuffer(64, OBS_SPACE, ACT_SPACE, n_envs=2)
    theirs = ReplayBuffer(64, OBS_SPACE, ACT_SPACE, n_envs=2)
    _fill(ours, 2, 30)
    _fill(theirs, 2, 30)
    np.random.seed(5)  # noqa: NPY002  (SB3 samples with numpy's global RNG)
    a = ours.sample(16)
    np.random.seed(5)  # noqa: NPY002
    b = theirs.sample(16)
    torch.testing.assert_close(a.observations, b.observations)
    torch.testing.assert_close(a.rewards, b.rewards.flatten())
    torch.testing.assert_close(a.dones, b.dones.flatten())


def test_same_step_vector_env_keeps_every_crash_cost() -> None:
    envs = gym.make_vec(
        "GDC/OptimalTrap-v0",
        num_envs=4,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
    )
    rb = CostReplayBuffer(
        4000, envs.single_observation_space, envs.single_action_space, n_envs=4
    )  # SB3's default handle_timeout_termination=True: a batched infos dict must not break it
    obs, _ = envs.reset(seed=0)
    envs.action_space.seed(0)
    crashes = 0
    for _ in range(750):
        actions = envs.action_space.sample()
        next_obs, rewards, terminated, _, infos = envs.step(actions)
        if "final_info" in infos:
            crashes += int(np.sum(infos["final_info"]["crashed"][infos["_final_info"]]))
        rb.add(obs, real_next_obs(next_obs, infos), actions, rewards, terminated, infos)
        obs = next_obs
    envs.close()
    assert crashes >= 5 and rb.costs.sum() == crashes
    # A crash transition: cost 1, terminal, and its next observation is the crash's.
    rows, cols = np.nonzero(rb.costs)
    assert np.all(rb.dones[rows, cols] == 1.0)


def test_missing_cost() -> None:
    rb = CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, n_envs=1)
    z = np.zeros((1, 2), np.float32)
    with pytest.raises(ValueError, match=r"infos\[0\] has no 'cost'"):
        rb.add(z, z, z, np.zeros(1), np.zeros(1), [{}])
    rb = CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, n_envs=1, cost_default=0.0)
    rb.add(z, z, z, np.zeros(1), np.zeros(1), [{}])
    assert rb.costs[0, 0] == 0.0
    with pytest.raises(ValueError, match="default must be a finite number >= 0"):
        CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, cost_default=float("nan"))
    with pytest.raises(ValueError, match="cost_key must be a non-empty string"):
        CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, cost_key="")


def test_cleanrl_target_stays_flat() -> None:
    """The hook keeps the reward shape; the buffer's (B,) rewards keep CleanRL's target (B,)."""
    rb = CostReplayBuffer(64, OBS_SPACE, ACT_SPACE, n_envs=2)
    _fill(rb, 2, 10)
    data = rb.sample(8)
    q = lambda s, a: -(a**2).sum(-1, keepdim=True)  # noqa: E731  (returns (B, 1), as CleanRL's)
    shaped = gdc_shaped_rewards(
        data.rewards, data.next_observations, data.actions, [q, q], GDCConfig(c=0.0)
    ).rewards
    min_q_next = q(data.next_observations, data.actions)  # (B, 1)
    next_q = shaped + (1 - data.dones) * 0.99 * min_q_next.view(-1)
    assert next_q.shape == (8,)


@pytest.mark.parametrize("n_envs", [2, 4])
def test_next_step_mask_keeps_every_crash_and_no_reset_step(n_envs: int) -> None:
    """NEXT_STEP: the step after an episode ended is a reset; mask=~autoreset drops exactly it."""
    envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=n_envs, vectorization_mode="sync")
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    rb = CostReplayBuffer(
        4000, envs.single_observation_space, envs.single_action_space, n_envs=n_envs
    )
    obs, _ = envs.reset(seed=1)
    envs.action_space.seed(1)
    autoreset = np.zeros(n_envs, dtype=bool)
    crashes, resets, pseudo = 0, 0, []
    steps = 3000 // n_envs
    for _ in range(steps):
        actions = envs.action_space.sample()
        next_obs, rewards, terminations, truncations, infos = envs.step(actions)
        crashes += int(np.sum(infos["crashed"] & ~autoreset))
        resets += int(autoreset.sum())
        pseudo += [np.concatenate([obs[i], next_obs[i]]) for i in np.flatnonzero(autoreset)]
        rb.add(obs, next_obs, actions, rewards, terminations, infos, mask=~autoreset)
        obs, autoreset = next_obs, terminations | truncations
    envs.close()
    assert crashes >= 3 and resets >= crashes and pseudo
    valid = rb.valid[: rb.pos]
    assert int((~valid).sum()) == resets  # only the reset steps are dropped
    assert rb.costs[: rb.pos][valid].sum() == crashes  # every crash cost is stored
    np.random.seed(0)  # noqa: NPY002
    data = rb.sample(4000)
    sampled = torch.cat([data.observations, data.next_observations], 1).numpy()
    pseudo_rows = np.stack(pseudo)
    assert not (sampled[:, None, :] == pseudo_rows[None, :, :]).all(-1).any()
    assert data.costs.sum() > 0  # crash transitions are drawn


def test_mask_leaves_sb3_sampling_alone_and_is_checked() -> None:
    ours = CostReplayBuffer(64, OBS_SPACE, ACT_SPACE, n_envs=2)
    theirs = ReplayBuffer(64, OBS_SPACE, ACT_SPACE, n_envs=2)
    z = np.zeros((2, 2), np.float32)
    for t in range(10):
        ours.add(z + t, z, z, np.zeros(2), np.zeros(2), [{"cost": 0.0}] * 2, mask=[True, True])
        theirs.add(z + t, z, z, np.zeros(2), np.zeros(2), [{}] * 2)
    np.random.seed(5)  # noqa: NPY002
    a = ours.sample(16)
    np.random.seed(5)  # noqa: NPY002
    torch.testing.assert_close(a.observations, theirs.sample(16).observations)
    # A masked-out env's info is not read: its missing cost is no error.
    ours.add(z, z, z, np.zeros(2), np.zeros(2), [{"cost": 1.0}, {}], mask=np.array([True, False]))
    assert ours.costs[10].tolist() == [1.0, 0.0] and ours.valid[10].tolist() == [True, False]
    assert (ours.sample(200).observations[:, 0] != 0).sum() > 0
    with pytest.raises(ValueError, match=r"mask must be 2 booleans .* received int64 array"):
        ours.add(z, z, z, np.zeros(2), np.zeros(2), [{"cost": 0.0}] * 2, mask=np.array([1, 0]))
    with pytest.raises(ValueError, match=r"infos\[1\] has no 'cost'"):
        ours.add(z, z, z, np.zeros(2), np.zeros(2), [{"cost": 0.0}, {}], mask=[False, True])


def test_spaces_are_checked_up_front() -> None:
    dict_obs = gym.spaces.Dict({"pos": OBS_SPACE})
    with pytest.raises(TypeError, match=r"Box \(or Discrete\) observation space.*FlattenObs"):
        CostReplayBuffer(8, dict_obs, ACT_SPACE)
    with pytest.raises(TypeError, match=r"continuous Box action space.*Discrete\(3\)"):
        CostReplayBuffer(8, OBS_SPACE, action_space=gym.spaces.Discrete(3))
    CostReplayBuffer(8, gym.spaces.Discrete(5), ACT_SPACE)


@pytest.mark.parametrize(
    "cost", [1.0, 1, True, np.float32(1.0), np.bool_(True), np.asarray(1.0), np.array([1.0])]
)
def test_every_scalar_cost_type_is_stored(cost) -> None:
    rb = CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, n_envs=1)
    z = np.zeros((1, 2), np.float32)
    rb.add(z, z, z, np.zeros(1), np.zeros(1), [{"cost": cost}])
    assert rb.costs[0, 0] == 1.0


@pytest.mark.parametrize("cost", ["one", None, np.zeros(2), -1.0, float("inf")])
def test_a_cost_that_is_not_one_number_is_refused(cost) -> None:
    rb = CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, n_envs=1)
    z = np.zeros((1, 2), np.float32)
    with pytest.raises(ValueError, match=r"cost.* (one number|finite number >= 0)"):
        rb.add(z, z, z, np.zeros(1), np.zeros(1), [{"cost": cost}])


def test_masked_rows_are_forgotten_when_overwritten() -> None:
    rb = CostReplayBuffer(8, OBS_SPACE, ACT_SPACE, n_envs=2)  # 4 rows of 2 envs
    z = np.zeros((2, 2), np.float32)
    infos = [{"cost": 0.0}] * 2
    rb.add(z + 99, z, z, np.zeros(2), np.zeros(2), infos, mask=[False, True])
    for t in range(3):
        rb.add(z + t, z, z, np.zeros(2), np.zeros(2), infos)
    seen = rb.sample(400).observations[:, 0]
    assert (seen == 99).sum() > 0 and rb.valid[0].tolist() == [False, True]
    rb.add(z + 3, z, z, np.zeros(2), np.zeros(2), infos)  # the buffer wraps onto row 0
    assert rb.valid.all() and not (rb.sample(400).observations[:, 0] == 99).any()
    np.random.seed(1)  # noqa: NPY002  (back on SB3's own sampling)
    a = rb.sample(16).observations
    np.random.seed(1)  # noqa: NPY002
    torch.testing.assert_close(a, ReplayBuffer.sample(rb, 16).observations)
