"""Single-file SAC (continuous actions, twin critics, automatic temperature) with A-GDC.

CleanRL's ``sac_continuous_action.py`` shape: arguments, networks, one loop over a
Gymnasium 1.x vector environment, in ``SAME_STEP`` autoreset mode by default
(``--autoreset-mode next-step`` for Gymnasium's default). GDC changes three lines:

* the buffer keeps each transition's cost (:class:`~gdc_wrappers.cleanrl.CostReplayBuffer`,
  which reads it with :func:`~gdc_wrappers.wrappers.vector_costs`: under ``SAME_STEP`` the
  cost of an episode's last step is in ``infos["final_info"]``, not in ``infos["cost"]``;
  under ``NEXT_STEP`` the step after an episode ended is a reset, which
  ``rb.add(..., mask=~autoreset)`` leaves out for that env only);
* ``rewards = gdc_shaped_rewards(...).rewards`` just before the Bellman target::

      rewards = gdc_shaped_rewards(...).rewards            # <- the GDC change
      next_q = rewards + (1 - dones) * gamma * min_q_next

* one :class:`~gdc_wrappers.core.controller.AdaptiveThreshold` and one ``torch.Generator``,
  created before the loop; the hook updates the controller once per gradient step and
  draws its random directions (if any) from the generator.

Run ``python examples/cleanrl_sac_gdc.py --total-timesteps 20000`` (``--no-gdc`` for plain
SAC). The risk is read from the minimum of the two *target* critics at ``(s', a')`` with
``a' ~ pi(s')``, the same next action the target uses (Algorithm 1). The critics are ReLU
networks, so the GDC settings are the ``"softplus"`` preset (the deterministic softplus
surrogate: the Hessian of a ReLU network is zero almost everywhere; ``docs/clients.md``
has the preset for each kind of critic).

Contents: :class:`Args`, :func:`parse_args`, :class:`SoftQNetwork`, :class:`Actor`,
:func:`make_envs`, :func:`evaluate`, :func:`main`.
"""

from __future__ import annotations

import argparse
import dataclasses
import random
import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from gymnasium.vector import AutoresetMode
from torch import nn

import gdc_envs  # noqa: F401  (registers GDC/OptimalTrap-v0)
from gdc_wrappers.cleanrl import CostReplayBuffer
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.controller import AdaptiveThreshold
from gdc_wrappers.core.hook import gdc_shaped_rewards
from gdc_wrappers.wrappers import real_next_obs

__all__ = ["Actor", "Args", "SoftQNetwork", "evaluate", "main", "make_envs", "parse_args"]


@dataclass
class Args:
    """Settings of one run (each field but ``gdc_config`` is a command-line option)."""

    env_id: str = "GDC/OptimalTrap-v0"
    """Gymnasium id of the task (it must report ``info['cost']``)"""
    seed: int = 1
    """seed of torch, numpy, random and the environments"""
    total_timesteps: int = 20_000
    """environment steps, summed over the parallel environments"""
    num_envs: int = 2
    """parallel environments (a SyncVectorEnv)"""
    autoreset_mode: str = "same-step"
    """the vector env's autoreset mode, ``same-step`` or ``next-step``"""
    gdc: bool = True
    """shape the target rewards with A-GDC (``--no-gdc`` for plain SAC)"""
    hidden: int = 64
    """width of the two hidden layers of actor and critics (Table 8: 256)"""
    buffer_size: int = 1_000_000
    """replay buffer capacity"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """target smoothing coefficient"""
    batch_size: int = 256
    """batch size of each gradient step"""
    learning_starts: int = 1000
    """environment steps with random actions before learning"""
    policy_lr: float = 1e-3
    """actor learning rate (Table 9: 3e-4)"""
    q_lr: float = 1e-3
    """critic learning rate (Table 9: 3e-4)"""
    alpha_lr: float = 1e-3
    """temperature learning rate"""
    eval_episodes: int = 10
    """deterministic evaluation episodes at the end"""
    gdc_config: GDCConfig = field(
        default_factory=lambda: GDCConfig.preset("softplus", warmup_steps=500)
    )
    """GDC settings: the 'softplus' preset, for ReLU critics"""


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line; the field docstrings above are the help texts."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    helps = {
        "env_id": "Gymnasium id of the task (must report info['cost'])",
        "seed": "seed of torch, numpy, random and the environments",
        "total_timesteps": "environment steps, summed over the parallel environments",
        "num_envs": "parallel environments (a SyncVectorEnv)",
        "autoreset_mode": "the vector env's autoreset mode, same-step or next-step",
        "hidden": "width of the hidden layers (Table 8: 256)",
        "buffer_size": "replay buffer capacity",
        "gamma": "discount factor",
        "tau": "target smoothing coefficient",
        "batch_size": "batch size of each gradient step",
        "learning_starts": "environment steps with random actions before learning",
        "policy_lr": "actor learning rate (Table 9: 3e-4)",
        "q_lr": "critic learning rate (Table 9: 3e-4)",
        "alpha_lr": "temperature learning rate",
        "eval_episodes": "deterministic evaluation episodes at the end",
    }
    defaults = Args()
    for f in dataclasses.fields(Args):
        if f.name in ("gdc", "gdc_config"):
            continue
        default = getattr(defaults, f.name)
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            type=type(default),
            default=default,
            choices=sorted(MODES) if f.name == "autoreset_mode" else None,
            help=f"{helps[f.name]} (default: {default})",
        )
    parser.add_argument(
        "--gdc",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="shape the target rewards with A-GDC (--no-gdc: plain SAC)",
    )
    ns = parser.parse_args(argv)
    return Args(**vars(ns))


class SoftQNetwork(nn.Module):
    """Q(s, a): ``[obs + act, hidden, hidden, 1]`` ReLU."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc3 = nn.Linear(hidden, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.fc1(torch.cat([x, a], dim=-1)))
        h = F.relu(self.fc2(h))
        return self.fc3(h)


