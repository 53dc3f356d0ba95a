"""Soft Actor-Critic for S seeds at once: stacked networks, one optimiser, per-seed everything.

Classes:
    * :class:`StackedSAC` - actor, twin critics, target critics and entropy temperature of
      ``S`` seeds as stacked tensors, with SAC's update (:meth:`StackedSAC.update`).
    * :class:`StackedBatch` - one minibatch per seed, ``(S, B, ...)`` tensors.
    * :class:`UpdateInfo` - the per-seed losses and temperature of one update.

The update, per seed and in this order (the order of SB3's ``SAC.train``):

1. ``a ~ pi(s)`` from the current actor (the caller's noise), ``log pi(a|s)``;
2. the temperature step: ``alpha = exp(log_alpha)`` is read *before* it, the loss
   ``-(log_alpha * (log pi + target_entropy).detach()).mean()`` takes one Adam step;
3. the target ``r + (1 - done) gamma (min_k Q_tgt,k(s', a') - alpha log pi(a'|s'))`` with
   ``a' ~ pi(s')`` (the caller's second noise; :meth:`StackedSAC.soft_target`);
4. the critic step on ``0.5 * sum_k mse(Q_k(s, a), target)``;
5. the actor step on ``mean(alpha log pi(a|s) - min_k Q_k(s, a))``, read from the critics
   *after* their step (the critics' weights are not differentiated by this loss);
6. every ``target_update_interval``-th update, the Polyak average
   ``Q_tgt <- (1 - tau) Q_tgt + tau Q``.

Why one optimiser is S optimisers. Each loss is the sum over seeds of the seed's own loss
(a mean over its batch), so the gradient of the stacked parameter's slice ``s`` is exactly
seed ``s``'s gradient. Adam is elementwise: its two moments and the update of an element
depend on that element's gradients only, and the step count (hence the bias corrections
``1 - beta^t``) is the same for every seed because all seeds step together. ``eps`` is
added to the bias-corrected ``sqrt(v)`` of each element. So one ``torch.optim.Adam`` over
the stacked tensors holds, slice by slice, the state of S separate Adams with the same
settings (``lr``, ``betas=(0.9, 0.999)``, ``eps=1e-8``: torch's defaults, which SB3's SAC
uses).

Noise: the update takes the reparameterisation noise as arguments, ``(S, B, d)`` each for
``a`` and ``a'``, so a caller decides where it comes from (one generator per seed in the
training loop; SB3's own draws in the exactness tests).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from .nets import LOG_STD_MAX, LOG_STD_MIN, StackedMLP, squashed_sample

__all__ = ["StackedBatch", "StackedSAC", "UpdateInfo"]


@dataclass(frozen=True)
class StackedBatch:
    """One minibatch per seed.

    Attributes:
        observations: ``(S, B, obs_dim)``.
        actions: ``(S, B, d)``, in the policy's ``[-1, 1]`` scale.
        next_observations: ``(S, B, obs_dim)``.
        dones: ``(S, B, 1)``, 1 where the episode terminated (not truncated).
        rewards: ``(S, B, 1)``.
    """

    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    dones: torch.Tensor
    rewards: torch.Tensor

    def replace_rewards(self, rewards: torch.Tensor) -> StackedBatch:
        """The same batch with other ``(S, B, 1)`` rewards."""
        return StackedBatch(
            self.observations, self.actions, self.next_observations, self.dones, rewards
        )


@dataclass(frozen=True)
class UpdateInfo:
    """Per-seed results of one update, ``(S,)`` tensors (detached).

    Attributes:
        critic_loss, actor_loss: the losses of the update's steps.
        ent_coef: the temperature the update used (before its own step).
        ent_coef_loss: the temperature loss (``None`` for a fixed temperature).
    """

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    ent_coef: torch.Tensor
    ent_coef_loss: torch.Tensor | None


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, received {value!r}")
    return value


class StackedSAC(torch.nn.Module):
    """SAC's networks and update for ``S`` seeds, stacked along a leading axis.

    Args:
        n_seeds: ``S`` (>= 1).
        obs_dim: flat observation size.
        action_dim: ``d``, the action size (actions live in ``[-1, 1]^d``).
        net_arch: hidden widths of actor and critics (SB3's ``net_arch`` list form).
        learning_rate: Adam step size of actor, critics and temperature.
        gamma: discount.
        tau: Polyak rate of the target critics (0: the targets move only by hard copies,
            :meth:`hard_target_copy`).
        ent_coef: ``"auto"`` or ``"auto_<init>"`` (learned, initial value 1 or ``<init>``),
            or a positive float (fixed).
        target_entropy: ``"auto"`` (``-d``) or a float.
        target_update_interval: Polyak update every this many updates.
        generators: one CPU generator per seed for the initial weights (``None``: torch's
            global generator).

    Attributes:
        actor_latent: :class:`~gdc_wrappers.batched.nets.StackedMLP` ``obs -> hidden``.
        actor_mu, actor_log_std: ``StackedMLP`` heads ``hidden -> d``.
        critic, critic_target: ``StackedMLP`` over ``2 S`` members ``cat(obs, a) -> 1``;
            member ``2 s + k`` is seed ``s``'s critic ``k``.
        log_ent_coef: ``(S,)`` learned log-temperature (``None`` when fixed).

    Example:
        >>> sac = StackedSAC(2, 3, 1, [8, 8])
        >>> b = StackedBatch(torch.zeros(2, 4, 3), torch.zeros(2, 4, 1), torch.zeros(2, 4, 3),
        ...                  torch.zeros(2, 4, 1), torch.ones(2, 4, 1))
        >>> info = sac.update(b, torch.zeros(2, 4, 1), torch.zeros(2, 4, 1))
        >>> info.critic_loss.shape, sac.ent_coef.shape
        (torch.Size([2]), torch.Size([2]))
    """

    def __init__(
        self,
        n_seeds: int,
        obs_dim: int,
        action_dim: int,
        net_arch: Sequence[int] = (64, 64),
        *,
        learning_rate: float = 1e-3,
        gamma: float = 0.99,
        tau: float = 0.005,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        target_update_interval: int = 1,
        generators: Sequence[torch.Generator] | None = None,
    ) -> None:
        super().__init__()
        _check_int("n_seeds", n_seeds, 1)
        _check_int("obs_dim", obs_dim, 1)
        _check_int("action_dim", action_dim, 1)
        _check_int("target_update_interval", target_update_interval, 1)
        arch = [int(w) for w in net_arch]
        if not arch or any(w < 1 for w in arch):
            raise ValueError(f"net_arch must be positive widths, received {list(net_arch)!r}")
        for name, value, low, high in (
            ("learning_rate", learning_rate, 0.0, float("inf")),
            ("gamma", gamma, 0.0, 1.0),
        ):
            if not isinstance(value, int | float) or not (low < value <= high):
                raise ValueError(f"{name} must lie in ({low}, {high}], received {value!r}")
        # tau = 0 leaves the targets to hard copies (BatchedTrainer's target_period)
        if isinstance(tau, bool) or not isinstance(tau, int | float) or not (0.0 <= tau <= 1.0):
            raise ValueError(f"tau must lie in [0, 1], received {tau!r}")
        self.n_seeds, self.obs_dim, self.action_dim = n_seeds, obs_dim, action_dim
        self.net_arch = arch
        self.gamma, self.tau = float(gamma), float(tau)
        self.learning_rate = float(learning_rate)
        self.target_update_interval = target_update_interval
        self.n_updates = 0
        self.target_entropy = _target_entropy(target_entropy, action_dim)

        gens = list(generators) if generators is not None else None
        if gens is not None and len(gens) != n_seeds:
            raise ValueError(
                f"generators must hold one generator per seed ({n_seeds}), received {len(gens)}"
            )
        twin = None if gens is None else [g for g in gens for _ in range(2)]
        # Initialisation order per seed: actor, then critics (the order does not matter for
        # exactness tests, which copy weights in).
        self.actor_latent = StackedMLP(n_seeds, [obs_dim, *arch], generators=gens)
        # the latent MLP ends in a ReLU (SB3's create_mlp with no output layer)
        self.actor_mu = StackedMLP(n_seeds, [arch[-1], action_dim], generators=gens)
        self.actor_log_std = StackedMLP(n_seeds, [arch[-1], action_dim], generators=gens)
        self.critic = StackedMLP(2 * n_seeds, [obs_dim + action_dim, *arch, 1], generators=twin)
        self.critic_target = StackedMLP(2 * n_seeds, [obs_dim + action_dim, *arch, 1])
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)

        self.log_ent_coef: torch.Tensor | None
        self.ent_coef_optimizer: torch.optim.Optimizer | None
        self._ent_coef_fixed: torch.Tensor | None
        if isinstance(ent_coef, str):
            if ent_coef != "auto" and not ent_coef.startswith("auto_"):
                raise ValueError(
                    f"ent_coef must be 'auto', 'auto_<init>' or a float, received {ent_coef!r}"
                )
            init = 1.0 if ent_coef == "auto" else float(ent_coef.split("_", 1)[1])
            if not init > 0:
                raise ValueError(f"the initial ent_coef must be > 0, received {ent_coef!r}")
            log_init = torch.log(torch.ones(1) * init)
            self.log_ent_coef = torch.nn.Parameter(log_init.expand(n_seeds).clone())
            self.ent_coef_optimizer = fused_adam([self.log_ent_coef], self.learning_rate)
            self._ent_coef_fixed = None
        else:
            if isinstance(ent_coef, bool) or not float(ent_coef) > 0:
                raise ValueError(f"a fixed ent_coef must be > 0, received {ent_coef!r}")
            self.log_ent_coef, self.ent_coef_optimizer = None, None
            self._ent_coef_fixed = torch.full((n_seeds,), float(ent_coef))
        actor_params = [
            *self.actor_latent.parameters(),
            *self.actor_mu.parameters(),
            *self.actor_log_std.parameters(),
        ]
        self.actor_optimizer = fused_adam(actor_params, self.learning_rate)
        self.critic_optimizer = fused_adam(list(self.critic.parameters()), self.learning_rate)

    # ------------------------------------------------------------------ policy
    @property
    def ent_coef(self) -> torch.Tensor:
        """``(S,)`` the current temperature ``alpha`` (detached)."""
        if self.log_ent_coef is None:
            assert self._ent_coef_fixed is not None
            return self._ent_coef_fixed
        return torch.exp(self.log_ent_coef.detach())

    def dist_params(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, clamped log_std)``, each ``(S, B, d)``, of the policy at ``obs (S, B, obs_dim)``."""
        latent = self.actor_latent.hidden(obs, len(self.net_arch))
        mean = self.actor_mu(latent)
        log_std = self.actor_log_std(latent).clamp(LOG_STD_MIN, LOG_STD_MAX)
        return mean, log_std

    def action_log_prob(
        self, obs: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(a (S, B, d), log pi(a|s) (S, B))`` with ``a = tanh(mean + std * noise)``."""
        mean, log_std = self.dist_params(obs)
        return squashed_sample(mean, log_std, noise)

    def deterministic_action(self, obs: torch.Tensor) -> torch.Tensor:
        """``tanh(mean)``, ``(S, B, d)``, without gradients."""
        with torch.no_grad():
            return torch.tanh(self.dist_params(obs)[0])

    # ------------------------------------------------------------------ critics
    def q_values(self, net: StackedMLP, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``(S, 2, B)``: both critics of every seed of ``net`` at ``(obs, actions)``."""
        return member_values(net, obs, actions, 2)

    def soft_target(
        self,
        batch: StackedBatch,
        next_q: torch.Tensor,
        next_log_prob: torch.Tensor,
        alpha: torch.Tensor,
    ) -> torch.Tensor:
        """``(S, B, 1)`` ``r + (1 - done) gamma (next_q - alpha log pi(a'|s'))`` (no gradients);
        ``next_q`` and ``next_log_prob`` are ``(S, B)``, ``alpha`` ``(S,)``."""
        with torch.no_grad():
            soft = (next_q - alpha[:, None] * next_log_prob).unsqueeze(-1)
            return batch.rewards + (1 - batch.dones) * self.gamma * soft

    # ------------------------------------------------------------------ update
    def _check_batch(self, batch: StackedBatch, *noises: torch.Tensor) -> None:
        s, o, d = self.n_seeds, self.obs_dim, self.action_dim
        b = batch.observations.shape[1] if batch.observations.ndim == 3 else -1
        expected = {
            "observations": (s, b, o),
            "actions": (s, b, d),
            "next_observations": (s, b, o),
            "dones": (s, b, 1),
            "rewards": (s, b, 1),
        }
        for name, shape in expected.items():
            got = tuple(getattr(batch, name).shape)
            if got != shape:
                raise ValueError(
                    f"batch.{name} must have shape {shape} (S, B, ...), received {got}"
                )
        for i, noise in enumerate(noises):
            if tuple(noise.shape) != (s, b, d):
                raise ValueError(
                    f"noise {i} must have shape {(s, b, d)}, received {tuple(noise.shape)}"
                )

    def temperature_step(self, log_prob: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(alpha (S,), loss (S,) or None)``: the temperature before its step, then its step."""
        alpha = self.ent_coef
        if self.log_ent_coef is None or self.ent_coef_optimizer is None:
            return alpha, None
        per_seed = -(self.log_ent_coef[:, None] * (log_prob + self.target_entropy).detach()).mean(1)
        self.ent_coef_optimizer.zero_grad()
        per_seed.sum().backward()
        self.ent_coef_optimizer.step()
        return alpha, per_seed.detach()

    def update(
        self, batch: StackedBatch, noise: torch.Tensor, next_noise: torch.Tensor
    ) -> UpdateInfo:
        """One SAC update of every seed (module docstring, steps 1-6).

        Args:
            batch: one minibatch per seed.
            noise: ``(S, B, d)`` standard normal noise of ``a ~ pi(s)``.
            next_noise: ``(S, B, d)`` standard normal noise of ``a' ~ pi(s')``.
        """
        self._check_batch(batch, noise, next_noise)
        actions_pi, log_prob = self.action_log_prob(batch.observations, noise)
        alpha, alpha_loss = self.temperature_step(log_prob)
        with torch.no_grad():
            next_actions, next_log_prob = self.action_log_prob(batch.next_observations, next_noise)
            next_q = self.q_values(self.critic_target, batch.next_observations, next_actions)
            target = self.soft_target(batch, next_q.min(dim=1).values, next_log_prob, alpha)
        return self.finish_update(batch, target, actions_pi, log_prob, alpha, alpha_loss)

    def finish_update(
        self,
        batch: StackedBatch,
        target: torch.Tensor,
        actions_pi: torch.Tensor,
        log_prob: torch.Tensor,
        alpha: torch.Tensor,
        alpha_loss: torch.Tensor | None,
        actor_term: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> UpdateInfo:
        """Steps 4-6 of the update (critic, actor, Polyak), given the target ``(S, B, 1)``.

        ``actor_term``, where given, is called with ``a ~ pi(s)`` ``(S, B, d)`` after the
        critic step and returns an ``(S, B)`` term added to the per-sample actor loss (how
        SAC-Lagrangian adds ``lambda Q_c(s, a)``; what it steps on the way runs between the
        critic and the actor steps, as in its SB3 ``train``)."""
        q_now = self.q_values(self.critic, batch.observations, batch.actions)  # (S, 2, B)
        # 0.5 * sum_k mean_b (q_k - y)^2, per seed
        critic_loss = 0.5 * ((q_now - target[:, None, :, 0]) ** 2).mean(dim=2).sum(dim=1)
        self.critic_optimizer.zero_grad()
        critic_loss.sum().backward()
        self.critic_optimizer.step()
        extra = None if actor_term is None else actor_term(actions_pi)

        # The critics' weights get no gradient from the actor loss (the next critic step
        # would discard it): only the actions' path through them is differentiated.
        self.critic.requires_grad_(False)
        try:
            q_pi = self.q_values(self.critic, batch.observations, actions_pi).min(dim=1).values
            per_sample = alpha[:, None] * log_prob - q_pi
            if extra is not None:
                per_sample = per_sample + extra
            actor_loss = per_sample.mean(dim=1)
            self.actor_optimizer.zero_grad()
            actor_loss.sum().backward()
        finally:
            self.critic.requires_grad_(True)
        self.actor_optimizer.step()

        if self.n_updates % self.target_update_interval == 0:
            self.polyak_update()
        self.n_updates += 1
        return UpdateInfo(critic_loss.detach(), actor_loss.detach(), alpha, alpha_loss)

    def hard_target_copy(self) -> None:
        """``target <- online`` for the critics of every seed (what SB3's ``HardTargetSync``
        does with ``load_state_dict``)."""
        with torch.no_grad():
            for p, t in zip(self.critic.parameters(), self.critic_target.parameters(), strict=True):
                t.copy_(p)

    def polyak_update(self) -> None:
        """``target <- (1 - tau) target + tau online``, elementwise, for the critics."""
        polyak(self.critic, self.critic_target, self.tau)


def member_values(
    net: StackedMLP, obs: torch.Tensor, actions: torch.Tensor, members: int
) -> torch.Tensor:
    """``(S, members, B)``: the ``members`` networks of every seed of ``net`` (member
    ``members * s + k`` is seed ``s``'s network ``k``) at ``(obs, actions)``, ``(S, B, ...)``."""
    s, b = obs.shape[0], obs.shape[1]
    x = torch.cat([obs, actions], dim=-1)
    x = x.unsqueeze(1).expand(s, members, b, x.shape[-1]).reshape(members * s, b, x.shape[-1])
    return net(x).reshape(s, members, b)


def polyak(online: StackedMLP, target: StackedMLP, tau: float) -> None:
    """``target <- (1 - tau) target + tau online``, elementwise, in place."""
    with torch.no_grad():
        for p, t in zip(online.parameters(), target.parameters(), strict=True):
            t.mul_(1 - tau)
            torch.add(t, p, alpha=tau, out=t)


def fused_adam(params: list[torch.Tensor], lr: float) -> torch.optim.Adam:
    """Adam with torch's fused kernel (one pass over each tensor for the moments and the
    step, the same update as SB3's default Adam to float rounding; ~20% of an update at
    ``[64, 64]`` saved on the CPU). Its parameters may move to another device afterwards
    (``.to``) as torch's fused Adam supports the CPU and CUDA."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def _target_entropy(value: str | float, action_dim: int) -> float:
    if value == "auto":
        return float(-action_dim)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"target_entropy must be 'auto' or a float, received {value!r}")
    return float(value)
