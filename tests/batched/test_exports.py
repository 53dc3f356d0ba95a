"""What the engine's modules export they define (no re-exports below ``gdc_wrappers.batched``).

The docstring bullets of every module are checked package-wide in ``tests/test_layout.py``.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import gdc_wrappers.batched

MODULES = sorted(
    info.name
    for info in pkgutil.walk_packages(gdc_wrappers.batched.__path__, prefix="gdc_wrappers.batched.")
)


@pytest.mark.parametrize("name", MODULES)
def test_exports_are_defined_in_their_module(name):
    module = importlib.import_module(name)
    for export in module.__all__:
        value = getattr(module, export)
        if inspect.isclass(value) or inspect.isfunction(value):
            assert value.__module__ == name, f"{name}.{export} comes from {value.__module__}"
