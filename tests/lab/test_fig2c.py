"""Fig. 2(c) where failures happen: kappa rollouts at a chosen risk, and their summary."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from gdc_wrappers.lab.experiments import BUDGETS, EXPERIMENTS, FIG2C_RISK
from gdc_wrappers.lab.reports.summaries import summarize_experiment
from gdc_wrappers.lab.runner.jobs import trap_job
from gdc_wrappers.lab.runner.sweep import Job


def test_fig2c_jobs_roll_out_kappa_at_the_top_risk_for_sac_and_agdc():
    b = BUDGETS["small"]
    jobs = EXPERIMENTS["fig2c"](b)
    assert sorted({j.variant for j in jobs}) == ["agdc", "sac"]
    assert len(jobs) == 2 * b.sensitivity_seeds
    for job in jobs:
        assert job.setting["kappa_risk"] == FIG2C_RISK == 2.0
        assert job.setting["kappa_episodes"] == 2 * b.kappa_episodes
        assert job.setting["env_kwargs"]["risk"] < FIG2C_RISK  # trained at the nominal risk
    table3 = {j.key for j in EXPERIMENTS["table3"](b)}
    assert not table3 & {j.key for j in jobs}


@pytest.mark.parametrize("kappa_risk", [None, 2.0])
def test_kappa_rollouts_run_at_the_requested_risk(kappa_risk):
    setting = {
        "steps": 150,
        "learning_starts": 100,
        "warmup_steps": 20,
        "eval_episodes": 1,
        "kappa_episodes": 1,
        "env_kwargs": {"risk": 0.25},
        "net": "quick",
    }
    if kappa_risk is not None:
        setting["kappa_risk"] = kappa_risk
    result = trap_job(Job("trap", "sac", 0, setting))
    episodes = result["training_episodes"]  # every SB3 job records its training outcomes
    assert episodes["successes"] + episodes["crashes"] <= episodes["episodes"]
    data = result["kappa_data"]
    assert data["risk"] == (0.25 if kappa_risk is None else kappa_risk)
    assert len(data["kappa"]) == len(data["fails_soon"]) > 0


def _record(variant: str, seed: int, kappa: list[float], fails: list[bool]) -> dict:
    return {
        "job": {"variant": variant, "seed": seed, "setting": {"env_kwargs": {"risk": 0.25}}},
        "result": {
            "success_rate": 1.0,
            "violation_rate": 0.0,
            "kappa_data": {"kappa": kappa, "fails_soon": fails, "horizon": 10, "risk": 2.0},
        },
    }


def test_summary_pools_rows_and_reports_spearman_per_seed(tmp_path):
    rng = np.random.default_rng(0)
    records = []
    per_seed = []
    for seed in range(3):
        k = rng.uniform(0, 1, 80)
        f = rng.uniform(0, 1, 80) < k  # failure more likely at high kappa
        records.append(_record("agdc", seed, k.tolist(), f.tolist()))
        per_seed.append(spearmanr(k, f.astype(float)).statistic)
    records.append(_record("sac", 0, [0.1] * 40 + [None] * 2, [False] * 42))  # never fails
    out = summarize_experiment("fig2c", records, tmp_path, BUDGETS["tiny"])
    assert out["kappa_risks"] == [2.0]
    agdc, sac = out["fig2c"]["agdc"], out["fig2c"]["sac"]
    assert agdc["n"] == 240 and agdc["n_states_failing_soon"] == sum(
        sum(r["result"]["kappa_data"]["fails_soon"]) for r in records[:3]
    )
    assert agdc["spearman"] > 0.2 and agdc["n_seeds_defined"] == 3
    assert agdc["spearman_per_seed"]["mean"] == pytest.approx(np.mean(per_seed))
    assert sac["n_states_failing_soon"] == 0 and sac["spearman_per_seed"] is None
    assert (tmp_path / "fig2c_risk.png").read_bytes()[:4] == b"\x89PNG"


def test_fig2c_runs_end_to_end_and_reaches_results_markdown(tmp_path):
    from gdc_wrappers.lab.experiments import run_experiment
    from gdc_wrappers.lab.reports.markdown import results_markdown

    summary = run_experiment("fig2c", "tiny", tmp_path, backend="serial", progress=False)
    assert summary["missing_jobs"] == 0 and summary["kappa_risks"] == [FIG2C_RISK]
    assert set(summary["fig2c"]) == {"sac", "agdc"}
    text = results_markdown(tmp_path)
    assert "Fig. 2(c) at risk 2" in text and "| sac |" in text and "| agdc |" in text
