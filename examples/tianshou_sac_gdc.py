"""Tianshou SAC (a collector, a vector replay buffer, the off-policy trainer) with A-GDC.

The Tianshou parts are the usual ones (``tianshou==2.0.1``); GDC changes one line:

* ``GDCSAC(gdc_config=..., **sac_kwargs)`` in place of ``SAC(**sac_kwargs)``: on every
  gradient step it shapes the sampled rewards in SAC's critic target with the risk of the
  target critics at the target's own ``(s', a')`` and updates the A-GDC controller, which
  it creates once and holds.

Nothing else is needed to store the cost: Tianshou's collector keeps each step's ``info``
in the replay buffer, so the sampled batches carry ``info["cost"]``, and its vector
environments leave resets to the collector, so the last step of an episode keeps its own
cost. The critics are Tianshou's ``Net`` (ReLU), so the GDC settings are the ``"softplus"``
preset (``docs/clients.md`` has the preset for each kind of critic).

Run ``python examples/tianshou_sac_gdc.py --epochs 5`` (``--no-gdc`` for plain SAC,
``--tiny`` for a seconds-long smoke run).

Contents: :class:`Args`, :func:`parse_args`, :func:`sac_kwargs`, :func:`make_algorithm`,
:func:`evaluate`, :func:`main`.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field, fields, replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tianshou.algorithm import SAC
from tianshou.algorithm.modelfree.sac import AutoAlpha, SACPolicy
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv
from tianshou.trainer import OffPolicyTrainerParams
from tianshou.utils.net.common import Net
from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic

import gdc_envs  # noqa: F401  (registers GDC/OptimalTrap-v0)
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.tianshou import GDCSAC

__all__ = ["Args", "evaluate", "main", "make_algorithm", "parse_args", "sac_kwargs"]


@dataclass
class Args:
    """Settings of one run (each field but ``gdc_config`` is a command-line option)."""

    env_id: str = "GDC/OptimalTrap-v0"
    seed: int = 1
    num_envs: int = 2
    epochs: int = 5
    epoch_num_steps: int = 4000
    start_timesteps: int = 1000
    gdc: bool = True
    hidden: int = 64
    buffer_size: int = 1_000_000
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 256
    lr: float = 1e-3
    eval_episodes: int = 10
    gdc_config: GDCConfig = field(
        default_factory=lambda: GDCConfig.preset("softplus", warmup_steps=500)
    )


#: ``--tiny``: a seconds-long run (a few dozen gradient steps) that exercises every part.
TINY = {
    "epochs": 1,
    "epoch_num_steps": 60,
    "start_timesteps": 100,
    "hidden": 8,
    "batch_size": 16,
    "eval_episodes": 1,
}

HELP = {
    "env_id": "Gymnasium id of the task (must report info['cost'])",
    "seed": "seed of torch, the environments and the buffer's sampler",
    "num_envs": "parallel training environments (a DummyVectorEnv)",
    "epochs": "trainer epochs",
    "epoch_num_steps": "environment steps per epoch (one gradient step per step)",
    "start_timesteps": "random-action steps before learning",
    "hidden": "width of the two hidden layers (Table 8: 256)",
    "buffer_size": "replay buffer capacity",
    "gamma": "discount factor",
    "tau": "target smoothing coefficient",
    "batch_size": "batch size of each gradient step",
    "lr": "learning rate of actor, critics and temperature",
    "eval_episodes": "deterministic evaluation episodes at the end",
}


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line (``--tiny`` sets the :data:`TINY` budget)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    defaults = Args()
    for f in fields(Args):
        if f.name in ("gdc", "gdc_config"):
            continue
        default = getattr(defaults, f.name)
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            type=type(default),
            default=None,
            help=f"{HELP[f.name]} (default: {default}; --tiny: {TINY.get(f.name, default)})",
        )
    parser.add_argument(
        "--gdc",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="shape the target rewards with A-GDC (--no-gdc: plain SAC)",
    )
    parser.add_argument("--tiny", action="store_true", help="a seconds-long smoke run")
    ns = vars(parser.parse_args(argv))
    tiny = ns.pop("tiny")
    args = replace(Args(), **TINY) if tiny else Args()
    given = {k: v for k, v in ns.items() if v is not None}
    if tiny:
        given["gdc_config"] = GDCConfig.preset("softplus", warmup_steps=10)
    return replace(args, **given)


def sac_kwargs(args: Args, env: gym.Env) -> dict[str, Any]:
    """``SAC``'s keywords: a squashed-Gaussian actor, twin ReLU critics, automatic temperature."""
    obs_shape = env.observation_space.shape
    act_shape = env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    hidden = [args.hidden, args.hidden]
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=obs_shape, hidden_sizes=hidden),
        action_shape=act_shape,
        unbounded=True,
        conditioned_sigma=True,
    )

    def critic() -> ContinuousCritic:
        net = Net(state_shape=obs_shape, action_shape=act_shape, hidden_sizes=hidden, concat=True)
        return ContinuousCritic(preprocess_net=net)

    optim = AdamOptimizerFactory(lr=args.lr)
    return {
        "policy": SACPolicy(
            actor=actor, action_space=env.action_space, observation_space=env.observation_space
        ),
        "policy_optim": optim,
        "critic": critic(),
        "critic_optim": optim,
        "critic2": critic(),
        "critic2_optim": optim,
        "tau": args.tau,
        "gamma": args.gamma,
        "alpha": AutoAlpha(target_entropy=-float(np.prod(act_shape)), log_alpha=0.0, optim=optim),
    }


