"""Safety-Gymnasium's benchmark tasks on Gymnasium 1.x (``gdc_envs.safety``).

:func:`register_safety_envs` (called when :mod:`gdc_envs` is imported)
registers, under Safety-Gymnasium's own ids:

* the velocity tasks ``SafetyHumanoidVelocity-v1``, ``SafetyAntVelocity-v1``,
  ``SafetyHalfCheetahVelocity-v1``, ``SafetyHopperVelocity-v1``,
  ``SafetyWalker2dVelocity-v1`` and ``SafetySwimmerVelocity-v1``, native on
  Gymnasium's MuJoCo v5 robots (:mod:`gdc_envs.safety.velocity`; needs
  ``mujoco``). ``gym.make(id, compat="safety-gymnasium")`` gives
  Safety-Gymnasium's observation and reward;
* the goal tasks ``SafetyPointGoal1-v0`` and ``SafetyCarGoal1-v0``, which run
  the real Safety-Gymnasium 1.0.0 in a Python 3.10 worker process
  (:mod:`gdc_envs.safety.bridge`; set it up once with
  :func:`gdc_envs.safety.setup.setup_safety_gymnasium`).

Every task reports its cost as ``info["cost"]``. The entry points are strings:
registering imports neither MuJoCo nor Safety-Gymnasium.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["GOAL_ENV_IDS", "SAFETY_ENV_IDS", "VELOCITY_ENV_IDS", "register_safety_envs"]

#: Velocity tasks: id -> entry point (all 1000-step episodes).
VELOCITY_ENV_IDS: dict[str, str] = {
    f"Safety{robot}Velocity-v1": f"gdc_envs.safety.velocity:Safety{robot}VelocityEnv"
    for robot in ("Humanoid", "Ant", "HalfCheetah", "Hopper", "Walker2d", "Swimmer")
}

#: Goal tasks run through the Safety-Gymnasium worker (1000-step episodes).
GOAL_ENV_IDS: tuple[str, ...] = ("SafetyPointGoal1-v0", "SafetyCarGoal1-v0")

#: Every id this subpackage registers.
SAFETY_ENV_IDS: tuple[str, ...] = (*VELOCITY_ENV_IDS, *GOAL_ENV_IDS)

_MAX_EPISODE_STEPS = 1000


def register_safety_envs() -> None:
    """Register the Safety-Gymnasium ids with Gymnasium; calling it again does nothing."""
    for env_id, entry_point in VELOCITY_ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=_MAX_EPISODE_STEPS)
    for env_id in GOAL_ENV_IDS:
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="gdc_envs.safety.bridge:SafetyGymnasiumEnv",
                max_episode_steps=_MAX_EPISODE_STEPS,
                kwargs={"task": env_id},
            )
