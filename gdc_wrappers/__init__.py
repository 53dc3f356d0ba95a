"""Geodesic Duality Control (GDC): geometry-aware reward shaping for any SAC.

The heavy part is one pure, batched function, :func:`geometric_risk`; every
integration (Stable-Baselines3, CleanRL-style scripts, TorchRL, Tianshou) is a
thin adapter around it and around :func:`risk_switch` / :func:`shape_reward`.

Importing this package registers the ``GDC/...`` Gymnasium ids. Everything
else is loaded on first use, so ``import gdc_wrappers`` stays cheap and does
not import torch until a torch-backed name is touched.
"""

from __future__ import annotations

import gdc_envs as _gdc_envs  # noqa: F401  (registers the environment ids)

from ._lazy import lazy_loader
from .config import PRESETS, GDCConfig

__version__ = "0.1.0"

#: Public name -> defining module (relative to this package).
_LAZY: dict[str, str] = {
    # risk core
    "RiskEstimate": ".risk",
    "geometric_risk": ".risk",
    "lanczos_min_eig": ".lanczos",
    "LanczosResult": ".lanczos",
    "SampledHessian": ".mollifier",
    "horizontal_basis": ".horizontal",
    "HorizontalBasis": ".horizontal",
    "risk_switch": ".switch",
    "shape_reward": ".switch",
    "AdaptiveThreshold": ".controller",
    "CurvatureSchedule": ".dynamic",
    "BoundaryPredictor": ".dynamic",
    "DynamicRiskSchedule": ".dynamic",
    "collect_boundary_data": ".dynamic",
    "calibration_report": ".dynamic",
    "laplace_crps": ".dynamic",
    # Gymnasium wrappers
    "GDCShapeReward": ".wrappers.shaping",
    "RecordEpisodeCost": ".wrappers.cost",
    "SafetyToGymnasium": ".wrappers.compat",
    "GymnasiumToSafety": ".wrappers.compat",
    # metrics (App. G)
    "violation_rate": ".metrics",
    "erl": ".metrics",
    "safety_auc": ".metrics",
    "pareto_upper_hull": ".metrics",
    "bootstrap_ci": ".metrics",
    "summarize_episodes": ".metrics",
    # constrained-RL baselines
    "BASELINES": ".baselines",
    "BASELINE_PRESETS": ".baselines",
    "PCPO": ".baselines",
    "FOCOPS": ".baselines",
    "SACLagrangian": ".baselines",
    # SAC integration
    "gdc_shaped_rewards": ".hook",
    "min_critic": ".hook",
    "GDCState": ".sb3",
    "attach_gdc": ".sb3",
    "load_agdc_sac": ".sb3",
    "VARIANTS": ".agents",
    "build_agent": ".agents",
    "risk_field": ".plotting",
    "plot_trajectories": ".plotting",
    "ShapedBatch": ".hook",
    "GDCReplayBuffer": ".sb3",
    "GDCCallback": ".sb3",
    "HardTargetSync": ".sb3",
    "make_agdc_sac": ".sb3",
}

__all__ = ["PRESETS", "GDCConfig", "__version__", *sorted(_LAZY)]


__getattr__, __dir__ = lazy_loader(__name__, _LAZY, globals())
