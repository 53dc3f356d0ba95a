"""The functional GDC hook: one call that turns a batch of rewards into shaped rewards.

Functions:
    * :func:`gdc_shaped_rewards` - risk at ``(s', a')`` (Algorithm 1) or ``(s, a)`` (eq. 2.4),
      controller update, switch and shaping, for one sampled batch.
    * :func:`min_critic` - the minimum of several (twin) critics as one critic callable.

Classes:
    * :class:`ShapedBatch` - the shaped rewards and everything that produced them (for logging).

Every SAC integration (the Stable-Baselines3 replay buffer in :mod:`gdc_wrappers.sb3`,
the CleanRL-style script in ``examples/``) is a thin adapter around
:func:`gdc_shaped_rewards`: batched torch tensors in, tensors out, no framework types.

Which critic gives the geometry: with twin critics, SAC's target reads
``min(Q1_tgt, Q2_tgt)``; the hook reads the risk geometry from the same
function, the pointwise minimum (:func:`min_critic`), so that ``kappa``
describes the surface the Bellman target actually uses. Where the two critics
cross, the minimum has a kink; its derivative there is the derivative of
whichever critic is smaller at that point (autodiff of ``torch.minimum``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from ..config import GDCConfig
from .controller import AdaptiveThreshold
from .risk import RiskEstimate, geometric_risk
from .switch import risk_switch, shape_reward

__all__ = ["CurvatureOverride", "ShapedBatch", "gdc_shaped_rewards", "min_critic"]

Critic = Callable[[torch.Tensor, torch.Tensor], Any]
#: A curvature weight override: a float, a ``(B,)`` tensor, or a callable of the
#: observations at which kappa is evaluated returning either (GDC-Dynamic's ``c(t)``).
CurvatureOverride = float | torch.Tensor | Callable[[torch.Tensor], float | torch.Tensor]


@dataclass(frozen=True)
class ShapedBatch:
    """Result of :func:`gdc_shaped_rewards` for one batch.

    Attributes:
        rewards: shaped rewards ``R_G``, same shape, dtype and device as the input rewards.
        sigma: ``(B,)`` switch values in ``[0, 1]`` (1 where the risk estimate fell back).
        kappa: ``(B,)`` geometric risk (``+inf`` where it fell back).
        risk: the full :class:`~gdc_wrappers.core.risk.RiskEstimate`.
        kappa0: threshold used for this batch (after the controller update).
        cost_ema: the controller's cost EMA after its update (``None`` without a controller).
        fallback_share: fraction of the batch whose risk estimate fell back (cautious side).
    """

    rewards: torch.Tensor
    sigma: torch.Tensor
    kappa: torch.Tensor
    risk: RiskEstimate
    kappa0: float
    cost_ema: float | None
    fallback_share: float


def _flat_q(value: Any, name: str) -> torch.Tensor:
    if isinstance(value, tuple | list):
        if not value:
            raise ValueError(f"{name} returned an empty sequence of Q-values")
        parts = [_flat_q(v, name) for v in value]
        out = parts[0]
        for p in parts[1:]:
            out = torch.minimum(out, p)
        return out
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must return a tensor, received {type(value).__name__}")
    if value.ndim == 2 and value.shape[1] == 1:
        return value[:, 0]
    if value.ndim != 1:
        raise ValueError(
            f"{name} must return Q-values of shape (B,) or (B, 1), received {tuple(value.shape)}"
        )
    return value


def min_critic(*critics: Critic) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The pointwise minimum of critics, as one critic ``(obs, actions) -> (B,)``.

    Each critic may return ``(B,)``, ``(B, 1)`` or a tuple of such tensors (as
    Stable-Baselines3's ``ContinuousCritic`` does for its ``n_critics`` heads);
    the minimum runs over every head of every critic. This is the function
    SAC's target uses, so the risk geometry is read from it.

    Example:
        >>> import torch
        >>> q1 = lambda s, a: (a**2).sum(-1)
        >>> q2 = lambda s, a: -(a**2).sum(-1)
        >>> min_critic(q1, q2)(torch.zeros(1, 2), torch.ones(1, 2))
        tensor([-2.])
    """
    if not critics:
        raise ValueError("min_critic needs at least one critic")
    for i, q in enumerate(critics):
        if not callable(q):
            raise TypeError(f"critic {i} must be callable (obs, actions) -> Q, received {q!r}")

    def q_min(obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return _flat_q(tuple(q(obs, actions) for q in critics), "critic")

    return q_min


def _check_batch(name: str, value: Any, batch: int | None) -> torch.Tensor:
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, received {type(value).__name__}")
    if value.ndim < 1 or (batch is not None and value.shape[0] != batch):
        expect = f"batch size {batch}" if batch is not None else "a batch dimension"
        raise ValueError(f"{name} must have {expect}, received shape {tuple(value.shape)}")
    return value


def gdc_shaped_rewards(
    rewards: torch.Tensor,
    next_obs: torch.Tensor,
    next_actions: torch.Tensor,
    critic: Critic | Sequence[Critic],
    config: GDCConfig,
    *,
    controller: AdaptiveThreshold | None = None,
    costs: torch.Tensor | Any | None = None,
    obs: torch.Tensor | None = None,
    actions: torch.Tensor | None = None,
    feature_std: torch.Tensor | None = None,
    c: CurvatureOverride | None = None,
    action_low: torch.Tensor | None = None,
    action_high: torch.Tensor | None = None,
) -> ShapedBatch:
    """Shape a batch of rewards with the GDC risk switch (Algorithm 1, lines 5-10).

    Steps, in the order of Algorithm 1:

    1. risk ``kappa`` at ``(next_obs, next_actions)`` when ``config.evaluate_at == "next"``
       (Algorithm 1: the target critic at ``(s', a')``, ``a' ~ pi(s')``) or at
       ``(obs, actions)`` when it is ``"current"`` (eq. 2.4 writes ``kappa(s, a)``);
    2. if a ``controller`` is given, it is updated with the batch ``costs`` (and the
       batch's kappa, for its warm-up statistics) **before** the switch is computed
       (lines 5-6), so this batch already uses the new threshold;
    3. ``sigma = sigmoid(k (kappa - kappa0))`` and ``R_G = (1 - sigma) R + sigma min(0, R)``.

    A sample whose risk estimate fell back (``kappa = +inf``) gets ``sigma = 1``:
    its positive reward is removed (the cautious side); the share is reported.

    Args:
        rewards: ``(B,)`` or ``(B, 1)`` rewards; the output keeps the shape and dtype.
        next_obs, next_actions: ``(B, ...)`` next observations and next actions ``a' ~ pi(s')``.
        critic: a critic ``(obs, actions) -> (B,) | (B, 1)``, or a sequence of critics
            (e.g. the twin *target* critics) whose pointwise minimum is used (:func:`min_critic`).
        config: the GDC settings (``k``, ``kappa0``, risk metric, ``evaluate_at``).
        controller: an :class:`~gdc_wrappers.core.controller.AdaptiveThreshold`; without it the
            threshold is the fixed ``config.kappa0``.
        costs: ``(B,)`` batch costs in ``[0, 1]``; required with a controller.
        obs, actions: current observations and actions; required when ``evaluate_at == "current"``.
        feature_std: per-action-dimension std for ``config.eps_scale == "feature_std"``.
        c: curvature weight override (float, ``(B,)`` tensor, or a callable of the
            evaluation observations, e.g. GDC-Dynamic's schedule).
        action_low, action_high: action box, used when ``config.out_of_box == "clip"``.

    Returns:
        A :class:`ShapedBatch`.

    Example:
        >>> import torch
        >>> from gdc_wrappers.config import GDCConfig
        >>> q = lambda s, a: -(a**2).sum(-1)  # ||grad_a Q|| = 2 ||a||
        >>> out = gdc_shaped_rewards(
        ...     torch.tensor([1.0, -1.0]), torch.zeros(2, 2), torch.tensor([[0.0, 0.0], [1.0, 0.0]]),
        ...     q, GDCConfig(k=5.0, c=0.0, kappa0=1.0))
        >>> out.kappa
        tensor([0., 2.])
        >>> out.rewards  # 1 * (1 - sigmoid(-5)); the penalty passes unchanged
        tensor([ 0.9933, -1.0000])
    """
    if not isinstance(config, GDCConfig):
        raise TypeError(f"config must be a GDCConfig, received {type(config).__name__}")
    rewards = _check_batch("rewards", rewards, None)
    batch = int(rewards.shape[0])
    if not (rewards.ndim == 1 or (rewards.ndim == 2 and rewards.shape[1] == 1)):
        raise ValueError(f"rewards must have shape (B,) or (B, 1), received {tuple(rewards.shape)}")
    if config.evaluate_at == "next":
        eval_obs = _check_batch("next_obs", next_obs, batch)
        eval_act = _check_batch("next_actions", next_actions, batch)
    else:
        if obs is None or actions is None:
            raise ValueError(
                "config.evaluate_at='current' (eq. 2.4) evaluates kappa at (s, a): "
                "pass obs= and actions= (the sampled transitions' observations and actions)"
            )
        eval_obs = _check_batch("obs", obs, batch)
        eval_act = _check_batch("actions", actions, batch)

    if isinstance(critic, Sequence) and not isinstance(critic, torch.nn.Module):
        q_fn = min_critic(*critic)
    elif callable(critic):
        q_fn = min_critic(critic)
    else:
        raise TypeError(f"critic must be callable or a sequence of callables, received {critic!r}")

    c_value = c(eval_obs) if callable(c) else c
    risk = geometric_risk(
        q_fn,
        eval_obs,
        eval_act,
        config,
        feature_std=feature_std,
        c=c_value,
        action_low=action_low,
        action_high=action_high,
    )
    kappa = risk.kappa

    cost_ema: float | None = None
    if controller is not None:
        if costs is None:
            raise ValueError("a controller needs the batch costs: pass costs= (shape (B,))")
        cost_t = torch.as_tensor(costs).reshape(-1)
        if cost_t.shape[0] != batch:
            raise ValueError(
                f"costs must hold one value per sample ({batch}), received shape {tuple(cost_t.shape)}"
            )
        kappa0 = float(controller.update(cost_t.detach().cpu(), kappa=kappa.detach().cpu()))
        cost_ema = float(controller.cost_ema)
    else:
        kappa0 = float(config.kappa0)
    if not math.isfinite(kappa0):
        raise ValueError(f"the threshold kappa0 must be finite, received {kappa0!r}")

    with torch.no_grad():
        sigma = risk_switch(kappa, kappa0, config.k).to(dtype=rewards.dtype, device=rewards.device)
        flat = rewards.detach().reshape(-1)
        shaped = shape_reward(flat, sigma).reshape(rewards.shape)
    return ShapedBatch(
        rewards=shaped,
        sigma=sigma,
        kappa=kappa,
        risk=risk,
        kappa0=kappa0,
        cost_ema=cost_ema,
        fallback_share=float(risk.n_fallback) / batch if batch else 0.0,
    )
