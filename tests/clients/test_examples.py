"""The client examples in examples/ run end to end at a tiny budget (seconds each)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest

from gdc_wrappers.config import GDCConfig

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
# The examples' critics are ReLU networks: the softplus preset (docs/clients.md's table).
TINY_GDC = GDCConfig.preset("softplus", warmup_steps=10)


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("mode", "num_envs"), [("same-step", 2), ("next-step", 3)])
def test_cleanrl_example_vector_env(mode: str, num_envs: int) -> None:
    example = _load("cleanrl_sac_gdc")
    args = example.Args(
        seed=3,
        total_timesteps=600,
        num_envs=num_envs,
        autoreset_mode=mode,
        learning_starts=300,
        hidden=8,
        batch_size=16,
        eval_episodes=1,
        gdc_config=TINY_GDC,
    )
    result = example.main(args)
    # Every crash of training reached the buffer as a cost (SAME_STEP: from final_info;
    # NEXT_STEP: the reset rows masked out, the other envs' rows kept).
    assert result["train_crashes"] >= 1
    assert result["train_cost"] == result["train_crashes"]
    assert 0.0 < result["sigma_mean"] <= 1.0 and result["kappa0"] >= 0.0
    assert math.isfinite(result["return"])
    assert example.parse_args(["--num-envs", "3", "--no-gdc"]).num_envs == 3
    with pytest.raises(SystemExit):
        example.parse_args(["--autoreset-mode", "disabled"])


def test_torchrl_example() -> None:
    pytest.importorskip("torchrl")
    example = _load("torchrl_sac_gdc")
    args = example.Args(
        seed=2,
        total_frames=200,
        frames_per_batch=50,
        init_random_frames=150,
        hidden=8,
        batch_size=16,
        eval_episodes=1,
        gdc_config=TINY_GDC,
    )
    result = example.main(args)
    assert 0.0 < result["sigma_mean"] <= 1.0 and math.isfinite(result["kappa0"])
    assert result["train_crashes"] >= 1 and result["train_cost"] == result["train_crashes"]
    assert math.isfinite(result["return"])
    assert example.parse_args(["--total-frames", "10", "--no-gdc"]).gdc is False


def test_sb3_recipe() -> None:
    example = _load("sb3_agdc_sac")
    args = example.parse_args(
        [
            "--total-timesteps",
            "800",
            "--learning-starts",
            "740",
            "--batch-size",
            "16",
            "--hidden",
            "8",
            "--eval-episodes",
            "1",
        ]
    )
    result = example.main(args, TINY_GDC)
    assert result["controller_updates_restored"] == 1.0
    assert result["train_crashes"] >= 1 and result["train_cost"] == result["train_crashes"]
    assert 0.0 < result["gdc_sigma_mean"] <= 1.0
    assert math.isfinite(result["return"])
