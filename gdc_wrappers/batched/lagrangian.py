"""SAC-Lagrangian for S seeds at once: SAC's stacked update plus a cost critic and a multiplier.

Classes:
    * :class:`StackedLagrange` - ``S`` multipliers ``lambda = softplus(x) >= 0``, each
      stepped as :class:`~gdc_wrappers.baselines.sac_lagrangian.LagrangeMultiplier` steps
      its one (momentum-free Adam ascent on ``lambda (estimate - budget)``).
    * :class:`StackedSACLagrangian` - :class:`~gdc_wrappers.batched.sac.StackedSAC` with
      ``n_cost_critics`` stacked cost critics per seed, their targets, and the multipliers.

The update of one seed, in the order of
:meth:`~gdc_wrappers.baselines.sac_lagrangian.SACLagrangian.train` (the SB3 baseline this
engine is tested against, update by update):

1. ``a ~ pi(s)``, ``log pi(a|s)``; the temperature step (as SAC);
2. with ``a' ~ pi(s')``: SAC's target, and the cost target
   ``c + (1 - done) gamma_c mean_j Q_c,tgt,j(s', a')`` (no entropy term);
3. the critic step (as SAC), then the cost critics' step on
   ``0.5 * sum_j mse(Q_c,j(s, a), cost target)``;
4. the actor step on ``mean(alpha log pi(a|s) - min_k Q_k(s, a) + lambda mean_j Q_c,j(s, a))``
   with ``lambda`` read before its own step and both critics read after theirs;
5. the multiplier's step on the batch's ``E[Q_c(s, pi(s))]`` (the value of step 4, before
   the actor step) against the budget ``d_Q``; a seed whose estimate is not finite skips
   it (its multiplier keeps its value and its Adam state) and is counted;
6. Polyak averaging of the critics and the cost critics.

Why stacked multipliers need their own Adam. Adam's bias correction reads a step count;
torch keeps one per parameter tensor, and a seed that skips its step (5.) must not advance
it. :class:`StackedLagrange` keeps one count per seed and applies torch's Adam formula
(``betas = (0, 0.999)``, ``eps = 1e-8``) elementwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F

from .._lagrange import episode_limit_to_q_budget
from .nets import StackedMLP
from .sac import StackedBatch, StackedSAC, UpdateInfo, fused_adam, member_values, polyak

__all__ = ["StackedLagrange", "StackedSACLagrangian"]


class StackedLagrange:
    """``S`` Lagrange multipliers ``lambda_s = softplus(x_s)``, each with its own Adam state.

    Args:
        n_seeds: ``S``.
        init: every multiplier's initial value (> 0).
        lr: Adam's step size (> 0).

    Example:
        >>> lag = StackedLagrange(2, init=1.0, lr=0.1)
        >>> after = lag.update(torch.tensor([2.0, float("nan")]), budget=1.0)
        >>> bool(after[0] > 1.0), float(after[1]), lag.steps.tolist()
        (True, 1.0, [1, 0])
    """

    BETA2 = 0.999
    EPS = 1e-8

    def __init__(self, n_seeds: int, init: float = 1.0, lr: float = 1e-3) -> None:
        if not (isinstance(init, int | float) and math.isfinite(init) and init > 0):
            raise ValueError(
                f"init must be a finite number > 0 (softplus is positive), received {init!r}"
            )
        if not (isinstance(lr, int | float) and math.isfinite(lr) and lr > 0):
            raise ValueError(f"lr must be a finite number > 0, received {lr!r}")
        raw = math.log(math.expm1(init)) if init < 20 else float(init)
        self.n_seeds, self.lr = int(n_seeds), float(lr)
        self.raw = torch.full((self.n_seeds,), raw, dtype=torch.float32)
        self.exp_avg_sq = torch.zeros(self.n_seeds)
        self.steps = torch.zeros(self.n_seeds, dtype=torch.int64)

    @property
    def value(self) -> torch.Tensor:
        """``(S,)`` the current multipliers."""
        return F.softplus(self.raw)

    def update(
        self, estimate: torch.Tensor, budget: float, active: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One ascent step per seed on ``lambda (estimate - budget)``; returns the new values.

        Seeds whose ``estimate`` is not finite, or where ``active`` is false, keep their
        multiplier and Adam state.
        """
        estimate = estimate.detach().reshape(self.n_seeds)
        step = torch.isfinite(estimate)
        if active is not None:
            step &= active.reshape(self.n_seeds).bool()
        if not bool(step.any()):
            return self.value
        # the SB3 multiplier subtracts the budget in double precision
        diff = torch.where(step, estimate, torch.zeros_like(estimate)).double() - float(budget)
        raw = self.raw.clone().requires_grad_(True)
        loss = (-F.softplus(raw) * diff.float()).sum()
        (grad,) = torch.autograd.grad(loss, raw)
        self.steps += step.long()
        self.exp_avg_sq = torch.where(
            step, self.exp_avg_sq * self.BETA2 + (1 - self.BETA2) * grad * grad, self.exp_avg_sq
        )
        # torch's Adam: denom = sqrt(v) / sqrt(1 - beta2^t) + eps; beta1 = 0, so m = grad
        bias_sqrt = torch.tensor(
            [math.sqrt(1 - self.BETA2 ** max(int(t), 1)) for t in self.steps],
            dtype=torch.float32,
        )
        denom = self.exp_avg_sq.sqrt() / bias_sqrt + self.EPS
        self.raw = torch.where(step, self.raw - self.lr * (grad / denom), self.raw)
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """Plain data: the raw parameters, second moments and step counts as lists."""
        return {
            "raw": self.raw.tolist(),
            "exp_avg_sq": self.exp_avg_sq.tolist(),
            "steps": self.steps.tolist(),
            "lr": self.lr,
        }


