"""Helpers shared by several test files (imported as ``support``: pytest puts tests/ on sys.path)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
from types import ModuleType

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces


def module_names(packages: tuple[ModuleType, ...]) -> list[str]:
    """Every module of the given installed packages, sorted."""
    names = []
    for package in packages:
        names.append(package.__name__)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}."):
            if not info.name.endswith(".__main__"):  # running it would run the command
                names.append(info.name)
    return sorted(names)


#: Adapter modules whose client library is an optional extra: skipped (with the reason)
#: where that library is not installed.
OPTIONAL_CLIENTS = {"gdc_wrappers.torchrl": "torchrl", "gdc_wrappers.tianshou": "tianshou"}


def run_doctests(name: str) -> None:
    """Run a module's docstring examples and fail on any failed example."""
    if name in OPTIONAL_CLIENTS:
        pytest.importorskip(OPTIONAL_CLIENTS[name], reason=f"{name} needs an optional extra")
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


class TinyCMDP(gym.Env):
    """1-D CMDP: reward ``a``, cost ``max(a, 0)``, ``horizon`` steps (the episode ends).

    The reward-greedy action ``a = 1`` costs ``horizon`` per episode, so any
    limit below that binds; the constrained optimum spends exactly the limit.
    """

    def __init__(self, horizon: int = 10) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.horizon = horizon

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        obs = np.array([self.t / self.horizon], np.float32)
        return obs, a, self.t >= self.horizon, False, {"cost": max(a, 0.0)}


class SpacesOnlyEnv(gym.Env):
    """An env that only carries spaces (3-D observations, 2-D actions) for models built to
    have their weights copied; its steps are zeros with zero cost."""

    observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(3, np.float32), {}

    def step(self, action):
        return np.zeros(3, np.float32), 0.0, False, False, {"cost": 0.0}
