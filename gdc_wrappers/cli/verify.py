"""``gdc verify``: check the theory claims of the source and print what holds and what does not.

Usage: ``gdc verify [--model PATH [--trust-model]] [--quick] [--seed N] [--json OUT]
[--preset NAME] [--env ID]``. With ``--model`` the critic is ``min(q1, q2)`` of a saved
Stable-Baselines3 SAC zip, loaded without unpickling anything unless ``--trust-model``;
without it a fresh critic. The table goes to stdout; ``--json`` also writes the full report
(numbers and witnesses).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "load_critic", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ._checks import nonnegative_int
    from .eval import TRUST_HELP

    p = sub.add_parser(
        "verify",
        help="check Lemma 3.1/3.2, Theorem 3.3, Proposition 4.1 and the App. K margin numerically",
        description=(
            "Check every theory claim of the source numerically: true statements are confirmed, "
            "false ones refuted with a computed witness. Prints a table; --json writes the full report."
        ),
    )
    p.add_argument("--model", default=None, help="saved SB3 SAC zip; its critic is min(q1, q2)")
    p.add_argument("--trust-model", action="store_true", help=TRUST_HELP)
    p.add_argument("--quick", action="store_true", help="small critic, batch and searches")
    p.add_argument(
        "--seed", type=nonnegative_int, default=0, help="seed of every random choice (default: 0)"
    )
    p.add_argument(
        "--json", dest="json_out", default=None, metavar="OUT", help="write the report as JSON"
    )
    p.add_argument(
        "--preset",
        default="table10",
        help="GDCConfig preset for k, c, eps and the mollifier (default: table10)",
    )
    p.add_argument(
        "--env",
        "--env-id",  # a second spelling of --env
        dest="env_id",
        default="GDC/OptimalTrap-v0",
        help="environment of the critic (default: GDC/OptimalTrap-v0)",
    )
    p.set_defaults(command="verify")


def load_critic(path: str, env_id: str, trusted: bool = False) -> Any:
    """``MinCritic`` of a saved SB3 SAC zip's twin Q networks
    (:func:`gdc_theory.report.load_sb3_critic`: nothing unpickled unless ``trusted``)."""
    from gdc_theory.report import load_sb3_critic

    return load_sb3_critic(path, env_id, trusted=trusted)[0]


def run(args: argparse.Namespace) -> int:
    from gdc_theory.report import verify
    from gdc_wrappers.config import GDCConfig
    from gdc_wrappers.sb3.safe_load import RefusedModelError

    from ._checks import UsageError, atomic_write_text, check_env, check_output_file

    if args.model is not None and not Path(args.model).is_file():
        raise UsageError(f"--model {args.model!r}: expected an existing SB3 SAC model file (.zip)")
    try:
        config = GDCConfig.preset(args.preset)
    except ValueError as err:
        raise UsageError(f"--preset {args.preset!r}: {err}") from None
    if args.json_out is not None:
        check_output_file(args.json_out, "--json")
    check_env(args.env_id, "--env", require_cost=False)  # the critic needs no cost
    critic = None
    if args.model is not None:
        try:
            critic = load_critic(args.model, args.env_id, trusted=args.trust_model)
        except RefusedModelError as err:
            raise UsageError(f"--model {args.model!r}: {err}") from None
    report = verify(
        critic,
        config,
        env_id=args.env_id,
        seed=args.seed,
        quick=args.quick,
    )
    print(report.to_table())
    print(f"\n{len(report.claims)} claims checked in {report.seconds:.1f} s (seed {args.seed}).")
    if args.json_out is not None:
        atomic_write_text(args.json_out, report.to_json())
        print(f"report written to {args.json_out}")
    return 0
