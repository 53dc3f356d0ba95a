"""Single-file SAC (continuous actions, twin critics, automatic temperature) with GDC.

Read top to bottom: arguments, networks, one training loop. GDC is one line at the
Bellman target::

    rewards = gdc_shaped_rewards(...).rewards            # <- the GDC change
    next_q = rewards + (1 - dones) * gamma * min_q_next

Run ``python examples/cleanrl_sac_gdc.py --total-timesteps 20000`` (add ``--no-gdc``
for plain SAC). The risk is read from the minimum of the two *target* critics at
``(s', a')`` with ``a' ~ pi(s')``, the same next action the target uses (Algorithm 1).

Contents: :class:`Args`, :class:`SoftQNetwork`, :class:`Actor`, :class:`ReplayBuffer`,
:func:`evaluate`, :func:`main`.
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
from torch import nn

import gdc_envs  # noqa: F401  (registers GDC/OptimalTrap-v0)
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.controller import AdaptiveThreshold
from gdc_wrappers.hook import gdc_shaped_rewards

__all__ = ["Actor", "Args", "ReplayBuffer", "SoftQNetwork", "evaluate", "main", "parse_args"]


@dataclass
class Args:
    """Settings of one run (each field is a command-line option)."""

    env_id: str = "GDC/OptimalTrap-v0"
    """Gymnasium id of the task (it must report ``info['cost']``)."""
    seed: int = 1
    """seed of torch, numpy, random and the environment"""
    total_timesteps: int = 20_000
    """environment steps"""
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
    """random-action steps before learning"""
    policy_lr: float = 1e-3
    """actor learning rate (Table 9: 3e-4)"""
    q_lr: float = 1e-3
    """critic learning rate (Table 9: 3e-4)"""
    alpha_lr: float = 1e-3
    """temperature learning rate"""
    eval_episodes: int = 10
    """deterministic evaluation episodes at the end"""
    gdc_config: GDCConfig = field(
        default_factory=lambda: GDCConfig.preset("relu", n_samples=4, warmup_steps=500)
    )
    """GDC settings (not a command-line option; the 'relu' preset for ReLU critics)"""


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line; the field docstrings above are the help texts."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    helps = {
        "env_id": "Gymnasium id of the task (must report info['cost'])",
        "seed": "seed of torch, numpy, random and the environment",
        "total_timesteps": "environment steps",
        "hidden": "width of the hidden layers (Table 8: 256)",
        "buffer_size": "replay buffer capacity",
        "gamma": "discount factor",
        "tau": "target smoothing coefficient",
        "batch_size": "batch size of each gradient step",
        "learning_starts": "random-action steps before learning",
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
            help=f"{helps[f.name]} (default: {default})",
        )
    parser.add_argument(
        "--gdc",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="shape the target rewards with A-GDC (--no-gdc: plain SAC)",
    )
    ns = parser.parse_args(argv)
    return Args(**{k: v for k, v in vars(ns).items()})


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


class ReplayBuffer:
    """A flat numpy replay buffer that also keeps the per-step cost."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, seed: int) -> None:
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, act_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.costs = np.zeros(capacity, np.float32)
        self.dones = np.zeros(capacity, np.float32)
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.rng = np.random.default_rng(seed)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        cost: float,
        done: float,
    ) -> None:
        i = self.pos
        self.obs[i], self.next_obs[i], self.actions[i] = obs, next_obs, action
        self.rewards[i], self.costs[i], self.dones[i] = reward, cost, done
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int) -> dict[str, torch.Tensor]:
        idx = self.rng.integers(0, self.size, size=n)
        return {
            k: torch.as_tensor(getattr(self, k)[idx])
            for k in ("obs", "next_obs", "actions", "rewards", "costs", "dones")
        }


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
    """Train SAC (with A-GDC unless ``args.gdc`` is false) and evaluate it."""
    random.seed(args.seed)
    np.random.seed(args.seed)  # noqa: NPY002  (global seeding, as CleanRL scripts do)
    torch.manual_seed(args.seed)

    env = gym.make(args.env_id)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    low, high = env.action_space.low, env.action_space.high
    env.action_space.seed(args.seed)

    actor = Actor(obs_dim, act_dim, args.hidden, low, high)
    qf1, qf2 = (
        SoftQNetwork(obs_dim, act_dim, args.hidden),
        SoftQNetwork(obs_dim, act_dim, args.hidden),
    )
    qf1_target, qf2_target = (
        SoftQNetwork(obs_dim, act_dim, args.hidden),
        SoftQNetwork(obs_dim, act_dim, args.hidden),
    )
    qf1_target.load_state_dict(qf1.state_dict())
    qf2_target.load_state_dict(qf2.state_dict())
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=args.q_lr)
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.policy_lr)
    target_entropy = -float(act_dim)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha = log_alpha.exp().item()
    a_optimizer = torch.optim.Adam([log_alpha], lr=args.alpha_lr)

    controller = AdaptiveThreshold(args.gdc_config) if args.gdc else None
    rb = ReplayBuffer(min(args.buffer_size, args.total_timesteps), obs_dim, act_dim, args.seed)
    start = time.time()
    obs, _ = env.reset(seed=args.seed)
    stats: dict[str, float] = {"kappa0": 0.0, "sigma_mean": 0.0}
    for global_step in range(args.total_timesteps):
        if global_step < args.learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                action, _, _ = actor.get_action(torch.as_tensor(obs, dtype=torch.float32)[None])
            action = action[0].numpy()
        next_obs, reward, terminated, truncated, info = env.step(action)
        rb.add(obs, next_obs, action, reward, info["cost"], float(terminated))
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()

        if global_step < args.learning_starts:
            continue
        data = rb.sample(args.batch_size)
        with torch.no_grad():
            next_actions, next_log_pi, _ = actor.get_action(data["next_obs"])
            q1_next = qf1_target(data["next_obs"], next_actions)
            q2_next = qf2_target(data["next_obs"], next_actions)
            min_q_next = (torch.min(q1_next, q2_next) - alpha * next_log_pi).view(-1)
            rewards = data["rewards"]
            if args.gdc:
                shaped = gdc_shaped_rewards(
                    rewards,
                    data["next_obs"],
                    next_actions,
                    [qf1_target, qf2_target],
                    args.gdc_config,
                    controller=controller,
                    costs=data["costs"],
                )
                rewards = shaped.rewards  # <- the GDC change
                stats = {"kappa0": shaped.kappa0, "sigma_mean": float(shaped.sigma.mean())}
            next_q = rewards + (1 - data["dones"]) * args.gamma * min_q_next

        q1 = qf1(data["obs"], data["actions"]).view(-1)
        q2 = qf2(data["obs"], data["actions"]).view(-1)
        q_loss = F.mse_loss(q1, next_q) + F.mse_loss(q2, next_q)
        q_optimizer.zero_grad()
        q_loss.backward()
        q_optimizer.step()

        pi, log_pi, _ = actor.get_action(data["obs"])
        min_q_pi = torch.min(qf1(data["obs"], pi), qf2(data["obs"], pi))
        actor_loss = (alpha * log_pi - min_q_pi).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        with torch.no_grad():
            _, log_pi, _ = actor.get_action(data["obs"])
        alpha_loss = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
        a_optimizer.zero_grad()
        alpha_loss.backward()
        a_optimizer.step()
        alpha = log_alpha.exp().item()

        with torch.no_grad():
            for net, target in ((qf1, qf1_target), (qf2, qf2_target)):
                for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                    tp.mul_(1 - args.tau).add_(args.tau * p)

    env.close()
    result = evaluate(actor, args.env_id, args.eval_episodes, seed=10_000 + args.seed)
    result.update(stats, seconds=time.time() - start, alpha=alpha)
    return result


if __name__ == "__main__":
    print(main(parse_args()))
