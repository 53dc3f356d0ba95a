"""The Tianshou adapter (gdc_wrappers.tianshou) and its example, at a tiny budget.

Tianshou's replay buffers JIT-compile numba kernels on first use (about 15 s on two cores);
this module runs them as the plain Python functions they are (``NUMBA_DISABLE_JIT=1``,
unless already set), which changes no result.
"""

from __future__ import annotations

import copy
import importlib.util
import math
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest

os.environ.setdefault("NUMBA_DISABLE_JIT", "1")
pytest.importorskip("tianshou", reason="the Tianshou adapter needs tianshou (pip install tianshou)")

import gymnasium as gym
import numpy as np
import torch
from tianshou.algorithm import SAC
from tianshou.data import Batch, Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv
from tianshou.utils.torch_utils import policy_within_training_step

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.hook import gdc_shaped_rewards
from gdc_wrappers.tianshou import GDCSAC, batch_costs

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TINY_GDC = GDCConfig.preset("softplus", warmup_steps=10)


def _example() -> ModuleType:
    name = "example_tianshou_sac_gdc"
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / "tianshou_sac_gdc.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def example() -> ModuleType:
    return _example()


def test_example_trains_and_updates_the_controller_once_per_gradient_step(
    example: ModuleType, monkeypatch: pytest.MonkeyPatch
) -> None:
    steps = {"n": 0}
    update = SAC._update_with_batch

    def counted(self: SAC, batch: Batch) -> object:
        steps["n"] += 1
        return update(self, batch)

    monkeypatch.setattr(SAC, "_update_with_batch", counted)
    args = example.parse_args(["--tiny", "--seed", "3", "--start-timesteps", "400"])
    assert args.gdc_config == TINY_GDC
    result = example.main(args)
    assert steps["n"] == args.epoch_num_steps == result["train_env_steps"]  # one per env step
    assert result["controller_updates"] == steps["n"]
    # Every crash of training reached the buffer with its cost (the last step's own info).
    assert result["train_crashes"] >= 1
    assert result["train_cost"] == result["train_crashes"]
    assert 0.0 < result["sigma_mean"] <= 1.0 and math.isfinite(result["kappa0"])
    assert math.isfinite(result["return"])
    assert example.parse_args(["--no-gdc"]).gdc is False


def _train_envs(seed: int) -> DummyVectorEnv:
    envs = DummyVectorEnv([lambda: gym.make("GDC/OptimalTrap-v0") for _ in range(2)])
    envs.seed(seed)
    return envs


def test_target_uses_the_hooks_shaped_rewards_at_the_targets_next_action(
    example: ModuleType,
) -> None:
    args = example.parse_args(["--tiny", "--seed", "4"])
    env, envs, buffer = gym.make("GDC/OptimalTrap-v0"), _train_envs(4), VectorReplayBuffer(400, 2)
    torch.manual_seed(4)
    gdc = example.make_algorithm(args, env)
    torch.manual_seed(4)
    plain = SAC(**example.sac_kwargs(args, env))  # the same initial networks
    collector = Collector(gdc, envs, buffer)
    collector.reset()
    collector.collect(n_step=400, random=True)
    batch, indices = buffer.sample(64)
    rewards = torch.as_tensor(batch.rew, dtype=torch.float32)
    assert (rewards > 0).any() and (rewards < 0).any()
    controller_before = copy.deepcopy(gdc.controller)
    generator_state = gdc.gdc_generator.get_state()

    returns = {}
    for name, algorithm in (("plain", plain), ("gdc", gdc)):
        torch.manual_seed(11)  # both targets draw the same a' ~ pi(s')
        with policy_within_training_step(algorithm.policy):
            out = algorithm._preprocess_batch(copy.deepcopy(batch), buffer, indices)
        returns[name] = out.returns.reshape(-1)
    assert gdc.controller.n_updates == controller_before.n_updates + 1
    # The hook saw the a' that SAC's target drew (same RNG state, same networks).
    torch.manual_seed(11)
    with policy_within_training_step(plain.policy), torch.no_grad():
        obs_next = Batch(obs=batch.obs_next, info=[None] * len(indices))
        target_actions = plain._target_q_compute_action(obs_next).act
    torch.testing.assert_close(gdc.last_next_actions, target_actions)

    direct = gdc_shaped_rewards(
        rewards,
        torch.as_tensor(batch.obs_next, dtype=torch.float32),
        gdc.last_next_actions,
        [gdc.critic_old, gdc.critic2_old],
        TINY_GDC,
        controller=controller_before,
        costs=torch.as_tensor(batch.info.cost),
        generator=torch.Generator().set_state(generator_state),
        flatten=True,
    )
    assert direct.rewards.shape == (64,)
    torch.testing.assert_close(gdc.last.rewards, direct.rewards)
    torch.testing.assert_close(gdc.last.kappa, direct.kappa)
    assert gdc.last.kappa0 == direct.kappa0
    assert not torch.equal(direct.rewards, rewards)  # the shaping changed some rewards
    # SAC's target with the raw reward replaced by the shaped one, nothing else changed.
    torch.testing.assert_close(
        returns["gdc"] - returns["plain"], direct.rewards - rewards, atol=1e-5, rtol=0
    )
    # The buffer keeps the raw rewards.
    np.testing.assert_array_equal(buffer.rew[indices], batch.rew)
    envs.close()


