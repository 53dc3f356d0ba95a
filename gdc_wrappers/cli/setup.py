"""``gdc setup safety-gymnasium``: the Python 3.10 interpreter that runs the Goal tasks."""

from __future__ import annotations

import argparse
import sys

TARGETS = ("safety-gymnasium",)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "setup",
        help="set up optional backends (the Safety-Gymnasium worker interpreter)",
        description=(
            "Set up an optional backend. 'safety-gymnasium' makes a Python 3.10 virtual "
            "environment under the user cache with safety-gymnasium==1.0.0, which "
            "SafetyPointGoal1-v0 and SafetyCarGoal1-v0 run in (a worker process). "
            "GDC_SAFETY_PYTHON points at another interpreter instead."
        ),
    )
    p.add_argument("target", choices=TARGETS, help="what to set up")
    p.add_argument(
        "--python",
        default=None,
        help="the Python 3.10 to build the environment from (default: python3.10 on PATH or pyenv's)",
    )
    p.add_argument(
        "--venv", default=None, help="where to make the environment (default: the user cache)"
    )
    p.set_defaults(command="setup")


def run(args: argparse.Namespace) -> int:
    from gdc_envs.safety.setup import SafetyGymnasiumUnavailable, setup_safety_gymnasium

    try:
        python = setup_safety_gymnasium(python=args.python, venv_dir=args.venv)
    except (SafetyGymnasiumUnavailable, ValueError) as err:
        print(f"gdc setup: {err}", file=sys.stderr)
        return 2
    print(python)
    return 0
