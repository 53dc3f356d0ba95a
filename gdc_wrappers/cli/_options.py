"""Options shared by the ``gdc`` subcommands: one spelling and one grammar each.

* ``--seeds``: lists and inclusive ranges, ``0-9`` or ``1,3,5`` or ``0-3,7``
  (:func:`parse_seeds`); a single number is that one seed.
* ``--env``: a Gymnasium id.
* ``--json PATH``: also write the result as JSON to ``PATH``.
* ``--progress`` / ``--no-progress``: :class:`argparse.BooleanOptionalAction`.
"""

from __future__ import annotations

import argparse

__all__ = ["add_env", "add_json", "add_progress", "add_seeds", "parse_seeds"]

_SEEDS_HELP = "seeds: a list and/or inclusive ranges, e.g. 0-9, 1,3,5 or 0-3,7"


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"1,3,7"`` -> [1, 3, 7]; ranges and lists may mix.

    Raises:
        argparse.ArgumentTypeError: naming the text and the expected form.
    """
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part[1:]:
                lo, hi = part.split("-", 1)
                a, b = int(lo), int(hi)
                if b < a:
                    raise argparse.ArgumentTypeError(f"seed range {part!r} runs backwards")
                seeds.extend(range(a, b + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected seeds such as 0-9 or 1,3,5, received {text!r}"
            ) from None
    if any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError(f"expected seeds >= 0, received {text!r}")
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected each seed once, received {text!r}")
    if not seeds:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return seeds


def add_seeds(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--seeds",
        type=parse_seeds,
        default=parse_seeds(default),
        help=f"{_SEEDS_HELP} (default: {default})",
    )


def add_env(p: argparse.ArgumentParser, default: str, help: str = "Gymnasium id") -> None:
    p.add_argument("--env", default=default, help=f"{help} (default: {default})")


def add_json(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--json",
        dest="json_out",
        default=None,
        metavar="PATH",
        help=f"also write {what} as JSON to PATH",
    )


def add_progress(p: argparse.ArgumentParser, default: bool, what: str = "the progress bar") -> None:
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=default,
        help=f"show {what} (default: {'shown' if default else 'hidden'})",
    )
