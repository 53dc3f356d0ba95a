"""Shared pytest configuration: hypothesis profiles, torch threads and seeds, markers by folder.

* hypothesis: the ``ci`` profile (derandomised, bounded) unless ``HYPOTHESIS_PROFILE=dev``.
* torch: one intra-op thread for the whole session (the networks under test are tiny and
  the machines have 2 shared cores), restored at the end; every test starts from
  ``torch.manual_seed(0)``, and a test that changes the thread count gets it restored.
* markers: every test under ``tests/theory/`` is marked ``theory`` (so ``pytest -k theory``
  and ``pytest -m theory`` select exactly the theory checks), the notebook runs ``notebook``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, settings

# "ci": derandomised and bounded, so a CI run is reproducible and fits 2 cores.
settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    max_examples=40,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
# "dev": a longer local hunt for counterexamples (HYPOTHESIS_PROFILE=dev).
settings.register_profile(
    "dev",
    deadline=None,
    max_examples=400,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

TESTS = Path(__file__).resolve().parent
_FOLDER_MARKERS = {"theory": "theory"}
_FILE_MARKERS = {"test_notebooks.py": ("notebook", "slow")}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.path)).resolve()
        try:
            folder = path.relative_to(TESTS).parts[0]
        except ValueError:
            continue
        if folder in _FOLDER_MARKERS:
            item.add_marker(_FOLDER_MARKERS[folder])
        for name in _FILE_MARKERS.get(path.name, ()):
            item.add_marker(name)


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """Small networks on a shared 2-core machine run far faster on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def torch_state(one_torch_thread):
    """Each test starts from a fixed torch seed; its thread-count changes are undone."""
    threads = torch.get_num_threads()
    torch.manual_seed(0)
    yield
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
