"""The core's module docstrings list only what each module defines (checked against __all__)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import gdc_wrappers.core

#: A bullet that names one object: ``* :func:`name``` (also ``:class:``, ``:data:``, ``:exc:``).
BULLET = re.compile(r"^\s*\*\s+:(?:func|class|data|exc):`([^`]+)`", re.MULTILINE)

MODULES = sorted(
    info.name
    for info in pkgutil.walk_packages(gdc_wrappers.core.__path__, prefix="gdc_wrappers.core.")
)


def unqualified_bullets(doc: str) -> list[str]:
    """Targets of the bullets that name an object without a module path."""
    return [t for t in BULLET.findall(doc) if "." not in t and not t.startswith("~")]


def test_the_checker_reads_bullets():
    doc = "Functions:\n    * :func:`a` - x.\n    * :class:`~m.B` - y.\n    * :data:`c`\n"
    assert unqualified_bullets(doc) == ["a", "c"]


@pytest.mark.parametrize("name", ["gdc_wrappers.core", *MODULES])
def test_module_docstring_bullets_name_only_the_modules_own_exports(name):
    module = importlib.import_module(name)
    exported = set(getattr(module, "__all__", ()))
    listed = unqualified_bullets(module.__doc__ or "")
    missing = [n for n in listed if n not in exported]
    assert not missing, f"{name}'s docstring lists {missing}, which are not in its __all__"


@pytest.mark.parametrize("name", MODULES)
def test_exported_functions_and_classes_are_defined_in_their_module(name):
    module = importlib.import_module(name)
    for export in getattr(module, "__all__", ()):
        value = getattr(module, export)
        if inspect.isclass(value) or inspect.isfunction(value):
            assert value.__module__ == name, f"{name}.{export} comes from {value.__module__}"