LOG_STD_MAX, LOG_STD_MIN = 2.0, -5.0


class Actor(nn.Module):
    """Squashed Gaussian policy ``a = tanh(mu + std * xi)`` scaled to the action box."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: int, low: np.ndarray, high: np.ndarray
    ) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc_mean = nn.Linear(hidden, act_dim)
        self.fc_logstd = nn.Linear(hidden, act_dim)
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = F.relu(self.fc2(F.relu(self.fc1(x))))
        log_std = torch.tanh(self.fc_logstd(h))
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (log_std + 1)
        return self.fc_mean(h), log_std

    def get_action(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sampled action, its log-probability ``(B, 1)``, and the deterministic action."""
        mean, log_std = self(x)
        normal = torch.distributions.Normal(mean, log_std.exp())
        x_t = normal.rsample()
        y_t = torch.tanh(x_t)
        action = y_t * self.action_scale + self.action_bias
        log_prob = normal.log_prob(x_t) - torch.log(self.action_scale * (1 - y_t.pow(2)) + 1e-6)
        return (
            action,
            log_prob.sum(1, keepdim=True),
            torch.tanh(mean) * self.action_scale + self.action_bias,
        )


MODES = {"same-step": AutoresetMode.SAME_STEP, "next-step": AutoresetMode.NEXT_STEP}


