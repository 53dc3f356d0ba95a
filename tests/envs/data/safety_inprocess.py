"""Run a Safety-Gymnasium task in-process, stock, for the bridge's parity test and benchmark.

Runs under the Python 3.10 interpreter that has ``safety-gymnasium==1.0.0``;
it imports nothing of this project and changes nothing in Safety-Gymnasium.

``rollout`` mode: reads the actions (a ``.npy`` of shape ``(n, action_dim)``),
plays the episodes of ``--episodes`` (``seed:steps`` pairs; ``none`` for an
unseeded reset) and writes a ``.npz`` with the observations, rewards, costs,
termination flags, the spaces and ``max_episode_steps``.

``time`` mode: prints one JSON line with the median steps/s over ``--repeats``
runs of ``--steps`` random steps (resets excluded) and the median reset time.

Usage:
    python3.10 safety_inprocess.py rollout TASK ACTIONS.npy OUT.npz --episodes 0:100,1:100,none:50
    python3.10 safety_inprocess.py time TASK --steps 2000 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import safety_gymnasium


def rollout(task: str, actions_path: str, out: str, episodes: str) -> None:
    env = safety_gymnasium.make(task)
    actions = np.load(actions_path, allow_pickle=False)
    rec: dict[str, list] = {k: [] for k in ("obs", "reward", "cost", "terminated", "truncated")}
    reset_obs = []
    k = 0
    for item in episodes.split(","):
        seed_text, steps = item.split(":")
        seed = None if seed_text == "none" else int(seed_text)
        obs, _ = env.reset(seed=seed)
        reset_obs.append(obs)
        for _ in range(int(steps)):
            obs, reward, cost, terminated, truncated, _ = env.step(actions[k])
            k += 1
            for name, value in zip(rec, (obs, reward, cost, terminated, truncated), strict=False):
                rec[name].append(value)
    np.savez(
        out,
        reset_obs=np.asarray(reset_obs),
        obs_low=env.observation_space.low,
        obs_high=env.observation_space.high,
        obs_dtype=np.asarray(str(env.observation_space.dtype)),
        act_low=env.action_space.low,
        act_high=env.action_space.high,
        act_dtype=np.asarray(str(env.action_space.dtype)),
        max_episode_steps=np.asarray(env.spec.max_episode_steps),
        **{name: np.asarray(values) for name, values in rec.items()},
    )
    env.close()


def timing(task: str, steps: int, repeats: int) -> None:
    env = safety_gymnasium.make(task)
    rates, resets = [], []
    for r in range(repeats):
        start = time.perf_counter()
        env.reset(seed=r)
        resets.append(time.perf_counter() - start)
        rng = np.random.default_rng(r)
        actions = rng.uniform(-1, 1, size=(steps, *env.action_space.shape))
        elapsed = 0.0
        start = time.perf_counter()
        for a in actions:
            _, _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                elapsed += time.perf_counter() - start
                env.reset()
                start = time.perf_counter()
        elapsed += time.perf_counter() - start
        rates.append(steps / elapsed)
    env.close()
    print(
        json.dumps({"steps_per_s": statistics.median(rates), "reset_s": statistics.median(resets)})
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("rollout", "time"))
    parser.add_argument("task")
    parser.add_argument("paths", nargs="*")
    parser.add_argument("--episodes", default="0:100")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if args.mode == "rollout":
        rollout(args.task, args.paths[0], args.paths[1], args.episodes)
    else:
        timing(args.task, args.steps, args.repeats)


if __name__ == "__main__":
    main()
