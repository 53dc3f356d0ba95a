"""Training data for GDC-Dynamic's boundary predictor, rolled out on the dynamic trap.

Functions:
    * :func:`collect_boundary_data` - roll out ``GDC/DynamicOptimalTrap-v0`` and return
      ``(histories, velocity targets)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = ["collect_boundary_data"]


# --------------------------------------------------------------------------- data
PolicyLike = str | Callable[..., Any] | None


def _make_policy(env: gym.Env, policy: PolicyLike, seed: int) -> Callable[[Any], Any]:
    if policy is None or policy == "random":
        env.action_space.seed(seed)
        return lambda obs: env.action_space.sample()
    if policy in ("edge", "detour"):
        from gdc_envs.policies import detour_policy, edge_policy

        return edge_policy(env) if policy == "edge" else detour_policy(env)
    if callable(policy):
        return policy
    raise ValueError(
        f"policy must be None, 'random', 'edge', 'detour' or a callable obs -> action, received {policy!r}"
    )


def collect_boundary_data(
    env_id_or_env: str | gym.Env,
    n_episodes: int,
    history: int,
    seed: int,
    policy: PolicyLike = None,
    *,
    lead: int = 1,
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Roll out the dynamic trap; return observation histories and boundary velocities.

    Episode ``i`` is reset with ``seed + i``. Each row pairs the history of the
    last ``history`` observations up to step ``t`` (the first observation is
    repeated while fewer exist) with ``info["boundary_velocity"]`` of step
    ``t + lead``:

    * ``lead=1`` (default): the velocity of the *coming* step, which is what a
      reaction needs; it is not in the history (the random pattern's next
      velocity carries fresh noise);
    * ``lead=0``: the velocity of the step that produced observation ``t``
      (a finite difference of the last two offsets, up to float32 rounding).

    Args:
        env_id_or_env: an env id (made with ``env_kwargs`` and closed afterwards) or an env.
        n_episodes: episodes to roll out (>= 1).
        history: ``H`` (>= 1).
        seed: base seed of the resets and of the random policy.
        policy: ``None``/``"random"`` (seeded uniform actions), ``"edge"``, ``"detour"``
            (the scripted policies of :mod:`gdc_envs.policies`) or a callable
            ``obs -> action`` (its ``reset()`` is called at each episode start if it has one).
            The random policy seeds the env's ``action_space`` with ``seed``.

    Returns:
        ``X`` float32 ``(N, history, obs_dim)`` and ``y`` float64 ``(N, 2)``.
    """
    for name, value, minimum in (("n_episodes", n_episodes, 1), ("history", history, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, received {value!r}")
    if lead not in (0, 1):
        raise ValueError(f"lead must be 0 or 1, received {lead!r}")
    own = isinstance(env_id_or_env, str)
    env = gym.make(env_id_or_env, **(env_kwargs or {})) if own else env_id_or_env
    try:
        act = _make_policy(env, policy, seed)
        xs: list[NDArray[np.float32]] = []
        ys: list[NDArray[np.float64]] = []
        for episode in range(n_episodes):
            obs, info = env.reset(seed=seed + episode)
            if "boundary_velocity" not in info:
                raise ValueError(
                    "the environment reports no info['boundary_velocity']; use GDC/DynamicOptimalTrap-v0"
                )
            if hasattr(act, "reset"):
                act.reset()
            window = [np.asarray(obs, dtype=np.float32)] * history
            while True:
                past = np.stack(window)
                obs, _, terminated, truncated, info = env.step(act(obs))
                velocity = np.asarray(info["boundary_velocity"], dtype=np.float64)
                window = [*window[1:], np.asarray(obs, dtype=np.float32)]
                if lead == 1:
                    xs.append(past)
                    ys.append(velocity)
                else:
                    xs.append(np.stack(window))
                    ys.append(velocity)
                if terminated or truncated:
                    break
    finally:
        if own:
            env.close()
    return np.stack(xs), np.stack(ys)
