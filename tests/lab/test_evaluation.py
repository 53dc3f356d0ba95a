"""Evaluation measures: the edge lure earned and the closest approach, on the scripted paths."""

from __future__ import annotations

import gymnasium as gym
import pytest

import gdc_envs  # noqa: F401
from gdc_envs.policies import detour_policy, edge_policy
from gdc_wrappers.lab.experiments import _evaluate_at


class Scripted:
    """A scripted path behind SB3's ``predict`` (a fresh path per episode)."""

    def __init__(self, make):
        self.make, self.env, self.policy = make, gym.make("GDC/OptimalTrap-v0"), None

    def predict(self, obs, deterministic=True):
        if self.policy is None or (
            abs(obs[0] - self.env.unwrapped.start[0]) < 0.03 and obs[1] < -0.65
        ):
            self.policy = self.make(self.env)
        return self.policy(obs), None


@pytest.mark.parametrize(("make", "ridden"), [(edge_policy, 1.0), (detour_policy, 0.0)])
def test_edge_ridden_and_clearance_tell_the_paths_apart(make, ridden):
    ev = _evaluate_at(Scripted(make), "GDC/OptimalTrap-v0", 4, 0, {}, risk=0.0)
    assert ev["success_rate"] == 1.0
    assert ev["median_edge_ridden"] == pytest.approx(ridden, abs=0.05)
    assert (ev["median_clearance"] < 0.05) == (make is edge_policy)
