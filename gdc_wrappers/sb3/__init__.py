"""A-GDC for Stable-Baselines3 SAC (the SB3 adapter around :mod:`gdc_wrappers.core`).

Modules:
    * :mod:`~gdc_wrappers.sb3.buffers` - :class:`GDCReplayBuffer` (stores costs, relabels rewards).
    * :mod:`~gdc_wrappers.sb3.state` - :class:`GDCState` (controller and sampler, saved with the model).
    * :mod:`~gdc_wrappers.sb3.sac` - :class:`AGDCSAC`, the SB3 algorithm class, and
      :func:`make_agdc_sac`, :func:`attach_gdc`, :func:`load_agdc_sac`.
    * :mod:`~gdc_wrappers.sb3.callbacks` - :class:`GDCCallback`, :class:`HardTargetSync`,
      :class:`EpisodeOutcomes`.
    * :mod:`~gdc_wrappers.sb3.safe_load` - loading zips without unpickling (the default of
      :meth:`AGDCSAC.load`), :class:`~gdc_wrappers.sb3.safe_load.RefusedModelError`.

The names below are this package's public API for good: saved SB3 zips refer to
``gdc_wrappers.sb3.GDCReplayBuffer`` and ``gdc_wrappers.sb3.GDCState`` by this path.
"""

from __future__ import annotations

from .buffers import GDCReplayBuffer, sample_arrays
from .callbacks import EpisodeOutcomes, GDCCallback, HardTargetSync
from .sac import AGDCSAC, attach_gdc, load_agdc_sac, make_agdc_sac
from .state import GDCState

__all__ = [
    "AGDCSAC",
    "EpisodeOutcomes",
    "GDCCallback",
    "GDCReplayBuffer",
    "GDCState",
    "HardTargetSync",
    "attach_gdc",
    "load_agdc_sac",
    "make_agdc_sac",
    "sample_arrays",
]

# Pickles (SB3's saved zips) name these classes by the stable package path.
AGDCSAC.__module__ = __name__
GDCReplayBuffer.__module__ = __name__
GDCState.__module__ = __name__
