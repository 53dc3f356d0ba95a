"""The experiment registry: every entry's jobs, cache folder and rows; the time-left estimate."""

from __future__ import annotations

import pytest

from gdc_wrappers.lab.experiments import BUDGETS, EXPERIMENTS, Experiment, job_time_left
from gdc_wrappers.lab.settings import SAFETY_CACHE, SAFETY_EXPERIMENTS


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_every_entry_gives_jobs_with_unique_keys_and_a_row_each(name):
    spec = EXPERIMENTS[name]
    assert isinstance(spec, Experiment)
    jobs = spec(BUDGETS["tiny"])
    assert jobs and len({j.key for j in jobs}) == len(jobs)
    assert all(isinstance(spec.row(j), str) and spec.row(j) for j in jobs)
    # The Safety tables (and safety-scale, their longer twins) share one cache folder (and
    # runs); the engine check shares Table 3's (its SB3 jobs are Table 3's); the other trap
    # experiments have their own.
    safety = (*SAFETY_EXPERIMENTS, "safety-scale")
    shared = {"engine": "table3", **{n: SAFETY_CACHE for n in safety}}
    assert spec.cache == shared.get(name)


def test_the_engine_check_holds_table3s_own_jobs_and_their_batched_twins():
    b = BUDGETS["tiny"]
    check = EXPERIMENTS["engine"](b)
    table3 = {j.key for j in EXPERIMENTS["table3"](b)}
    trap = [j for j in check if "env_id" not in j.setting]
    sb3 = [j for j in trap if "engine" not in j.setting]
    assert {j.variant for j in trap} == {"sac", "agdc"}
    assert sb3 and {j.key for j in sb3} <= table3
    assert len(trap) == 2 * len(sb3)


def test_safety_rows_name_the_task():
    job = EXPERIMENTS["table4"](BUDGETS["tiny"])[0]
    assert EXPERIMENTS["table4"].row(job) == f"{job.setting['env_id']} {job.variant}"


def test_time_left_is_each_rows_median_finished_job_times_its_missing_count():
    spec = EXPERIMENTS["table3"]
    b = BUDGETS["small"]  # 10 seeds per row
    jobs = spec(b)
    sac = [j for j in jobs if spec.row(j) == "sac"]
    agdc = [j for j in jobs if spec.row(j) == "agdc"]
    assert len(sac) == len(agdc) == b.seeds == 10
    # SAC: 3 finished (10, 20, 90 s; median 20), 7 missing. A-GDC: 2 finished (30, 50 s;
    # median 40), 8 missing. PCPO: none finished, so no estimate for it.
    records = [
        {"key": j.key, "wall_time_s": t} for j, t in zip(sac[:3], (10.0, 20.0, 90.0), strict=True)
    ]
    records += [
        {"key": j.key, "wall_time_s": t} for j, t in zip(agdc[:2], (30.0, 50.0), strict=True)
    ]
    missing = {"sac": 7, "agdc": 8, "pcpo": 10}
    left, unknown, borrowed = job_time_left(spec, jobs, records, missing)
    # PCPO has no finished job: its steps times the median seconds per step of all
    # finished jobs (no PCPO job finished at any length).
    steps = {spec.row(j): j.setting["steps"] for j in jobs}
    rates = sorted(
        [t / steps["sac"] for t in (10.0, 20.0, 90.0)] + [t / steps["agdc"] for t in (30.0, 50.0)]
    )
    assert left == pytest.approx(7 * 20.0 + 8 * 40.0 + 10 * steps["pcpo"] * rates[2])
    assert unknown == [] and borrowed == ["pcpo"]


def test_a_row_with_no_finished_job_is_estimated_from_its_variant_at_another_length():
    spec = EXPERIMENTS["scale"]
    jobs = spec(BUDGETS["small"])
    short = [j for j in jobs if spec.row(j) == "agdc@12000"]
    records = [{"key": j.key, "wall_time_s": 40.0} for j in short[:10]]
    missing = {"agdc@12000": 20, "agdc@48000": 30}
    left, unknown, borrowed = job_time_left(spec, jobs, records, missing)
    assert left == pytest.approx(20 * 40.0 + 30 * 48_000 * 40.0 / 12_000)
    assert unknown == [] and borrowed == ["agdc@48000"]
    # nothing finished anywhere: no estimate, and the row is named
    assert job_time_left(spec, jobs, [], {"sac@12000": 30}) == (0.0, ["sac@12000"], [])
