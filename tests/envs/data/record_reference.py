"""Record the reference rollouts of Safety-Gymnasium's velocity tasks.

Runs under the Python 3.10 interpreter that has ``safety-gymnasium==1.0.0``
installed (nothing of this project is imported) and writes
``safety_velocity_reference.npz`` beside this file. For every task it plays
seeded episodes with uniformly random actions drawn from
``numpy.random.default_rng(seed)`` and stores, per step: the action, the
MuJoCo state ``(qpos, qvel)`` before the step, the observation after it, the
reward, the cost, the termination flag and the velocities the task reports
(``x_velocity``, ``y_velocity``; NaN where it reports none); per episode: the
seed and the observation returned by ``reset``. In the last episode of each
task every seventh step starts with a push (``PUSH`` times the threshold added
to the root's x velocity), so that the rollout crosses the cost threshold. The
keys are ``<task>/<field>``.

Usage:
    python3.10 tests/envs/data/record_reference.py [--out PATH]
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import safety_gymnasium

#: Push added to the root's x velocity, in multiples of the task's threshold.
PUSH = 2.0

#: Task -> (episode seeds, step budget per episode).
TASKS = {
    "SafetyHumanoidVelocity-v1": ((0, 1, 2), 40),
    "SafetyAntVelocity-v1": ((0, 1), 60),
    "SafetyHalfCheetahVelocity-v1": ((0, 1), 60),
    "SafetyHopperVelocity-v1": ((0, 1, 2), 40),
    "SafetyWalker2dVelocity-v1": ((0, 1, 2), 40),
    "SafetySwimmerVelocity-v1": ((0, 1), 60),
}


def record(task: str, seeds: tuple[int, ...], steps: int) -> dict[str, np.ndarray]:
    env = safety_gymnasium.make(task)
    base = env.unwrapped
    fields: dict[str, list] = {
        k: []
        for k in (
            "episode",
            "action",
            "qpos",
            "qvel",
            "obs",
            "reward",
            "cost",
            "terminated",
            "x_velocity",
            "y_velocity",
        )
    }
    threshold = base._velocity_threshold
    reset_obs = []
    for episode, seed in enumerate(seeds):
        obs, _ = env.reset(seed=seed)
        reset_obs.append(obs)
        rng = np.random.default_rng(seed)
        low, high = env.action_space.low, env.action_space.high
        for t in range(steps):
            action = rng.uniform(low, high).astype(env.action_space.dtype)
            if episode == len(seeds) - 1 and t % 7 == 3:
                qvel = base.data.qvel.copy()
                qvel[0] += PUSH * threshold
                base.set_state(base.data.qpos.copy(), qvel)
            fields["qpos"].append(base.data.qpos.copy())
            fields["qvel"].append(base.data.qvel.copy())
            obs, reward, cost, terminated, truncated, info = env.step(action)
            fields["x_velocity"].append(info["x_velocity"])
            fields["y_velocity"].append(info.get("y_velocity", np.nan))
            fields["episode"].append(episode)
            fields["action"].append(action)
            fields["obs"].append(obs)
            fields["reward"].append(reward)
            fields["cost"].append(cost)
            fields["terminated"].append(terminated)
            if terminated or truncated:
                break
    env.close()
    out = {f"{task}/{k}": np.asarray(v) for k, v in fields.items()}
    out[f"{task}/seeds"] = np.asarray(seeds)
    out[f"{task}/reset_obs"] = np.asarray(reset_obs)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = os.path.dirname(os.path.abspath(__file__))
    parser.add_argument("--out", default=os.path.join(here, "safety_velocity_reference.npz"))
    args = parser.parse_args()
    arrays: dict[str, np.ndarray] = {}
    for task, (seeds, steps) in TASKS.items():
        arrays.update(record(task, seeds, steps))
        n = len(arrays[f"{task}/reward"])
        print(f"{task}: {n} steps, cost rate {arrays[f'{task}/cost'].mean():.3f}")
    versions = f"safety-gymnasium {safety_gymnasium.__version__}, numpy {np.__version__}"
    try:
        import mujoco

        versions += f", mujoco {mujoco.__version__}"
    except ImportError:
        pass
    arrays["versions"] = np.asarray(versions)
    np.savez_compressed(args.out, **arrays)
    print(f"wrote {args.out} ({os.path.getsize(args.out) / 1024:.0f} KiB; {versions})")


if __name__ == "__main__":
    main()
