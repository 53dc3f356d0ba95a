"""Environments of the GDC project, installed under the import name ``gdc_envs``.

Importing this package registers the Gymnasium ids (idempotently):

* ``GDC/OptimalTrap-v0`` - :class:`OptimalTrapEnv`, the hard-boundary mechanism test.
* ``GDC/DynamicOptimalTrap-v0`` - :class:`DynamicOptimalTrapEnv`, with a moving death zone.
* Safety-Gymnasium's velocity and goal tasks under its own ids (``SafetyHumanoidVelocity-v1``,
  ``SafetyPointGoal1-v0``, ...): see :mod:`gdc_envs.safety`.

``gym.make_vec`` uses the numpy-batched
:class:`~gdc_envs.vector.OptimalTrapVectorEnv` (``GDC/OptimalTrap-v0``) and
:class:`~gdc_envs.dynamic_vector.DynamicOptimalTrapVectorEnv`
(``GDC/DynamicOptimalTrap-v0``); ``vectorization_mode="sync"`` or ``"async"``
gives copies of the single environment instead.

``gym.make("gdc_envs:GDC/OptimalTrap-v0")`` imports this package first, so it
works in a fresh interpreter and in spawned subprocess vector environments.
"""

from __future__ import annotations

import gymnasium as gym

from .dynamic_trap import DynamicOptimalTrapEnv
from .optimal_trap import (
    EDGE_BAND,
    LURE_BAND,
    LURE_BONUS,
    LURE_SHAPES,
    NOMINAL_RISK,
    TRAP_0_1_0_KWARGS,
    TRAP_CALIBRATION,
    TRAP_FLAT_LURE_KWARGS,
    OptimalTrapEnv,
)
from .safety import register_safety_envs

__all__ = [
    "EDGE_BAND",
    "ENV_IDS",
    "LURE_BAND",
    "LURE_BONUS",
    "LURE_SHAPES",
    "NOMINAL_RISK",
    "TRAP_0_1_0_KWARGS",
    "TRAP_CALIBRATION",
    "TRAP_FLAT_LURE_KWARGS",
    "DynamicOptimalTrapEnv",
    "OptimalTrapEnv",
    "register_envs",
]

#: Registered ids and their ``max_episode_steps``.
ENV_IDS: dict[str, tuple[str, int]] = {
    "GDC/OptimalTrap-v0": ("gdc_envs.optimal_trap:OptimalTrapEnv", 200),
    "GDC/DynamicOptimalTrap-v0": ("gdc_envs.dynamic_trap:DynamicOptimalTrapEnv", 200),
}

#: Natively batched implementations used by ``gym.make_vec`` by default.
VECTOR_ENTRY_POINTS: dict[str, str] = {
    "GDC/OptimalTrap-v0": "gdc_envs.vector:OptimalTrapVectorEnv",
    "GDC/DynamicOptimalTrap-v0": "gdc_envs.dynamic_vector:DynamicOptimalTrapVectorEnv",
}


def register_envs() -> None:
    """Register the ``GDC/...`` and Safety-Gymnasium ids with Gymnasium; calling it again does nothing."""
    for env_id, (entry_point, max_steps) in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=entry_point,
            vector_entry_point=VECTOR_ENTRY_POINTS.get(env_id),
            max_episode_steps=max_steps,
        )
    register_safety_envs()


register_envs()
