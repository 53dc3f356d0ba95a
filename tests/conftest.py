"""Shared pytest configuration: hypothesis profiles and deterministic torch."""

from __future__ import annotations

import os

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
