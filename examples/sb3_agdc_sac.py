"""Stable-Baselines3 SAC with A-GDC: train on a vector env, log, save, load and resume.

:func:`~gdc_wrappers.sb3.make_agdc_sac` builds an ``AGDCSAC``, SB3's ``SAC`` whose replay
buffer stores ``info["cost"]`` beside the raw reward and relabels the rewards of every
sampled batch with the model's current target critics and actor (its update shares the
risk's ``a'`` and target-critic values with the SAC target); the
A-GDC controller lives in the buffer's state (created once, updated once per gradient
step) and is saved with the model. SB3's ``VecEnv`` hands the buffer one info dict per env,
the final step's own on the step an episode ends, so the cost of a crash is kept.

Run ``python examples/sb3_agdc_sac.py --total-timesteps 20000`` (``--no-gdc`` for plain SAC).

SB3's ``MlpPolicy`` critics are ReLU networks, so the settings are
``GDCConfig.preset("softplus")`` (``docs/clients.md`` has the preset for each critic).

Contents: :func:`parse_args`, :class:`CrashCounter`, :func:`main`.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import gdc_envs  # noqa: F401  (registers GDC/OptimalTrap-v0)
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.sb3 import GDCCallback, load_agdc_sac, make_agdc_sac

__all__ = ["main", "parse_args"]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``--help`` lists them)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--env-id", default="GDC/OptimalTrap-v0", help="task reporting info['cost']")
    p.add_argument("--seed", type=int, default=1, help="seed of SAC and the environments")
    p.add_argument("--total-timesteps", type=int, default=20_000, help="environment steps")
    p.add_argument("--num-envs", type=int, default=2, help="parallel environments (DummyVecEnv)")
    p.add_argument("--learning-starts", type=int, default=1000, help="random steps first")
    p.add_argument("--batch-size", type=int, default=256, help="batch size per gradient step")
    p.add_argument("--hidden", type=int, default=64, help="width of the two hidden layers")
    p.add_argument("--eval-episodes", type=int, default=10, help="deterministic test episodes")
    p.add_argument(
        "--gdc",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="A-GDC-shaped targets (--no-gdc: plain SAC)",
    )
    return p.parse_args(argv)


def _evaluate(model: SAC, env_id: str, episodes: int, seed: int) -> dict[str, float]:
    env = make_vec_env(env_id, n_envs=1, seed=seed)
    returns, violations = [], []
    for _ in range(episodes):
        obs, total, cost, done = env.reset(), 0.0, 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, dones, infos = env.step(action)
            total, cost, done = total + float(reward[0]), cost + float(infos[0]["cost"]), dones[0]
        returns.append(total)
        violations.append(float(cost > 0))
    env.close()
    return {"return": float(np.mean(returns)), "violation_rate": float(np.mean(violations))}


class CrashCounter(BaseCallback):
    """Counts the training steps the env flagged ``info["crashed"]``."""

    def __init__(self) -> None:
        super().__init__()
        self.crashes = 0

    def _on_step(self) -> bool:
        self.crashes += sum(bool(info.get("crashed", False)) for info in self.locals["infos"])
        return True


def main(args: argparse.Namespace, config: GDCConfig | None = None) -> dict[str, float]:
    """Train, save and load (the controller state restored), evaluate.

    With GDC the result holds ``train_cost`` (the costs the buffer stored) and
    ``train_crashes`` (steps the env flagged as crashes), which agree when costs are read
    right.
    """
    config = config or GDCConfig.preset("softplus", warmup_steps=500)
    env = make_vec_env(args.env_id, n_envs=args.num_envs, seed=args.seed)
    sac_kwargs = {
        "learning_starts": args.learning_starts,
        "batch_size": args.batch_size,
        "policy_kwargs": {"net_arch": [args.hidden, args.hidden]},  # ReLU: the "softplus" preset
    }
    start = time.time()
    if args.gdc:
        model = make_agdc_sac(env, config, seed=args.seed, **sac_kwargs)
    else:
        model = SAC("MlpPolicy", env, seed=args.seed, **sac_kwargs)
    callback = GDCCallback() if args.gdc else None
    counter = CrashCounter()
    model.learn(
        args.total_timesteps, callback=[counter] if callback is None else [callback, counter]
    )
    result: dict[str, float] = {}
    if args.gdc:
        rb = model.replay_buffer
        result["train_cost"] = float(rb.costs[: rb.buffer_size if rb.full else rb.pos].sum())
        result["train_crashes"] = float(counter.crashes)
        last = callback.history[-1] if callback.history else {}
        result.update(
            {f"gdc_{k}": v for k, v in last.items() if k in ("kappa0", "sigma_mean", "batch_cost")}
        )
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "agdc.zip"
            updates = model.replay_buffer.gdc_state.controller.n_updates
            model.save(path)  # the controller state is saved with the model
            model = load_agdc_sac(path, env=env)  # ... and resumes exactly
            result["controller_updates_restored"] = float(
                model.replay_buffer.gdc_state.controller.n_updates == updates
            )
    result.update(_evaluate(model, args.env_id, args.eval_episodes, seed=10_000 + args.seed))
    result["seconds"] = time.time() - start
    env.close()
    return result


if __name__ == "__main__":
    print(main(parse_args()))
