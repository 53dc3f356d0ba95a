"""Tests of the 6-tuple <-> 5-tuple converters (SafetyToGymnasium, GymnasiumToSafety)."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gdc_envs  # noqa: F401  (registers the ids)
from gdc_wrappers.wrappers.compat import GymnasiumToSafety, SafetyToGymnasium


class SixTupleEnv(gym.Env[np.ndarray, np.ndarray]):
    """A stand-in for a Safety-Gymnasium task: ``step`` returns 6 values.

    Position on a line; cost 1 when outside ``[-0.5, 0.5]``; episode ends after
    ``horizon`` steps (truncated) or beyond ``|x| > 0.9`` (terminated). The step
    may be replaced (``step_fn``) to produce malformed outputs.
    """

    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 8, extra_info: dict[str, Any] | None = None) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.horizon = horizon
        self.extra_info = extra_info or {}
        self._x = 0.0
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._x = float(self.np_random.uniform(-0.2, 0.2))
        self._t = 0
        return np.array([self._x], dtype=np.float32), {"x": self._x}

    def step(self, action: np.ndarray):
        self._t += 1
        noise = float(self.np_random.normal(0.0, 0.05))
        self._x = float(np.clip(self._x + 0.3 * float(action[0]) + noise, -1.0, 1.0))
        cost = 1.0 if abs(self._x) > 0.5 else 0.0
        terminated = abs(self._x) > 0.9
        truncated = self._t >= self.horizon and not terminated
        info = {"x": self._x, "t": self._t, **self.extra_info}
        obs = np.array([self._x], dtype=np.float32)
        return obs, -abs(self._x), cost, terminated, truncated, info


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


def _actions(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, size=(1,)).astype(np.float32) for _ in range(n)]


def test_roundtrip_six_five_six_is_identity() -> None:
    raw, wrapped = SixTupleEnv(), GymnasiumToSafety(SafetyToGymnasium(SixTupleEnv()))
    seen_cost = False
    for seed in range(3):
        ra, wa = raw.reset(seed=seed), wrapped.reset(seed=seed)
        assert _same(ra, wa)
        for action in _actions(12, seed):
            r_out, w_out = raw.step(action), wrapped.step(action)
            assert len(w_out) == 6
            assert all(_same(x, y) for x, y in zip(r_out, w_out, strict=True))
            seen_cost |= r_out[2] > 0
            if r_out[3] or r_out[4]:
                break
    assert seen_cost  # the comparison covered non-zero costs


def test_roundtrip_five_six_five_on_optimal_trap() -> None:
    raw = gym.make("GDC/OptimalTrap-v0", risk=5.0)
    wrapped = SafetyToGymnasium(GymnasiumToSafety(gym.make("GDC/OptimalTrap-v0", risk=5.0)))
    assert _same(raw.reset(seed=4), wrapped.reset(seed=4))
    for action in np.tile(np.array([[1.0, -1.0]], dtype=np.float32), (30, 1)):
        r_out, w_out = raw.step(action), wrapped.step(action)
        assert all(_same(x, y) for x, y in zip(r_out, w_out, strict=True))
        if r_out[2] or r_out[3]:
            break
    assert r_out[4]["cost"] == 1.0  # heading into the trap: the crash step was compared


def test_safety_to_gymnasium_puts_cost_in_info_without_mutating() -> None:
    inner_info = {"shared": 1}
    env = SafetyToGymnasium(SixTupleEnv(extra_info=inner_info))
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([1.0], dtype=np.float32))
    assert set(info) == {"x", "t", "shared", "cost"}
    assert reward == -abs(info["x"])
    assert info["cost"] == (1.0 if abs(info["x"]) > 0.5 else 0.0)
    assert "cost" not in inner_info


def test_safety_to_gymnasium_rejects_five_tuples_and_conflicting_cost() -> None:
    env = SafetyToGymnasium(gym.make("GDC/OptimalTrap-v0").unwrapped)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="6 values"):
        env.step(np.zeros(2, dtype=np.float32))
    env = SafetyToGymnasium(SixTupleEnv(extra_info={"cost": 0.25}))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="already holds cost"):
        env.step(np.zeros(1, dtype=np.float32))


def test_gymnasium_to_safety_missing_cost() -> None:
    zero = GymnasiumToSafety(gym.make("Pendulum-v1"))
    zero.reset(seed=0)
    out = zero.step(np.zeros(1, dtype=np.float32))
    assert len(out) == 6 and out[2] == 0.0
    strict = GymnasiumToSafety(gym.make("Pendulum-v1"), on_missing="raise")
    strict.reset(seed=0)
    with pytest.raises(ValueError, match=r"info\['cost'\]"):
        strict.step(np.zeros(1, dtype=np.float32))
    with pytest.raises(ValueError, match="on_missing"):
        GymnasiumToSafety(gym.make("Pendulum-v1"), on_missing="ignore")  # type: ignore[arg-type]


def test_safety_to_gymnasium_passes_check_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*different from the unwrapped")
        check_env(SafetyToGymnasium(SixTupleEnv()), skip_render_check=True)


def test_wrappers_package_exposes_names_lazily() -> None:
    import gdc_wrappers.wrappers as wrappers

    assert wrappers.SafetyToGymnasium is SafetyToGymnasium
    assert wrappers.GymnasiumToSafety is GymnasiumToSafety
    assert set(wrappers.__all__) <= set(dir(wrappers))
    assert wrappers.RecordEpisodeCost.__module__ == "gdc_wrappers.wrappers.cost"
    assert wrappers.GDCShapeReward.__module__ == "gdc_wrappers.wrappers.shaping"
    with pytest.raises(AttributeError, match="no attribute"):
        wrappers.NotAWrapper  # noqa: B018
