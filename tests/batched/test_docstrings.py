"""The engine's module docstrings list only what each module defines (checked against __all__)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import gdc_wrappers.batched

BULLET = re.compile(r"^\s*\*\s+:(?:func|class|data|exc):`([^`]+)`", re.MULTILINE)
MODULES = sorted(
    info.name
    for info in pkgutil.walk_packages(gdc_wrappers.batched.__path__, prefix="gdc_wrappers.batched.")
)


@pytest.mark.parametrize("name", ["gdc_wrappers.batched", *MODULES])
def test_bullets_name_only_the_modules_own_exports(name):
    module = importlib.import_module(name)
    listed = [
        t for t in BULLET.findall(module.__doc__ or "") if "." not in t and not t.startswith("~")
    ]
    missing = [n for n in listed if n not in set(getattr(module, "__all__", ()))]
    assert not missing, f"{name}'s docstring lists {missing}, which are not in its __all__"


@pytest.mark.parametrize("name", MODULES)
def test_exports_are_defined_in_their_module(name):
    module = importlib.import_module(name)
    for export in module.__all__:
        value = getattr(module, export)
        if inspect.isclass(value) or inspect.isfunction(value):
            assert value.__module__ == name, f"{name}.{export} comes from {value.__module__}"
