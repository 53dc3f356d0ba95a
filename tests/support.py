"""Helpers shared by several test files (imported as ``support``: pytest puts tests/ on sys.path)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
from types import ModuleType


def module_names(packages: tuple[ModuleType, ...]) -> list[str]:
    """Every module of the given installed packages, sorted."""
    names = []
    for package in packages:
        names.append(package.__name__)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}."):
            names.append(info.name)
    return sorted(names)


def run_doctests(name: str) -> None:
    """Run a module's docstring examples and fail on any failed example."""
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