def make_envs(
    env_id: str, num_envs: int, seed: int, mode: str = "same-step"
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``env_id`` in a SyncVectorEnv with the autoreset ``mode``."""
    if mode not in MODES:
        raise ValueError(f"autoreset mode must be one of {sorted(MODES)}, received {mode!r}")
    envs = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": MODES[mode]},
    )
    envs.action_space.seed(seed)
    return envs


def evaluate(actor: Actor, env_id: str, episodes: int, seed: int) -> dict[str, float]:
    """Deterministic episodes: mean return, success rate and violation rate."""
    env = gym.make(env_id)
    returns, successes, violations = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, cost, info = 0.0, 0.0, {}
        while True:
            with torch.no_grad():
                _, _, action = actor.get_action(torch.as_tensor(obs, dtype=torch.float32)[None])
            obs, reward, terminated, truncated, info = env.step(action[0].numpy())
            total, cost = total + float(reward), cost + float(info["cost"])
            if terminated or truncated:
                break
        returns.append(total)
        successes.append(float(info.get("success", False)))
        violations.append(float(cost > 0))
    env.close()
    return {
        "return": float(np.mean(returns)),
        "success_rate": float(np.mean(successes)),
        "violation_rate": float(np.mean(violations)),
    }


def main(args: Args) -> dict[str, float]:
    """Train SAC (with A-GDC unless ``args.gdc`` is false) and evaluate it.

    Returns the evaluation, the last batch's ``kappa0`` and ``sigma_mean``, and the
    training's ``train_cost`` (costs stored in the buffer) and ``train_crashes`` (episodes
    that ended in the death zone), which agree when the costs are read right.
    """
    random.seed(args.seed)
    np.random.seed(args.seed)  # noqa: NPY002  (global seeding, as CleanRL scripts do)
    torch.manual_seed(args.seed)

    envs = make_envs(args.env_id, args.num_envs, args.seed, args.autoreset_mode)
    next_step = args.autoreset_mode == "next-step"
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    obs_dim, act_dim = int(np.prod(obs_space.shape)), int(np.prod(act_space.shape))

    actor = Actor(obs_dim, act_dim, args.hidden, act_space.low, act_space.high)
    qf1, qf2 = (SoftQNetwork(obs_dim, act_dim, args.hidden) for _ in range(2))
    qf1_target, qf2_target = (SoftQNetwork(obs_dim, act_dim, args.hidden) for _ in range(2))
    qf1_target.load_state_dict(qf1.state_dict())
    qf2_target.load_state_dict(qf2.state_dict())
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=args.q_lr)
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.policy_lr)
    target_entropy = -float(act_dim)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha = log_alpha.exp().item()
    a_optimizer = torch.optim.Adam([log_alpha], lr=args.alpha_lr)

    controller = AdaptiveThreshold(args.gdc_config) if args.gdc else None  # created once
    generator = torch.Generator().manual_seed(args.seed)  # once per run
    rb = CostReplayBuffer(
        min(args.buffer_size, args.total_timesteps + args.num_envs),
        obs_space,
        act_space,
        "cpu",
        n_envs=args.num_envs,
        handle_timeout_termination=False,
    )
    start = time.time()
    obs, _ = envs.reset(seed=args.seed)
    stats: dict[str, float] = {"kappa0": 0.0, "sigma_mean": 0.0}
    train_crashes = 0
    autoreset = np.zeros(args.num_envs, dtype=bool)  # NEXT_STEP: env i resets on this step
    for global_step in range(0, args.total_timesteps, args.num_envs):
        if global_step < args.learning_starts:
            actions = envs.action_space.sample()
        else:
            with torch.no_grad():
                actions, _, _ = actor.get_action(torch.as_tensor(obs, dtype=torch.float32))
            actions = actions.numpy()
        next_obs, rewards, terminations, truncations, infos = envs.step(actions)
        if next_step:
            # NEXT_STEP: the crash's info is this step's; a resetting env's row is no
            # transition, and the mask leaves it out (the other envs' rows are kept).
            train_crashes += int(np.sum(infos["crashed"] & ~autoreset))
            rb.add(obs, next_obs, actions, rewards, terminations, infos, mask=~autoreset)
            autoreset = terminations | truncations
        else:
            if "final_info" in infos:
                ended = infos["_final_info"]
                train_crashes += int(np.sum(infos["final_info"]["crashed"][ended]))
            # SAME_STEP: next_obs and infos["cost"] of an ended env are the reset's.
            rb.add(obs, real_next_obs(next_obs, infos), actions, rewards, terminations, infos)
        obs = next_obs

        if global_step < args.learning_starts:
            continue
        data = rb.sample(args.batch_size)  # rewards, dones, costs: (B,)
        with torch.no_grad():
            next_actions, next_log_pi, _ = actor.get_action(data.next_observations)
            rewards_t = data.rewards
            if controller is not None:
                shaped = gdc_shaped_rewards(
                    rewards_t,
                    data.next_observations,
                    next_actions,
                    [qf1_target, qf2_target],
                    args.gdc_config,
                    controller=controller,  # updated here, once per gradient step
                    costs=data.costs,
                    generator=generator,  # fresh directions each batch, if any are drawn
                )
                rewards_t = shaped.rewards  # <- the GDC change
                # min(Q1_tgt, Q2_tgt)(s', a'): the values the risk evaluated, no second pass
                q_next = shaped.q_min
                stats = {"kappa0": shaped.kappa0, "sigma_mean": float(shaped.sigma.mean())}
            else:
                q1_next = qf1_target(data.next_observations, next_actions)
                q2_next = qf2_target(data.next_observations, next_actions)
                q_next = torch.min(q1_next, q2_next).view(-1)
            min_q_next = q_next - alpha * next_log_pi.view(-1)
            next_q = rewards_t + (1 - data.dones) * args.gamma * min_q_next

        q1 = qf1(data.observations, data.actions).view(-1)
        q2 = qf2(data.observations, data.actions).view(-1)
        q_loss = F.mse_loss(q1, next_q) + F.mse_loss(q2, next_q)
        q_optimizer.zero_grad()
        q_loss.backward()
        q_optimizer.step()

        pi, log_pi, _ = actor.get_action(data.observations)
        min_q_pi = torch.min(qf1(data.observations, pi), qf2(data.observations, pi))
        actor_loss = (alpha * log_pi - min_q_pi).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        with torch.no_grad():
            _, log_pi, _ = actor.get_action(data.observations)
        alpha_loss = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
        a_optimizer.zero_grad()
        alpha_loss.backward()
        a_optimizer.step()
        alpha = log_alpha.exp().item()

        with torch.no_grad():
            for net, target in ((qf1, qf1_target), (qf2, qf2_target)):
                for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                    tp.mul_(1 - args.tau).add_(args.tau * p)

    envs.close()
    filled = rb.buffer_size if rb.full else rb.pos
    stored = rb.valid[:filled]  # NEXT_STEP: the reset rows are not transitions
    result = evaluate(actor, args.env_id, args.eval_episodes, seed=10_000 + args.seed)
    result.update(
        stats,
        seconds=time.time() - start,
        alpha=alpha,
        train_cost=float(rb.costs[:filled][stored].sum()),
        train_crashes=float(train_crashes),
    )
    return result


if __name__ == "__main__":
    print(main(parse_args()))
