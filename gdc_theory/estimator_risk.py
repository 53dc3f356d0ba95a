"""Lemma 3.1 for the estimator GDC actually runs: which Lipschitz statement holds, and with what constant.

The risk core (:func:`gdc_wrappers.core.risk.geometric_risk`) does not compute the exactly
mollified ``kappa_eps``: it estimates ``grad Q_eps`` and ``H_eps`` by Stein's identity from
``n`` antithetic Gaussian samples ``u_i``, drawn once per batch from a seeded generator. For
one fixed sample set the estimate is a deterministic function of ``Q``, and the question of
Lemma 3.1 / Theorem 3.3 is how it moves when ``Q`` does.

* **First-order Stein** (``mollifier="gaussian"``, the ``relu`` preset): the estimate uses the
  action-gradients ``grad Q(a +- sigma u_i)``. It is **not** Lipschitz in the sup norm of ``Q``:
  ``Q + delta sin(omega a_0)`` moves ``Q`` by ``delta`` and the estimate by ``O(delta omega)``,
  growing without bound in ``omega`` (:func:`estimator_sine_probe`). What holds is a Lipschitz
  bound in the ``C^1`` norm ``sup_a ||grad_a (Q1 - Q2)||``:
  ``|kappa_1 - kappa_2| <= (1 + c mean_i ||u_i / sigma||) sup_a ||grad_a (Q1 - Q2)||``
  (the gradient estimate is a mean of gradients; the Hessian estimate is
  ``sym(mean_i x_i y_i^T)`` with ``||x_i|| <= sup ||grad ΔQ||`` and ``y_i = u_i / sigma``).
* **Zero-order Stein** (``"gaussian_zero_order"``): values only, so it **is** sup-norm
  Lipschitz, with a constant that depends on the samples:
  ``mean_i ||u~_i|| + 2 c mean_i ||u~_i u~_i^T - diag(1/sigma^2)||_2`` (``u~ = u / sigma``).
* **Exact mollifier** (the expectation over ``u``): sup-norm Lipschitz with
  ``sqrt(2/pi)/eps + c 4 phi(1)/eps^2`` (:func:`gdc_theory.mollified_risk.L_kappa_continuum`),
  with ``eps`` the smallest per-dimension bandwidth; that is the constant App. K's certified
  margin uses, and it bounds neither Monte-Carlo estimator.

Scope of the two sample-set constants (:func:`estimator_scope`): l2 gradient norm, the exact
smallest eigenvalue (``curvature_method="exact"``, or ``"auto"`` with the action dimension at
most ``lanczos_steps``), no horizontal projection (its basis depends on ``Q``), either
``out_of_box`` mode (clipping only moves where ``Q`` is evaluated), any Tikhonov ``delta``;
the constant is the maximum over the batch rows.

Contents:
    * :func:`risk_kappa` - ``kappa`` of a critic on a batch with a seeded sample set.
    * :class:`SineBump` - ``Q + delta sin(omega a_0)``: a sup-norm change of exactly ``delta``
      and a ``C^1`` change of exactly ``delta omega``.
    * :func:`estimator_scope`, :func:`sample_set_constants` - the constants above for the
      sample set a seed draws.
    * :func:`estimator_sine_probe` -> :class:`EstimatorProbe` - the two ratios (sup norm, ``C^1``
      norm) over frequencies, for one configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from gdc_theory.mollified_risk import GAUSS_D1_L1, GAUSS_D2_L1

__all__ = [
    "EstimatorProbe",
    "SineBump",
    "estimator_scope",
    "estimator_sine_probe",
    "exact_mollified_constant",
    "risk_kappa",
    "sample_set_constants",
]


class SineBump(torch.nn.Module):
    """``Q(s, a) + delta sin(omega a_0)``: a sup-norm change of exactly ``delta`` (ERRATA.md item 6).

    Its action-gradient change is ``delta omega cos(omega a_0) e_0``, so the ``C^1`` distance
    ``sup_a ||grad_a (Q2 - Q1)||`` is exactly ``delta omega``.
    """

    def __init__(self, base: torch.nn.Module, delta: float, omega: float) -> None:
        super().__init__()
        self.base, self.delta, self.omega = base, float(delta), float(omega)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.base(obs, actions).reshape(-1) + self.delta * torch.sin(
            self.omega * actions[..., 0]
        )


def _exact_kappa(
    critic: Any, obs: Any, actions: Any, c: float, delta: float, use_gradient: bool
) -> Any:
    """``||grad_a Q|| + c max(0, -(lambda_min - delta))`` by autodiff (no mollifier)."""
    import torch
    from torch.func import grad, hessian, vmap

    def q_one(a: Any, o: Any) -> Any:
        return critic(o.unsqueeze(0), a.unsqueeze(0)).reshape(())

    g = vmap(grad(q_one))(actions, obs)
    H = vmap(hessian(q_one))(actions, obs)
    lam = torch.linalg.eigvalsh(0.5 * (H + H.transpose(-1, -2)))[..., 0]
    kappa = c * torch.clamp(-(lam - delta), min=0.0)
    if use_gradient:
        kappa = kappa + torch.linalg.vector_norm(g, dim=-1)
    return kappa


def risk_kappa(
    critic: Any, obs: Any, actions: Any, config: Any, feature_std: Any = None, seed: int = 0
) -> Any:
    """``kappa`` of ``critic`` on a batch.

    Uses :func:`gdc_wrappers.geometric_risk` with a generator seeded by ``seed`` (so that
    two critics compared with the same seed see the same Monte-Carlo samples); falls back
    to exact autodiff derivatives for ``mollifier="none"`` when that module is missing.
    """
    import torch

    try:
        from gdc_wrappers.core.risk import geometric_risk
    except ImportError:
        if config.mollifier != "none":
            raise
        return _exact_kappa(critic, obs, actions, config.c, config.delta, config.use_gradient)
    gen = torch.Generator().manual_seed(seed)
    return geometric_risk(
        critic, obs, actions, config, feature_std=feature_std, generator=gen
    ).kappa


def estimator_scope(config: Any, act_dim: int) -> tuple[bool, str]:
    """``(in_scope, reason)``: whether :func:`sample_set_constants` applies to ``config``."""
    if config.mollifier == "none":
        return False, "no mollifier: exact derivatives, no sup-norm constant exists"
    if config.mollifier not in ("gaussian", "gaussian_zero_order"):
        return False, f"mollifier {config.mollifier!r} has no sample-set constant here"
    if config.grad_norm != "l2":
        return False, "squared gradient norm: quadratic in Q, no global constant"
    if config.horizontal:
        return False, "horizontal projection: its basis depends on Q"
    method = config.curvature_method
    if method == "lanczos" or (method == "auto" and act_dim > config.lanczos_steps):
        return False, "Lanczos Ritz value: not covered (exact smallest eigenvalue needed)"
    return True, "exact smallest eigenvalue of the sampled Hessian, l2 gradient norm"


def _sigma(config: Any, act_dim: int, feature_std: Any) -> torch.Tensor:
    from gdc_wrappers.core.mollifier import bandwidth

    return bandwidth(
        config.eps,
        config.eps_scale,
        feature_std,
        act_dim,
        dtype=torch.float64,
        device=torch.device("cpu"),
    )


def exact_mollified_constant(config: Any, act_dim: int, feature_std: Any = None) -> float:
    """``sqrt(2/pi)/eps + c 4 phi(1)/eps^2`` (``eps`` the smallest bandwidth): the exact mollifier's bound."""
    if config.mollifier == "none" or config.grad_norm != "l2":
        return math.inf
    eps = float(_sigma(config, act_dim, feature_std).min())
    grad_term = GAUSS_D1_L1 / eps if config.use_gradient else 0.0
    return grad_term + config.c * GAUSS_D2_L1 / eps**2


