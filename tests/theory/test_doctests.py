"""Run the docstring examples of gdc_theory (part of the `pytest -k theory` selection)."""

from __future__ import annotations

import pytest
from support import module_names, run_doctests

import gdc_theory


@pytest.mark.parametrize("name", module_names((gdc_theory,)))
def test_theory_docstring_examples(name):
    run_doctests(name)
