"""Gymnasium wrappers of the GDC project, grouped by concern.

Modules and classes:
    * :mod:`.shaping` - :class:`GDCShapeReward`: collection-time GDC reward shaping for
      agents that cannot be hooked (uses the critic of collection time).
    * :mod:`.cost` - :class:`RecordEpisodeCost`: episode cost, violation flag, ERL and length
      in ``info["episode_cost"]``, next to Gymnasium's ``RecordEpisodeStatistics``.
    * :mod:`.compat` - :class:`SafetyToGymnasium` and :class:`GymnasiumToSafety`: converters
      between the Safety-Gymnasium 6-tuple step and Gymnasium's 5-tuple with ``info["cost"]``.
    * :mod:`.vector` - vector-environment versions of :class:`GDCShapeReward` and
      :class:`RecordEpisodeCost` (same names, as in ``gymnasium.wrappers.vector``).

Names are loaded on first use, so importing the cost or converter wrappers does
not import torch.
"""

from __future__ import annotations

from .._lazy import lazy_loader

__all__ = [
    "GDCShapeReward",
    "GymnasiumToSafety",
    "RecordEpisodeCost",
    "SafetyToGymnasium",
    "real_next_obs",
    "vector_costs",
]

_LAZY: dict[str, str] = {
    "GDCShapeReward": ".shaping",
    "RecordEpisodeCost": ".cost",
    "GymnasiumToSafety": ".compat",
    "SafetyToGymnasium": ".compat",
    "real_next_obs": ".infos",
    "vector_costs": ".infos",
}


__getattr__, __dir__ = lazy_loader(__name__, _LAZY, globals())
