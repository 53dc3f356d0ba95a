"""Geodesic Duality Control (GDC): geometry-aware reward shaping for any SAC.

The heavy part is one pure, batched function, :func:`geometric_risk`; every
integration (Stable-Baselines3, CleanRL-style scripts, TorchRL, Tianshou) is a
thin adapter around it and around :func:`risk_switch` / :func:`shape_reward`.

Layout (imports run one way, ``cli -> lab -> adapters -> core``):

* :mod:`gdc_wrappers.core` - the method: risk, Lanczos, mollifier, switch, controller,
  GDC-Dynamic's predictor and schedule, the shaping hook, metrics;
* adapters - :mod:`gdc_wrappers.sb3` (Stable-Baselines3), :mod:`gdc_wrappers.wrappers`
  (Gymnasium wrappers), :mod:`gdc_wrappers.baselines` (PCPO, FOCOPS, SAC-Lagrangian);
* :mod:`gdc_wrappers.lab` - agents by name, experiment jobs, the sweep runner, figures;
* :mod:`gdc_wrappers.cli` - the ``gdc`` command.

Importing this package registers the ``GDC/...`` Gymnasium ids. Everything
else is loaded on first use, so ``import gdc_wrappers`` stays cheap and does
not import torch until a torch-backed name is touched.
"""

from __future__ import annotations

import gdc_envs as _gdc_envs  # noqa: F401  (registers the environment ids)

from . import _moved
from ._lazy import lazy_loader
from .config import PRESETS, GDCConfig

_moved.install()  # 0.1.0's module paths (gdc_wrappers.risk, ...) keep working, with a warning

__version__ = "0.1.0"

#: Public name -> defining module (relative to this package), grouped by room.
_LAZY: dict[str, str] = {
    # core: the method (tensors in, tensors out)
    "RiskEstimate": ".core.risk",
    "geometric_risk": ".core.risk",
    "lanczos_min_eig": ".core.lanczos",
    "LanczosResult": ".core.lanczos",
    "SampledHessian": ".core.mollifier",
    "horizontal_basis": ".core.horizontal",
    "HorizontalBasis": ".core.horizontal",
    "risk_switch": ".core.switch",
    "shape_reward": ".core.switch",
    "AdaptiveThreshold": ".core.controller",
    "CurvatureSchedule": ".core.schedule",
    "BoundaryPredictor": ".core.predictor",
    "DynamicRiskSchedule": ".core.schedule",
    "calibration_report": ".core.predictor",
    "laplace_crps": ".core.predictor",
    "gdc_shaped_rewards": ".core.hook",
    "min_critic": ".core.hook",
    "ShapedBatch": ".core.hook",
    "violation_rate": ".core.metrics",
    "erl": ".core.metrics",
    "safety_auc": ".core.metrics",
    "pareto_upper_hull": ".core.metrics",
    "bootstrap_ci": ".core.metrics",
    "summarize_episodes": ".core.metrics",
    # adapters: Stable-Baselines3
    "AGDCSAC": ".sb3",
    "GDCState": ".sb3",
    "GDCReplayBuffer": ".sb3",
    "GDCCallback": ".sb3",
    "HardTargetSync": ".sb3",
    "EpisodeOutcomes": ".sb3",
    "attach_gdc": ".sb3",
    "load_agdc_sac": ".sb3",
    "make_agdc_sac": ".sb3",
    # adapters: Gymnasium wrappers
    "GDCShapeReward": ".wrappers.shaping",
    "RecordEpisodeCost": ".wrappers.cost",
    "SafetyToGymnasium": ".wrappers.compat",
    "GymnasiumToSafety": ".wrappers.compat",
    # constrained-RL baselines
    "BASELINES": ".baselines",
    "BASELINE_PRESETS": ".baselines",
    "PCPO": ".baselines",
    "FOCOPS": ".baselines",
    "SACLagrangian": ".baselines",
    # lab: agents by name, data collection, plots
    "VARIANTS": ".lab.runner.agents",
    "build_agent": ".lab.runner.agents",
    "collect_boundary_data": ".lab.runner.boundary_data",
    "risk_field": ".lab.runner.probes",
    "plot_trajectories": ".lab.reports.plotting",
}

__all__ = ["PRESETS", "GDCConfig", "__version__", *sorted(_LAZY)]


__getattr__, __dir__ = lazy_loader(__name__, _LAZY, globals())
