"""The (B, 1) reward bug: a (B, 1) reward added to (B,) target terms broadcasts to (B, B)."""

from __future__ import annotations

import torch

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.hook import gdc_shaped_rewards

B = 6


def _q(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    return -(a**2).sum(-1, keepdim=True)


def _inputs() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return torch.randn(B, 1, generator=g), torch.randn(B, 3, generator=g), torch.rand(B, 2)


def test_hook_keeps_the_reward_shape() -> None:
    """Today's documented rule: the output has the input's shape and dtype."""
    rewards, obs, act = _inputs()
    cfg = GDCConfig(c=0.0)
    assert gdc_shaped_rewards(rewards, obs, act, _q, cfg).rewards.shape == (B, 1)
    assert gdc_shaped_rewards(rewards.reshape(-1), obs, act, _q, cfg).rewards.shape == (B,)


def test_hook_can_return_flat_rewards_for_a_flat_target() -> None:
    rewards, obs, act = _inputs()
    out = gdc_shaped_rewards(rewards, obs, act, _q, GDCConfig(c=0.0), flatten=True)
    assert out.rewards.shape == (B,)
    dones = torch.zeros(B)
    min_q_next = _q(obs, act).view(-1)
    assert (out.rewards + (1 - dones) * 0.99 * min_q_next).shape == (B,)
