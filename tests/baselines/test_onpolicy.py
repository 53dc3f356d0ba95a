"""Tests of the on-policy core: GAE, running statistics, next-step autoreset handling."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.baselines.onpolicy import RunningMeanStd, gae, make_vector_env
from gdc_wrappers.baselines.pcpo import PCPO


class CountingEnv(gym.Env):
    """Observation = step index ``t``; reward ``t``; cost 1 on the last step of ``length``."""

    def __init__(self, length: int = 3, truncate: bool = False) -> None:
        self.observation_space = spaces.Box(0.0, 100.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.length, self.truncate = length, truncate

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        last = self.t >= self.length
        obs = np.array([self.t], np.float32)
        cost = 1.0 if last else 0.0
        return (
            obs,
            float(self.t),
            last and not self.truncate,
            last and self.truncate,
            {"cost": cost},
        )


def _direct_gae(r, v, v2, term, end, gamma, lam):
    """GAE as the explicit sum ``sum_l (gamma lam)^l delta_{t+l}`` up to the episode's end."""
    T, N = r.shape
    delta = r + gamma * (1.0 - term) * v2 - v
    adv = np.zeros_like(r)
    for i in range(N):
        for t in range(T):
            total, weight = 0.0, 1.0
            for u in range(t, T):
                total += weight * delta[u, i]
                if end[u, i]:
                    break
                weight *= gamma * lam
            adv[t, i] = total
    return adv


@st.composite
def gae_inputs(draw):
    """Random ``(T, N)`` rewards, values and episode boundaries (terminations are ends)."""
    T, N = draw(st.integers(1, 9)), draw(st.integers(1, 3))
    floats = st.floats(-5.0, 5.0, allow_nan=False)

    def arr():
        return np.array(draw(st.lists(floats, min_size=T * N, max_size=T * N))).reshape(T, N)

    end = np.array(draw(st.lists(st.booleans(), min_size=T * N, max_size=T * N))).reshape(T, N)
    term = end & np.array(draw(st.lists(st.booleans(), min_size=T * N, max_size=T * N))).reshape(
        T, N
    )
    gamma, lam = draw(st.floats(0.0, 1.0)), draw(st.floats(0.0, 1.0))
    return arr(), arr(), arr(), term, end, gamma, lam


@given(gae_inputs())
def test_gae_equals_direct_sum(inputs):
    r, v, v2, term, end, gamma, lam = inputs
    adv, ret = gae(r, v, v2, term, end, gamma, lam)
    np.testing.assert_allclose(adv, _direct_gae(r, v, v2, term, end, gamma, lam), atol=1e-9)
    np.testing.assert_allclose(ret, adv + v, atol=1e-12)


def test_gae_truncation_bootstraps_and_termination_does_not():
    r = np.array([[1.0], [1.0]])
    v = np.zeros((2, 1))
    v2 = np.full((2, 1), 10.0)
    end = np.array([[False], [True]])
    trunc_adv, _ = gae(r, v, v2, np.zeros((2, 1), bool), end, 0.5, 1.0)
    term_adv, _ = gae(r, v, v2, end, end, 0.5, 1.0)
    # truncated: delta_1 = 1 + 0.5 * 10 = 6, delta_0 = 1 + 5 = 6, A_0 = 6 + 0.5 * 6 = 9
    assert trunc_adv[:, 0].tolist() == [9.0, 6.0]
    # terminated: delta_1 = 1, A_0 = 6 + 0.5 * 1
    assert term_adv[:, 0].tolist() == [6.5, 1.0]


def test_gae_rejects_bad_shapes_and_parameters():
    z = np.zeros((3, 2))
    b = np.zeros((3, 2), bool)
    with pytest.raises(ValueError, match="shape"):
        gae(z, np.zeros((3, 1)), z, b, b, 0.9, 0.9)
    with pytest.raises(ValueError, match="gamma"):
        gae(z, z, z, b, b, 1.5, 0.9)


@given(
    st.lists(
        st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=6),
        min_size=1,
        max_size=5,
    )
)
def test_running_mean_std_equals_batch_statistics(chunks):
    rms = RunningMeanStd((1,))
    for chunk in chunks:
        rms.update(np.array(chunk).reshape(-1, 1))
    allx = np.concatenate([np.array(c) for c in chunks])
    np.testing.assert_allclose(rms.mean[0], allx.mean(), atol=1e-8)
    np.testing.assert_allclose(rms.var[0], allx.var(), rtol=1e-7, atol=1e-6)


