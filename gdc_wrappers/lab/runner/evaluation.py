"""Evaluation episodes of a trained agent (shared by the experiments and the CLI).

Functions:
    * :func:`evaluate` - deterministic evaluation episodes: return, success, violation,
      cost, length and (optionally) the paths.
"""

from __future__ import annotations

from typing import Any

__all__ = ["evaluate"]


def evaluate(
    agent: Any,
    env_id: str,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    keep_paths: int = 0,
) -> dict[str, Any]:
    """Deterministic evaluation: per-episode return, success, violation, cost and clearance.

    Episode ``i`` resets with seed ``seed + i`` (identical starts for every variant).
    ``keep_paths`` episodes also return their ``(x, y)`` path (``obs[:2]``).
    ``clearance`` is the smallest ``info["signed_distance"]`` of the episode (its closest
    approach to the failure boundary, corners included; ``None`` for environments that do
    not report it). ``edge_ridden`` is the share of the edge lure's maximum that the
    episode earned (the sum of ``info["lure"]`` over the env's ``lure_bonus``: with the
    flat lure the share of the Optimal Trap's top edge ridden within the band, with the
    graded lure that share weighted by closeness to the edge; ``None`` where the
    environment pays no lure).
    """
    import gymnasium as gym
    import numpy as np

    env = gym.make(env_id, **(env_kwargs or {}))
    out: dict[str, Any] = {
        "return": [],
        "success": [],
        "violation": [],
        "cost": [],
        "length": [],
        "paths": [],
        "clearance": [],
        "edge_ridden": [],
    }
    bonus = float(getattr(env.unwrapped, "lure_bonus", 0.0) or 0.0)
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        path = [np.asarray(obs, dtype=float)[:2].tolist()]
        total, cost, steps = 0.0, 0.0, 0
        clearance = info.get("signed_distance")
        lure = 0.0 if "lure" in info and bonus > 0.0 else None
        while True:
            action, _ = agent.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total, cost, steps = (
                total + float(reward),
                cost + float(info.get("cost", 0.0)),
                steps + 1,
            )
            if lure is not None:
                lure += float(info.get("lure", 0.0))
            if clearance is not None and "signed_distance" in info:
                clearance = min(clearance, float(info["signed_distance"]))
            if ep < keep_paths:
                path.append(np.asarray(obs, dtype=float)[:2].tolist())
            if terminated or truncated:
                break
        out["return"].append(total)
        out["success"].append(bool(info.get("success", False)))
        out["violation"].append(bool(cost > 0))
        out["cost"].append(cost)
        out["length"].append(steps)
        out["clearance"].append(None if clearance is None else float(clearance))
        out["edge_ridden"].append(None if lure is None else lure / bonus)
        if ep < keep_paths:
            out["paths"].append(path)
    env.close()
    return out
