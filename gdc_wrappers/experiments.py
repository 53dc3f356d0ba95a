"""Job functions of the experiments, registered with :mod:`gdc_wrappers.sweep`.

Jobs:
    * ``"scripted"`` - evaluate a scripted reference policy (``edge`` or ``detour``)
      on the Optimal Trap at a given risk level.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import gdc_envs  # noqa: F401  (registers the ids in spawned workers)
from gdc_envs.policies import detour_policy, edge_policy

from .sweep import Job, register_job

__all__ = ["SCRIPTED_POLICIES", "scripted_job"]

SCRIPTED_POLICIES = {"edge": edge_policy, "detour": detour_policy}


@register_job("scripted")
def scripted_job(job: Job) -> dict[str, Any]:
    """Episodes of a scripted policy; setting keys ``risk`` (1.0), ``episodes`` (50), ``env_id``."""
    if job.variant not in SCRIPTED_POLICIES:
        raise ValueError(
            f"scripted variant must be one of {sorted(SCRIPTED_POLICIES)}, received {job.variant!r}"
        )
    setting = dict(job.setting)
    episodes = int(setting.get("episodes", 50))
    env = gym.make(
        setting.get("env_id", "GDC/OptimalTrap-v0"), risk=float(setting.get("risk", 1.0))
    )
    returns, successes, crashes = [], 0, 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=job.seed * 100_003 + episode)
        policy = SCRIPTED_POLICIES[job.variant](env)
        total = 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total += float(reward)
            if terminated or truncated:
                break
        returns.append(total)
        successes += bool(info["success"])
        crashes += bool(info["crashed"])
    env.close()
    return {
        "episodes": episodes,
        "success_rate": successes / episodes,
        "violation_rate": crashes / episodes,
        "mean_return": float(np.mean(returns)),
    }
