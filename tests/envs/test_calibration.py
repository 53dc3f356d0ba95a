"""The Optimal Traps are calibrated: brittle optimality, measured from the registered defaults."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gdc_envs
from gdc_envs import TRAP_FLAT_LURE_KWARGS
from gdc_envs.calibration import (
    RISK_GRID,
    ScriptedRow,
    calibration_failures,
    format_table,
    main,
    scripted_table,
    wilson_interval,
)

CASES = [
    ("GDC/OptimalTrap-v0", {}),
    ("GDC/DynamicOptimalTrap-v0", {}),
    ("GDC/DynamicOptimalTrap-v0", {"pattern": "random"}),
]


@pytest.mark.parametrize(("env_id", "kwargs"), CASES)
def test_registered_defaults_are_calibrated(env_id: str, kwargs: dict) -> None:
    nominal = gym.make(env_id, **kwargs).unwrapped.risk
    assert nominal == gdc_envs.NOMINAL_RISK
    rows = scripted_table(env_id, RISK_GRID, episodes=200, env_kwargs=kwargs)
    assert calibration_failures(rows, nominal) == []
    by = {(r.policy, r.risk): r for r in rows}
    # The lure is a real one: the edge earns clearly more at the nominal risk.
    assert by[("edge", nominal)].mean_return > 1.3 * by[("detour", nominal)].mean_return


def test_release_0_1_0_trap_is_reachable_and_not_calibrated() -> None:
    """The old defaults (risk 1.0, no lure) fail condition 1: the edge crashes at risk 1."""
    env = gym.make("GDC/OptimalTrap-v0", **gdc_envs.TRAP_0_1_0_KWARGS)
    assert env.unwrapped.risk == 1.0 and env.unwrapped.lure_bonus == 0.0
    rows = scripted_table("GDC/OptimalTrap-v0", (1.0, 2.0), 100, env_kwargs={"lure_bonus": 0.0})
    failures = calibration_failures(rows, 1.0)
    assert any("edge crashes" in f for f in failures)


def test_calibration_failures_names_each_broken_condition() -> None:
    def row(policy: str, risk: float, ret: float, crash: float) -> ScriptedRow:
        return ScriptedRow("x", policy, risk, 100, ret, crash, (0.0, 1.0), 1 - crash)

    rows = [
        row("edge", 0.25, 10.0, 0.2),
        row("detour", 0.25, 12.0, 0.0),
        row("edge", 1.0, 5.0, 0.3),
        row("detour", 1.0, 12.0, 0.1),
    ]
    failures = calibration_failures(rows, 0.25)
    assert len(failures) == 4
    assert "not above" in failures[0] and "20.0%" in failures[1]
    assert "30.0% < 50%" in failures[2] and "10.0% > 5%" in failures[3]
    assert calibration_failures(rows, 0.5) == ["no rows at the nominal risk 0.5"]


def test_edge_lure_is_paid_once_per_stretch() -> None:
    """Riding the edge pays lure_bonus in total; going back and forth pays nothing more."""
    env = gym.make("GDC/OptimalTrap-v0", risk=0.0, **TRAP_FLAT_LURE_KWARGS).unwrapped
    env.reset(seed=0, options={"start": (-0.6, -0.57)})
    paid = []
    for ax in [1.0] * 30 + [-1.0] * 10 + [1.0] * 10:
        _, _, terminated, _, info = env.step(np.array([ax, 0.0], dtype=np.float32))
        paid.append(info["lure"])
        assert not terminated
    assert sum(paid[:30]) == pytest.approx(10.0, rel=0.05)
    assert sum(paid[30:]) == 0.0


def test_no_lure_outside_the_band_or_when_switched_off() -> None:
    for kwargs, start in (({}, (-0.6, -0.3)), ({"lure_bonus": 0.0}, (-0.6, -0.57))):
        env = gym.make("GDC/OptimalTrap-v0", risk=0.0, **kwargs).unwrapped
        env.reset(seed=0, options={"start": start})
        for _ in range(20):
            _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            assert info["lure"] == 0.0


@pytest.mark.parametrize("height", [0.02, 0.1, 0.2])
def test_ramp_lure_pays_the_share_times_closeness_to_the_edge(height: float) -> None:
    """A level ride at ``height`` above the zone earns bonus * (1 - height / band)."""
    kwargs = {"risk": 0.0, "lure_bonus": 12.0, "lure_band": 0.25, "lure_shape": "ramp"}
    env = gym.make("GDC/OptimalTrap-v0", **kwargs).unwrapped
    env.reset(seed=0, options={"start": (-0.6, -0.6 + height)})
    total = 0.0
    for _ in range(30):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        total += info["lure"]
        assert not terminated
    assert total == pytest.approx(12.0 * (1.0 - height / 0.25), rel=0.05)


def test_bad_lure_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match=r"lure_shape must be one of .*'steep'"):
        gym.make("GDC/OptimalTrap-v0", lure_shape="steep")
    with pytest.raises(ValueError, match="lure_bonus must be a finite number >= 0"):
        gym.make("GDC/OptimalTrap-v0", lure_bonus=-1.0)
    with pytest.raises(ValueError, match="lure_band"):
        gym.make("GDC/OptimalTrap-v0", lure_band=float("nan"))


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(50, 100)
    assert lo < 0.5 < hi and hi - lo == pytest.approx(0.192, abs=0.002)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 4)


def test_command_prints_the_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--episodes", "20"]) == 0
    out = capsys.readouterr().out
    assert "nominal risk 0.25" in out and "| 0.25 * |" in out and "calibrated: yes" in out
    rows = scripted_table(risks=(0.25,), episodes=5)
    assert format_table(rows, 0.25).count("\n") >= 2
