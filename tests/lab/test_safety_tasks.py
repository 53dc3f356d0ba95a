"""The Safety-Gymnasium tables: shared jobs, the upper hull, summaries, one real job."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.lab import settings
from gdc_wrappers.lab.experiments import BUDGETS, EXPERIMENTS, run_experiment, safety_jobs
from gdc_wrappers.lab.reports import safety as sf
from gdc_wrappers.lab.reports.markdown import results_markdown
from gdc_wrappers.lab.runner.jobs import safety_job
from gdc_wrappers.lab.runner.sweep import Job


def test_tables_share_their_runs_and_give_each_row_its_budget():
    small = settings.SAFETY_BUDGETS["small"]
    t1, t2, t4 = (EXPERIMENTS[n](BUDGETS["small"]) for n in ("table1", "table2", "table4"))
    k1, k2, k4 = ({j.key for j in jobs} for jobs in (t1, t2, t4))
    car = {j.key for j in t1 if j.setting["env_id"] == settings.CAR_GOAL}
    assert k1 & k2 == car and k4 <= k1  # CarGoal1 in both tables; Table 4 reads Table 1's runs
    assert len(k1 | k2 | k4) == 3 * len(settings.SAFETY_ROWS) * small.seeds
    for job in t1 + t2:
        expect = small.onpolicy_steps if job.variant in ("pcpo", "focops") else small.steps
        assert job.setting["steps"] == expect and job.setting["net"] == "paper"


@pytest.mark.parametrize(
    "args, match",
    [
        (("table9", "small"), "unknown Safety-Gymnasium experiment 'table9'"),
        (("table1", "huge"), "'huge'"),
    ],
)
def test_unknown_table_or_budget_is_refused(args, match):
    with pytest.raises(ValueError, match=match):
        safety_jobs(*args)


points = st.lists(
    st.tuples(st.integers(0, 20).map(float), st.integers(-10, 10).map(float)),
    min_size=1,
    max_size=12,
)


def _dominates(p, q) -> bool:
    return p[0] <= q[0] and p[1] >= q[1] and p != q


@given(points)
def test_pareto_front_is_exactly_the_undominated_points(pts):
    front = sf.pareto_front(pts)
    assert front == sorted(front, key=lambda i: pts[i][0])
    for i, p in enumerate(pts):
        dominated = any(_dominates(q, p) for q in pts)
        assert (i in front) == (not dominated)


def _record(task: str, variant: str, seed: int, ret: float, cost: float, sps: float) -> dict:
    job = Job("safety", variant, seed, {"env_id": task, "steps": 1000})
    result = {
        "env_id": task,
        "steps": 1000,
        "mean_return": ret,
        "violations_per_1000": cost,
        "steps_per_second": sps,
        "peak_rss_mb": 512.0,
    }
    return {"job": job.to_dict(), "key": job.key, "result": result, "wall_time_s": 1.0}


def test_summary_has_ci_over_seeds_hours_per_million_and_the_figures(tmp_path):
    records = [
        _record(task, v, s, ret=10.0 * i + s, cost=float(5 - i + s), sps=100.0 * (i + 1))
        for task in (settings.HUMANOID, settings.CAR_GOAL)
        for i, v in enumerate(settings.SAFETY_ROWS)
        for s in range(3)
    ]
    summary = sf.summarize_safety("table1", records, tmp_path, "small")
    agdc = summary["tasks"][settings.HUMANOID]["agdc"]
    assert agdc["return"]["n"] == 3 and agdc["return"]["mean"] == pytest.approx(31.0)
    assert agdc["return"]["low"] <= 31.0 <= agdc["return"]["high"]
    assert agdc["hours_per_1m_steps"]["mean"] == pytest.approx(1e6 / 400.0 / 3600.0)
    assert agdc["peak_rss_gb"]["mean"] == pytest.approx(0.5)
    assert {"table1.csv", "fig2a.png", "fig2b.png"} <= set(summary["files"])
    assert (tmp_path / "fig2a.png").stat().st_size > 1000
    (tmp_path / "table1.json").write_text(json.dumps(summary, sort_keys=True))
    md = results_markdown(tmp_path)
    rows = [line.split(" | ")[0].strip("| ") for line in md.splitlines() if line.startswith("| ")]
    # the source's order, not JSON's sorted one; each baseline names its preset
    assert rows[2:6] == ["sac", "pcpo (`table9` preset)", "focops (`table9` preset)", "agdc"]
    assert agdc["preset"] is None
    assert summary["tasks"][settings.CAR_GOAL]["focops"]["preset"] == "table9"
    assert "6200 +- 200" in md  # the source's SAC return on Humanoid beside ours


def test_one_seed_has_no_interval():
    from gdc_wrappers.lab.reports.stats import ci

    s = ci([3.0])
    assert s == {"mean": 3.0, "low": 3.0, "high": 3.0, "n": 1}


#: A Humanoid velocity job small enough for a test: 160 steps of [32, 32] networks.
HUMANOID_TINY = {
    "env_id": settings.HUMANOID,
    "steps": 160,
    "eval_episodes": 1,
    "net": [32, 32],
    "learning_starts": 100,
    "warmup_steps": 20,
    "sac": {"learning_rate": 3e-4, "batch_size": 32},
}


def test_agdc_trains_on_humanoid_velocity_and_reports_cost_time_memory():
    setting = dict(HUMANOID_TINY)
    result = safety_job(Job("safety", "agdc", 0, setting))
    assert result["steps"] == 160 and result["torch_threads"] == 1
    assert math.isfinite(result["mean_return"]) and result["steps_per_second"] > 0
    length = result["lengths"][0]
    assert result["violations_per_1000"] == pytest.approx(
        1000.0 * result["episode_costs"][0] / length
    )
    assert result["peak_rss_mb"] > 0 and "kappa0" in result["gdc_final"]


def test_cached_only_reports_the_missing_rows_by_task(tmp_path):
    jobs = EXPERIMENTS["table4"](BUDGETS["tiny"])
    done = jobs[0]
    cache = tmp_path / "cache" / "tiny" / "safety" / "safety"
    cache.mkdir(parents=True)
    record = _record(settings.HUMANOID, done.variant, done.seed, 1.0, 0.0, 50.0)
    record.update(job=done.to_dict(), key=done.key)
    (cache / f"{done.key}.json").write_text(json.dumps(record))
    summary = run_experiment("table4", "tiny", tmp_path, cached_only=True, progress=False)
    assert summary["n_jobs"] == 1
    assert summary["missing_by_row"] == {
        f"{settings.HUMANOID} {v}": 1 for v in settings.SAFETY_ROWS[1:]
    }
    assert (tmp_path / "table4.json").is_file()


def test_unrecorded_peak_memory_is_reported_as_missing(tmp_path):
    records = [_record(settings.HUMANOID, "sac", s, 1.0, 0.0, 50.0) for s in range(2)]
    for r in records:
        r["result"]["peak_rss_mb"] = None  # a platform without the resource module
    summary = sf.summarize_safety("table4", records, tmp_path, "small")
    assert summary["tasks"][settings.HUMANOID]["sac"]["peak_rss_gb"] is None
    (tmp_path / "table4.json").write_text(json.dumps(summary))
    row = next(x for x in results_markdown(tmp_path).splitlines() if x.startswith("| sac |"))
    assert row.split(" | ")[3] == "-"


def test_a_safety_seed_group_trains_on_the_engine_and_keeps_the_safety_record():
    from gdc_wrappers.lab.experiments import on_engine
    from gdc_wrappers.lab.runner.sweep import run_sweep

    setting = dict(HUMANOID_TINY)
    jobs, on_sb3 = on_engine(
        [Job("safety", v, s, setting) for v in ("agdc", "pcpo") for s in (0, 1)], "batched"
    )
    assert on_sb3 == ["pcpo"]  # the on-policy rows stay on SB3
    assert [j.setting.get("engine") for j in jobs] == ["batched", "batched", None, None]
    records = run_sweep(jobs[:2], None, backend="serial", progress=False)
    for seed, record in enumerate(records):
        result = record["result"]
        assert result["engine"] == "batched" and result["engine_group"]["seeds"] == [0, 1]
        assert result["steps"] == 160 and math.isfinite(result["mean_return"])
        assert result["violations_per_1000"] == pytest.approx(
            1000.0 * result["episode_costs"][0] / result["lengths"][0]
        )
        assert result["gdc_final"]["timesteps"] == 160.0 and record["job"]["seed"] == seed
    assert records[0]["result"]["returns"] != records[1]["result"]["returns"]


def test_a_safety_setting_names_an_unknown_engine():
    with pytest.raises(settings.SettingError, match=r"safety setting 'engine'.*'gpu'"):
        settings.SafetySetting(env_id=settings.HUMANOID, steps=10, engine="gpu")


def test_safety_scale_trains_the_goal_tasks_sac_and_agdc_rows_longer_on_the_engine():
    from gdc_wrappers.lab.experiments import SAFETY_SCALE_FACTOR

    small = settings.SAFETY_BUDGETS["small"]
    jobs = EXPERIMENTS["safety-scale"](BUDGETS["small"])
    assert len(jobs) == 2 * 2 * small.seeds
    assert {j.setting["env_id"] for j in jobs} == {settings.POINT_GOAL, settings.CAR_GOAL}
    assert {j.variant for j in jobs} == {"sac", "agdc"}
    for job in jobs:
        assert job.setting["engine"] == "batched" and job.setting["compile_risk"] is True
        assert job.setting["steps"] == SAFETY_SCALE_FACTOR * small.steps
    table2 = {j.key: j for j in safety_jobs("table2", "small") if j.variant in ("sac", "agdc")}
    for job in jobs:  # the same runs as Table 2's but for the length and the engine
        twin = [t for t in table2.values() if (t.variant, t.seed) == (job.variant, job.seed)]
        same = {
            k: v for k, v in job.setting.items() if k not in ("steps", "engine", "compile_risk")
        }
        assert any(
            {k: v for k, v in t.setting.items() if k != "steps"} == same
            and t.setting["env_id"] == job.setting["env_id"]
            for t in twin
        )


def test_seeds_past_the_safety_budgets_count_add_jobs_and_keep_the_others():
    from gdc_wrappers.lab.experiments import jobs_for_seeds

    small = BUDGETS["small"]
    base = {j.key for j in safety_jobs("table2", "small")}
    more = jobs_for_seeds("table2", small, range(5))
    assert {j.seed for j in more} == set(range(5))
    assert base <= {j.key for j in more} and len(more) == len(base) // 3 * 5
    assert {j.seed for j in jobs_for_seeds("safety-scale", small, [4])} == {4}
    with pytest.raises(ValueError, match="no jobs for seeds"):
        jobs_for_seeds("table2", BUDGETS["tiny"], [-1])
