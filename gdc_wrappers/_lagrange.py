"""The Lagrangian relaxation's budget, shared by SAC-Lagrangian on SB3 and on the batched engine.

Functions:
    * :func:`episode_limit_to_q_budget` - a per-episode cost limit as a budget on the
      discounted cost-to-go ``Q_c`` (the conversion :mod:`gdc_wrappers.baselines.sac_lagrangian`
      documents).

Framework-free (no SB3, no torch), so both adapters read the one definition.
"""

from __future__ import annotations

import math

__all__ = ["episode_limit_to_q_budget"]


def episode_limit_to_q_budget(cost_limit: float, episode_length: int, gamma: float) -> float:
    """Per-episode cost limit ``d`` -> discounted cost-to-go budget ``(d/T)(1-gamma^T)/(1-gamma)``.

    Example:
        >>> round(episode_limit_to_q_budget(25.0, 1000, 0.99), 3)
        2.5
        >>> episode_limit_to_q_budget(2.0, 4, 1.0)
        2.0
    """
    if not (math.isfinite(cost_limit) and cost_limit >= 0):
        raise ValueError(f"cost_limit must be a finite number >= 0, received {cost_limit!r}")
    if not isinstance(episode_length, int) or episode_length < 1:
        raise ValueError(f"episode_length must be an int >= 1, received {episode_length!r}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], received {gamma!r}")
    per_step = cost_limit / episode_length
    if gamma == 1.0:
        return per_step * episode_length
    return per_step * (1.0 - gamma**episode_length) / (1.0 - gamma)
