"""The package's import graph: arrows run cli -> lab -> adapters -> core, one way."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "gdc_wrappers"
ADAPTERS = {"sb3", "batched", "wrappers", "baselines", "torchrl", "cleanrl", "tianshou"}


def _module_name(path: Path, base: Path, package: str) -> str:
    parts = list(path.relative_to(base).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([package, *parts])


def _import_statements(path: Path, module: str) -> list[tuple[str, list[str]]]:
    """``(source module, imported names)`` of every import in a file, at any depth
    (function-level imports included; ``import a.b`` gives ``("a.b", [])``)."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            out.append((source, [alias.name for alias in node.names]))
    return out


def _imports(path: Path, module: str) -> set[str]:
    """Every module (or module attribute) a file imports, at any depth."""
    return {
        target
        for source, names in _import_statements(path, module)
        for target in (source, *(f"{source}.{n}" for n in names))
    }


def _room(name: str) -> str | None:
    parts = name.split(".")
    if parts[0] != "gdc_wrappers" or len(parts) < 2:
        return None
    return parts[1]


def _graph(base: Path, package: str) -> dict[str, set[str]]:
    return {
        _module_name(p, base, package): _imports(p, _module_name(p, base, package))
        for p in base.rglob("*.py")
    }


GRAPH = _graph(PKG, "gdc_wrappers")


@pytest.mark.parametrize(
    ("room", "forbidden"),
    [
        ("core", {"lab", "cli", *ADAPTERS}),
        *((a, {"lab", "cli"}) for a in sorted(ADAPTERS)),
        ("lab", {"cli"}),
    ],
)
def test_rooms_import_only_inward(room, forbidden):
    bad = {
        (mod, imp)
        for mod, imports in GRAPH.items()
        if _room(mod) == room
        for imp in imports
        if _room(imp) in forbidden
    }
    assert not bad, f"{room} must not import {sorted(forbidden)}: {sorted(bad)}"


def test_core_does_not_import_the_environments():
    bad = {
        (m, i)
        for m, imps in GRAPH.items()
        if _room(m) == "core"
        for i in imps
        if i.split(".")[0] == "gdc_envs"
    }
    assert not bad, sorted(bad)


def test_the_sweep_runner_does_not_import_the_experiments():
    imports = GRAPH["gdc_wrappers.lab.runner.sweep"]
    assert not any(i.startswith("gdc_wrappers.lab.experiments") for i in imports), imports


def test_environments_and_theory_use_only_public_names():
    envs = _graph(ROOT / "envs", "gdc_envs")
    assert not {i for imps in envs.values() for i in imps if i.startswith("gdc_wrappers")}
    theory = _graph(ROOT / "gdc_theory", "gdc_theory")
    private = {
        (m, i)
        for m, imps in theory.items()
        for i in imps
        if i.startswith("gdc_wrappers") and any(p.startswith("_") for p in i.split(".")[1:])
    }
    assert not private, sorted(private)


def test_the_checker_sees_a_violation():
    """The graph is real: the SB3 adapter imports the core (an allowed edge)."""
    assert any(_room(i) == "core" for i in GRAPH["gdc_wrappers.sb3.buffers"])


def test_builtin_job_references_are_the_registered_job_functions():
    """What workers import by reference is what the experiments register under that name."""
    from gdc_wrappers.lab.runner.sweep import BUILTIN_JOBS, JOB_FUNCTIONS, resolve_job_function

    for name, reference in BUILTIN_JOBS.items():
        assert resolve_job_function(reference) is JOB_FUNCTIONS[name], name


# ------------------------------------------------------ the whole package
#: Every package of the project: import name -> folder.
PACKAGES = {"gdc_wrappers": PKG, "gdc_theory": ROOT / "gdc_theory", "gdc_envs": ROOT / "envs"}
MODULE_FILES = {
    _module_name(p, base, package): p
    for package, base in PACKAGES.items()
    for p in base.rglob("*.py")
}


def _depends_on(module: str) -> set[str]:
    """The project modules ``module`` imports: ``from pkg import mod`` names the submodule,
    ``from mod import name`` the module (a package's ``__init__`` is not an edge of its own
    submodules' ``from . import x``)."""
    out: set[str] = set()
    for source, names in _import_statements(MODULE_FILES[module], module):
        subs = [f"{source}.{n}" for n in names if f"{source}.{n}" in MODULE_FILES]
        if subs:
            out.update(subs)
        elif source in MODULE_FILES:
            out.add(source)
    out.discard(module)
    return out


DEPENDS = {m: _depends_on(m) for m in MODULE_FILES}


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_circle_finder_finds_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_anywhere():
    circles = _circles(DEPENDS)
    assert not circles, [{m: sorted(DEPENDS[m] & set(c)) for m in c} for c in circles]


