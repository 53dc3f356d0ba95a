"""A-GDC for Stable-Baselines3 SAC (the SB3 adapter around :mod:`gdc_wrappers.core`).

The names below are this package's public API for good: saved SB3 zips refer to
``gdc_wrappers.sb3.GDCReplayBuffer`` and ``gdc_wrappers.sb3.GDCState`` by this path.
"""

from __future__ import annotations

from .buffers import (
    GDCCallback,
    GDCReplayBuffer,
    GDCState,
    HardTargetSync,
    attach_gdc,
    load_agdc_sac,
    make_agdc_sac,
    sample_arrays,
)

__all__ = [
    "GDCCallback",
    "GDCReplayBuffer",
    "GDCState",
    "HardTargetSync",
    "attach_gdc",
    "load_agdc_sac",
    "make_agdc_sac",
    "sample_arrays",
]
