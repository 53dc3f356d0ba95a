"""Run the docstring examples of the installed modules (they are documentation that must work)."""

from __future__ import annotations

import pytest
from support import module_names, run_doctests

import gdc_envs
import gdc_wrappers

# gdc_theory's examples run in test_theory_doctests.py, inside `pytest -k theory`.


@pytest.mark.parametrize("name", module_names((gdc_envs, gdc_wrappers)))
def test_docstring_examples(name):
    run_doctests(name)
