"""The SB3 adapter's modules: what their docstrings list, what they import from each other."""

from __future__ import annotations

import ast
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import gdc_wrappers.sb3 as sb3

PACKAGE = Path(sb3.__file__).parent
MODULES = ["gdc_wrappers.sb3"] + [
    f"gdc_wrappers.sb3.{info.name}" for info in pkgutil.iter_modules([str(PACKAGE)])
]
# A bullet that names an object: ``* :class:`Name``` (any of these roles, anywhere in it).
ROLE = re.compile(r":(func|class|data|exc):`([^`]+)`")
BULLET = re.compile(r"^\s*\*\s")


def _path(module: str) -> Path:
    parts = module.split(".")[2:]
    return PACKAGE.joinpath(*parts).with_suffix(".py") if parts else PACKAGE / "__init__.py"


def _listed(docstring: str) -> set[str]:
    """Unqualified targets (no dot, no ``~``) named in the docstring's bullets."""
    names: set[str] = set()
    for line in docstring.splitlines():
        if BULLET.match(line):
            names |= {t for _, t in ROLE.findall(line) if "." not in t and "~" not in t}
    return names


def _imports(module: str) -> list[tuple[str, str]]:
    """``(imported module, name)`` for every ``from ... import name`` in the module, at any depth."""
    path = _path(module)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            out += [(source, alias.name) for alias in node.names]
        elif isinstance(node, ast.Import):
            out += [(alias.name, "") for alias in node.names]
    return out


@pytest.mark.parametrize("module", MODULES)
def test_docstring_bullets_list_only_what_the_module_exports(module):
    mod = importlib.import_module(module)
    exported = set(getattr(mod, "__all__", ()))
    assert exported, f"{module} has no __all__"
    listed = _listed(mod.__doc__ or "")
    assert listed <= exported, f"{module} lists {sorted(listed - exported)}, not in __all__"
    missing = {n for n in exported if not hasattr(mod, n)}
    assert not missing, f"{module}.__all__ names {sorted(missing)}, which it does not define"


@pytest.mark.parametrize("module", MODULES)
def test_no_module_imports_a_private_name_of_another(module):
    private = [
        (source, name) for source, name in _imports(module) if name.startswith("_") and name != "*"
    ]
    assert not private, f"{module} imports private names {private}"


def test_the_adapter_has_no_import_circle():
    inside = {m: set() for m in MODULES if m != "gdc_wrappers.sb3"}
    for module in inside:
        for source, name in _imports(module):
            for target in (source, f"{source}.{name}"):
                if target in inside and target != module:
                    inside[module].add(target)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in inside[start] - seen:
            if nxt == goal or reaches(nxt, goal, seen | {nxt}):
                return True
        return False

    circles = sorted(m for m in inside if reaches(m, m, set()))
    assert not circles, {m: sorted(inside[m]) for m in circles}
    # The shape of SB3's sac/sac.py: the modules it builds on never import it.
    assert not any("gdc_wrappers.sb3.sac" in deps for deps in inside.values())


def test_the_package_exports_what_it_did():
    assert set(sb3.__all__) >= {
        "AGDCSAC",
        "EpisodeOutcomes",
        "GDCCallback",
        "GDCReplayBuffer",
        "GDCState",
        "HardTargetSync",
        "attach_gdc",
        "load_agdc_sac",
        "make_agdc_sac",
        "sample_arrays",
    }
    # Saved zips and pickled buffers name these by the package path.
    for name in ("AGDCSAC", "GDCReplayBuffer", "GDCState"):
        assert getattr(sb3, name).__module__ == "gdc_wrappers.sb3", name
