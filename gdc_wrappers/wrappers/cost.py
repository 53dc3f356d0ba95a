"""Per-episode cost statistics, next to Gymnasium's ``RecordEpisodeStatistics``.

Classes:
    * :class:`RecordEpisodeCost` - at the end of every episode puts the summed cost, a
      violation flag, the expected risk level (ERL, eq. G.2) and the length into
      ``info["episode_cost"]``.

The vector-environment version (same name) lives in :mod:`gdc_wrappers.wrappers.vector`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
from gymnasium.core import ActType, ObsType

from .._checks import cost_from_info

__all__ = ["RecordEpisodeCost", "default_steps_per_second", "info_cost"]

HazardFn = Callable[[Mapping[str, Any]], Any]


def info_cost(info: Mapping[str, Any], where: str = "step", default: float | None = None) -> float:
    """``info["cost"]`` as a float (:func:`gdc_wrappers._checks.cost_from_info`: a missing
    cost is an error unless ``default`` is given)."""
    return cost_from_info(info, default=default, where=where)


def default_steps_per_second(metadata: Mapping[str, Any]) -> float:
    """``metadata["render_fps"]`` when it is a positive number, else 1.0."""
    fps = metadata.get("render_fps")
    if (
        isinstance(fps, int | float)
        and not isinstance(fps, bool)
        and math.isfinite(fps)
        and fps > 0
    ):
        return float(fps)
    return 1.0


def check_steps_per_second(value: float | None, metadata: Mapping[str, Any]) -> float:
    """Validate ``steps_per_second`` or take it from ``metadata``."""
    if value is None:
        return default_steps_per_second(metadata)
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value <= 0:
        raise ValueError(f"steps_per_second must be a finite number > 0, received {value!r}")
    return float(value)


class RecordEpisodeCost(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], gym.utils.RecordConstructorArgs
):
    """Record each episode's cost, violation flag, ERL and length in ``info``.

    At the end of an episode (``terminated`` or ``truncated``) ``info`` gets::

        info["episode_cost"] = {
            "cost": <sum of info["cost"] over the episode>,
            "violation": <True if any step had info["cost"] > 0>,
            "erl": <hazard steps per minute, eq. G.2>,
            "length": <number of steps T>,
            "violation_steps": <number of steps with info["cost"] > 0>,
            "hazard_steps": <number of steps with hazard(s_t)>,
        }

    ``violation_steps / length`` is the per-step violation rate of eq. G.1.
    ERL follows eq. G.2, ``60 * steps_per_second * hazard_steps / T``: the source
    prints ``60 * (1/T) * sum_t 1{hazard(s_t)}`` "per minute", which holds only if
    a step lasts one second, so the time unit is an explicit argument here. A
    state ``s_t`` is hazardous when ``hazard_fn(info_t)`` is true, by default when
    ``info_t["cost"] > 0`` (then ``hazard_steps == violation_steps``).

    The last ``buffer_length`` episodes are kept in ``cost_queue``,
    ``violation_queue``, ``erl_queue`` and ``length_queue``.

    Args:
        env: an environment reporting ``info["cost"]`` at every step.
        hazard_fn: ``hazard_fn(info) -> bool`` for the state reached by the step.
        steps_per_second: steps per second of simulated time (> 0). By default
            ``env.metadata["render_fps"]`` if set, else 1.0. ``render_fps`` is the
            rendering rate, which is the control rate only for environments that
            render once per step: pass the control rate explicitly when it is not.
        buffer_length: length of the queues.
        stats_key: the info key of the statistics.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import gdc_envs
        >>> env = RecordEpisodeCost(gym.make("GDC/OptimalTrap-v0"), steps_per_second=1.0)
        >>> _ = env.reset(seed=0)
        >>> done = False
        >>> while not done:  # straight into the death zone
        ...     _, _, terminated, truncated, info = env.step(np.array([1.0, -1.0], dtype=np.float32))
        ...     done = terminated or truncated
        >>> stats = info["episode_cost"]
        >>> stats["cost"], stats["violation"], stats["erl"] == 60.0 / stats["length"]
        (1.0, True, True)

    Change logs:
        * v0.1.0 - initially added.
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        hazard_fn: HazardFn | None = None,
        steps_per_second: float | None = None,
        buffer_length: int = 100,
        stats_key: str = "episode_cost",
    ) -> None:
        if hazard_fn is not None and not callable(hazard_fn):
            raise TypeError(f"hazard_fn must be callable or None, received {hazard_fn!r}")
        if (
            isinstance(buffer_length, bool)
            or not isinstance(buffer_length, int)
            or buffer_length < 1
        ):
            raise ValueError(f"buffer_length must be an integer >= 1, received {buffer_length!r}")
        if not isinstance(stats_key, str) or not stats_key:
            raise ValueError(f"stats_key must be a non-empty string, received {stats_key!r}")
        gym.utils.RecordConstructorArgs.__init__(
            self,
            hazard_fn=hazard_fn,
            steps_per_second=steps_per_second,
            buffer_length=buffer_length,
            stats_key=stats_key,
        )
        gym.Wrapper.__init__(self, env)
        self.steps_per_second = check_steps_per_second(steps_per_second, env.metadata)
        self.hazard_fn = hazard_fn
        self._stats_key = stats_key
        self.episode_count = 0
        self.cost_queue: deque[float] = deque(maxlen=buffer_length)
        self.violation_queue: deque[bool] = deque(maxlen=buffer_length)
        self.erl_queue: deque[float] = deque(maxlen=buffer_length)
        self.length_queue: deque[int] = deque(maxlen=buffer_length)
        self._clear()

    def _clear(self) -> None:
        self._cost = 0.0
        self._length = 0
        self._violations = 0
        self._hazards = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        self._clear()
        return super().reset(seed=seed, options=options)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        cost = info_cost(info, where=f"step {self._length + 1}")
        hazard = cost > 0 if self.hazard_fn is None else bool(self.hazard_fn(info))
        self._cost += cost
        self._length += 1
        self._violations += int(cost > 0)
        self._hazards += int(hazard)
        if terminated or truncated:
            if self._stats_key in info:
                raise ValueError(
                    f"info already holds {self._stats_key!r}; pass another stats_key to RecordEpisodeCost"
                )
            stats = {
                "cost": self._cost,
                "violation": self._violations > 0,
                "erl": 60.0 * self.steps_per_second * self._hazards / self._length,
                "length": self._length,
                "violation_steps": self._violations,
                "hazard_steps": self._hazards,
            }
            info[self._stats_key] = stats
            self.cost_queue.append(stats["cost"])
            self.violation_queue.append(stats["violation"])
            self.erl_queue.append(stats["erl"])
            self.length_queue.append(stats["length"])
            self.episode_count += 1
            self._clear()
        return obs, reward, terminated, truncated, info
