"""Smoke test of the CleanRL-style single-file SAC with the one-line GDC change."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "cleanrl_sac_gdc.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("cleanrl_sac_gdc", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_argparse_flags(example) -> None:
    args = example.parse_args(["--no-gdc", "--total-timesteps", "300", "--seed", "3"])
    assert (args.gdc, args.total_timesteps, args.seed) == (False, 300, 3)
    assert example.parse_args([]).gdc is True


@pytest.mark.parametrize("gdc", [True, False])
def test_tiny_run(example, gdc: bool) -> None:
    args = example.Args(
        total_timesteps=300, learning_starts=100, hidden=16, batch_size=32, eval_episodes=1, gdc=gdc
    )
    args.gdc_config = args.gdc_config.replace(warmup_steps=20)
    result = example.main(args)
    assert 0.0 <= result["success_rate"] <= 1.0 and math.isfinite(result["return"])
    if gdc:
        # 200 gradient steps with shaping: the controller left warm-up and the switch acted.
        assert 0.0 < result["sigma_mean"] <= 1.0 and result["kappa0"] >= 0.0
    else:
        assert result["sigma_mean"] == 0.0


def test_seeded_runs_are_reproducible(example) -> None:
    args = example.Args(
        total_timesteps=200, learning_starts=100, hidden=8, batch_size=16, eval_episodes=1
    )
    assert example.main(args)["return"] == example.main(args)["return"]
