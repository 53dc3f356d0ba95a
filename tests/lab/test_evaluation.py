"""Evaluation measures: the edge lure earned and the closest approach, on the scripted paths."""

from __future__ import annotations

import gymnasium as gym
import pytest

from gdc_envs import LURE_BAND, TRAP_FLAT_LURE_KWARGS
from gdc_envs.policies import EDGE_MARGIN, detour_policy, edge_policy
from gdc_wrappers.lab.runner.evaluation import evaluate
from gdc_wrappers.lab.runner.jobs import trap_measures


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


# The scripted edge path runs EDGE_MARGIN (0.03) above the zone: the graded lure (the
# default) pays it 1 - 0.03 / LURE_BAND of its maximum, the flat lure all of it.
GRADED_EDGE = 1.0 - EDGE_MARGIN / LURE_BAND


@pytest.mark.parametrize(
    ("make", "kwargs", "ridden"),
    [
        (edge_policy, {}, GRADED_EDGE),
        (detour_policy, {}, 0.0),
        (edge_policy, TRAP_FLAT_LURE_KWARGS, 1.0),
        (detour_policy, TRAP_FLAT_LURE_KWARGS, 0.0),
    ],
)
def test_edge_ridden_and_clearance_tell_the_paths_apart(make, kwargs, ridden):
    ev = trap_measures(
        evaluate(Scripted(make), "GDC/OptimalTrap-v0", 4, 0, {**kwargs, "risk": 0.0})
    )
    assert ev["success_rate"] == 1.0
    assert ev["median_edge_ridden"] == pytest.approx(ridden, abs=0.05)
    assert (ev["median_clearance"] < 0.05) == (make is edge_policy)
