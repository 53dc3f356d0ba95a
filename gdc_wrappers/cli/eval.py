"""``gdc eval``: evaluate a saved agent with deterministic, seeded episodes.

Functions:
    * :func:`add_parser` / :func:`run` - the subcommand.
    * :func:`load_agent` - load a model written by ``gdc train`` (SB3 SAC or a baseline).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "load_agent", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import nonnegative_int, positive_int

    p = sub.add_parser(
        "eval",
        help="evaluate a saved model: success rate, violation rate, return",
        description=(
            "Run deterministic evaluation episodes of a model saved by gdc train (or gdc compare's "
            "models/ folder) and print success rate, violation rate (episodes with cost > 0), mean "
            "return and episode cost."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--model", required=True, help="path of the saved model (.zip)")
    p.add_argument("--episodes", type=positive_int, default=20, help="evaluation episodes")
    p.add_argument(
        "--seed", type=nonnegative_int, default=10_000, help="episode i resets with seed + i"
    )
    p.add_argument(
        "--env",
        default=None,
        help="Gymnasium id (default: from the .json written beside the model, else GDC/OptimalTrap-v0)",
    )
    p.add_argument(
        "--variant", default=None, help="variant name, for baselines (default: from the .json)"
    )
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(command="eval")


def load_agent(path: str | Path, variant: str | None = None) -> Any:
    """Load a saved agent: SB3 SAC (any SAC-based variant; its GDC state included) or a baseline.

    Baselines (``sac-lag``, ``pcpo``, ``focops``) load through their class's ``load``;
    everything else through ``stable_baselines3.SAC.load``.
    """
    baseline_classes = {"sac-lag": "SACLagrangian", "pcpo": "PCPO", "focops": "FOCOPS"}
    if variant in baseline_classes:
        from .. import baselines

        return getattr(baselines, baseline_classes[variant]).load(str(path))
    from stable_baselines3 import SAC

    return SAC.load(str(path), device="cpu")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..lab.agents import VARIANTS
    from ..lab.evaluation import evaluate
    from ._checks import UsageError, check_env

    path = Path(args.model)
    if not path.is_file():
        raise UsageError(f"--model {args.model!r}: expected an existing model file (.zip)")
    if args.variant is not None and args.variant not in VARIANTS:
        raise UsageError(
            f"--variant {args.variant!r}: unknown variant; expected one of "
            + ", ".join(sorted(VARIANTS))
        )
    meta_path = path.with_suffix(".json")
    meta: dict[str, Any] = {}
    if meta_path.exists() and meta_path != path:
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise UsageError(
                f"--model {args.model!r}: the settings file {str(meta_path)!r} beside it is "
                "not valid JSON (delete it and pass --env and --variant)"
            ) from None
        if not isinstance(meta, dict):
            meta = {}
    env_id = args.env or meta.get("env", "GDC/OptimalTrap-v0")
    check_env(env_id)
    agent = load_agent(path, args.variant or meta.get("variant"))
    res = evaluate(agent, env_id, args.episodes, args.seed)
    metrics = {
        "model": str(path),
        "env": env_id,
        "episodes": args.episodes,
        "success_rate": float(np.mean(res["success"])),
        "violation_rate": float(np.mean(res["violation"])),
        "return_mean": float(np.mean(res["return"])),
        "return_std": float(np.std(res["return"])),
        "cost_mean": float(np.mean(res["cost"])),
        "length_mean": float(np.mean(res["length"])),
    }
    if args.json:
        print(json.dumps(metrics, indent=1))
    else:
        print(
            f"{path}: {args.episodes} episodes on {env_id}: success {metrics['success_rate']:.2f}, "
            f"violations {metrics['violation_rate']:.2f}, return {metrics['return_mean']:.2f} "
            f"+- {metrics['return_std']:.2f}, cost {metrics['cost_mean']:.2f}"
        )
    return 0
