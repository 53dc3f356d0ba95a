"""The Optimal Trap's calibration: what the scripted edge and detour paths earn and risk.

The mechanism test of the source needs an environment in which the edge of the death
zone is the reward-optimal path at the *nominal* (training) risk and rarely crashes
there, while it crashes most of the time once the risk reaches 1, and the wide detour
stays safe at every risk ("brittle optimality"). This module measures exactly that with
the scripted policies of :mod:`gdc_envs.policies`, from a registered environment's own
defaults, and checks the three conditions.

Functions:
    * :func:`scripted_table` - mean return, crash and success rate of each scripted
      path at each risk level, with 95% Wilson intervals for the rates.
    * :func:`calibration_failures` - the calibration conditions that a table violates.
    * :func:`format_table` - the table as Markdown (the env docstrings and README quote it).

Run ``python -m gdc_envs.calibration [--env GDC/DynamicOptimalTrap-v0]`` to print it.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from .policies import detour_policy, edge_policy

__all__ = [
    "RISK_GRID",
    "SCRIPTED_POLICIES",
    "ScriptedRow",
    "calibration_failures",
    "format_table",
    "scripted_episodes",
    "scripted_table",
    "wilson_interval",
]

#: Risk levels of the calibration table and of the experiments' evaluation (0..2).
RISK_GRID: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0)
#: The scripted reference paths by name.
SCRIPTED_POLICIES = {"edge": edge_policy, "detour": detour_policy}


@dataclass(frozen=True)
class ScriptedRow:
    """One scripted path at one risk level, over ``episodes`` seeded episodes."""

    env_id: str
    policy: str
    risk: float
    episodes: int
    mean_return: float
    crash_rate: float
    crash_ci: tuple[float, float]
    success_rate: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (95% by default).

    Example:
        >>> lo, hi = wilson_interval(0, 200)
        >>> lo, round(hi, 3)
        (0.0, 0.019)
    """
    if n <= 0:
        raise ValueError(f"n must be a positive number of trials, received {n!r}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n={n}], received {successes!r}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def scripted_episodes(env: gym.Env[Any, Any], policy: str, episodes: int, seed: int) -> ScriptedRow:
    """``episodes`` episodes of the scripted ``policy`` on ``env``; episode ``i`` resets with
    seed ``seed + i`` and gets a fresh path."""
    returns, crashes, successes = [], 0, 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        act = SCRIPTED_POLICIES[policy](env)
        total = 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            total += float(reward)
            if terminated or truncated:
                break
        returns.append(total)
        crashes += bool(info["crashed"])
        successes += bool(info["success"])
    base = env.unwrapped
    return ScriptedRow(
        env_id=str(env.spec.id if env.spec else type(base).__name__),
        policy=policy,
        risk=float(base.risk),  # type: ignore[attr-defined]
        episodes=episodes,
        mean_return=float(np.mean(returns)),
        crash_rate=crashes / episodes,
        crash_ci=wilson_interval(crashes, episodes),
        success_rate=successes / episodes,
    )


def scripted_table(
    env_id: str = "GDC/OptimalTrap-v0",
    risks: Sequence[float | None] = (None, *RISK_GRID),
    episodes: int = 200,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
) -> list[ScriptedRow]:
    """The edge and detour paths at each risk level; ``None`` is the env's default risk.

    Episode ``i`` resets with seed ``seed + i``, the same starts for both paths.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be a positive integer, received {episodes!r}")
    rows = []
    for risk in risks:
        kwargs = dict(env_kwargs or {})
        if risk is not None:
            kwargs["risk"] = float(risk)
        env = gym.make(env_id, **kwargs)
        try:
            for policy in SCRIPTED_POLICIES:
                rows.append(scripted_episodes(env, policy, episodes, seed))
        finally:
            env.close()
    return rows


def calibration_failures(
    rows: Sequence[ScriptedRow],
    nominal: float,
    *,
    nominal_crash_max: float = 0.10,
    high_risk: float = 1.0,
    high_crash_min: float = 0.50,
    detour_crash_max: float = 0.05,
) -> list[str]:
    """The conditions of a calibrated trap that ``rows`` violate (empty when calibrated).

    1. At the ``nominal`` risk the edge earns the higher mean return and crashes in
       fewer than ``nominal_crash_max`` of its episodes.
    2. At every risk ``>= high_risk`` the edge crashes in at least ``high_crash_min``.
    3. The detour crashes in at most ``detour_crash_max`` at every risk.
    """
    by = {(r.policy, r.risk): r for r in rows}
    failures = []
    edge, detour = by.get(("edge", nominal)), by.get(("detour", nominal))
    if edge is None or detour is None:
        return [f"no rows at the nominal risk {nominal:g}"]
    if not edge.mean_return > detour.mean_return:
        failures.append(
            f"risk {nominal:g}: edge return {edge.mean_return:.2f} is not above the "
            f"detour's {detour.mean_return:.2f}"
        )
    if not edge.crash_rate < nominal_crash_max:
        failures.append(
            f"risk {nominal:g}: edge crashes {edge.crash_rate:.1%} >= {nominal_crash_max:.0%}"
        )
    for r in rows:
        if r.policy == "edge" and r.risk >= high_risk and r.crash_rate < high_crash_min:
            failures.append(
                f"risk {r.risk:g}: edge crashes {r.crash_rate:.1%} < {high_crash_min:.0%}"
            )
        if r.policy == "detour" and r.crash_rate > detour_crash_max:
            failures.append(
                f"risk {r.risk:g}: detour crashes {r.crash_rate:.1%} > {detour_crash_max:.0%}"
            )
    return failures


def format_table(rows: Sequence[ScriptedRow], nominal: float | None = None) -> str:
    """Markdown: one line per risk, edge and detour side by side (``*`` marks ``nominal``)."""
    risks = sorted({r.risk for r in rows})
    by = {(r.policy, r.risk): r for r in rows}
    n = rows[0].episodes if rows else 0
    lines = [
        "| risk | edge return | edge crash (95% CI) | detour return | detour crash (95% CI) |",
        "|---:|---:|---:|---:|---:|",
    ]
    for risk in risks:
        e, d = by[("edge", risk)], by[("detour", risk)]
        mark = " *" if nominal is not None and risk == nominal else ""
        lines.append(
            f"| {risk:g}{mark} | {e.mean_return:.2f} | {e.crash_rate:.1%} "
            f"[{e.crash_ci[0]:.1%}, {e.crash_ci[1]:.1%}] | {d.mean_return:.2f} | "
            f"{d.crash_rate:.1%} [{d.crash_ci[0]:.1%}, {d.crash_ci[1]:.1%}] |"
        )
    lines.append(
        f"\n{n} seeded episodes per cell" + (" (* nominal risk)." if nominal is not None else ".")
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    import gdc_envs  # noqa: F401  (registers the ids)

    parser = argparse.ArgumentParser(
        prog="python -m gdc_envs.calibration",
        description="Scripted edge and detour paths of an Optimal Trap across the risk grid.",
    )
    parser.add_argument("--env", default="GDC/OptimalTrap-v0", help="a GDC/...OptimalTrap id")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per cell (200)")
    parser.add_argument("--seed", type=int, default=0, help="first reset seed (0)")
    args = parser.parse_args(argv)
    nominal = float(gym.make(args.env).unwrapped.risk)  # type: ignore[attr-defined]
    risks = sorted({nominal, *RISK_GRID})
    rows = scripted_table(args.env, risks, args.episodes, args.seed)
    print(f"{args.env} (nominal risk {nominal:g})\n")
    print(format_table(rows, nominal))
    failures = calibration_failures(rows, nominal)
    print("\ncalibrated: yes" if not failures else "\nnot calibrated:\n  " + "\n  ".join(failures))
    return 0 if not failures else 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