def make_algorithm(args: Args, env: gym.Env) -> SAC:
    """``GDCSAC`` (``SAC`` with ``--no-gdc``) with the networks of :func:`sac_kwargs`."""
    kwargs = sac_kwargs(args, env)
    if args.gdc:
        generator = torch.Generator().manual_seed(args.seed)  # once per run
        return GDCSAC(gdc_config=args.gdc_config, gdc_generator=generator, **kwargs)
    return SAC(**kwargs)


def evaluate(env: gym.Env, algorithm: SAC, episodes: int, seed: int) -> dict[str, float]:
    """Deterministic episodes: mean return, success rate and violation rate."""
    returns, successes, violations = [], [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, cost, done, info = 0.0, 0.0, False, {}
        while not done:
            with torch.no_grad():
                action = algorithm.policy.compute_action(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            total, cost = total + float(reward), cost + float(info["cost"])
            done = terminated or truncated
        returns.append(total)
        violations.append(float(cost > 0))
        successes.append(float(bool(info.get("success", False))))
    n = max(len(returns), 1)
    return {
        "return": sum(returns) / n,
        "success_rate": sum(successes) / n,
        "violation_rate": sum(violations) / n,
    }


def main(args: Args) -> dict[str, float]:
    """Train SAC (with A-GDC unless ``args.gdc`` is false) and evaluate it."""
    torch.manual_seed(args.seed)
    train_envs = DummyVectorEnv([lambda: gym.make(args.env_id) for _ in range(args.num_envs)])
    train_envs.seed(args.seed)
    eval_env = gym.make(args.env_id)
    algorithm = make_algorithm(args, eval_env)

    buffer = VectorReplayBuffer(
        min(args.buffer_size, args.start_timesteps + args.epochs * args.epoch_num_steps),
        args.num_envs,
        random_seed=args.seed,  # the buffer's sampler
    )
    collector = Collector(algorithm, train_envs, buffer, exploration_noise=True)
    collector.reset()
    collector.collect(n_step=args.start_timesteps, random=True)

    start = time.time()
    stats = algorithm.run_training(
        OffPolicyTrainerParams(
            training_collector=collector,
            max_epochs=args.epochs,
            epoch_num_steps=args.epoch_num_steps,
            collection_step_num_env_steps=args.num_envs,
            update_step_num_gradient_steps_per_sample=1.0,
            batch_size=args.batch_size,
            verbose=False,
            show_progress=False,
        )
    )
    seconds = time.time() - start
    # Every stored transition; an episode that terminated without success crashed, and the
    # crash's cost must be in the info stored with that transition.
    stored = buffer.sample_indices(0)
    result = evaluate(eval_env, algorithm, args.eval_episodes, 10_000 + args.seed)
    result.update(
        seconds=seconds,
        train_env_steps=float(stats.train_step),
        update_steps=float(stats.update_step),  # each: num_envs env steps, as many gradient steps
        train_cost=float(np.sum(buffer.info.cost[stored])),
        train_crashes=float(np.sum(buffer.terminated[stored] & ~buffer.info.success[stored])),
    )
    if isinstance(algorithm, GDCSAC) and algorithm.last is not None:
        controller = algorithm.controller
        result.update(
            controller_updates=float(controller.n_updates if controller else 0),
            kappa0=algorithm.last.kappa0,
            sigma_mean=float(algorithm.last.sigma.mean()),
        )
    train_envs.close()
    eval_env.close()
    return result


if __name__ == "__main__":
    print(main(parse_args()))
