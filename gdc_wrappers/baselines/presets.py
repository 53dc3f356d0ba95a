"""Hyperparameter presets of the baselines (keyword arguments of each agent).

Contents:

* :data:`BASELINE_PRESETS` - ``preset name -> algorithm key -> kwargs``.
* :func:`preset_kwargs` - a copy of one entry, with a clear error for unknown names.
* :func:`default_preset` - the preset a factory picks for an env id.

``"table9"`` follows Table 9 of the source paper (cost limit ``d = 25``, KL
``delta = 0.01`` for PCPO, ``nu_0 = 1.0`` for FOCOPS, learning rate 3e-4,
``gamma = 0.99``, batch 256) with Table 8's ``[256, 256]`` ReLU networks.
Entries of Table 9 that do not apply are not used and are said so here:
PCPO and FOCOPS are on-policy, so the replay buffer size and the target
smoothing coefficient have no meaning for them, and PCPO has no Lagrange
multiplier (its "lambda_0 = 1.0" is ignored). Table 9 gives FOCOPS no trust
region and no temperature; the FOCOPS paper's ``delta = 0.02``,
``lambda = 1.5``, ``alpha_nu = 0.01`` and ``nu_max = 2`` are used. The batch
size 256 is the minibatch of the critic (and FOCOPS actor) epochs; PCPO's
natural-gradient step uses the whole rollout.

``"optimal_trap"`` suits ``GDC/OptimalTrap-v0``: episodes last at most 200
steps and the cost is one terminal violation per episode, so the per-episode
cost is in ``{0, 1}`` and ``d = 25`` can never bind. The limit there is in
violations per episode, ``d = 0.05`` (at most 5% of episodes may crash), the
episode window of the cost estimate is 40 episodes (resolution 0.025), and
FOCOPS's ``alpha_nu`` is raised to 0.2 because ``d - J_c`` is about 25 times
smaller than on the Safety-Gymnasium scale.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["BASELINE_PRESETS", "default_preset", "preset_kwargs"]

_ONPOLICY_TABLE9: dict[str, Any] = {
    "lr": 3e-4,
    "gamma": 0.99,
    "cost_gamma": 0.99,
    "batch_size": 256,
    "hidden_sizes": (256, 256),
    "activation": "relu",
    "cost_limit": 25.0,
    "num_envs": 4,
    "n_steps": 256,
}
_ONPOLICY_TRAP: dict[str, Any] = {
    **_ONPOLICY_TABLE9,
    "cost_limit": 0.05,
    "n_steps": 200,
    "episode_window": 40,
}
_SAC_TABLE9: dict[str, Any] = {
    "learning_rate": 3e-4,
    "buffer_size": 1_000_000,
    "batch_size": 256,
    "gamma": 0.99,
    "tau": 0.005,
    "ent_coef": "auto_0.2",
    "lagrange_init": 1.0,
    "cost_limit": 25.0,
    "policy_kwargs": {"net_arch": [256, 256]},
}

#: preset name -> algorithm key (as in ``BASELINES``) -> constructor kwargs.
BASELINE_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "table9": {
        "pcpo": {**_ONPOLICY_TABLE9, "target_kl": 0.01},
        "focops": {**_ONPOLICY_TABLE9, "nu_init": 1.0, "temperature": 1.5, "delta": 0.02},
        "sac-lag": dict(_SAC_TABLE9),
    },
    "optimal_trap": {
        "pcpo": {**_ONPOLICY_TRAP, "target_kl": 0.01},
        "focops": {
            **_ONPOLICY_TRAP,
            "nu_init": 1.0,
            "temperature": 1.5,
            "delta": 0.02,
            "nu_lr": 0.2,
        },
        "sac-lag": {**_SAC_TABLE9, "cost_limit": 0.05},
    },
}


def preset_kwargs(algorithm: str, preset: str) -> dict[str, Any]:
    """A deep copy of ``BASELINE_PRESETS[preset][algorithm]``.

    Example:
        >>> preset_kwargs("pcpo", "table9")["cost_limit"]
        25.0
    """
    if preset not in BASELINE_PRESETS:
        raise ValueError(f"preset must be one of {sorted(BASELINE_PRESETS)}, received {preset!r}")
    entries = BASELINE_PRESETS[preset]
    if algorithm not in entries:
        raise ValueError(f"algorithm must be one of {sorted(entries)}, received {algorithm!r}")
    return copy.deepcopy(entries[algorithm])


def default_preset(env_id: str) -> str:
    """``"optimal_trap"`` for the project's Optimal Trap ids, ``"table9"`` otherwise.

    Example:
        >>> default_preset("GDC/OptimalTrap-v0"), default_preset("Pendulum-v1")
        ('optimal_trap', 'table9')
    """
    return "optimal_trap" if "OptimalTrap" in env_id else "table9"
