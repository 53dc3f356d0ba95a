"""Module-level lazy loading (PEP 562) shared by the packages' ``__init__`` files."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_loader(
    package: str, table: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: names in ``table`` load on first use.

    ``table`` maps a public name to the module (relative to ``package``) that defines
    it; the loaded value is cached in ``namespace`` (the package's ``globals()``) so the
    import happens once.

    Example:
        >>> ns = {}
        >>> getattr_, dir_ = lazy_loader("gdc_wrappers", {"GDCConfig": ".config"}, ns)
        >>> getattr_("GDCConfig").__name__, "GDCConfig" in ns, dir_()
        ('GDCConfig', True, ['GDCConfig'])
        >>> getattr_("nothing")
        Traceback (most recent call last):
        AttributeError: module 'gdc_wrappers' has no attribute 'nothing'
    """

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__
