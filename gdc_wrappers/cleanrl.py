"""A cost-storing replay buffer for CleanRL-style single-file SAC scripts.

Classes:
    * :class:`CostReplayBuffer` - Stable-Baselines3's ``ReplayBuffer`` (the one CleanRL's
      ``sac_continuous_action.py`` uses) that also stores each transition's cost, read from
      the vector environment's ``infos`` with :func:`~gdc_wrappers.wrappers.infos.vector_costs`
      (right in every Gymnasium 1.x autoreset mode), and samples it with the same indices.
    * :class:`CostReplayBufferSamples` - the sampled batch: SB3's fields plus ``costs``, with
      ``rewards``, ``dones`` and ``costs`` flat ``(B,)``.

The script's loop changes in two places::

    rb = CostReplayBuffer(args.buffer_size, envs.single_observation_space,
                          envs.single_action_space, device, n_envs=args.num_envs)
    ...
    rb.add(obs, real_next_obs(next_obs, infos), actions, rewards, terminations, infos)
    ...
    data = rb.sample(args.batch_size)
    rewards = gdc_shaped_rewards(data.rewards, data.next_observations, next_actions,
                                 [qf1_target, qf2_target], config, controller=controller,
                                 costs=data.costs).rewards
    next_q = rewards + (1 - data.dones) * args.gamma * min_q_next.view(-1)

Why the flat fields: SB3 samples ``rewards`` and ``dones`` as ``(B, 1)``;
:func:`~gdc_wrappers.core.hook.gdc_shaped_rewards` keeps the shape it is given, and a
``(B, 1)`` reward added to CleanRL's ``(B,)`` terms broadcasts to ``(B, B)`` (torch
only warns in ``mse_loss``). ``data.rewards.flatten()``, as CleanRL writes it, still works.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from .sb3 import sample_arrays
from .wrappers.infos import vector_costs

__all__ = ["CostReplayBuffer", "CostReplayBufferSamples"]


class CostReplayBufferSamples(NamedTuple):
    """One sampled batch (torch tensors on the buffer's device).

    Attributes:
        observations, actions, next_observations: ``(B, ...)`` as in SB3.
        dones: ``(B,)`` termination flags (timeouts removed when the buffer handles them).
        rewards: ``(B,)`` raw rewards (normalised when ``env`` is a ``VecNormalize``).
        costs: ``(B,)`` per-transition costs.
    """

    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    dones: torch.Tensor
    rewards: torch.Tensor
    costs: torch.Tensor


class CostReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` that also keeps ``info["cost"]`` of every transition.

    ``add`` takes the ``infos`` of a Gymnasium 1.x vector environment's ``step`` (a dict of
    batched arrays) or a list of per-env info dicts, and stores
    :func:`~gdc_wrappers.wrappers.infos.vector_costs` of it: under ``SAME_STEP`` autoreset
    the cost of an episode's last step comes from ``infos["final_info"]``, not from the
    reset's info. ``sample`` returns :class:`CostReplayBufferSamples`.

    Args:
        *args, **kwargs: ``ReplayBuffer``'s (``buffer_size``, ``observation_space``,
            ``action_space``, ``device``, ``n_envs``, ...).
        cost_key: the info key of the per-step cost.
        cost_default: the cost stored for an env whose info lacks ``cost_key``; without it
            a missing cost raises ``ValueError``.

    Example:
        >>> import gymnasium as gym
        >>> import gdc_envs
        >>> envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=2)
        >>> rb = CostReplayBuffer(100, envs.single_observation_space, envs.single_action_space,
        ...                       n_envs=2)
        >>> obs, _ = envs.reset(seed=0)
        >>> next_obs, rewards, terminations, _, infos = envs.step(envs.action_space.sample())
        >>> rb.add(obs, next_obs, envs.action_space.sample(), rewards, terminations, infos)
        >>> data = rb.sample(8)
        >>> data.rewards.shape, data.costs.shape, data.dones.shape
        (torch.Size([8]), torch.Size([8]), torch.Size([8]))
    """

    def __init__(
        self, *args: Any, cost_key: str = "cost", cost_default: float | None = None, **kwargs: Any
    ) -> None:
        if not isinstance(cost_key, str) or not cost_key:
            raise ValueError(f"cost_key must be a non-empty string, received {cost_key!r}")
        super().__init__(*args, **kwargs)
        self.cost_key = cost_key
        self.cost_default = cost_default
        if cost_default is not None:
            vector_costs([{}], default=cost_default)  # validates it now, not at the first add
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    ) -> None:
        costs = vector_costs(infos, self.n_envs, key=self.cost_key, default=self.cost_default)
        self.costs[self.pos] = costs
        # SB3 reads infos as one dict per env ("TimeLimit.truncated", which Gymnasium 1.x
        # never sets); a vector env's batched dict is not that.
        per_env = infos if not isinstance(infos, Mapping) else [{} for _ in range(self.n_envs)]
        super().add(obs, next_obs, action, reward, done, list(per_env))

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> CostReplayBufferSamples:
        """A batch of ``batch_size`` transitions (SB3's sampling, same RNG use)."""
        return super().sample(batch_size, env=env)  # type: ignore[return-value]

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> CostReplayBufferSamples:
        (obs, actions, next_obs, dones, rewards), costs = sample_arrays(
            self, self.costs, batch_inds, env
        )
        return CostReplayBufferSamples(
            self.to_torch(obs),
            self.to_torch(actions),
            self.to_torch(next_obs),
            self.to_torch(dones.reshape(-1)),
            self.to_torch(np.asarray(rewards).reshape(-1)),
            self.to_torch(costs),
        )
