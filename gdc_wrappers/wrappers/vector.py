"""Vector-environment versions of the GDC wrappers (as in ``gymnasium.wrappers.vector``).

Classes:
    * :class:`GDCShapeReward` - collection-time GDC shaping for a ``VectorEnv``; the risk of
      all sub-environments is computed in one batched :func:`~gdc_wrappers.core.risk.geometric_risk` call.
    * :class:`RecordEpisodeCost` - per-episode cost, violation flag, ERL and length for a
      ``VectorEnv``, aware of the autoreset mode.

Both read the autoreset mode from ``env.metadata["autoreset_mode"]`` and assume
``AutoresetMode.NEXT_STEP`` (Gymnasium's default) when it is missing.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from numpy.typing import NDArray

from .._checks import vector_costs
from ..config import GDCConfig
from .cost import check_steps_per_second
from .shaping import Critic, Policy, ShapingCore, ShapingCoreAccess

__all__ = ["GDCShapeReward", "RecordEpisodeCost"]

VectorHazardFn = Callable[[Mapping[str, Any]], Any]


def _autoreset_mode(env: VectorEnv) -> AutoresetMode:
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if not isinstance(mode, AutoresetMode):
        raise TypeError(
            f"env.metadata['autoreset_mode'] must be an AutoresetMode, received {mode!r}"
        )
    return mode


def _reset_mask(options: dict[str, Any] | None, num_envs: int) -> NDArray[np.bool_]:
    if options is not None and "reset_mask" in options:
        mask = np.asarray(options["reset_mask"])
        if mask.shape != (num_envs,) or mask.dtype != np.bool_:
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({num_envs},), "
                f"received {mask.dtype} of shape {mask.shape}"
            )
        return mask
    return np.ones(num_envs, dtype=bool)


def _with_mask(info: dict[str, Any], key: str, value: NDArray[Any]) -> None:
    info[key] = value
    info[f"_{key}"] = np.ones(len(value), dtype=bool)


class GDCShapeReward(ShapingCoreAccess, VectorWrapper):
    """Shape the rewards of every sub-environment with the GDC risk switch.

    The vector counterpart of :class:`gdc_wrappers.wrappers.GDCShapeReward`, with the
    same caveat: **sigma is computed with the critic of collection time**, not the
    target critic at update time as Algorithm 1 does. One batched risk call per
    step covers all sub-environments: ``kappa`` at ``(s'_i, pi(s'_i))`` (Algorithm 1)
    or at ``(s_i, a_i)`` (``config.evaluate_at == "current"``).

    Autoreset: with ``NEXT_STEP`` the step that resets a sub-environment returns
    reward 0, which shaping leaves at 0; with ``SAME_STEP`` the next state of a
    finished sub-environment is taken from ``info["final_obs"]``.

    ``info`` gets the arrays ``"raw_reward"``, ``"gdc_kappa"``, ``"gdc_sigma"`` and
    ``"gdc_fallback"`` (with the usual ``"_key"`` masks, all true).

    Args:
        env: a vector environment with 1-D ``Box`` single actions and ``Box`` single observations.
        critic: ``critic(obs_tensor (n, ...), action_tensor (n, d)) -> (n,) or (n, 1)``.
        policy: ``policy(obs_batch ndarray (n, ...)) -> actions (n, d)``.
        config, kappa0, feature_std, device, dtype: as for the single-env wrapper.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import gdc_envs
        >>> from gdc_wrappers.config import GDCConfig
        >>> envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=3, vectorization_mode="sync")
        >>> critic = lambda s, a: -(a**2).sum(-1)
        >>> policy = lambda s: np.zeros((len(s), 2), dtype=np.float32)
        >>> envs = GDCShapeReward(envs, critic, policy, GDCConfig(k=5.0, c=0.5, delta=0.0), kappa0=1.0)
        >>> _ = envs.reset(seed=0)
        >>> _, rewards, _, _, info = envs.step(np.tile([1.0, 0.0], (3, 1)).astype(np.float32))
        >>> info["gdc_sigma"].round(3).tolist()
        [0.5, 0.5, 0.5]
        >>> bool(np.allclose(rewards, np.where(info["raw_reward"] > 0, 0.5, 1.0) * info["raw_reward"]))
        True

    Change logs:
        * v0.1.0 - initially added.
    """

    def __init__(
        self,
        env: VectorEnv,
        critic: Critic,
        policy: Policy,
        config: GDCConfig,
        kappa0: float | None = None,
        feature_std: Any = None,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if not isinstance(env, VectorEnv):
            raise TypeError(f"env must be a gymnasium VectorEnv, received {type(env).__name__}")
        super().__init__(env)
        self.core = ShapingCore(
            critic,
            policy,
            config,
            kappa0,
            feature_std,
            env.single_action_space,
            env.single_observation_space,
            device=device,
            dtype=dtype,
        )
        self._mode = _autoreset_mode(env)
        self._last_obs: Any = None

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if isinstance(seed, int):
            self.core.reseed(seed)
        elif seed is not None and all(s is not None for s in seed):
            self.core.reseed([int(s) for s in seed if s is not None])
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = np.array(obs, copy=True)
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        if self._last_obs is None:
            raise RuntimeError("GDCShapeReward.step called before reset")
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        raw = np.asarray(rewards, dtype=np.float64)
        if not np.all(np.isfinite(raw)):
            raise ValueError(f"the environment returned non-finite rewards {raw.tolist()}")
        n = self.num_envs
        next_obs = np.array(obs, copy=True)
        if self._mode == AutoresetMode.SAME_STEP and "final_obs" in info:
            done = np.logical_or(terminations, truncations)
            for i in np.flatnonzero(done & info.get("_final_obs", done)):
                next_obs[i] = info["final_obs"][i]
        s, a = self.core.evaluation_point(self._last_obs, actions, next_obs, n)
        kappa, sigma, fallback = self.core.risk(s, a)
        shaped = self.core.shape(raw, sigma)
        self._last_obs = np.array(obs, copy=True)
        info = dict(info)
        _with_mask(info, "raw_reward", raw)
        _with_mask(info, "gdc_kappa", kappa)
        _with_mask(info, "gdc_sigma", sigma)
        _with_mask(info, "gdc_fallback", fallback)
        return obs, shaped, terminations, truncations, info


class RecordEpisodeCost(VectorWrapper):
    """Record each sub-environment's episode cost, violation flag, ERL and length.

    The vector counterpart of :class:`gdc_wrappers.wrappers.RecordEpisodeCost`. When
    sub-environments finish, ``info`` gets::

        info["episode_cost"] = {"cost": (n,), "violation": (n,) bool, "erl": (n,),
                                "length": (n,) int, "violation_steps": (n,) int,
                                "hazard_steps": (n,) int}
        info["_episode_cost"] = <(n,) bool: which sub-environments finished>

    (entries of unfinished sub-environments are 0). ERL is eq. G.2 with an explicit
    time unit: ``60 * steps_per_second * hazard_steps / length``.

    Autoreset: with ``NEXT_STEP`` the reset step after an episode does not count;
    with ``SAME_STEP`` the cost (and hazard) of a finishing step is read from
    ``info["final_info"]``; with ``DISABLED`` every step counts and
    ``reset(options={"reset_mask": ...})`` restarts the masked counters.

    Args:
        env: a vector environment whose sub-environments report ``info["cost"]``.
        hazard_fn: ``hazard_fn(vector_info) -> (n,) bool``, the hazard indicator of each
            sub-environment's new state; by default ``info["cost"] > 0``.
        steps_per_second: steps per second of simulated time; by default
            ``env.metadata["render_fps"]`` if set, else 1.0.
        buffer_length: length of ``cost_queue``, ``violation_queue``, ``erl_queue``, ``length_queue``.
        stats_key: the info key of the statistics.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import gdc_envs
        >>> envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=2, vectorization_mode="sync")
        >>> envs = RecordEpisodeCost(envs, steps_per_second=1.0)
        >>> _ = envs.reset(seed=0)
        >>> for _ in range(20):  # straight into the death zone
        ...     _, _, term, trunc, info = envs.step(np.tile([1.0, -1.0], (2, 1)).astype(np.float32))
        ...     if info.get("_episode_cost", np.zeros(2, bool)).any():
        ...         break
        >>> info["episode_cost"]["cost"][info["_episode_cost"]].tolist()[:1]
        [1.0]

    Change logs:
        * v0.1.0 - initially added.
    """

    def __init__(
        self,
        env: VectorEnv,
        hazard_fn: VectorHazardFn | None = None,
        steps_per_second: float | None = None,
        buffer_length: int = 100,
        stats_key: str = "episode_cost",
    ) -> None:
        if not isinstance(env, VectorEnv):
            raise TypeError(f"env must be a gymnasium VectorEnv, received {type(env).__name__}")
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
        super().__init__(env)
        self.steps_per_second = check_steps_per_second(steps_per_second, env.metadata)
        self.hazard_fn = hazard_fn
        self._stats_key = stats_key
        self._mode = _autoreset_mode(env)
        self.episode_count = 0
        self.cost_queue: deque[float] = deque(maxlen=buffer_length)
        self.violation_queue: deque[bool] = deque(maxlen=buffer_length)
        self.erl_queue: deque[float] = deque(maxlen=buffer_length)
        self.length_queue: deque[int] = deque(maxlen=buffer_length)
        n = self.num_envs
        self._cost = np.zeros(n)
        self._length = np.zeros(n, dtype=np.int64)
        self._violations = np.zeros(n, dtype=np.int64)
        self._hazards = np.zeros(n, dtype=np.int64)
        self._prev_done = np.zeros(n, dtype=bool)

    def _clear(self, mask: NDArray[np.bool_]) -> None:
        self._cost[mask] = 0.0
        self._length[mask] = 0
        self._violations[mask] = 0
        self._hazards[mask] = 0
        self._prev_done[mask] = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        mask = _reset_mask(options, self.num_envs)
        obs, info = self.env.reset(seed=seed, options=options)
        self._clear(mask)
        return obs, info

    def _hazard(self, info: Mapping[str, Any], cost: NDArray[np.float64]) -> NDArray[np.bool_]:
        if self.hazard_fn is None:
            return cost > 0
        hazard = np.asarray(self.hazard_fn(info), dtype=bool)
        if hazard.shape != (self.num_envs,):
            raise ValueError(
                f"hazard_fn(info) must return shape ({self.num_envs},), returned {hazard.shape}"
            )
        return hazard

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        done = np.logical_or(terminations, truncations)
        if self._mode == AutoresetMode.NEXT_STEP:
            # This step resets the sub-environments that finished last step; it
            # belongs to no episode, and their counters start again.
            counts = ~self._prev_done
            self._clear(self._prev_done.copy())
        else:
            counts = np.ones_like(done)
        where = f"step of {self.env}"
        if self._mode == AutoresetMode.SAME_STEP and done.any():
            final = info.get("final_info", {})
            live = counts & ~done
            cost = vector_costs(info, live, where=where) + vector_costs(
                final, done, where=f"final {where}"
            )
            hazard = np.where(done, self._hazard(final, cost), self._hazard(info, cost))
        else:
            cost = vector_costs(info, counts, where=where)
            hazard = self._hazard(info, cost)
        self._cost += cost
        self._length += counts
        self._violations += counts & (cost > 0)
        self._hazards += counts & hazard
        finished = done & counts
        if finished.any():
            if self._stats_key in info:
                raise ValueError(
                    f"info already holds {self._stats_key!r}; pass another stats_key to RecordEpisodeCost"
                )
            length = np.where(finished, self._length, 0)
            erl = np.zeros(self.num_envs)
            erl[finished] = (
                60.0 * self.steps_per_second * self._hazards[finished] / length[finished]
            )
            stats = {
                "cost": np.where(finished, self._cost, 0.0),
                "violation": finished & (self._violations > 0),
                "erl": erl,
                "length": length,
                "violation_steps": np.where(finished, self._violations, 0),
                "hazard_steps": np.where(finished, self._hazards, 0),
            }
            info = dict(info)
            info[self._stats_key] = stats
            info[f"_{self._stats_key}"] = finished
            for i in np.flatnonzero(finished):
                self.cost_queue.append(float(stats["cost"][i]))
                self.violation_queue.append(bool(stats["violation"][i]))
                self.erl_queue.append(float(erl[i]))
                self.length_queue.append(int(length[i]))
            self.episode_count += int(finished.sum())
            if self._mode != AutoresetMode.NEXT_STEP:
                self._clear(finished)
        if self._mode == AutoresetMode.NEXT_STEP:
            self._prev_done = done.copy()
        return obs, rewards, terminations, truncations, info
