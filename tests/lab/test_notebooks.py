"""Notebooks: each jupytext script runs end to end at the tiny budget, and its .ipynb twin is in sync."""

from __future__ import annotations

import os
from pathlib import Path

import jupytext
import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.py"))


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("script", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_ipynb_twin_matches_script(script):
    twin = script.with_suffix(".ipynb")
    assert twin.is_file(), f"{twin.name} missing: run `jupytext --sync {script}`"
    from_script = [c.source for c in jupytext.read(script).cells]
    from_twin = [c.source for c in nbformat.read(twin, as_version=4).cells]
    assert from_script == from_twin, f"{twin.name} is out of sync: run `jupytext --sync {script}`"


@pytest.mark.parametrize("script", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_at_tiny_budget(script, tmp_path, monkeypatch):
    monkeypatch.setenv("GDC_BUDGET", "tiny")
    monkeypatch.setenv("GDC_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = jupytext.read(script)
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute(env=dict(os.environ))
