"""Options shared by the ``gdc`` subcommands: one spelling and one grammar each.

* ``--seeds``: lists and inclusive ranges, ``0-9`` or ``1,3,5`` or ``0-3,7``
  (:func:`parse_seeds`); a single number is that one seed; at most :data:`MAX_SEEDS`.
* ``--env``: a Gymnasium id.
* ``--json PATH``: also write the result as JSON to ``PATH``.
* ``--progress`` / ``--no-progress``: :class:`argparse.BooleanOptionalAction`.
"""

from __future__ import annotations

import argparse

__all__ = ["MAX_SEEDS", "add_env", "add_json", "add_progress", "add_seeds", "parse_seeds"]

_SEEDS_HELP = "seeds: a list and/or inclusive ranges, e.g. 0-9, 1,3,5 or 0-3,7"


MAX_SEEDS = 10_000
"""The most seeds one ``--seeds`` may list (ranges are counted before they are expanded)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"1,3,7"`` -> [1, 3, 7]; ranges and lists may mix.

    Each seed lies in 0 to 2**32 - 1, each once, at most :data:`MAX_SEEDS` of them; no
    empty item (``1,,2``).

    Raises:
        argparse.ArgumentTypeError: naming the text and the expected form.
    """
    from ._checks import MAX_SEED

    form = f"expected seeds such as 0-9 or 1,3,5, received {text!r}"
    parts: list[tuple[int, int]] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            raise argparse.ArgumentTypeError(f"{form} (an empty item)")
        lo, sep, hi = part[1:].partition("-")
        lo = part[0] + lo
        if len(part) > 45:
            raise argparse.ArgumentTypeError(form)
        try:
            a, b = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(form) from None
        if b < a:
            raise argparse.ArgumentTypeError(f"seed range {part!r} runs backwards")
        if a < 0 or b > MAX_SEED:
            raise argparse.ArgumentTypeError(
                f"expected seeds >= 0 and at most {MAX_SEED} (2**32 - 1), received {text!r}"
            )
        parts.append((a, b))
    if sum(b - a + 1 for a, b in parts) > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_SEEDS} seeds, received {text!r}")
    seeds = [s for a, b in parts for s in range(a, b + 1)]
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected each seed once, received {text!r}")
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
