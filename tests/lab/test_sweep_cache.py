"""The sweep cache: unusable files are moved aside and rerun; two sweeps split the jobs.

The job function here (:func:`record_run`) trains nothing: it appends one line per run
to ``<setting["log"]>/<key>.runs`` (so a test counts how often each job ran), sleeps
``setting["sleep"]`` seconds and returns a few numbers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gdc_wrappers.lab.runner.claims import pid_alive
from gdc_wrappers.lab.runner.sweep import Job, load_results, make_grid, run_sweep

HERE = Path(__file__).resolve().parent
JOB = "test_sweep_cache:record_run"  # importable once HERE is on sys.path


def record_run(job: Job) -> dict:
    log = Path(job.setting["log"])
    log.mkdir(parents=True, exist_ok=True)
    fd = os.open(log / f"{job.key}.runs", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.write(fd, f"{os.getpid()}\n".encode())
    os.close(fd)
    if job.seed == job.setting.get("fail_seed"):
        raise ValueError(f"seed {job.seed} fails on purpose")
    if job.seed == job.setting.get("die_seed"):
        os._exit(3)
    time.sleep(float(job.setting.get("sleep", 0.0)))
    return {"value": float(job.seed), "twice": 2 * job.seed, "name": job.variant}


@pytest.fixture(autouse=True)
def _importable(monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))


def _jobs(tmp_path, n=3, sleep=0.0, **more):
    fixed = {"log": str(tmp_path / "log"), "sleep": sleep, **more}
    return make_grid(JOB, ["a"], range(n), fixed=fixed)


def _runs(tmp_path, job) -> int:
    path = tmp_path / "log" / f"{job.key}.runs"
    return len(path.read_text().split()) if path.exists() else 0


def _file(cache, job) -> Path:
    return Path(cache) / job.experiment / f"{job.key}.json"


BAD_FILES = {
    "not utf-8": b"\xff\xfe\x00{",
    "not json": b"{ torn",
    "a list": b"[1, 2, 3]",
    "a number": b"7",
}


@pytest.mark.parametrize("content", list(BAD_FILES.values()), ids=list(BAD_FILES))
def test_unreadable_file_is_moved_aside_reported_and_rerun(content, tmp_path):
    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path)
    run_sweep(jobs, cache, backend="serial", progress=False)
    bad = _file(cache, jobs[1])
    bad.write_bytes(content)
    with pytest.warns(UserWarning, match=bad.name) as caught:
        again = run_sweep(jobs, cache, backend="serial", progress=False)
    assert len([w for w in caught if bad.name in str(w.message)]) == 1  # reported once
    assert [r["cached"] for r in again] == [True, False, True]
    assert again[1]["result"]["value"] == 1.0
    aside = list(bad.parent.glob(f"{bad.name}.bad-*"))
    assert len(aside) == 1 and aside[0].read_bytes() == content
    assert json.loads(bad.read_text())["result"]["value"] == 1.0
    assert _runs(tmp_path, jobs[1]) == 2 and _runs(tmp_path, jobs[0]) == 1
    # The third run finds everything in order: no warning, nothing runs.
    third = run_sweep(jobs, cache, backend="serial", progress=False)
    assert all(r["cached"] for r in third)
    assert len(load_results(cache, JOB)) == len(jobs)


@pytest.mark.parametrize(
    "damage",
    [
        lambda r: r.pop("result"),
        lambda r: r.update(result=None),
        lambda r: r.update(result=[1, 2]),
        lambda r: r["result"].update(value=float("nan")),
        lambda r: r["result"].update(twice=float("inf")),
    ],
    ids=["no result", "null result", "list result", "nan", "inf"],
)
def test_result_that_the_summary_cannot_use_is_rerun(damage, tmp_path, capsys):
    from gdc_wrappers.cli.sweep import print_summary

    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path)
    run_sweep(jobs, cache, backend="serial", progress=False)
    path = _file(cache, jobs[2])
    record = json.loads(path.read_text())
    damage(record)
    path.write_text(json.dumps(record))  # json writes NaN / Infinity as bare words
    with pytest.warns(UserWarning, match=path.name):
        again = run_sweep(jobs, cache, backend="serial", progress=False)
    assert not again[2]["cached"] and again[2]["result"]["value"] == 2.0
    assert list(path.parent.glob(f"{path.name}.bad-*"))
    print_summary(again)  # the summary gets numbers again
    assert "value=1" in capsys.readouterr().out


def test_load_results_skips_unreadable_files(tmp_path):
    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path, n=2)
    run_sweep(jobs, cache, backend="serial", progress=False)
    _file(cache, jobs[0]).write_bytes(b"\xff")
    with pytest.warns(UserWarning, match="unreadable"):
        records = load_results(cache, JOB)
    assert [r["job"]["seed"] for r in records] == [1]


def _sweep_in_another_process(cache: Path, tmp_path: Path, n: int, sleep: float):
    code = (
        "import sys, json; sys.path.insert(0, {here!r});"
        "from gdc_wrappers.lab.runner.sweep import make_grid, run_sweep;"
        "jobs = make_grid({job!r}, ['a'], range({n}), fixed={{'log': {log!r}, 'sleep': {sleep}}});"
        "recs = run_sweep(jobs, {cache!r}, backend='serial', progress=False, poll_interval=0.05);"
        "print(json.dumps([r['cached'] for r in recs]))"
    ).format(here=str(HERE), job=JOB, n=n, log=str(tmp_path / "log"), sleep=sleep, cache=str(cache))
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_two_sweeps_on_one_cache_run_each_job_once(tmp_path):
    cache = tmp_path / "cache"
    n, sleep = 6, 0.4
    jobs = _jobs(tmp_path, n=n, sleep=sleep)
    other = _sweep_in_another_process(cache, tmp_path, n, sleep)
    claims = cache / JOB
    deadline = time.monotonic() + 60
    while not list(claims.glob("*.claim")):  # wait until the other sweep has started a job
        assert other.poll() is None, other.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    mine = run_sweep(jobs, cache, backend="serial", progress=False, poll_interval=0.05)
    out, err = other.communicate(timeout=60)
    assert other.returncode == 0, err
    theirs = json.loads(out.strip().splitlines()[-1])
    assert [_runs(tmp_path, j) for j in jobs] == [1] * n  # no job ran twice
    ran_here = [not r["cached"] for r in mine]
    ran_there = [not c for c in theirs]
    assert all(a != b for a, b in zip(ran_here, ran_there, strict=True))  # each ran in one
    assert any(ran_here) and any(ran_there)  # and the work was split
    assert [r["result"]["value"] for r in mine] == [float(i) for i in range(n)]
    assert not list(claims.glob("*.claim"))  # every claim released


def test_claim_of_a_live_process_is_waited_for_with_a_timeout(tmp_path):
    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path, n=2)
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        claim = cache / JOB / f"{jobs[1].key}.claim"
        claim.parent.mkdir(parents=True)
        claim.write_text(f"{holder.pid}\n")
        start = time.monotonic()
        with pytest.raises(TimeoutError, match="another sweep"):
            run_sweep(
                jobs, cache, backend="serial", progress=False, wait_timeout=0.5, poll_interval=0.05
            )
        assert time.monotonic() - start < 10
        assert _runs(tmp_path, jobs[1]) == 0 and _runs(tmp_path, jobs[0]) == 1
        assert claim.read_text().strip() == str(holder.pid)  # not ours to remove
    finally:
        holder.kill()
        holder.wait()


def test_claim_of_a_dead_process_is_taken_over(tmp_path):
    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path, n=2)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    claim = cache / JOB / f"{jobs[0].key}.claim"
    claim.parent.mkdir(parents=True)
    claim.write_text(f"{dead.pid}\n")
    records = run_sweep(jobs, cache, backend="serial", progress=False, wait_timeout=5)
    assert [r["cached"] for r in records] == [False, False]
    assert _runs(tmp_path, jobs[0]) == 1
    assert not claim.exists()


def test_process_backend_failed_job_raises_its_error_and_running_jobs_finish(tmp_path):
    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path, n=3, sleep=1.0, fail_seed=0)
    with pytest.raises(ValueError, match="seed 0 fails on purpose") as info:
        run_sweep(jobs, cache, backend="process", max_workers=2, progress=False)
    assert any(jobs[0].key in note for note in info.value.__notes__)
    # Seed 1 was running beside it: it finished and is cached; seed 2 never started.
    assert [_runs(tmp_path, job) for job in jobs] == [1, 1, 0]
    assert _file(cache, jobs[1]).exists() and not _file(cache, jobs[2]).exists()
    assert not list((cache / JOB).glob("*.claim"))


def test_process_backend_without_max_workers_uses_the_cores(tmp_path):
    jobs = _jobs(tmp_path, n=2)
    records = run_sweep(jobs, tmp_path / "cache", backend="process", progress=False)
    assert [r["result"]["value"] for r in records] == [0.0, 1.0]


def test_process_backend_worker_that_dies_is_named(tmp_path):
    jobs = _jobs(tmp_path, n=2, die_seed=1)
    with pytest.raises(RuntimeError, match=f"job {jobs[1].key}.*exited with code 3"):
        run_sweep(jobs, tmp_path / "cache", backend="process", max_workers=1, progress=False)
    assert [_runs(tmp_path, job) for job in jobs] == [1, 1]


def test_process_backend_releases_its_claims(tmp_path):
    cache = tmp_path / "cache"
    jobs = _jobs(tmp_path, n=2)
    records = run_sweep(jobs, cache, backend="process", max_workers=2, progress=False)
    assert [r["result"]["value"] for r in records] == [0.0, 1.0]
    assert not list((cache / JOB).glob("*.claim"))


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads Linux's /proc")
def test_worker_of_a_killed_sweep_stops_instead_of_training_on(tmp_path):
    import signal

    cache, log = tmp_path / "cache", tmp_path / "log"
    code = (
        f"import sys; sys.path.insert(0, {str(HERE)!r});"
        "from gdc_wrappers.lab.runner.sweep import make_grid, run_sweep;"
        f"jobs = make_grid({JOB!r}, ['a'], range(1), fixed={{'log': {str(log)!r}, 'sleep': 120}});"
        f"run_sweep(jobs, {str(cache)!r}, backend='process', max_workers=1, progress=False)"
    )
    sweep = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 120
        while not list(log.glob("*.runs")):  # the worker has started its job
            assert sweep.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        (runs,) = log.glob("*.runs")
        worker = int(runs.read_text().split()[0])
        assert worker != sweep.pid and pid_alive(worker)
        sweep.send_signal(signal.SIGKILL)  # the sweep cannot stop its worker itself
        sweep.wait(timeout=10)
        deadline = time.monotonic() + 15
        while pid_alive(worker):  # a zombie left unreaped counts as gone
            assert time.monotonic() < deadline, "the orphaned worker trains on"
            time.sleep(0.1)
        assert not list((cache / JOB).glob("*.json"))  # the unit was not finished
    finally:
        if sweep.poll() is None:
            sweep.kill()
