"""gdc_theory as a package: docstrings list what each module defines, public names only, no circle."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest
from support import module_names

import gdc_theory

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "gdc_theory"
MODULES = module_names((gdc_theory,))

#: a reference to something a module defines: :func:`name`, :class:`name`, ...
ROLE = re.compile(r":(func|class|data|exc):`([^`]+)`")
BULLET = re.compile(r"^(\s*)[*-]\s+(.*)$")


def _bullets(doc: str) -> list[str]:
    """The items of the docstring's bullet lists, each with its continuation lines."""
    items: list[str] = []
    current, indent = None, 0
    for line in doc.splitlines():
        m = BULLET.match(line)
        if m:
            if current is not None:
                items.append(current)
            current, indent = m.group(2), len(m.group(1))
        elif current is not None and line.strip() and len(line) - len(line.lstrip()) > indent:
            current += " " + line.strip()
        else:
            if current is not None:
                items.append(current)
            current = None
    if current is not None:
        items.append(current)
    return items


def _unqualified(item: str) -> list[str]:
    return [n for _, n in ROLE.findall(item) if "." not in n and not n.startswith("~")]


def _path(module: str) -> Path:
    parts = module.split(".")[1:]
    folder = PACKAGE.joinpath(*parts)
    return folder / "__init__.py" if folder.is_dir() else folder.with_suffix(".py")


def _imports(module: str) -> list[tuple[str, str | None]]:
    """``(module imported, name imported from it or None)`` for every import, at any depth."""
    path = _path(module)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: list[tuple[str, str | None]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.append((sub, None) if sub in MODULES else (target, alias.name))
    return out


def test_theory_the_module_list_is_real():
    assert {"gdc_theory.report", "gdc_theory.claims.theorem33", "gdc_theory.mlp"} <= set(MODULES)
    assert ("gdc_theory.mlp", "up") in _imports("gdc_theory.gradient_lipschitz")
    assert _unqualified("* :func:`a`, :class:`~x.B`, :func:`c.d` - :data:`E`") == ["a", "E"]
    doc = "Title.\n\n* :func:`a` - one,\n  :func:`b` two\n- :class:`C`\n\nText :func:`d`.\n"
    assert [_unqualified(item) for item in _bullets(doc)] == [["a", "b"], ["C"]]


@pytest.mark.parametrize("name", MODULES)
def test_theory_docstring_lists_only_what_the_module_exports(name):
    module = importlib.import_module(name)
    listed = {n for item in _bullets(module.__doc__ or "") for n in _unqualified(item)}
    if listed:
        assert hasattr(module, "__all__"), f"{name} lists {sorted(listed)} but has no __all__"
        missing = listed - set(module.__all__)
        assert not missing, f"{name}'s docstring lists {sorted(missing)}, not in its __all__"


def test_theory_no_module_imports_a_private_name_of_another():
    private = [
        (m, f"{target}.{n}")
        for m in MODULES
        for target, n in _imports(m)
        if target.startswith("gdc_theory") and target != m and n and n.startswith("_")
    ]
    assert not private, private


def test_theory_no_import_circle():
    graph = {m: {t for t, _ in _imports(m) if t in MODULES and t != m} for m in MODULES}

    def reaches(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in graph[todo.pop()] - seen:
                seen.add(nxt)
                todo.append(nxt)
        return seen

    circles = sorted(m for m in MODULES if m in reaches(m))
    assert not circles, circles


def test_theory_no_module_over_800_lines():
    long = {m: n for m in MODULES if (n := len(_path(m).read_text().splitlines())) > 800}
    assert not long, long