def sample_set_constants(
    config: Any, batch: int, act_dim: int, *, seed: int = 0, feature_std: Any = None
) -> dict[str, float]:
    """The Lipschitz constants of the Monte-Carlo ``kappa`` for the sample set ``seed`` draws.

    Draws the directions exactly as :func:`gdc_wrappers.core.risk.geometric_risk` does with a
    generator seeded by ``seed`` (the first draw: ``(batch, n_samples, act_dim)`` standard
    normals). Returns ``C1_constant`` (first-order Stein, in the ``C^1`` norm) and
    ``sup_constant`` (zero-order Stein, in the sup norm), each the maximum over the batch.
    """
    from gdc_wrappers.core.mollifier import draw_directions

    gen = torch.Generator().manual_seed(seed)
    u = draw_directions(
        gen, batch, config.n_samples, act_dim, dtype=torch.float64, device=torch.device("cpu")
    )
    sigma = _sigma(config, act_dim, feature_std)
    ut = u / sigma
    g1 = 1.0 if config.use_gradient else 0.0
    c1 = g1 + config.c * ut.norm(dim=-1).mean(dim=1)
    outer = ut[..., :, None] * ut[..., None, :] - torch.diag(1.0 / sigma**2)
    op = torch.linalg.matrix_norm(outer, ord=2)
    g0 = ut.norm(dim=-1).mean(dim=1) if config.use_gradient else torch.zeros(batch, dtype=u.dtype)
    c0 = g0 + 2.0 * config.c * op.mean(dim=1)
    return {"C1_constant": float(c1.max()), "sup_constant": float(c0.max())}


