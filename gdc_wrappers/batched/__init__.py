"""The seed-batched engine: S seeds of SAC / A-GDC trained as stacked tensors in one process.

Modules:
    * :mod:`gdc_wrappers.batched.nets` - stacked ReLU MLPs and the squashed Gaussian.
    * :mod:`gdc_wrappers.batched.sac` - SAC's update for S seeds (:class:`StackedSAC`).
    * :mod:`gdc_wrappers.batched.agdc` - the A-GDC update for S seeds (:class:`StackedAGDC`).
    * :mod:`gdc_wrappers.batched.lagrangian` - SAC-Lagrangian for S seeds
      (:class:`StackedSACLagrangian`).
    * :mod:`gdc_wrappers.batched.loop` - the training loop on a vector env (:class:`BatchedTrainer`).
    * :mod:`gdc_wrappers.batched.convert` - copy S SB3 models into the engine and a seed back out.

An adapter like :mod:`gdc_wrappers.sb3`: it builds on :mod:`gdc_wrappers.core` (the GDC
risk, switch and controller) and :mod:`gdc_wrappers.config`, and nothing of the lab.
"""

from __future__ import annotations

from .agdc import ShapedStack, StackedAGDC, member_critic
from .convert import copy_from_sb3, copy_to_sb3
from .lagrangian import StackedLagrange, StackedSACLagrangian
from .loop import BatchedTrainer, SeedFailure, StackedReplay, TrainResult
from .nets import StackedMLP, squashed_sample
from .sac import StackedBatch, StackedSAC, UpdateInfo

__all__ = [
    "BatchedTrainer",
    "SeedFailure",
    "ShapedStack",
    "StackedAGDC",
    "StackedBatch",
    "StackedLagrange",
    "StackedMLP",
    "StackedReplay",
    "StackedSAC",
    "StackedSACLagrangian",
    "TrainResult",
    "UpdateInfo",
    "copy_from_sb3",
    "copy_to_sb3",
    "member_critic",
    "squashed_sample",
]
