"""``gdc train``: train one agent variant and save it.

Functions:
    * :func:`add_parser` / :func:`run` - the subcommand.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from .compare import VARIANT_HELP

    p = sub.add_parser(
        "train",
        help="train one agent variant and save it as an SB3 .zip",
        description=(
            "Train one agent variant on a task and save it (gdc eval reads it back). GDC variants "
            "log gdc/... values through the SB3 logger (--tensorboard DIR to write TensorBoard "
            "files; needs the tensorboard extra)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--variant",
        default="agdc",
        help="variant name: " + VARIANT_HELP,
    )
    p.add_argument("--steps", type=int, default=10_000, help="environment steps of training")
    p.add_argument("--seed", type=int, default=0, help="seed of the agent and its environment")
    p.add_argument(
        "--env", default="GDC/OptimalTrap-v0", help="Gymnasium id (must report info['cost'])"
    )
    p.add_argument(
        "--net",
        default="quick",
        choices=("quick", "paper"),
        help="quick = [64, 64], paper = [256, 256] (Table 8); ReLU",
    )
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, auto)")
    p.add_argument("--out", default="model.zip", help="where to save the trained model")
    p.add_argument("--tensorboard", default=None, help="TensorBoard log folder (optional)")
    p.add_argument("--progress", action="store_true", help="show SB3's progress bar")
    p.set_defaults(command="train")


def run(args: argparse.Namespace) -> int:
    from ..lab.agents import VARIANTS, build_agent

    if args.steps < 1:
        raise SystemExit(f"gdc train: --steps must be >= 1, received {args.steps}")
    if args.variant not in VARIANTS:
        raise SystemExit(f"gdc train: unknown variant {args.variant!r}; known: {sorted(VARIANTS)}")
    variant = VARIANTS[args.variant]
    extra = (
        {"tensorboard_log": args.tensorboard}
        if args.tensorboard and variant.name in _SB3_NAMES
        else {}
    )
    agent = build_agent(args.variant, args.env, args.seed, None, args.device, net=args.net, **extra)
    callback = None
    if variant.uses_gdc:
        from ..sb3 import GDCCallback

        callback = GDCCallback()
    start = time.perf_counter()
    agent.learn(total_timesteps=args.steps, callback=callback, progress_bar=args.progress)
    seconds = time.perf_counter() - start
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    agent.save(str(out))
    meta = {
        "variant": args.variant,
        "env": args.env,
        "seed": args.seed,
        "steps": args.steps,
        "net": args.net,
    }
    out.with_suffix(".json").write_text(json.dumps(meta, indent=1))
    line = f"trained {args.variant} for {args.steps} steps in {seconds:.0f} s; saved {out}"
    if callback is not None and callback.history:
        last = callback.history[-1]
        line += f" (kappa0={last.get('kappa0', float('nan')):.3g}, cost_ema={last.get('cost_ema', float('nan')):.3g})"
    print(line)
    return 0


_SB3_NAMES = {"sac", "agdc", "agdc-paper", "agdc-running", "gdc-grad", "gdc-hess", "gdc-fixed"}
