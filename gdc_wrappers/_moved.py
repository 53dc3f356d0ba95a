"""Import shims for the modules that moved into ``core/``, ``lab/`` and ``cli/``.

``import gdc_wrappers.risk`` (0.1.0's path) still works: a meta-path finder answers the
old names with a thin module that forwards every attribute to the new home(s) and warns
once with a ``DeprecationWarning`` naming where the module went. Pickles that name a
class by its old module path (``gdc_wrappers.controller.AdaptiveThreshold``) resolve
through it too. ``gdc_wrappers.sb3`` did not move: it is a package that re-exports its
names for good (saved SB3 zips name ``GDCReplayBuffer`` and ``GDCState`` by that path).

Example:
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     import gdc_wrappers.switch as old
    >>> from gdc_wrappers.core import switch
    >>> old.risk_switch is switch.risk_switch, caught[0].category.__name__
    (True, 'DeprecationWarning')
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings
from typing import Any

__all__ = ["MOVED", "install"]

#: Old module (relative to ``gdc_wrappers``) -> the module(s) that now hold its names.
MOVED: dict[str, tuple[str, ...]] = {
    "risk": ("core.risk",),
    "lanczos": ("core.lanczos",),
    "mollifier": ("core.mollifier",),
    "horizontal": ("core.horizontal",),
    "switch": ("core.switch",),
    "controller": ("core.controller",),
    "hook": ("core.hook",),
    "metrics": ("core.metrics",),
    "dynamic": ("core.predictor", "core.schedule", "lab.runner.boundary_data"),
    "agents": ("lab.runner.agents",),
    "experiments": ("lab.experiments",),
    "sweep": ("lab.runner.sweep",),
    "figures": ("lab.reports.summaries",),
    "plotting": ("lab.reports.plotting", "lab.runner.probes"),
    "commands": ("cli",),
    "commands.compare": ("cli.compare",),
    "commands.envs": ("cli.envs",),
    "commands.eval": ("cli.eval",),
    "commands.experiment": ("cli.experiment",),
    "commands.sweep": ("cli.sweep",),
    "commands.train": ("cli.train",),
    "commands.verify": ("cli.verify",),
}

_PACKAGE = __name__.rsplit(".", 1)[0]


class _ForwardingModule(types.ModuleType):
    """A module whose attributes are looked up in its targets, first hit wins."""

    def __init__(self, name: str, targets: tuple[str, ...]) -> None:
        super().__init__(name)
        self.__dict__["_targets"] = targets

    def _modules(self) -> list[types.ModuleType]:
        return [importlib.import_module(t) for t in self.__dict__["_targets"]]

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__") and attr.endswith("__"):  # module machinery stays our own
            raise AttributeError(attr)
        for module in self._modules():
            if hasattr(module, attr):
                return getattr(module, attr)
        raise AttributeError(f"module {self.__name__!r} has no attribute {attr!r}")

    def __dir__(self) -> list[str]:
        names: set[str] = set()
        for module in self._modules():
            names.update(dir(module))
        return sorted(names)


class _Loader(importlib.abc.Loader):
    def __init__(self, targets: tuple[str, ...]) -> None:
        self.targets = targets

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        module = _ForwardingModule(spec.name, self.targets)
        public: list[str] = []
        for mod in module._modules():
            public.extend(getattr(mod, "__all__", ()))
        module.__dict__["__all__"] = public
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        new = " and ".join(self.targets)
        warnings.warn(
            f"{module.__name__} moved to {new}; the old path is a shim and will be removed",
            DeprecationWarning,
            stacklevel=2,
        )


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(
        self, fullname: str, path: Any = None, target: Any = None
    ) -> importlib.machinery.ModuleSpec | None:
        prefix = _PACKAGE + "."
        if not fullname.startswith(prefix):
            return None
        targets = MOVED.get(fullname[len(prefix) :])
        if targets is None:
            return None
        full = tuple(f"{_PACKAGE}.{t}" for t in targets)
        is_package = any(k.startswith(fullname[len(prefix) :] + ".") for k in MOVED)
        return importlib.machinery.ModuleSpec(fullname, _Loader(full), is_package=is_package)


def install() -> None:
    """Put the shim finder on ``sys.meta_path`` (idempotent)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
