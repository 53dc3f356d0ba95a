"""Every method trains on the Safety-Gymnasium velocity tasks, with Table 8's networks there."""

from __future__ import annotations

import json

import pytest

import gdc_envs  # noqa: F401
from gdc_wrappers.cli.main import main
from gdc_wrappers.lab.runner.agents import build_agent, default_net

TASK = "SafetyHalfCheetahVelocity-v1"


@pytest.mark.parametrize("variant", ["sac", "agdc", "gdc-grad", "sac-lag", "pcpo", "focops"])
def test_every_method_trains_on_a_velocity_task(variant):
    agent = build_agent(variant, TASK, seed=0, net=[16, 16])
    if hasattr(agent, "learning_starts"):
        agent.learning_starts = 50
    agent.learn(total_timesteps=120)
    assert agent.num_timesteps >= 120


def test_gdc_train_defaults_to_the_paper_networks_on_safety_tasks(tmp_path):
    assert default_net(TASK) == "paper"
    out = tmp_path / "hc"
    assert (
        main(["train", "--variant", "sac", "--env", TASK, "--steps", "60", "--out", str(out)]) == 0
    )
    meta = json.loads((tmp_path / "hc.json").read_text())
    assert meta["net"] == "paper" and meta["env"] == TASK


def test_gdc_compare_runs_on_a_velocity_task(tmp_path, capsys):
    """End to end on a Safety task: the tables and compare.json, no trap figures."""
    out = tmp_path / "cmp"
    args = ["compare", "--env", TASK, "--variants", "sac,agdc", "--seeds", "0", "--steps", "120"]
    args += ["--eval-episodes", "1", "--jobs", "1", "--net", "quick", "--out", str(out)]
    assert main(args) == 0
    report = json.loads((out / "compare.json").read_text())
    assert report["settings"]["eval_risks"] == [] and report["settings"]["env_kwargs"] == {}
    assert {r["variant"] for r in report["runs"]} == {"sac", "agdc"}
    assert report["figures"] == [] and not (out / "compare.png").exists()
    assert "success rate" in capsys.readouterr().out
