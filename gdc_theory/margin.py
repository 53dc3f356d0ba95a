"""App. K: the logged contraction margin ``1 - [gamma + k/4 L_kappa ||R||_inf + C_tau tau]``.

App. K: "We estimate L_kappa^Q via small critic perturbations on a validation buffer and log
the target lag tau = ||Q - Q_tgt||_inf. We visualize the empirical contraction margin
Margin = 1 - [gamma + k/4 L_kappa^Q ||R||_inf + C_tau tau] (K.1)."

:func:`contraction_margin` computes it two ways (:class:`ContractionMargin`): with App. K's
perturbation estimate (not a bound: parameter perturbations move ``Q`` smoothly, so it sits far
below the sup-norm constant) and with a certified constant: one the toolkit has proven for the
estimator ``config`` selects. That is the zero-order Stein estimator's sample-set constant
(:func:`gdc_theory.estimator_risk.sample_set_constants`, for the sample set ``seed`` draws) and
``inf`` for every other estimator: the first-order Stein estimator has no sup-norm constant at
all (:func:`gdc_theory.estimator_risk.estimator_sine_probe` exceeds any), and the softplus
surrogate's kappa is not a functional of ``Q``. The exact mollifier's constant is reported
beside them as ``exact_mollifier_L``: it bounds the *exactly* mollified risk, which GDC does
not compute, and is not a bound for the estimators GDC runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gdc_theory.estimator_risk import (
    estimator_scope,
    exact_mollified_constant,
    risk_kappa,
    sample_set_constants,
)
from gdc_theory.mollified_risk import finite_positive

__all__ = ["ContractionMargin", "contraction_margin"]


@dataclass
class ContractionMargin:
    """App. K's margin ``1 - [gamma + k/4 L_kappa ||R|| + C_tau tau]``, computed two ways.

    Attributes:
        perturbation_L: ``max |kappa' - kappa| / max |Q' - Q|`` over small random critic
            perturbations on the batch (App. K's estimate). An *estimate*: parameter
            perturbations change ``Q`` smoothly, so it sits far below the sup-norm constant
            (an optimistic margin), and it is not a bound of any kind.
        certified_L: a proven sup-norm Lipschitz constant of ``Q -> kappa`` for the estimator
            ``config`` selects, on this batch and sample set: the zero-order Stein estimator's
            sample-set constant (within :func:`gdc_theory.estimator_risk.estimator_scope`);
            ``inf`` otherwise: no mollifier (no constant exists, ERRATA.md item 6), first-order
            Stein (none exists for a fixed sample set), the softplus surrogate (kappa is not a
            functional of ``Q``), ``grad_norm="squared"`` (quadratic in ``Q``).
        exact_mollifier_L: ``sqrt(2/pi)/eps + c 4 phi(1)/eps^2``
            (:func:`gdc_theory.estimator_risk.exact_mollified_constant`), the constant of the
            *exactly* mollified risk; not a bound for any estimator GDC runs.
        perturbation_margin, certified_margin: the two margins; ``certified <= perturbation``
            whenever ``certified_L >= perturbation_L``.
        n_nonfinite: perturbations whose risk was not finite (skipped, counted).
    """

    perturbation_L: float
    certified_L: float
    perturbation_margin: float
    certified_margin: float
    exact_mollifier_L: float
    eps_abs: float
    n_perturbations: int
    n_nonfinite: int
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(self.__dict__)


def contraction_margin(
    critic: Any,
    config: Any,
    obs: Any,
    actions: Any,
    gamma: float,
    R_inf: float,
    tau: float = 0.0,
    C_tau: float = 1.0,
    *,
    feature_std: Any = None,
    n_perturbations: int = 8,
    perturb_scale: float = 1e-3,
    seed: int = 0,
) -> ContractionMargin:
    """App. K's contraction margin with a perturbation estimate and a certified ``L_kappa``.

    ``critic`` is a ``torch.nn.Module`` called as ``critic(obs, actions)``; each
    perturbation adds Gaussian noise of relative size ``perturb_scale`` (times each
    parameter tensor's RMS) to a copy. The certified constant needs no critic at all:
    it is a property of the estimator and its sample set (the ``seed`` of every
    :func:`~gdc_theory.estimator_risk.risk_kappa` call here), which is why it is so large at
    ``eps = 1e-3``.

    Example:
        >>> import torch
        >>> from gdc_wrappers.config import GDCConfig
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))
        >>> class Q(torch.nn.Module):
        ...     def __init__(self):
        ...         super().__init__()
        ...         self.net = net
        ...     def forward(self, o, a):
        ...         return self.net(torch.cat([o, a], -1)).squeeze(-1)
        >>> m = contraction_margin(Q(), GDCConfig(), torch.zeros(4, 1), torch.zeros(4, 2), 0.99, 1.0)
        >>> m.certified_margin <= m.perturbation_margin
        True
    """
    import copy

    import torch

    if not isinstance(critic, torch.nn.Module):
        raise TypeError(
            f"critic must be a torch.nn.Module called as critic(obs, actions), received {type(critic).__name__}"
        )
    if n_perturbations < 1:
        raise ValueError(f"n_perturbations must be >= 1, received {n_perturbations!r}")
    finite_positive("perturb_scale", perturb_scale)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        q0 = critic(obs, actions).reshape(-1)
    k0 = risk_kappa(critic, obs, actions, config, feature_std, seed).detach().reshape(-1)
    ratios: list[float] = []
    n_bad = 0
    for _ in range(n_perturbations):
        other = copy.deepcopy(critic)
        with torch.no_grad():
            for p in other.parameters():
                rms = p.detach().pow(2).mean().sqrt().clamp_min(1e-12)
                p.add_(perturb_scale * rms * torch.randn(p.shape, generator=gen, dtype=p.dtype))
            q1 = other(obs, actions).reshape(-1)
        k1 = risk_kappa(other, obs, actions, config, feature_std, seed).detach().reshape(-1)
        dq = float((q1 - q0).abs().max())
        dk = float((k1 - k0).abs().max())
        if not (math.isfinite(dq) and math.isfinite(dk)) or dq == 0.0:
            n_bad += 1
            continue
        ratios.append(dk / dq)
    L_pert = max(ratios) if ratios else math.inf  # no usable estimate: the cautious side

    d = int(actions.shape[-1])
    if config.eps_scale == "feature_std" and feature_std is not None:
        eps_abs = float(config.eps * float(np.min(np.asarray(feature_std, dtype=np.float64))))
    else:
        eps_abs = float(config.eps)
    L_exact = exact_mollified_constant(config, d, feature_std)
    L_cert = math.inf
    in_scope, scope = estimator_scope(config, d)
    if config.mollifier == "none":
        notes = "no mollifier: no sup-norm Lipschitz constant of Q -> kappa exists"
    elif config.mollifier in ("auto", "softplus"):
        # "auto" is the softplus surrogate on a ReLU critic and no smoothing on a smooth one
        notes = (
            "softplus surrogate (or no smoothing): kappa is a function of the critic's "
            "parameters, not a sup-norm Lipschitz functional of Q; no certified constant"
        )
    elif not in_scope:
        notes = f"no certified constant: {scope}"
    elif config.mollifier == "gaussian":
        notes = (
            "first-order Stein: no sup-norm constant exists for a fixed sample set (a sine "
            "bump exceeds any, gdc_theory.estimator_risk); exact_mollifier_L bounds only the "
            "exactly mollified risk"
        )
    else:
        batch = int(actions.shape[0])
        consts = sample_set_constants(config, batch, d, seed=seed, feature_std=feature_std)
        L_cert = consts["sup_constant"]
        notes = "certified: the zero-order Stein estimator's sample-set constant (" + scope + ")"
    base = gamma + C_tau * tau
    slope = config.k / 4.0 * R_inf
    return ContractionMargin(
        perturbation_L=float(L_pert),
        certified_L=float(L_cert),
        perturbation_margin=float(1.0 - (base + slope * L_pert)),
        certified_margin=float(1.0 - (base + slope * L_cert)),
        exact_mollifier_L=float(L_exact),
        eps_abs=eps_abs,
        n_perturbations=n_perturbations,
        n_nonfinite=n_bad,
        notes=notes,
    )
