"""SAC-Lagrangian: Soft Actor-Critic with a cost critic and a Lagrange multiplier.

The usual Lagrangian relaxation of SAC (e.g. Ha, Xu, Tan, Levine, Tan,
"Learning to Walk in the Real World with Minimal Human Effort", CoRL 2020;
Haarnoja et al. 2018 for SAC): a cost critic ``Q_c`` is trained on the
``info["cost"]`` stored in the replay buffer, the actor minimises

``alpha log pi(a|s) - min_j Q_r,j(s, a) + lambda Q_c(s, a)``,  ``a ~ pi(.|s)``,

and the multiplier ``lambda = softplus(x) >= 0`` ascends
``lambda (E[Q_c(s, pi(s))] - d_Q)`` (Adam on ``x``): it rises while the
estimated cost-to-go exceeds the budget and falls once it is below.

Budget conversion (a choice, documented): the limit ``cost_limit = d`` is a
per-episode undiscounted cost, as for PCPO/FOCOPS. Spread evenly over an
episode of ``T`` steps it is ``d / T`` per step, whose discounted cost-to-go
over ``T`` steps is ``d_Q = (d / T) (1 - gamma_c^T) / (1 - gamma_c)``
(:func:`~gdc_wrappers._lagrange.episode_limit_to_q_budget`, shared with the batched engine). ``Q_c`` is averaged over replay states,
so this is a budget on the cost-to-go of a typical visited state. Where the
cost is one terminal event (Optimal Trap), the even spread is a rough
approximation.

Contents:

* :class:`CostReplayBuffer` - an SB3 ``ReplayBuffer`` that also stores ``info["cost"]``
  and tracks finished episodes' costs.
* :class:`CostReplayBufferSamples` - the replay samples with a ``costs`` column.
* :class:`LagrangeMultiplier` - ``softplus``-parametrised multiplier with its optimiser.
* :class:`SACLagrangian` - ``stable_baselines3.SAC`` with the cost critic and multiplier.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.utils import polyak_update
from torch import nn

from .._checks import costs_from_infos
from .._lagrange import episode_limit_to_q_budget
from ..sb3.safe_load import PlainSaveLoad

__all__ = [
    "CostReplayBuffer",
    "CostReplayBufferSamples",
    "LagrangeMultiplier",
    "SACLagrangian",
]


class CostReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` plus the per-transition ``costs`` (shape ``(batch, 1)``)."""

    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    dones: torch.Tensor
    rewards: torch.Tensor
    costs: torch.Tensor
    discounts: torch.Tensor | None = None