@dataclass
class EstimatorProbe:
    """Sine-bump ratios of one estimator configuration (see :func:`estimator_sine_probe`)."""

    mollifier: str
    eps_abs: float
    omegas: list[float]
    delta: float
    sup_ratios: list[float]
    C1_ratios: list[float]
    exact_constant: float
    sample_constants: dict[str, float]
    in_scope: bool
    scope: str
    notes: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(self.__dict__)


def estimator_sine_probe(
    critic: Any,
    obs: Any,
    actions: Any,
    config: Any,
    omegas: Sequence[float],
    *,
    delta: float = 1e-4,
    seed: int = 0,
    feature_std: Any = None,
) -> EstimatorProbe:
    """``max |kappa(Q + delta sin(omega a_0)) - kappa(Q)|`` over the batch, per ``omega``.

    Both critics see the same sample set (same ``seed``). ``sup_ratios`` divide by the
    sup-norm change ``delta``; ``C1_ratios`` by the ``C^1`` change ``delta omega``. The
    Monte-Carlo estimate with a fixed sample set is a map of ``Q``; the sup ratios show
    whether it is sup-norm Lipschitz, the ``C^1`` ratios check the constant of the statement
    that holds.
    """
    k0 = risk_kappa(critic, obs, actions, config, feature_std, seed).detach().double()
    sup, c1 = [], []
    for omega in omegas:
        k1 = risk_kappa(SineBump(critic, delta, omega), obs, actions, config, feature_std, seed)
        change = float((k1.detach().double() - k0).abs().max())
        sup.append(change / delta)
        c1.append(change / (delta * float(omega)))
    d = actions.shape[-1]
    ok, why = estimator_scope(config, d)
    consts = (
        sample_set_constants(config, actions.shape[0], d, seed=seed, feature_std=feature_std)
        if ok
        else {}
    )
    return EstimatorProbe(
        mollifier=config.mollifier,
        eps_abs=float(_sigma(config, d, feature_std).min()),
        omegas=[float(w) for w in omegas],
        delta=float(delta),
        sup_ratios=sup,
        C1_ratios=c1,
        exact_constant=exact_mollified_constant(config, d, feature_std),
        sample_constants=consts,
        in_scope=ok,
        scope=why,
    )
