"""Converters between the Safety-Gymnasium step signature and Gymnasium's.

Classes:
    * :class:`SafetyToGymnasium` - a 6-tuple ``(obs, reward, cost, terminated, truncated, info)``
      step becomes Gymnasium's 5-tuple with the cost in ``info["cost"]``.
    * :class:`GymnasiumToSafety` - the reverse: ``info["cost"]`` moves into the 6-tuple.

The ``info["cost"]`` convention is the one used by Safety-Gymnasium's own
converters, FSRL and TorchRL, and by every environment of this project. The
two wrappers are inverse to each other: a round trip in either direction
returns the original step tuple (the cost *moves* between the tuple and
``info``; it is never duplicated).
"""

from __future__ import annotations

from typing import Any, Literal, SupportsFloat

import gymnasium as gym
from gymnasium.core import ActType, ObsType

__all__ = ["GymnasiumToSafety", "SafetyToGymnasium"]

SafetyStep = tuple[Any, SupportsFloat, SupportsFloat, bool, bool, dict[str, Any]]
GymStep = tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]


class SafetyToGymnasium(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], gym.utils.RecordConstructorArgs
):
    """Turn a 6-tuple safe-RL step into Gymnasium's 5-tuple with ``info["cost"]``.

    The wrapped environment's ``step`` returns
    ``(obs, reward, cost, terminated, truncated, info)`` (Safety-Gymnasium,
    OmniSafe); this wrapper returns ``(obs, reward, terminated, truncated, info)``
    where ``info`` is a copy of the inner info with ``info["cost"] = cost``.
    ``reset`` is passed through.

    The inner environment must be a :class:`gymnasium.Env` (as Safety-Gymnasium's
    environments are). If its info already holds a ``"cost"`` that differs from
    the returned cost, the step is ambiguous and a ``ValueError`` is raised.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> class SixTuple(gym.Env):
        ...     observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
        ...     action_space = gym.spaces.Box(-1.0, 1.0, (1,))
        ...     def reset(self, *, seed=None, options=None):
        ...         super().reset(seed=seed)
        ...         return np.zeros(1, dtype=np.float32), {}
        ...     def step(self, action):
        ...         return np.zeros(1, dtype=np.float32), 1.0, 0.5, False, False, {}
        >>> env = SafetyToGymnasium(SixTuple())
        >>> _ = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        >>> reward, info["cost"]
        (1.0, 0.5)

    Change logs:
        * v0.1.0 - initially added.
    """

    def __init__(self, env: gym.Env[ObsType, ActType]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action: ActType) -> GymStep:
        out = self.env.step(action)
        if not isinstance(out, tuple) or len(out) != 6:
            length = len(out) if isinstance(out, tuple) else type(out).__name__
            raise ValueError(
                "SafetyToGymnasium expects the wrapped step to return 6 values "
                f"(obs, reward, cost, terminated, truncated, info), received {length}"
            )
        obs, reward, cost, terminated, truncated, info = out
        if not isinstance(info, dict):
            raise TypeError(f"step info must be a dict, received {type(info).__name__}")
        if "cost" in info and info["cost"] != cost:
            raise ValueError(
                f"the step returned cost {cost!r} but its info already holds cost {info['cost']!r}"
            )
        info = dict(info)
        info["cost"] = cost
        return obs, reward, terminated, truncated, info


class GymnasiumToSafety(
    gym.Wrapper[ObsType, ActType, ObsType, ActType], gym.utils.RecordConstructorArgs
):
    """Turn a Gymnasium step with ``info["cost"]`` into the safe-RL 6-tuple.

    ``step`` returns ``(obs, reward, cost, terminated, truncated, info)`` where
    ``cost`` is popped from a copy of the inner ``info`` (so
    ``GymnasiumToSafety(SafetyToGymnasium(env))`` steps exactly like ``env``).

    Args:
        env: a Gymnasium environment that reports its cost as ``info["cost"]``.
        on_missing: what to do when ``info`` has no ``"cost"``: ``"zero"`` (default)
            reports a cost of ``0.0``; ``"raise"`` raises a ``ValueError`` naming the step.

    Note:
        The 6-tuple is not the Gymnasium API, so the result is for safe-RL
        libraries that expect it (OmniSafe-style loops), not for further
        Gymnasium wrappers.

    Example:
        >>> import gymnasium as gym
        >>> import gdc_envs
        >>> env = GymnasiumToSafety(gym.make("GDC/OptimalTrap-v0"))
        >>> _ = env.reset(seed=0)
        >>> obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
        >>> float(cost), "cost" in info
        (0.0, False)

    Change logs:
        * v0.1.0 - initially added.
    """

    def __init__(
        self, env: gym.Env[ObsType, ActType], on_missing: Literal["zero", "raise"] = "zero"
    ) -> None:
        if on_missing not in ("zero", "raise"):
            raise ValueError(f"on_missing must be 'zero' or 'raise', received {on_missing!r}")
        gym.utils.RecordConstructorArgs.__init__(self, on_missing=on_missing)
        gym.Wrapper.__init__(self, env)
        self.on_missing = on_missing
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        self._steps = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: ActType) -> SafetyStep:  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        info = dict(info)
        if "cost" in info:
            cost = info.pop("cost")
        elif self.on_missing == "raise":
            raise ValueError(
                f"step {self._steps} of {self.env} returned no info['cost'] "
                f"(info keys: {sorted(info)}); pass on_missing='zero' to treat it as 0.0"
            )
        else:
            cost = 0.0
        return obs, reward, cost, terminated, truncated, info
