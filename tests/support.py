"""Helpers shared by several test files (imported as ``support``: pytest puts tests/ on sys.path)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
from types import ModuleType

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces


def module_names(packages: tuple[ModuleType, ...]) -> list[str]:
    """Every module of the given installed packages, sorted."""
    names = []
    for package in packages:
        names.append(package.__name__)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}."):
            if not info.name.endswith(".__main__"):  # running it would run the command
                names.append(info.name)
    return sorted(names)


#: Adapter modules whose client library is an optional extra: skipped (with the reason)
#: where that library is not installed.
OPTIONAL_CLIENTS = {"gdc_wrappers.torchrl": "torchrl", "gdc_wrappers.tianshou": "tianshou"}


def run_doctests(name: str) -> None:
    """Run a module's docstring examples and fail on any failed example."""
    if name in OPTIONAL_CLIENTS:
        pytest.importorskip(OPTIONAL_CLIENTS[name], reason=f"{name} needs an optional extra")
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


class TinyCMDP(gym.Env):
    """1-D CMDP: reward ``a``, cost ``max(a, 0)``, ``horizon`` steps (the episode ends).

    The reward-greedy action ``a = 1`` costs ``horizon`` per episode, so any
    limit below that binds; the constrained optimum spends exactly the limit.
    """

    def __init__(self, horizon: int = 10) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.horizon = horizon

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        obs = np.array([self.t / self.horizon], np.float32)
        return obs, a, self.t >= self.horizon, False, {"cost": max(a, 0.0)}


class SpacesOnlyEnv(gym.Env):
    """An env that only carries spaces (3-D observations, 2-D actions) for models built to
    have their weights copied; its steps are zeros with zero cost."""

    observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(3, np.float32), {}

    def step(self, action):
        return np.zeros(3, np.float32), 0.0, False, False, {"cost": 0.0}


# ------------------------------------------------ the engine's exactness tests
class ReplayFeeder:
    """Stands in for an SB3 model's replay buffer: hands out the given batches in turn."""

    episode_costs = ()  # what SACLagrangian.train reads for its statistics

    def __init__(self, batches):
        self.batches = list(batches)

    def sample(self, batch_size, env=None):
        return self.batches.pop(0)


def stacked_minibatches(n_seeds, n_updates, seed, batch, obs_dim, act_dim, costs=False):
    """``n_updates`` random :class:`~gdc_wrappers.batched.StackedBatch` es of ``n_seeds`` x
    ``batch`` rows in ``[-1, 1]`` (and, with ``costs``, each with ``(S, B)`` 0/1 costs: a
    list of ``(batch, costs)`` pairs), from one seeded generator."""
    import torch

    from gdc_wrappers.batched import StackedBatch

    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(n_updates):
        obs = torch.rand(n_seeds, batch, obs_dim, generator=g) * 2 - 1
        b = StackedBatch(
            obs,
            torch.rand(n_seeds, batch, act_dim, generator=g) * 2 - 1,
            (obs + 0.1 * torch.randn(n_seeds, batch, obs_dim, generator=g)).clamp(-1, 1),
            (torch.rand(n_seeds, batch, 1, generator=g) < 0.1).float(),
            torch.randn(n_seeds, batch, 1, generator=g),
        )
        if costs:
            out.append((b, (torch.rand(n_seeds, batch, generator=g) < 0.3).float()))
        else:
            out.append(b)
    return out


def sb3_noise_seed(s, t):
    """The torch seed set before seed ``s``'s SB3 ``train(1)`` at update ``t``."""
    return 1000 * s + t + 7


def sb3_noise(n_seeds, t, batch, act_dim):
    """The two ``(S, B, d)`` standard normal draws SB3's SAC makes after
    :func:`sb3_noise_seed`: ``a ~ pi(s)``, then ``a' ~ pi(s')``."""
    import torch

    first, second = [], []
    for s in range(n_seeds):
        torch.manual_seed(sb3_noise_seed(s, t))
        first.append(torch.empty(batch, act_dim).normal_())
        second.append(torch.empty(batch, act_dim).normal_())
    return torch.stack(first), torch.stack(second)


def _linears(module):
    import torch

    return [x for x in module.modules() if isinstance(x, torch.nn.Linear)]


def layer_pairs(net, member, layers, seed):
    """``(name, engine tensor, SB3 tensor)`` for every weight and bias of one member of a
    stacked MLP against the SB3 network's ``Linear`` layers."""
    out = []
    for i, lin in enumerate(layers):
        where = f"seed {seed} member {member} layer {i}"
        out.append((f"{where} weight", net.weights[i][member], lin.weight))
        out.append((f"{where} bias", net.biases[i][member, 0], lin.bias))
    return out


def sac_parameter_pairs(engine, models):
    """Every parameter of the engine's actor, critics and target critics, and its learned
    temperature, beside the SB3 model's (seed ``s`` = ``models[s]``)."""
    out = []
    for s, m in enumerate(models):
        nets = [
            (engine.actor_latent, s, _linears(m.actor.latent_pi)),
            (engine.actor_mu, s, [m.actor.mu]),
            (engine.actor_log_std, s, [m.actor.log_std]),
        ]
        for k in range(2):
            nets.append((engine.critic, 2 * s + k, _linears(m.critic.q_networks[k])))
            nets.append((engine.critic_target, 2 * s + k, _linears(m.critic_target.q_networks[k])))
        for net, j, layers in nets:
            out += layer_pairs(net, j, layers, s)
        out.append((f"seed {s} log_ent_coef", engine.log_ent_coef[s], m.log_ent_coef[0]))
    return out
