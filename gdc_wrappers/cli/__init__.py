"""The ``gdc`` command line (the outermost room: it may import everything, nothing imports it).

:mod:`gdc_wrappers.cli.main` builds the parser and dispatches; each subcommand lives in
``gdc_wrappers/cli/<name>.py`` and provides ``add_parser(subparsers)`` and
``run(args) -> int``. Subcommand modules are imported only when the parser is
built, so ``gdc --help`` stays fast (no torch import).
"""

from __future__ import annotations

from .main import COMMANDS, build_parser, main

__all__ = ["COMMANDS", "build_parser", "main"]