@pytest.mark.parametrize("truncate", [False, True])
def test_next_step_autoreset_steps_are_excluded(truncate):
    venv = gym.vector.SyncVectorEnv(
        [lambda: CountingEnv(3, truncate), lambda: CountingEnv(4, truncate)]
    )
    agent = PCPO(venv, seed=0, n_steps=10, hidden_sizes=(4,), value_epochs=1)
    batch = agent.collect_rollout()
    # env 0: 3 valid + 1 reset step, twice, then 2 valid; env 1: (4 + 1) twice.
    assert len(batch) == 16
    assert agent.num_timesteps == 16
    assert sorted(agent.episode_returns) == [6.0, 6.0, 10.0, 10.0]
    assert list(agent.episode_costs) == [1.0, 1.0, 1.0, 1.0]
    assert sorted(agent.episode_lengths) == [3, 3, 4, 4]
    # the final observation (t = length) is only ever the obs of a reset step
    obs = batch.obs[:, 0].numpy()
    assert set(np.unique(obs).tolist()) == {0.0, 1.0, 2.0, 3.0}
    assert np.sum(obs == 3.0) == 2  # env 1's third step, in both of its episodes
    # the next rollout continues the episodes: env 0 finishes its third (1 step), then
    # (1 reset + 3) twice and a reset step; env 1 runs (4 + 1 reset) twice: 7 + 8 valid.
    agent.collect_rollout()
    assert agent.num_timesteps == 31


@pytest.mark.parametrize("truncate", [False, True])
def test_last_step_target_bootstraps_only_on_truncation(truncate):
    venv = gym.vector.SyncVectorEnv([lambda: CountingEnv(3, truncate)] * 2)
    agent = PCPO(venv, seed=2, n_steps=8, hidden_sizes=(4,), gamma=0.9, lam=0.5)
    batch = agent.collect_rollout()
    last = batch.obs[:, 0] == 2.0  # the step from t = 2 ends the episode (reward 3)
    with torch.no_grad():
        v_final = float(agent.critic(torch.tensor([[3.0]])))
        vc_final = float(agent.cost_critic(torch.tensor([[3.0]])))
    expected = 3.0 + (0.9 * v_final if truncate else 0.0)
    expected_cost = 1.0 + (agent.cost_gamma * vc_final if truncate else 0.0)
    assert int(last.sum()) == 4 and v_final != 0.0
    np.testing.assert_allclose(batch.ret[last].numpy(), expected, rtol=1e-5)
    np.testing.assert_allclose(batch.cost_ret[last].numpy(), expected_cost, rtol=1e-5)


def test_make_vector_env_rejects_other_autoreset_modes_and_spaces():
    same = gym.vector.SyncVectorEnv([CountingEnv], autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(ValueError, match="NEXT_STEP"):
        make_vector_env(same, 1)
    with pytest.raises(TypeError, match="Box"):
        make_vector_env(gym.make_vec("CartPole-v1", num_envs=1), 1)
    with pytest.raises(TypeError, match="VectorEnv"):
        make_vector_env(CountingEnv(), 1)  # type: ignore[arg-type]


def test_predict_maps_to_the_action_box_and_keeps_batch_shape():
    venv = gym.make_vec("GDC/OptimalTrap-v0", num_envs=1)
    agent = PCPO(venv, seed=1, n_steps=4, hidden_sizes=(4,))
    single, state = agent.predict(np.zeros(2, np.float32))
    batch, _ = agent.predict(np.zeros((5, 2), np.float32), deterministic=False)
    assert state is None
    assert single.shape == (2,) and batch.shape == (5, 2)
    assert np.all(np.abs(batch) <= 1.0)


def test_invalid_arguments_raise_value_error():
    with pytest.raises(ValueError, match="n_steps"):
        PCPO("GDC/OptimalTrap-v0", n_steps=0)
    with pytest.raises(ValueError, match="cost_limit"):
        PCPO("GDC/OptimalTrap-v0", cost_limit=-1.0)
    with pytest.raises(ValueError, match="activation"):
        PCPO("GDC/OptimalTrap-v0", activation="gelu")