def test_missing_cost_is_an_error_before_the_controller_moves(example: ModuleType) -> None:
    args = example.parse_args(["--tiny"])
    env = gym.make("GDC/OptimalTrap-v0")
    gdc = example.make_algorithm(args, env)
    buffer = VectorReplayBuffer(8, 1)
    obs = np.zeros((1, 2), dtype=np.float32)
    for _ in range(4):
        buffer.add(
            Batch(
                obs=obs,
                act=obs,
                rew=np.ones(1),
                terminated=np.zeros(1, bool),
                truncated=np.zeros(1, bool),
                done=np.zeros(1, bool),
                obs_next=obs,
                info=np.array([{"other": 0.0}], dtype=object),
            ),
            buffer_ids=[0],
        )
    batch, indices = buffer.sample(4)
    with pytest.raises(
        ValueError, match=r"^the sampled batch has no info\['cost'\].*keys: \['other'\]"
    ):
        with policy_within_training_step(gdc.policy):
            gdc._preprocess_batch(batch, buffer, indices)
    assert gdc.controller.n_updates == 0
    batch.info.cost = np.full(4, 0.5)
    np.testing.assert_array_equal(batch_costs(batch), np.full(4, 0.5))


def test_n_step_returns_are_refused(example: ModuleType) -> None:
    args = example.parse_args(["--tiny"])
    env = gym.make("GDC/OptimalTrap-v0")
    kwargs = example.sac_kwargs(args, env)
    with pytest.raises(ValueError, match="n-step returns are not supported"):
        GDCSAC(gdc_config=TINY_GDC, n_step_return_horizon=3, **kwargs)
    with pytest.raises(ValueError, match="evaluate_at"):
        GDCSAC(gdc_config=GDCConfig(evaluate_at="current"), **example.sac_kwargs(args, env))


def test_spaces_and_generator_are_checked(example: ModuleType) -> None:
    args = example.parse_args(["--tiny"])
    env = gym.make("GDC/OptimalTrap-v0")
    kwargs = example.sac_kwargs(args, env)
    kwargs["policy"].observation_space = gym.spaces.Dict({"pos": env.observation_space})
    with pytest.raises(TypeError, match=r"Dict observation spaces are not supported.*Flatten"):
        GDCSAC(gdc_config=TINY_GDC, **kwargs)
    kwargs = example.sac_kwargs(args, env)
    with pytest.raises(TypeError, match=r"gdc_generator must be a torch\.Generator"):
        GDCSAC(gdc_config=TINY_GDC, gdc_generator=3, **kwargs)
    generator = torch.Generator().manual_seed(0)
    assert GDCSAC(gdc_config=TINY_GDC, gdc_generator=generator, **kwargs).gdc_generator is generator


class _CostAs(gym.Wrapper):
    def __init__(self, env: gym.Env, convert) -> None:
        super().__init__(env)
        self.convert = convert

    def step(self, action):  # dives into the death zone: a crash every few steps
        dive = np.array([1.0, -1.0], dtype=np.float32)
        obs, reward, terminated, truncated, info = self.env.step(dive)
        return obs, reward, terminated, truncated, {**info, "cost": self.convert(info["cost"])}


@pytest.mark.parametrize("convert", [float, int, bool, np.float32, np.asarray], ids=repr)
def test_collected_costs_of_every_scalar_type_are_read(example: ModuleType, convert) -> None:
    """The collector stores Python and numpy scalar costs; batch_costs reads them as floats."""
    env = gym.make("GDC/OptimalTrap-v0")
    algorithm = example.make_algorithm(example.parse_args(["--tiny"]), env)
    envs = DummyVectorEnv([lambda: _CostAs(gym.make("GDC/OptimalTrap-v0"), convert)])
    envs.seed(0)
    buffer = VectorReplayBuffer(60, 1)
    Collector(algorithm.policy, envs, buffer).collect(
        n_step=300, random=True, reset_before_collect=True
    )
    stored = np.arange(len(buffer))
    crashes = int(np.sum(buffer.info.crashed[stored]))
    costs = batch_costs(buffer[stored])
    assert costs.dtype == np.float64 and crashes >= 3 and costs.sum() == crashes
