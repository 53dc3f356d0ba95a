"""``gdc envs``: list the registered environments and roll each out once."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import nonnegative_int

    p = sub.add_parser(
        "envs",
        help="list the GDC environments and run one random episode of each",
        description="List the registered GDC/... environment ids; with --rollout, run one seeded random episode of each.",
    )
    p.add_argument(
        "--rollout", action="store_true", help="run one seeded random-action episode per id"
    )
    p.add_argument(
        "--seed", type=nonnegative_int, default=0, help="seed of the rollout (default: 0)"
    )
    p.set_defaults(command="envs")


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from gdc_envs import ENV_IDS

    for env_id, (entry_point, max_steps) in ENV_IDS.items():
        line = f"{env_id:28s} {entry_point}  max_episode_steps={max_steps}"
        if args.rollout:
            env = gym.make(env_id)
            env.reset(seed=args.seed)
            env.action_space.seed(args.seed)
            total, steps, info = 0.0, 0, {}
            while True:
                _, r, term, trunc, info = env.step(env.action_space.sample())
                total, steps = total + float(r), steps + 1
                if term or trunc:
                    break
            env.close()
            line += f"  random episode: return={total:.2f} steps={steps} cost={info['cost']:.0f}"
        print(line)
    return 0