class StackedSACLagrangian(StackedSAC):
    """SAC-Lagrangian's networks and update for ``S`` seeds (module docstring, steps 1-6).

    Args:
        n_seeds, obs_dim, action_dim, net_arch: as for :class:`StackedSAC`.
        cost_limit: the per-episode cost limit ``d`` (>= 0).
        episode_length: ``T`` of the budget conversion
            (:func:`~gdc_wrappers._lagrange.episode_limit_to_q_budget`).
        cost_gamma: the cost discount (default ``gamma``).
        lagrange_init, lagrange_lr: the multipliers' initial value and Adam step size.
        n_cost_critics: cost critics per seed (averaged).
        **kwargs: :class:`StackedSAC`'s settings (``generators`` also initialise the cost
            critics, after the actor and critics).

    Attributes:
        cost_critic, cost_critic_target: :class:`StackedMLP` over ``n_cost_critics * S``
            members; member ``n_cost_critics * s + j`` is seed ``s``'s cost critic ``j``.
        lagrange: the :class:`StackedLagrange` multipliers.
        cost_budget: ``d_Q``, the budget on ``E[Q_c]``.
        cost_q: ``(S,)`` the last update's ``E[Q_c(s, pi(s))]``.
        cost_loss: ``(S,)`` the last update's cost-critic loss.
        numerical_fallbacks: ``(S,)`` updates whose estimate was not finite (skipped).

    Example:
        >>> lag = StackedSACLagrangian(2, 3, 1, [8], cost_limit=1.0, episode_length=10)
        >>> z = torch.zeros(2, 4, 3)
        >>> b = StackedBatch(z, torch.zeros(2, 4, 1), z, torch.zeros(2, 4, 1), torch.ones(2, 4, 1))
        >>> info = lag.update_lagrangian(b, torch.zeros(2, 4, 1), torch.zeros(2, 4, 1),
        ...                              torch.ones(2, 4))
        >>> lag.lagrange.value.shape, lag.cost_q.shape
        (torch.Size([2]), torch.Size([2]))
    """

    def __init__(
        self,
        n_seeds: int,
        obs_dim: int,
        action_dim: int,
        net_arch: Sequence[int] = (64, 64),
        *,
        cost_limit: float = 25.0,
        episode_length: int,
        cost_gamma: float | None = None,
        lagrange_init: float = 1.0,
        lagrange_lr: float = 1e-3,
        n_cost_critics: int = 1,
        **kwargs: Any,
    ) -> None:
        super().__init__(n_seeds, obs_dim, action_dim, net_arch, **kwargs)
        if (
            isinstance(n_cost_critics, bool)
            or not isinstance(n_cost_critics, int)
            or n_cost_critics < 1
        ):
            raise ValueError(f"n_cost_critics must be an int >= 1, received {n_cost_critics!r}")
        self.cost_limit = float(cost_limit)
        self.cost_gamma = float(self.gamma if cost_gamma is None else cost_gamma)
        self.episode_length = episode_length
        self.cost_budget = episode_limit_to_q_budget(
            self.cost_limit, episode_length, self.cost_gamma
        )
        self.n_cost_critics = n_cost_critics
        gens = kwargs.get("generators")
        members = None if gens is None else [g for g in gens for _ in range(n_cost_critics)]
        sizes = [obs_dim + action_dim, *self.net_arch, 1]
        self.cost_critic = StackedMLP(n_cost_critics * n_seeds, sizes, generators=members)
        self.cost_critic_target = StackedMLP(n_cost_critics * n_seeds, sizes)
        self.cost_critic_target.load_state_dict(self.cost_critic.state_dict())
        self.cost_critic_target.requires_grad_(False)
        self.cost_critic_optimizer = fused_adam(
            list(self.cost_critic.parameters()), self.learning_rate
        )
        self.lagrange = StackedLagrange(n_seeds, lagrange_init, lagrange_lr)
        self.cost_q = torch.full((n_seeds,), math.nan)
        self.cost_loss = torch.full((n_seeds,), math.nan)
        self.numerical_fallbacks = torch.zeros(n_seeds, dtype=torch.int64)

    def cost_values(
        self, net: StackedMLP, obs: torch.Tensor, actions: torch.Tensor
    ) -> torch.Tensor:
        """``(S, n_cost_critics, B)``: every cost critic of every seed of ``net``."""
        return member_values(net, obs, actions, self.n_cost_critics)

    def update(
        self, batch: StackedBatch, noise: torch.Tensor, next_noise: torch.Tensor
    ) -> UpdateInfo:
        raise TypeError(
            "SAC-Lagrangian trains on costs: call update_lagrangian(batch, noise, next_noise, costs)"
        )

    def update_lagrangian(
        self,
        batch: StackedBatch,
        noise: torch.Tensor,
        next_noise: torch.Tensor,
        costs: torch.Tensor,
        active: Sequence[bool] | None = None,
    ) -> UpdateInfo:
        """One SAC-Lagrangian update of every seed (module docstring, steps 1-6).

        Args:
            batch, noise, next_noise: as for :meth:`StackedSAC.update`.
            costs: ``(S, B)`` the sampled transitions' costs.
            active: per seed, whether its multiplier steps (a failed seed's does not).
        """
        self._check_batch(batch, noise, next_noise)
        s, b = self.n_seeds, batch.observations.shape[1]
        if tuple(costs.shape) != (s, b):
            raise ValueError(
                f"costs must have shape {(s, b)} (S, B), received {tuple(costs.shape)}"
            )
        polyak_now = self.n_updates % self.target_update_interval == 0
        actions_pi, log_prob = self.action_log_prob(batch.observations, noise)
        alpha, alpha_loss = self.temperature_step(log_prob)
        with torch.no_grad():
            next_actions, next_log_prob = self.action_log_prob(batch.next_observations, next_noise)
            next_q = self.q_values(self.critic_target, batch.next_observations, next_actions)
            target = self.soft_target(batch, next_q.min(dim=1).values, next_log_prob, alpha)
            next_qc = self.cost_values(
                self.cost_critic_target, batch.next_observations, next_actions
            ).mean(dim=1)
            cost_target = costs + (1 - batch.dones[..., 0]) * self.cost_gamma * next_qc
        lam = self.lagrange.value

        def cost_term(actions: torch.Tensor) -> torch.Tensor:
            qc_now = self.cost_values(self.cost_critic, batch.observations, batch.actions)
            cost_loss = 0.5 * ((qc_now - cost_target[:, None, :]) ** 2).mean(dim=2).sum(dim=1)
            self.cost_critic_optimizer.zero_grad()
            cost_loss.sum().backward()
            self.cost_critic_optimizer.step()
            self.cost_critic.requires_grad_(False)
            try:
                qc_pi = self.cost_values(self.cost_critic, batch.observations, actions).mean(dim=1)
            finally:
                self.cost_critic.requires_grad_(True)
            self.cost_q = qc_pi.detach().mean(dim=1)
            self.cost_loss = cost_loss.detach()
            return lam[:, None] * qc_pi

        info = self.finish_update(
            batch, target, actions_pi, log_prob, alpha, alpha_loss, actor_term=cost_term
        )
        on = torch.ones(s, dtype=torch.bool) if active is None else torch.tensor(list(active))
        self.numerical_fallbacks += (~torch.isfinite(self.cost_q) & on).long()
        self.lagrange.update(self.cost_q, self.cost_budget, on)
        if polyak_now:
            polyak(self.cost_critic, self.cost_critic_target, self.tau)
        return info
