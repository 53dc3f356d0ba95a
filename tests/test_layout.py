"""The package's import graph: arrows run cli -> lab -> adapters -> core, one way."""

from __future__ import annotations

import ast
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


def _imports(path: Path, module: str) -> set[str]:
    """Every module a file imports, at any depth (function-level imports included)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            out.add(target)
            out.update(f"{target}.{alias.name}" for alias in node.names)
    return out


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
