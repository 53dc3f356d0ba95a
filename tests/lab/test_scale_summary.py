"""The ``scale`` summary: finishing seeds, Fisher's test against SAC, per training length."""

from __future__ import annotations

import pytest
from scipy.stats import fisher_exact

from gdc_wrappers.lab.reports.markdown import SECTIONS
from gdc_wrappers.lab.reports.scale import summarize_scale
from gdc_wrappers.lab.settings import BUDGETS


def _record(variant, seed, steps, success, at2, first=None, clearance=None):
    by_risk = {k: {"success_rate": success, "violation_rate": 0.0} for k in ("0", "0.25", "1")}
    by_risk["0.25"]["median_clearance"] = clearance
    by_risk["2"] = {"success_rate": at2, "violation_rate": 1.0 - at2}
    return {
        "job": {
            "variant": variant,
            "seed": seed,
            "setting": {"steps": steps, "engine": "batched", "env_kwargs": {"risk": 0.25}},
        },
        "result": {
            "success_rate": success,
            "by_risk": by_risk,
            "training_episodes": {
                "episodes": 50,
                "successes": 0 if first is None else 5,
                "first_success_step": first,
            },
        },
    }


def test_finishing_seeds_and_fisher_against_sac_per_length(tmp_path):
    records = []
    for seed in range(10):
        records.append(
            _record("sac", seed, 100, 1.0 if seed < 8 else 0.0, 0.9 if seed < 2 else 0.1, first=10)
        )
        records.append(
            _record(
                "agdc",
                seed,
                100,
                1.0 if seed < 3 else 0.2,
                0.6 if seed < 6 else 0.0,
                first=20 if seed < 4 else None,
            )
        )
        records.append(_record("sac", seed, 400, 1.0, 1.0))
    summary = summarize_scale(records, tmp_path, BUDGETS["tiny"])
    agdc = summary["scale"]["agdc"]["100"]
    assert agdc["finishing"] == (3, 10) and agdc["finishing_risk2"] == (6, 10)
    assert agdc["p_vs_sac"] == pytest.approx(fisher_exact([[3, 7], [8, 2]])[1])
    assert agdc["p_vs_sac_risk2"] == pytest.approx(fisher_exact([[6, 4], [2, 8]])[1])
    assert agdc["reached"] == (4, 10) and summary["scale"]["sac"]["100"]["reached"] == (10, 10)
    assert agdc["p_reached_vs_sac"] == pytest.approx(fisher_exact([[4, 6], [10, 0]])[1])
    assert summary["scale"]["sac"]["100"]["p_vs_sac"] is None
    assert "400" not in summary["scale"]["agdc"]  # no A-GDC record at that length
    assert agdc["success_pct"]["mean"] == pytest.approx(100 * (3 + 7 * 0.2) / 10)
    assert (tmp_path / "scale.csv").is_file() and (tmp_path / "scale.png").is_file()
    lines = SECTIONS["scale"]({**summary, "budget": BUDGETS["tiny"].__dict__}, tmp_path)
    assert any(
        "| agdc | 100 |" in line and "3 of 10" in line and "4 of 10" in line for line in lines
    )


def test_clearance_is_the_seeds_median_approach_at_the_training_risk(tmp_path):
    records = [_record("sac", s, 100, 1.0, 0.0, clearance=0.01 * s) for s in range(4)]
    records += [_record("agdc", s, 100, 1.0, 1.0) for s in range(2)]  # not recorded
    summary = summarize_scale(records, tmp_path, BUDGETS["tiny"])
    sac = summary["scale"]["sac"]["100"]["clearance"]
    assert sac["mean"] == pytest.approx(0.015) and sac["n"] == 4
    assert summary["scale"]["agdc"]["100"]["clearance"] is None
