"""A-GDC-SAC for S seeds at once: the stacked SAC update on rewards shaped by the GDC core.

Classes:
    * :class:`StackedAGDC` - :class:`~gdc_wrappers.batched.sac.StackedSAC` with one GDC
      controller and risk generator per seed; :meth:`StackedAGDC.update` is the update of
      :meth:`gdc_wrappers.sb3.sac.AGDCSAC.train` for every seed.
    * :class:`ShapedStack` - what the shaping of one update computed, per seed.

Functions:
    * :func:`member_critic` - one member of a stacked critic as a plain MLP callable.
    * :func:`stacked_risk_supported` - whether a config's risk runs on the stacked path.

The update, per seed, in the order of ``AGDCSAC.train``:

1. ``a' ~ pi(s')`` from the current actor (the caller's ``next_noise``) and
   ``log pi(a'|s')``;
2. the batch is shaped by :func:`gdc_wrappers.core.hook.gdc_shaped_rewards`, the function
   the SB3 adapter calls: the risk ``kappa`` of the seed's twin *target* critics at
   ``(s', a')`` (``evaluate_at="next"``; ``(s, a)`` for ``"current"``), the seed's
   controller updated with the batch's costs, ``sigma`` and ``R_G``;
3. the soft target uses the risk's ``a'`` and the twin target values the risk evaluated
   (``min_k Q_tgt,k(s', a')``; with ``evaluate_at="current"`` the target critics are
   evaluated at ``(s', a')``);
4. SAC's steps: ``a ~ pi(s)`` (the caller's ``noise``), temperature, critic, actor, Polyak
   (:meth:`~gdc_wrappers.batched.sac.StackedSAC.finish_update`).

Two paths to the same risk, both through the core:

* stacked (``risk_path="stacked"``, the default where it applies): the ``2 S`` target
  critics form one stacked :class:`~gdc_wrappers.core.surrogate.ParsedChain` (their
  ``(2S, out, in)`` weights, on ``2 S B`` rows), and one
  :func:`~gdc_wrappers.core.risk.geometric_risk` call forms the softplus surrogate's closed
  form for every critic of every seed; each sample's kappa is then its smaller critic's
  (what :func:`~gdc_wrappers.core.hook.min_critic_risk` computes, at twice the risk's
  arithmetic and none of its per-seed calls), the controllers are updated seed by seed
  and :func:`~gdc_wrappers.core.switch.risk_switch` /
  :func:`~gdc_wrappers.core.switch.shape_reward` shape all seeds at once;
* per seed (``"per_seed"``; every other setting, e.g. ``c = 0`` or the Stein mollifiers):
  each seed's target critics are read as two ordinary MLP callables on the seed's slices
  of the stacked weights (:func:`member_critic`) and
  :func:`~gdc_wrappers.core.hook.gdc_shaped_rewards` shapes the seed's batch exactly as
  it does for an SB3 critic: one core call per seed and update.

Supported settings: every :class:`~gdc_wrappers.config.GDCConfig` except
``horizontal=True`` (the core finds the MLP of an ``nn.Module`` critic for it) and
``eps_scale="feature_std"`` (the engine has no feature std to scale ``eps`` by), an
adaptive controller or a fixed ``kappa0``; ``a'`` of the risk is a sample of the policy
(``next_action="sample"``, the one the target uses too) or its mean action
``tanh(mean(s'))`` (``"mean"``: the target then uses the sample of ``next_noise``, as the
SB3 buffer's target draws its own ``a'``). GDC-Dynamic's per-sample curvature weight ``c(t)`` comes from
one schedule per seed (``curvature_schedules``: each maps the batch's observation
histories ``(B, 2, obs_dim)`` = ``[s, s']`` to ``(B,)`` weights, as the SB3 buffer's
``curvature_schedule`` does), on either path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from ..config import GDCConfig
from ..core.controller import AdaptiveThreshold
from ..core.hook import gdc_shaped_rewards
from ..core.risk import geometric_risk
from ..core.surrogate import ParsedChain
from ..core.switch import risk_switch, shape_reward
from .nets import StackedMLP, squashed_sample
from .sac import StackedBatch, StackedSAC, UpdateInfo

__all__ = ["ShapedStack", "StackedAGDC", "member_critic", "stacked_risk_supported"]


@dataclass(frozen=True)
class ShapedStack:
    """The shaping of one update, per seed (detached).

    Attributes:
        rewards: ``(S, B, 1)`` shaped rewards ``R_G``.
        kappa: ``(S, B)`` risk (``+inf`` where a sample fell back).
        sigma: ``(S, B)`` switch values.
        kappa0: ``(S,)`` thresholds the batch was shaped with (after the controllers' update).
        next_actions: ``(S, B, d)`` the target's ``a'`` (also the risk's, except with
            ``next_action="mean"``, whose risk reads ``tanh(mean(s'))``).
        next_log_prob: ``(S, B)`` ``log pi(a'|s')``.
        next_q: ``(S, B)`` ``min_k Q_tgt,k(s', a')``.
        fallback_share: ``(S,)`` share of each batch whose risk fell back.
        grad_norm: ``(S, B)`` the risk's gradient term ``||grad_a Q||`` (of the critic
            ``kappa`` was read from).
        curvature: ``(S, B)`` its curvature term ``max(0, -lambda_min)``.
    """

    rewards: torch.Tensor
    kappa: torch.Tensor
    sigma: torch.Tensor
    kappa0: torch.Tensor
    next_actions: torch.Tensor
    next_log_prob: torch.Tensor
    next_q: torch.Tensor
    fallback_share: torch.Tensor
    grad_norm: torch.Tensor
    curvature: torch.Tensor


def member_critic(net: StackedMLP, j: int) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """Member ``j`` of ``net`` as a critic ``(obs (B, o), actions (B, d)) -> (B, 1)``: a plain
    ``cat`` / ``F.linear`` / ``relu`` chain on the member's slices of the stacked weights
    (read at call time, so it follows in-place updates)."""

    def q(obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, actions], dim=1)
        last = len(net.weights) - 1
        for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
            x = F.linear(x, w[j], b[j, 0])
            if i < last:
                x = F.relu(x)
        return x

    return q


def stacked_risk_supported(config: GDCConfig) -> bool:
    """Whether the stacked risk path covers ``config``: the softplus surrogate's closed form
    (``mollifier`` ``"softplus"`` or ``"auto"`` on the engine's ReLU critics) with a
    curvature term (``c > 0``) read from the full Hessian (``curvature_method`` ``"auto"``
    or ``"exact"``), no horizontal restriction."""
    return (
        config.mollifier in ("softplus", "auto")
        and config.c > 0
        and config.curvature_method in ("auto", "exact")
        and not config.horizontal
    )


class StackedAGDC(StackedSAC):
    """A-GDC-SAC (or GDC-SAC with a fixed threshold) for ``S`` seeds.

    Takes :class:`~gdc_wrappers.batched.sac.StackedSAC`'s arguments plus:

    Args:
        gdc_config: the GDC settings (one config for all seeds; or its dict).
        adaptive: one :class:`~gdc_wrappers.core.controller.AdaptiveThreshold` per seed
            (A-GDC), or the fixed ``gdc_config.kappa0``.
        risk_generators: one CPU generator per seed for the core's Stein samples and
            Lanczos start vectors (the softplus closed form draws nothing); ``None``
            seeds seed ``s``'s with ``gdc_config.seed + s``.
        risk_path: ``"stacked"`` (one core call for all seeds on the stacked chain; the
            softplus closed form with a curvature term only), ``"per_seed"`` (one
            :func:`~gdc_wrappers.core.hook.gdc_shaped_rewards` call per seed, any supported
            setting) or ``"auto"`` (stacked where it applies).
        next_action: ``"sample"`` or ``"mean"``: the risk's ``a'`` (module docstring).
        curvature_schedules: GDC-Dynamic: one callable per seed mapping the batch's
            observation histories ``(B, 2, obs_dim)`` to the curvature weights ``(B,)``
            (e.g. a :class:`~gdc_wrappers.core.schedule.DynamicRiskSchedule`); ``None``
            keeps ``gdc_config.c``.
        compile_risk: on the stacked path, run the softplus closed form through
            ``torch.compile`` (:func:`~gdc_wrappers.core.surrogate.compiled_chain_from_parsed`:
            fused kernels, the same values to float rounding; a one-time compile of tens of
            seconds, then about half the shaping time on the CPU;
            ``benchmarks/bench_engine.py`` measures it). Where torch cannot compile, it
            warns once and runs uncompiled.

    Attributes:
        controllers: ``S`` controllers, or ``None`` entries for a fixed threshold.

    Raises:
        ValueError: ``gdc_config.horizontal`` is set or ``eps_scale`` is ``"feature_std"``
            (not supported by the engine), or
            ``risk_path="stacked"`` for a setting it does not cover.
    """

    def __init__(
        self,
        n_seeds: int,
        obs_dim: int,
        action_dim: int,
        net_arch: Sequence[int] = (64, 64),
        *,
        gdc_config: GDCConfig | dict[str, Any] | None = None,
        adaptive: bool = True,
        risk_generators: Sequence[torch.Generator] | None = None,
        risk_path: str = "auto",
        compile_risk: bool = False,
        next_action: str = "sample",
        curvature_schedules: Sequence[Callable[[torch.Tensor], torch.Tensor]] | None = None,
        **sac_kwargs: Any,
    ) -> None:
        if next_action not in ("sample", "mean"):
            raise ValueError(f"next_action must be 'sample' or 'mean', received {next_action!r}")
        config = GDCConfig.coerce(gdc_config)
        if config.eps_scale == "feature_std":
            raise ValueError(
                "the batched engine takes no feature std: eps_scale='feature_std' would "
                "leave eps unscaled; set eps_scale='absolute' (the lab's presets do)"
            )
        if config.horizontal:
            raise ValueError(
                "the batched engine does not support GDCConfig.horizontal=True (the core's "
                "horizontal subspace needs an nn.Module critic); use the SB3 engine for it"
            )
        if not isinstance(adaptive, bool):
            raise TypeError(f"adaptive must be True or False, received {adaptive!r}")
        if not isinstance(compile_risk, bool):
            raise TypeError(f"compile_risk must be True or False, received {compile_risk!r}")
        if risk_path not in ("auto", "stacked", "per_seed"):
            raise ValueError(
                f"risk_path must be 'auto', 'stacked' or 'per_seed', received {risk_path!r}"
            )
        if risk_path == "stacked" and not stacked_risk_supported(config):
            raise ValueError(
                "risk_path='stacked' needs the softplus surrogate's closed form with a "
                f"curvature term (mollifier 'softplus'/'auto', c > 0, curvature_method "
                f"'auto'/'exact'); received {config}"
            )
        if curvature_schedules is not None:
            curvature_schedules = list(curvature_schedules)
            if len(curvature_schedules) != n_seeds or not all(map(callable, curvature_schedules)):
                raise ValueError(
                    f"curvature_schedules must hold one callable per seed ({n_seeds}), "
                    f"received {curvature_schedules!r}"
                )
        super().__init__(n_seeds, obs_dim, action_dim, net_arch, **sac_kwargs)
        self.curvature_schedules = curvature_schedules
        self.next_action = next_action
        self.gdc_config = config
        self.adaptive = adaptive
        self.compile_risk = compile_risk
        self.controllers: list[AdaptiveThreshold | None] = [
            AdaptiveThreshold(config) if adaptive else None for _ in range(n_seeds)
        ]
        if risk_generators is None:
            risk_generators = [
                torch.Generator().manual_seed(config.seed + s) for s in range(n_seeds)
            ]
        if len(risk_generators) != n_seeds:
            raise ValueError(
                f"risk_generators must hold one generator per seed ({n_seeds}), "
                f"received {len(risk_generators)}"
            )
        self.risk_generators = list(risk_generators)
        self.risk_path = (
            ("stacked" if stacked_risk_supported(config) else "per_seed")
            if risk_path == "auto"
            else risk_path
        )

    # ------------------------------------------------------------------ shaping
    def shape(
        self,
        batch: StackedBatch,
        next_noise: torch.Tensor,
        costs: torch.Tensor,
        active: Sequence[bool] | None = None,
    ) -> ShapedStack:
        """Steps 1-3 of the update (module docstring): ``a'``, the shaped rewards and the
        target's ``min Q_tgt(s', a')``; ``costs`` is ``(S, B)``.

        A seed whose entry of ``active`` is false (a seed that failed) is not shaped: its
        controller is not updated and its rewards pass unchanged.
        """
        s_n, b_n, d = self.n_seeds, batch.observations.shape[1], self.action_dim
        if tuple(costs.shape) != (s_n, b_n):
            raise ValueError(
                f"costs must have shape {(s_n, b_n)} (S, B), received {tuple(costs.shape)}"
            )
        active = [True] * s_n if active is None else [bool(a) for a in active]
        c = self._curvature_weights(batch)
        if self.risk_path == "stacked":
            return self._shape_stacked(batch, next_noise, costs, active, c)
        cfg = self.gdc_config
        low = -torch.ones(d, dtype=batch.actions.dtype, device=batch.actions.device)
        high = torch.ones(d, dtype=batch.actions.dtype, device=batch.actions.device)
        with torch.no_grad():
            mean, log_std = self.dist_params(batch.next_observations)
            next_actions, next_log_prob = squashed_sample(mean, log_std, next_noise)
            risk_actions = torch.tanh(mean) if self.next_action == "mean" else next_actions
            rewards = batch.rewards.clone()
            kappa = torch.full_like(rewards[..., 0], math.inf)
            sigma = torch.ones_like(rewards[..., 0])
            kappa0 = torch.full((s_n,), math.nan, dtype=torch.float64)
            fallback = torch.ones(s_n, dtype=torch.float64)
            grad_norm = torch.full_like(kappa, math.nan)
            curvature = torch.full_like(kappa, math.nan)
            next_q: torch.Tensor | None = None
            if cfg.evaluate_at == "next" and self.next_action == "sample":
                next_q = torch.full_like(rewards[..., 0], math.nan)
            for s in range(s_n):
                if not active[s]:
                    continue
                heads = [member_critic(self.critic_target, 2 * s + k) for k in range(2)]
                out = gdc_shaped_rewards(
                    batch.rewards[s],
                    batch.next_observations[s],
                    risk_actions[s],
                    heads,
                    cfg,
                    generator=self.risk_generators[s],
                    controller=self.controllers[s],
                    costs=costs[s],
                    obs=batch.observations[s],
                    actions=batch.actions[s],
                    action_low=low,
                    action_high=high,
                    c=None if c is None else c[s],
                )
                rewards[s] = out.rewards
                kappa[s], sigma[s] = out.kappa, out.sigma
                kappa0[s], fallback[s] = out.kappa0, out.fallback_share
                grad_norm[s], curvature[s] = out.risk.grad_norm, out.risk.curvature
                if next_q is not None:
                    q_min = out.q_min
                    assert q_min is not None  # two critics: the risk evaluated both
                    next_q[s] = q_min
            if next_q is None:
                values = self.q_values(self.critic_target, batch.next_observations, next_actions)
                next_q = values.min(dim=1).values
        return ShapedStack(
            rewards,
            kappa,
            sigma,
            kappa0,
            next_actions,
            next_log_prob,
            next_q,
            fallback,
            grad_norm,
            curvature,
        )

    def _curvature_weights(self, batch: StackedBatch) -> torch.Tensor | None:
        """``(S, B)`` GDC-Dynamic's curvature weights of the batch (``None`` without
        schedules): seed ``s``'s schedule on its histories ``[s, s']``."""
        if self.curvature_schedules is None:
            return None
        obs, next_obs = batch.observations, batch.next_observations
        b_n = obs.shape[1]
        out = []
        with torch.no_grad():
            for s, schedule in enumerate(self.curvature_schedules):
                c = schedule(torch.stack([obs[s], next_obs[s]], dim=1))
                c = torch.as_tensor(c).to(device=obs.device, dtype=obs.dtype).reshape(-1)
                if c.shape != (b_n,):
                    raise ValueError(
                        f"seed {s}'s curvature schedule must return one weight per sample "
                        f"({b_n},), returned shape {tuple(c.shape)}"
                    )
                out.append(c)
        return torch.stack(out)

    def _shape_stacked(
        self,
        batch: StackedBatch,
        next_noise: torch.Tensor,
        costs: torch.Tensor,
        active: list[bool],
        c: torch.Tensor | None = None,
    ) -> ShapedStack:
        """:meth:`shape` with one core call for all seeds: the ``2 S`` target critics as one
        stacked chain on ``2 S B`` rows, each sample's kappa read from its smaller critic."""
        s_n, b_n, o_n, d = self.n_seeds, batch.observations.shape[1], self.obs_dim, self.action_dim
        cfg = self.gdc_config
        net = self.critic_target
        with torch.no_grad():
            mean, log_std = self.dist_params(batch.next_observations)
            next_actions, next_log_prob = squashed_sample(mean, log_std, next_noise)
            if cfg.evaluate_at == "next":
                obs = batch.next_observations
                acts = torch.tanh(mean) if self.next_action == "mean" else next_actions
            else:
                obs, acts = batch.observations, batch.actions
            alive = torch.tensor(active)[:, None, None]
            # a failed seed's rows are evaluated at zeros (their results are not used)
            obs, acts = torch.where(alive, obs, 0.0), torch.where(alive, acts, 0.0)
            x0 = torch.cat([obs, acts], dim=-1)
            x0 = x0.unsqueeze(1).expand(s_n, 2, b_n, o_n + d).reshape(2 * s_n, b_n, o_n + d)
            values = net(x0)[..., 0]  # (2S, B)
            last = len(net.weights) - 1
            layers = [
                (w, b[:, 0], None if i == last else 0.0)
                for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True))
            ]
            chain = ParsedChain(values, x0, o_n, d, layers, compiled=self.compile_risk)

            def rows_critic(o: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
                x = torch.cat([o, a], dim=-1).reshape(2 * s_n, -1, o_n + d)
                return net(x).reshape(-1)

            risk = geometric_risk(
                rows_critic,
                x0[..., :o_n].reshape(-1, o_n),
                x0[..., o_n:].reshape(-1, d),
                cfg,
                generator=self.risk_generators[0],
                chain=chain,
                c=None if c is None else c[:, None, :].expand(s_n, 2, b_n).reshape(-1),
            )
            pair = values.reshape(s_n, 2, b_n)
            # each sample's smaller critic (a NaN value counts as the smallest); critic 1
            # only where strictly smaller, the first minimum as argmin picks it (a
            # comparison: argmin over a length-2 axis is a slow strided reduction)
            safe = torch.nan_to_num(pair, nan=-torch.inf)
            second = safe[:, 1] < safe[:, 0]

            def pick(t: torch.Tensor) -> torch.Tensor:
                t = t.reshape(s_n, 2, b_n)
                return torch.where(second, t[:, 1], t[:, 0])

            kappa, fallback = pick(risk.kappa), pick(risk.fallback)
            kappa0 = torch.full((s_n,), math.nan, dtype=torch.float64)
            for s in range(s_n):
                if not active[s]:
                    continue
                ctrl = self.controllers[s]
                if ctrl is None:
                    kappa0[s] = float(cfg.kappa0)
                else:
                    kappa0[s] = float(ctrl.update(costs[s].detach().cpu(), kappa=kappa[s].cpu()))
            rewards = batch.rewards[..., 0]
            alive2 = torch.tensor(active)[:, None]
            sigma = risk_switch(kappa, torch.nan_to_num(kappa0, nan=0.0)[:, None], cfg.k)
            sigma = torch.where(alive2, sigma.to(rewards.dtype), 1.0)
            shaped = torch.where(alive2, shape_reward(rewards, sigma), rewards)
            kappa = torch.where(alive2, kappa, math.inf)
            next_q = pair.min(dim=1).values
            if cfg.evaluate_at != "next" or self.next_action == "mean":
                q_next = self.q_values(self.critic_target, batch.next_observations, next_actions)
                next_q = q_next.min(dim=1).values
        return ShapedStack(
            shaped.unsqueeze(-1),
            kappa,
            sigma,
            kappa0,
            next_actions,
            next_log_prob,
            next_q,
            fallback.to(torch.float64).mean(dim=1),
            pick(risk.grad_norm),
            pick(risk.curvature),
        )

    def update_gdc(
        self,
        batch: StackedBatch,
        noise: torch.Tensor,
        next_noise: torch.Tensor,
        costs: torch.Tensor,
        active: Sequence[bool] | None = None,
    ) -> tuple[UpdateInfo, ShapedStack]:
        """One A-GDC update of every seed (module docstring, steps 1-4).

        Args:
            batch: one minibatch per seed, raw rewards.
            noise: ``(S, B, d)`` standard normal noise of ``a ~ pi(s)``.
            next_noise: ``(S, B, d)`` standard normal noise of ``a' ~ pi(s')``.
            costs: ``(S, B)`` the sampled transitions' costs, in ``[0, 1]``.
            active: per seed, whether it is shaped (see :meth:`shape`).
        """
        self._check_batch(batch, noise, next_noise)
        shaped = self.shape(batch, next_noise, costs, active)
        actions_pi, log_prob = self.action_log_prob(batch.observations, noise)
        alpha, alpha_loss = self.temperature_step(log_prob)
        shaped_batch = batch.replace_rewards(shaped.rewards)
        target = self.soft_target(shaped_batch, shaped.next_q, shaped.next_log_prob, alpha)
        info = self.finish_update(shaped_batch, target, actions_pi, log_prob, alpha, alpha_loss)
        return info, shaped
