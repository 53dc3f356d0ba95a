"""Cost of one :func:`gdc_shaped_rewards` call against one whole plain SAC update.

A CleanRL-style SAC (``sac_continuous_action.py``'s shapes: twin ``SoftQNetwork``s of
width 256 built from ``nn.Linear`` and ``F.relu``, a tanh-Gaussian actor, batch 256,
HalfCheetah-sized observation 17 and action 6): the denominator is one plain update
(target with ``a' ~ pi(s')``, twin critic loss, backward, step, actor loss, backward,
step), the numerator one hook call on the same batch with the twin *target* critics, for
every estimator. Both are timed interleaved in this one process; the medians' ratio is
printed. The goal for the default estimator of ReLU critics is at most 1x.

Run: ``python benchmarks/bench_hook.py`` (``--repeats``, ``--act-dim``, ``--threads``).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
import torch.nn.functional as F
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.controller import AdaptiveThreshold
from gdc_wrappers.core.hook import gdc_shaped_rewards

__all__ = ["main"]


class SoftQNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, width: int = 256) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, width)
        self.fc2 = nn.Linear(width, width)
        self.fc3 = nn.Linear(width, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([x, a], 1)
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(x)))))


class Actor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, width: int = 256) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, width)
        self.fc2 = nn.Linear(width, width)
        self.mean = nn.Linear(width, act_dim)
        self.log_std = nn.Linear(width, act_dim)

    def get_action(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = F.relu(self.fc2(F.relu(self.fc1(x))))
        mean, log_std = self.mean(h), torch.tanh(self.log_std(h)) * 3.5 - 1.5
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()
        a = torch.tanh(u)
        logp = (normal.log_prob(u) - torch.log(1 - a.pow(2) + 1e-6)).sum(1, keepdim=True)
        return a, logp


ESTIMATORS: dict[str, GDCConfig] = {
    "gradient only (c=0)": GDCConfig(c=0.0, mollifier="none", warmup_steps=10),
    "softplus surrogate (default for ReLU)": GDCConfig.preset("softplus", warmup_steps=10),
    "Stein first order, n=4": GDCConfig.preset("relu", n_samples=4, warmup_steps=10),
    "Stein first order, n=16": GDCConfig.preset("relu", warmup_steps=10),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--obs-dim", type=int, default=17)
    parser.add_argument("--act-dim", type=int, default=6)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    od, ad, b = args.obs_dim, args.act_dim, args.batch
    actor, qf1, qf2 = Actor(od, ad), SoftQNetwork(od, ad), SoftQNetwork(od, ad)
    qf1_t, qf2_t = copy.deepcopy(qf1), copy.deepcopy(qf2)
    q_opt = torch.optim.Adam([*qf1.parameters(), *qf2.parameters()], lr=1e-3)
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    obs, next_obs = torch.randn(b, od), torch.randn(b, od)
    actions = torch.rand(b, ad) * 2 - 1
    rewards, dones, costs = torch.randn(b), torch.zeros(b), torch.zeros(b)
    alpha, gamma = 0.2, 0.99

    def plain_update() -> None:
        with torch.no_grad():
            next_a, next_logp = actor.get_action(next_obs)
            min_q = torch.min(qf1_t(next_obs, next_a), qf2_t(next_obs, next_a)) - alpha * next_logp
            target = rewards + (1 - dones) * gamma * min_q.view(-1)
        loss = F.mse_loss(qf1(obs, actions).view(-1), target) + F.mse_loss(
            qf2(obs, actions).view(-1), target
        )
        q_opt.zero_grad()
        loss.backward()
        q_opt.step()
        pi, logp = actor.get_action(obs)
        actor_loss = (alpha * logp - torch.min(qf1(obs, pi), qf2(obs, pi))).mean()
        a_opt.zero_grad()
        actor_loss.backward()
        a_opt.step()

    with torch.no_grad():
        next_a, _ = actor.get_action(next_obs)
    hooks = {}
    for name, cfg in ESTIMATORS.items():
        controller = AdaptiveThreshold(cfg)
        gen = torch.Generator().manual_seed(0)

        def hook(cfg=cfg, controller=controller, gen=gen) -> None:
            gdc_shaped_rewards(
                rewards,
                next_obs,
                next_a,
                [qf1_t, qf2_t],
                cfg,
                controller=controller,
                costs=costs,
                generator=gen,
                flatten=True,
            )

        hooks[name] = hook
    timings: dict[str, list[float]] = {"plain": [], **{k: [] for k in hooks}}
    for fn in (plain_update, *hooks.values()):
        fn()
    for _ in range(args.repeats):
        for name, fn in (("plain", plain_update), *hooks.items()):
            start = time.perf_counter()
            fn()
            timings[name].append(time.perf_counter() - start)
    plain = statistics.median(timings["plain"])
    print(
        f"CleanRL-style SAC, width 256, batch {b}, obs {od}, action {ad}, "
        f"threads {torch.get_num_threads()}, {args.repeats} interleaved repeats (medians)"
    )
    print(f"{'one plain SAC update':<44} {plain * 1e3:8.2f} ms   1.00x")
    for name in hooks:
        t = statistics.median(timings[name])
        print(f"{'hook: ' + name:<44} {t * 1e3:8.2f} ms  {t / plain:5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
