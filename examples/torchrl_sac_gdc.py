"""TorchRL SAC (``SACLoss``, a data collector, a tensordict replay buffer) with A-GDC.

The TorchRL parts are the usual ones; GDC adds two things:

* the environment's ``info["cost"]`` is read into every step's tensordict
  (``env.set_info_dict_reader(CostInfoReader())``, which refuses a step without a cost
  and reads Python and numpy scalars alike), so the replay buffer stores
  ``("next", "cost")`` next to ``("next", "reward")``;
* the loss is wrapped: ``GDCSACLoss(loss, config)`` shapes ``("next", "reward")`` of
  each sampled batch with the risk of the loss's target critics at the loss's own
  ``a' ~ pi(s')`` and updates the A-GDC controller (created once, inside the wrapper)
  once per gradient step; its ``generator`` (one per run) feeds any random draws.

The critics are ReLU ``MLP`` networks (TorchRL's ``MLP`` defaults to Tanh), so the settings are
``GDCConfig.preset("softplus")``; ``docs/clients.md`` has the preset for each critic.

Run ``python examples/torchrl_sac_gdc.py --total-frames 20000`` (``--no-gdc`` for plain SAC).

Contents: :class:`Args`, :func:`parse_args`, :func:`make_env`, :func:`make_loss`,
:func:`evaluate`, :func:`main`.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field, fields

import gymnasium as gym
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import GymWrapper
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

import gdc_envs  # noqa: F401  (registers GDC/OptimalTrap-v0)
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.torchrl import CostInfoReader, GDCSACLoss

__all__ = ["Args", "evaluate", "main", "make_env", "make_loss", "parse_args"]


@dataclass
class Args:
    """Settings of one run (each field but ``gdc_config`` is a command-line option)."""

    env_id: str = "GDC/OptimalTrap-v0"
    seed: int = 1
    total_frames: int = 20_000
    frames_per_batch: int = 100
    init_random_frames: int = 1000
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


HELP = {
    "env_id": "Gymnasium id of the task (must report info['cost'])",
    "seed": "seed of torch and the environment",
    "total_frames": "environment steps",
    "frames_per_batch": "environment steps per collector batch (= gradient steps per batch)",
    "init_random_frames": "random-action steps before learning",
    "hidden": "width of the two hidden layers (Table 8: 256)",
    "buffer_size": "replay buffer capacity",
    "gamma": "discount factor",
    "tau": "target smoothing coefficient",
    "batch_size": "batch size of each gradient step",
    "lr": "learning rate of actor, critics and temperature",
    "eval_episodes": "deterministic evaluation episodes at the end",
}


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    defaults = Args()
    for f in fields(Args):
        if f.name in ("gdc", "gdc_config"):
            continue
        default = getattr(defaults, f.name)
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            type=type(default),
            default=default,
            help=f"{HELP[f.name]} (default: {default})",
        )
    parser.add_argument(
        "--gdc",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="shape the target rewards with A-GDC (--no-gdc: plain SAC)",
    )
    return Args(**vars(parser.parse_args(argv)))


def make_env(env_id: str, seed: int) -> GymWrapper:
    """The Gymnasium env in TorchRL, with ``info["cost"]`` read into ``("next", "cost")``
    (and the trap's ``info["crashed"]`` flag, as 0/1, into ``("next", "crashed")``)."""
    env = GymWrapper(gym.make(env_id))
    env.set_info_dict_reader(CostInfoReader())
    env.set_info_dict_reader(CostInfoReader("crashed"))
    env.set_seed(seed)
    return env


class QNet(torch.nn.Module):
    """Q(s, a): ``[obs + act, hidden, hidden, 1]`` ReLU."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = MLP(
            in_features=obs_dim + act_dim,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=torch.nn.ReLU,
        )

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1))


def make_loss(env: GymWrapper, hidden: int) -> SACLoss:
    """A squashed-Gaussian actor, twin ReLU critics and TorchRL's ``SACLoss`` (TD(0))."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_spec = env.action_spec
    act_dim = act_spec.shape[-1]
    body = torch.nn.Sequential(
        MLP(
            in_features=obs_dim,
            out_features=2 * act_dim,
            num_cells=[hidden, hidden],
            activation_class=torch.nn.ReLU,
        ),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(body, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=act_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec.space.low, "high": act_spec.space.high},
    )
    qvalue = ValueOperator(QNet(obs_dim, act_dim, hidden), in_keys=["observation", "action"])
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2", action_spec=act_spec)
    return loss


def evaluate(env: GymWrapper, actor: ProbabilisticActor, episodes: int) -> dict[str, float]:
    """Deterministic episodes: mean return, success rate and violation rate."""
    returns, successes, violations = [], [], []
    for _ in range(episodes):
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            rollout = env.rollout(10_000, actor)
        returns.append(float(rollout["next", "reward"].sum()))
        violations.append(float(rollout["next", "cost"].sum() > 0))
        last = rollout[-1]["next"]
        successes.append(float(last["terminated"].item() and last["cost"].item() == 0))
    n = max(len(returns), 1)
    return {
        "return": sum(returns) / n,
        "success_rate": sum(successes) / n,
        "violation_rate": sum(violations) / n,
    }


def main(args: Args) -> dict[str, float]:
    """Train SAC (with A-GDC unless ``args.gdc`` is false) and evaluate it.

    Returns the evaluation, the last batch's ``kappa0`` and ``sigma_mean``, and the
    training's ``train_cost`` (costs read into the collected data) and ``train_crashes``
    (steps the env flagged as crashes), which agree when the costs are read right.
    """
    torch.manual_seed(args.seed)
    env = make_env(args.env_id, args.seed)
    loss = make_loss(env, args.hidden)
    loss.make_value_estimator(gamma=args.gamma)
    updater = SoftUpdate(loss, tau=args.tau)
    generator = torch.Generator().manual_seed(args.seed)  # once per run
    objective: torch.nn.Module = (
        GDCSACLoss(loss, args.gdc_config, generator=generator) if args.gdc else loss
    )
    optimizer = torch.optim.Adam(loss.parameters(), lr=args.lr)

    collector = Collector(
        env,
        loss.actor_network,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.total_frames,
        init_random_frames=args.init_random_frames,
        auto_register_policy_transforms=True,
    )
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(min(args.buffer_size, args.total_frames)),
        batch_size=args.batch_size,
    )
    start = time.time()
    stats = {"kappa0": 0.0, "sigma_mean": 0.0}
    frames, train_cost, train_crashes = 0, 0.0, 0.0
    for data in collector:
        data = data.reshape(-1)
        rb.extend(data)
        frames += data.numel()
        train_cost += float(data["next", "cost"].sum())
        train_crashes += float(data["next", "crashed"].sum())
        if frames < args.init_random_frames:
            continue
        for _ in range(data.numel()):
            out = objective(rb.sample())
            total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
            optimizer.zero_grad()
            total.backward()
            optimizer.step()
            updater.step()
        if args.gdc:
            stats = {"kappa0": float(out["gdc_kappa0"]), "sigma_mean": float(out["gdc_sigma_mean"])}
    collector.shutdown()

    eval_env = make_env(args.env_id, 10_000 + args.seed)
    result = evaluate(eval_env, loss.actor_network, args.eval_episodes)
    result.update(
        stats, seconds=time.time() - start, train_cost=train_cost, train_crashes=train_crashes
    )
    return result


if __name__ == "__main__":
    print(main(parse_args()))
