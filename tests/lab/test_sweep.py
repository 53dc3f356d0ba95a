"""The sweep runner: grid, cache, resume, and equal results across backends."""

from __future__ import annotations

import json

import pytest

from gdc_wrappers.lab.runner.sweep import Job, load_results, make_grid, run_sweep


def grid():
    return make_grid(
        "scripted", ["edge", "detour"], range(2), {"risk": [0.0, 1.5]}, fixed={"episodes": 5}
    )


def test_grid_is_the_cross_product_with_unique_keys():
    jobs = grid()
    assert len(jobs) == 2 * 2 * 2
    assert len({j.key for j in jobs}) == len(jobs)
    assert all(j.setting["episodes"] == 5 for j in jobs)


def test_sweep_caches_every_job_and_resumes_after_a_lost_result(tmp_path):
    jobs = grid()
    first = run_sweep(jobs, tmp_path, backend="serial", progress=False)
    assert [r["cached"] for r in first] == [False] * len(jobs)
    files = sorted((tmp_path / "scripted").glob("*.json"))
    assert len(files) == len(jobs)
    record = json.loads(files[0].read_text())
    assert {"job", "result", "wall_time_s", "versions", "command"} <= set(record)
    assert record["versions"]["gdc"]
    # Lose one result, as a killed sweep would: only that job runs again.
    lost = tmp_path / "scripted" / f"{jobs[3].key}.json"
    lost.unlink()
    second = run_sweep(jobs, tmp_path, backend="serial", progress=False)
    assert [r["cached"] for r in second] == [i != 3 for i in range(len(jobs))]
    assert second[3]["result"] == first[3]["result"]
    # A torn (half-written) file is moved aside, reported, and the job runs again.
    lost.write_text("{ not json")
    with pytest.warns(UserWarning, match=lost.name):
        third = run_sweep(jobs, tmp_path, backend="serial", progress=False)
    assert not third[3]["cached"]
    assert len(list(lost.parent.glob(f"{lost.name}.bad-*"))) == 1
    assert len(load_results(tmp_path, "scripted")) == len(jobs)


def test_process_pool_gives_the_serial_results(tmp_path):
    jobs = grid()[:4]
    serial = run_sweep(jobs, None, backend="serial", progress=False)
    pooled = run_sweep(jobs, tmp_path, backend="process", max_workers=2, progress=False)
    assert [r["result"] for r in pooled] == [r["result"] for r in serial]


def test_scripted_results_show_the_trade_off():
    records = run_sweep(grid(), None, backend="serial", progress=False)
    by = {(r["job"]["variant"], r["job"]["setting"]["risk"]): r["result"] for r in records}
    assert by[("edge", 0.0)]["mean_return"] > by[("detour", 0.0)]["mean_return"]
    assert by[("edge", 1.5)]["violation_rate"] > by[("detour", 1.5)]["violation_rate"]


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="backend"):
        run_sweep(grid(), None, backend="slurm")
    with pytest.raises(ValueError, match="unknown experiment"):
        run_sweep([Job("no-such-experiment", "x", 0)], None, backend="serial", progress=False)
    with pytest.raises(TypeError, match="seed"):
        Job("scripted", "edge", 1.5)
    with pytest.raises(TypeError, match="JSON"):
        Job("scripted", "edge", 0, {"risk": object()})
    with pytest.raises(ValueError, match="variant"):
        make_grid("scripted", [], [0])


@pytest.mark.ray
def test_ray_backend_gives_the_serial_results(tmp_path):
    ray = pytest.importorskip("ray", reason="the ray extra is part of .[test]")
    jobs = grid()[:2]
    serial = run_sweep(jobs, None, backend="serial", progress=False)
    on_ray = run_sweep(jobs, tmp_path, backend="ray", max_workers=2, progress=False)
    assert not ray.is_initialized()
    assert [r["result"] for r in on_ray] == [r["result"] for r in serial]
    assert len(load_results(tmp_path, "scripted")) == 2


def test_records_name_the_source_commit_of_a_git_checkout(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    import gdc_wrappers
    from gdc_wrappers.lab.runner.sweep import source_revision

    root = Path(gdc_wrappers.__file__).resolve().parents[1]
    record = run_sweep(grid()[:1], tmp_path, backend="serial", progress=False)[0]
    # The record carries this process's value (computed once per process) ...
    assert record["versions"].get("gdc_source") == source_revision()
    # ... which a fresh interpreter computes as the checkout's HEAD right now.
    fresh = subprocess.run(
        [
            sys.executable,
            "-c",
            "from gdc_wrappers.lab.runner.sweep import source_revision as s; print(s())",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    ).stdout.strip()
    if not (root / ".git").exists():  # an installed wheel: nothing to name
        assert fresh == "None"
        return
    head = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert fresh in (head, f"{head}+dirty")


def test_records_name_the_cpu_and_the_kernel_path(tmp_path, monkeypatch):
    """Bit-reproducibility holds per kind of CPU, so a record says which one it ran on."""
    import platform

    import torch

    monkeypatch.setenv("MKL_CBWR", "AVX2")
    record = run_sweep(grid()[:1], tmp_path, backend="serial", progress=False)[0]
    cpu = record["versions"]["cpu"]
    assert cpu["machine"] == platform.machine()
    assert cpu["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert cpu["mkl_cbwr"] == "AVX2"
    assert cpu["cpu"]  # a non-empty processor description
    # ... and the record file on disk carries the same.
    stored = load_results(tmp_path, grid()[0].experiment)[0]
    assert stored["versions"]["cpu"] == cpu