class CostReplayBuffer(ReplayBuffer):
    """Replay buffer that stores ``info["cost"]`` of every transition.

    A missing cost is an error unless ``cost_default`` is given (through
    ``replay_buffer_kwargs``). ``episode_costs`` holds the total cost of the last finished
    episodes (``episode_window`` of them), counted from the ``done`` flags passed to ``add``.
    """

    def __init__(
        self,
        *args: Any,
        episode_window: int = 100,
        cost_default: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.cost_default = None if cost_default is None else float(cost_default)
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.episode_costs: deque[float] = deque(maxlen=int(episode_window))
        self._running_cost = np.zeros(self.n_envs)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        cost = costs_from_infos(infos, self.n_envs, default=self.cost_default)
        self.costs[self.pos] = cost
        self._running_cost += cost
        for i in np.flatnonzero(np.asarray(done, dtype=bool).reshape(self.n_envs)):
            self.episode_costs.append(float(self._running_cost[i]))
            self._running_cost[i] = 0.0
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> CostReplayBufferSamples:  # type: ignore[override]
        from ..sb3 import sample_arrays

        data, costs = sample_arrays(self, self.costs, batch_inds, env)
        data = (*data, costs.reshape(-1, 1))
        return CostReplayBufferSamples(*tuple(map(self.to_torch, data)))


class LagrangeMultiplier(nn.Module):
    """``lambda = softplus(x)`` updated by momentum-free Adam ascent on ``lambda (estimate - budget)``.

    Example:
        >>> lag = LagrangeMultiplier(init=1.0, lr=0.1)
        >>> before = lag.value
        >>> after = lag.update(estimate=2.0, budget=1.0)
        >>> after > before
        True
    """

    def __init__(self, init: float = 1.0, lr: float = 1e-3) -> None:
        super().__init__()
        if not (math.isfinite(init) and init > 0):
            raise ValueError(
                f"init must be a finite number > 0 (softplus is positive), received {init!r}"
            )
        if not (math.isfinite(lr) and lr > 0):
            raise ValueError(f"lr must be a finite number > 0, received {lr!r}")
        raw = math.log(math.expm1(init)) if init < 20 else init
        self.raw = nn.Parameter(torch.tensor(raw, dtype=torch.float32))
        # No momentum (beta1 = 0): the multiplier turns as soon as the sign of
        # ``estimate - budget`` does; the second moment keeps the step near ``lr``.
        self.optimizer = torch.optim.Adam([self.raw], lr=lr, betas=(0.0, 0.999))

    @property
    def value(self) -> float:
        """The current multiplier ``softplus(x)``."""
        return float(F.softplus(self.raw.detach()))

    def forward(self) -> torch.Tensor:
        return F.softplus(self.raw)

    def update(self, estimate: float, budget: float) -> float:
        """One ascent step on ``lambda (estimate - budget)``; returns the new value.

        A non-finite estimate is skipped (the multiplier keeps its value).
        """
        if not math.isfinite(estimate):
            return self.value
        loss = -F.softplus(self.raw) * (float(estimate) - float(budget))
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return self.value


class SACLagrangian(PlainSaveLoad, SAC):
    """``stable_baselines3.SAC`` with a cost critic and a Lagrange multiplier on the actor loss.

    Extra arguments: ``cost_limit`` (per-episode ``d``), ``episode_length``
    (``T`` of the budget conversion; default the env's ``max_episode_steps``),
    ``cost_gamma`` (default ``gamma``), ``lagrange_init`` (Table 9 style 1.0),
    ``lagrange_lr``, ``n_cost_critics`` (cost critics are averaged).
    :attr:`stats` holds the last training statistics.

    Example:
        >>> import gdc_envs
        >>> model = SACLagrangian("MlpPolicy", "GDC/OptimalTrap-v0", cost_limit=0.05,
        ...                       learning_starts=8, batch_size=8, seed=0,
        ...                       policy_kwargs={"net_arch": [8]})
        >>> _ = model.learn(16)
        >>> model.stats["lambda"] > 0
        True
    """

    #: Loaded safely (nothing unpickled) like A-GDC-SAC's zips: its buffer class is known.
    safe_buffer_classes = (CostReplayBuffer,)

    def __init__(
        self,
        policy: Any,
        env: Any,
        *,
        cost_limit: float = 25.0,
        episode_length: int | None = None,
        cost_gamma: float | None = None,
        lagrange_init: float = 1.0,
        lagrange_lr: float = 1e-3,
        n_cost_critics: int = 1,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if not (math.isfinite(cost_limit) and cost_limit >= 0):
            raise ValueError(f"cost_limit must be a finite number >= 0, received {cost_limit!r}")
        if not isinstance(n_cost_critics, int) or n_cost_critics < 1:
            raise ValueError(f"n_cost_critics must be an int >= 1, received {n_cost_critics!r}")
        if kwargs.get("replay_buffer_class") not in (None, CostReplayBuffer):
            raise ValueError(
                "SACLagrangian needs replay_buffer_class=CostReplayBuffer (the default)"
            )
        kwargs["replay_buffer_class"] = CostReplayBuffer
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        self.cost_limit = float(cost_limit)
        self.cost_gamma = float(self.gamma if cost_gamma is None else cost_gamma)
        self.lagrange_init, self.lagrange_lr = float(lagrange_init), float(lagrange_lr)
        self.n_cost_critics = n_cost_critics
        self.numerical_fallbacks = 0
        self.stats: dict[str, float] = {}
        # ``load`` builds the model with ``_init_setup_model=False`` and then restores
        # the saved attributes, the episode length and the budget included.
        if episode_length is None and self.env is not None and _init_setup_model:
            spec = self.env.get_attr("spec")[0]
            episode_length = getattr(spec, "max_episode_steps", None)
            if episode_length is None:
                raise ValueError("the env has no max_episode_steps: pass episode_length=")
        self.episode_length = int(episode_length) if episode_length is not None else 1
        self.cost_budget = episode_limit_to_q_budget(
            self.cost_limit, self.episode_length, self.cost_gamma
        )
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        kwargs = dict(self.policy.critic_kwargs)
        kwargs["n_critics"] = self.n_cost_critics
        kwargs = self.policy._update_features_extractor(kwargs, None)
        self.cost_critic = ContinuousCritic(**kwargs).to(self.device)
        self.cost_critic_target = ContinuousCritic(**kwargs).to(self.device)
        self.cost_critic_target.load_state_dict(self.cost_critic.state_dict())
        self.cost_critic_target.set_training_mode(False)
        self.cost_critic.optimizer = self.policy.optimizer_class(
            self.cost_critic.parameters(), lr=self.lr_schedule(1), **self.policy.optimizer_kwargs
        )
        self.lagrange = LagrangeMultiplier(self.lagrange_init, self.lagrange_lr).to(self.device)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "cost_critic", "cost_critic_target", "lagrange"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        extra = [
            "cost_critic",
            "cost_critic_target",
            "cost_critic.optimizer",
            "lagrange",
            "lagrange.optimizer",
        ]
        return [*state_dicts, *extra], variables

    @staticmethod
    def _mean_q(critic: ContinuousCritic, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return torch.cat(critic(obs, actions), dim=1).mean(dim=1, keepdim=True)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's update plus the cost critic, the ``+ lambda Q_c`` actor term and the multiplier."""
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.cost_critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        log: dict[str, list[float]] = {
            k: [] for k in ("actor_loss", "critic_loss", "cost_critic_loss", "cost_q", "ent_coef")
        }
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = torch.exp(self.log_ent_coef.detach())
                ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = torch.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q = next_q.min(dim=1, keepdim=True)[0] - ent_coef * next_log_prob.reshape(
                    -1, 1
                )
                target_q = data.rewards + (1 - data.dones) * discounts * next_q
                next_qc = self._mean_q(
                    self.cost_critic_target, data.next_observations, next_actions
                )
                target_qc = data.costs + (1 - data.dones) * self.cost_gamma * next_qc
            critic_loss = 0.5 * sum(
                F.mse_loss(q, target_q) for q in self.critic(data.observations, data.actions)
            )
            self.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[union-attr]
            self.critic.optimizer.step()
            cost_loss = 0.5 * sum(
                F.mse_loss(q, target_qc) for q in self.cost_critic(data.observations, data.actions)
            )
            self.cost_critic.optimizer.zero_grad()
            cost_loss.backward()  # type: ignore[union-attr]
            self.cost_critic.optimizer.step()

            lam = self.lagrange.value
            q_pi = torch.cat(self.critic(data.observations, actions_pi), dim=1).min(
                dim=1, keepdim=True
            )[0]
            qc_pi = self._mean_q(self.cost_critic, data.observations, actions_pi)
            actor_loss = (ent_coef * log_prob - q_pi + lam * qc_pi).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            cost_q = float(qc_pi.detach().mean())
            if not math.isfinite(cost_q):
                self.numerical_fallbacks += 1
            self.lagrange.update(cost_q, self.cost_budget)

            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(
                    self.cost_critic.parameters(), self.cost_critic_target.parameters(), self.tau
                )
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            log["actor_loss"].append(float(actor_loss.detach()))
            log["critic_loss"].append(float(critic_loss.detach()))  # type: ignore[union-attr]
            log["cost_critic_loss"].append(float(cost_loss.detach()))  # type: ignore[union-attr]
            log["cost_q"].append(cost_q)
            log["ent_coef"].append(float(ent_coef.detach()))
        self._n_updates += gradient_steps
        means = {k: float(np.mean(v)) for k, v in log.items() if v}
        for key, value in means.items():
            self.logger.record(f"train/{key}", value)
        self.logger.record("train/lambda", self.lagrange.value)
        costs = self.replay_buffer.episode_costs  # type: ignore[union-attr]
        returns = [ep["r"] for ep in self.ep_info_buffer] if self.ep_info_buffer else []
        self.stats = {
            "timesteps": float(self.num_timesteps),
            "ep_return": float(np.mean(returns)) if returns else float("nan"),
            "ep_cost": float(np.mean(costs)) if costs else float("nan"),
            "cost_limit": self.cost_limit,
            "cost_budget_q": self.cost_budget,
            "lambda": self.lagrange.value,
            "numerical_fallbacks": float(self.numerical_fallbacks),
            **means,
        }