def test_no_module_imports_a_private_name_of_another():
    """``from m import _name`` ties two modules by an implementation detail; a private
    module (``from . import _worker``) is a module, not a name, and may be imported."""
    private = sorted(
        (module, f"{source}.{name}")
        for module in MODULE_FILES
        for source, names in _import_statements(MODULE_FILES[module], module)
        for name in names
        if name.startswith("_")
        and not name.startswith("__")
        and f"{source}.{name}" not in MODULE_FILES
    )
    assert not private, private


LAB = "gdc_wrappers.lab"
LAB_ROOMS = {
    # room -> what it may not import
    f"{LAB}.runner": {f"{LAB}.reports", f"{LAB}.experiments", f"{LAB}.compare"},
    f"{LAB}.reports": {f"{LAB}.runner", f"{LAB}.experiments", f"{LAB}.compare"},
    f"{LAB}.settings": {f"{LAB}.runner", f"{LAB}.reports", f"{LAB}.experiments", f"{LAB}.compare"},
    f"{LAB}.records": {f"{LAB}.runner", f"{LAB}.reports", f"{LAB}.experiments", f"{LAB}.compare"},
}


@pytest.mark.parametrize("room", sorted(LAB_ROOMS))
def test_the_lab_rooms_run_one_way(room):
    """The runner writes records, the reports read them; neither imports the other, and
    what both read (settings, records) imports neither."""
    forbidden = LAB_ROOMS[room]
    bad = sorted(
        (m, d)
        for m, deps in DEPENDS.items()
        if m == room or m.startswith(room + ".")
        for d in deps
        if any(d == f or d.startswith(f + ".") for f in forbidden)
    )
    assert not bad, bad


def _functions(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [
        (node.name, node.end_lineno - node.lineno + 1)
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
    ]


def test_no_function_of_the_lab_or_the_cli_reaches_120_lines():
    long = sorted(
        (f"{m}.{name}", n)
        for m, path in MODULE_FILES.items()
        if m.startswith((f"{LAB}.", "gdc_wrappers.cli."))
        for name, n in _functions(path)
        if n >= 120
    )
    assert not long, long


#: A role that names an object in a docstring bullet: ``* :func:`name``` (any of them on the line).
ROLE = re.compile(r":(?:func|class|data|exc):`([^`]+)`")


def _bullet_names(doc: str) -> set[str]:
    """Unqualified targets (no dot, no ``~``) named on the docstring's bullet lines."""
    return {
        t
        for line in doc.splitlines()
        if re.match(r"^\s*\*\s", line)
        for t in ROLE.findall(line)
        if "." not in t and "~" not in t
    }


def _defined(path: Path) -> set[str]:
    """Names a module defines at its top level (functions, classes, assignments)."""
    names: set[str] = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(n.id for t in node.targets for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def test_the_bullet_reader_reads_bullets():
    doc = "Functions:\n    * :func:`a` / :func:`b` - x.\n    * :class:`~m.C` - y.\n    :data:`d`\n"
    assert _bullet_names(doc) == {"a", "b"}


@pytest.mark.parametrize("module", sorted(m for m in MODULE_FILES if not m.endswith("__main__")))
def test_docstring_bullets_name_only_what_the_module_defines_and_exports(module):
    """A bullet ``* :func:`name``` names something of this module, in its ``__all__``
    (a package ``__init__`` may list what it re-exports); names from elsewhere are written
    qualified (``:func:`~pkg.mod.name```)."""
    import importlib

    mod = importlib.import_module(module)
    listed = _bullet_names(mod.__doc__ or "")
    exported = set(getattr(mod, "__all__", ()))
    assert listed <= exported, f"{module} lists {sorted(listed - exported)}, not in its __all__"
    missing = [n for n in exported if not hasattr(mod, n)]
    assert not missing, f"{module}.__all__ names {missing}, which it does not have"
    if MODULE_FILES[module].name != "__init__.py":
        elsewhere = sorted(listed - _defined(MODULE_FILES[module]))
        assert not elsewhere, f"{module} lists {elsewhere}, which are defined elsewhere"


#: Rooms whose modules export only what they define (re-exports only in a package ``__init__``).
NO_REEXPORT_ROOMS = ("gdc_wrappers.core.", "gdc_wrappers.batched.")


@pytest.mark.parametrize(
    "module",
    sorted(
        m
        for m, p in MODULE_FILES.items()
        if m.startswith(NO_REEXPORT_ROOMS) and p.name != "__init__.py"
    ),
)
def test_the_core_and_the_engine_export_only_what_they_define(module):
    import importlib
    import inspect

    mod = importlib.import_module(module)
    borrowed = [
        f"{name} (from {value.__module__})"
        for name in getattr(mod, "__all__", ())
        if (inspect.isclass(value := getattr(mod, name)) or inspect.isfunction(value))
        and value.__module__ != module
    ]
    assert not borrowed, f"{module} exports {borrowed}"
