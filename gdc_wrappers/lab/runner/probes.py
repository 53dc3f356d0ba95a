"""What the experiments measure on a trained agent besides its evaluation episodes.

Functions:
    * :func:`q_critic` - the minimum of an SB3 SAC-like agent's target q-networks.
    * :func:`kappa_rollouts` - Fig. 2(c): kappa along the agent's own rollouts, and whether
      a failure follows within :data:`FAILURE_HORIZON` steps.
    * :func:`risk_field` - Fig. 3: ``kappa(s, pi(s))`` of the agent's critic over the arena.
    * :func:`margin_check` - Fig. 4: Proposition 4.1 at the agent's visited states.

Values:
    * :data:`FAILURE_HORIZON` - steps ahead within which a visited state counts as
      "followed by a failure".

The risk is read from the agent's target critic (the minimum of its q-networks, as in
training) with the policy's deterministic action: it shows where the critic the agent
trained with sees a steep or sharply curved landscape along the actions it takes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FAILURE_HORIZON", "kappa_rollouts", "margin_check", "q_critic", "risk_field"]

#: Steps ahead within which a visited state counts as "followed by a failure" (Fig. 2(c)).
FAILURE_HORIZON = 10


def q_critic(agent: Any) -> Callable[[Any, Any], Any] | None:
    """The minimum of the target q-networks of an SB3 SAC-like agent, else ``None``."""
    critic = getattr(agent, "critic_target", None)
    if critic is None or not hasattr(agent, "actor"):
        return None
    from ...core.hook import min_critic

    return min_critic(critic)


def kappa_rollouts(
    agent: Any, config: Any, env_id: str, episodes: int, seed: int, env_kwargs: dict[str, Any]
) -> dict[str, Any]:
    """kappa(s, pi(s)) of the agent's own critic at every visited state of ``episodes``
    stochastic rollouts, and whether the episode fails within :data:`FAILURE_HORIZON`
    steps of it (Fig. 2(c)); ``{}`` for an agent without a target critic."""
    import gymnasium as gym
    import torch

    from ...core.risk import geometric_risk

    critic = q_critic(agent)
    if critic is None:
        return {}
    env = gym.make(env_id, **env_kwargs)
    kappas: list[float] = []
    labels: list[bool] = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        visited = [np.asarray(obs, dtype=np.float32)]
        crashed = False
        while True:
            action, _ = agent.predict(obs, deterministic=False)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                crashed = bool(info.get("crashed", False))
                break
            visited.append(np.asarray(obs, dtype=np.float32))
        states = torch.as_tensor(np.stack(visited)).to(agent.device)
        with torch.no_grad():
            actions = agent.actor(states, deterministic=True)
        kappa = geometric_risk(critic, states, actions, config).kappa.cpu().double().numpy()
        n = len(visited)
        fails = [crashed and (n - 1 - t) < FAILURE_HORIZON for t in range(n)]
        kappas.extend(np.where(np.isfinite(kappa), kappa, np.nan).tolist())
        labels.extend(fails)
    env.close()
    risk = env_kwargs.get("risk")
    return {
        "kappa": kappas,
        "fails_soon": labels,
        "horizon": FAILURE_HORIZON,
        "risk": None if risk is None else float(risk),
    }


def risk_field(
    model: Any, config: Any, env: Any, size: int = 48
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``kappa(s, pi(s))`` on a ``size x size`` grid of the arena.

    Args:
        model: a trained SB3 SAC (``critic_target`` and ``actor``); 2-D positional observations.
        config: the :class:`~gdc_wrappers.config.GDCConfig` of the risk metric.
        env: the (unwrapped) Optimal Trap env, for :meth:`arena_grid`.
        size: grid size.

    Returns:
        ``(X, Y, kappa)``, each ``(size, size)``, row 0 at the top (largest y); samples whose
        risk estimate fell back are NaN.
    """
    import torch

    from ...core.hook import min_critic
    from ...core.risk import geometric_risk

    X, Y = env.arena_grid(size)
    obs = torch.as_tensor(np.stack([X.ravel(), Y.ravel()], axis=1), dtype=torch.float32)
    obs = obs.to(model.device)
    with torch.no_grad():
        actions = model.actor(obs, deterministic=True)
        est = geometric_risk(
            min_critic(model.critic_target),
            obs,
            actions,
            config,
            action_low=-torch.ones(actions.shape[1], device=actions.device),
            action_high=torch.ones(actions.shape[1], device=actions.device),
        )
    kappa = est.kappa.detach().cpu().double().numpy()
    kappa[~np.isfinite(kappa)] = np.nan
    return X, Y, kappa.reshape(X.shape)


def margin_check(
    agent: Any, config: Any, env_id: str, env_kwargs: dict[str, Any], seed: int
) -> dict[str, Any]:
    """Fig. 4: Proposition 4.1 as printed and corrected at the agent's visited states
    (:func:`gdc_theory.rollout_margin.rollout_check`, 3 deterministic episodes)."""
    from gdc_theory.rollout_margin import rollout_check

    from ..records import jsonable

    def policy(obs: Any, info: Any = None) -> Any:
        return agent.predict(obs, deterministic=True)[0]

    check = rollout_check(
        q_critic(agent),
        env_id=env_id,
        policy=policy,
        n_episodes=3,
        seed=seed,
        config=config,
        env_kwargs=env_kwargs,
    )
    return jsonable(check.to_dict())
