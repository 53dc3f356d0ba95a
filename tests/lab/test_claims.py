"""Claims name their process so that a reused pid or a restarted machine frees them."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, replace

import pytest

from gdc_wrappers.lab.runner import claims
from gdc_wrappers.lab.runner.claims import Holder, claim, claim_holder, holder_alive

linux_proc = pytest.mark.skipif(
    not os.path.exists("/proc/self/stat"), reason="needs Linux's /proc for start times"
)


@dataclass(frozen=True)
class _Job:
    experiment: str = "exp"
    key: str = "job-s0-abc"


@pytest.fixture
def live():
    """Another live process and the holder its own claim would write."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        me = claims.this_holder()
        yield replace(me, pid=proc.pid, started=claims._started(proc.pid))
    finally:
        proc.kill()
        proc.wait()


def _write(tmp_path, holder_text: str):
    path = claims.claim_path(_Job(), str(tmp_path))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(holder_text)
    return path


def test_a_claim_names_pid_host_boot_and_start_time(tmp_path):
    assert claim(_Job(), str(tmp_path))
    held = claim_holder(claims.claim_path(_Job(), str(tmp_path)))
    assert held == claims.this_holder()
    assert held.pid == os.getpid() and held.host == socket.gethostname()


@linux_proc
def test_claim_of_a_live_process_is_kept(tmp_path, live):
    assert holder_alive(live)
    path = _write(tmp_path, live.line())
    assert not claim(_Job(), str(tmp_path))
    assert claim_holder(path) == live


@linux_proc
def test_claim_whose_pid_now_belongs_to_a_later_process_is_taken_over(tmp_path, live):
    reused = replace(live, started=live.started - 1)  # same pid, another process's start
    assert not holder_alive(reused)
    _write(tmp_path, reused.line())
    assert claim(_Job(), str(tmp_path))
    assert claim_holder(claims.claim_path(_Job(), str(tmp_path))) == claims.this_holder()


@linux_proc
def test_claim_from_an_earlier_boot_is_taken_over_although_its_pid_lives(tmp_path, live):
    earlier = replace(live, boot="00000000-0000-0000-0000-000000000000")
    assert not holder_alive(earlier)
    _write(tmp_path, earlier.line())
    assert claim(_Job(), str(tmp_path))


def test_claim_of_another_host_counts_as_live(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    elsewhere = Holder(dead.pid, socket.gethostname() + "-other", "x", 1)
    assert holder_alive(elsewhere)
    _write(tmp_path, elsewhere.line())
    assert not claim(_Job(), str(tmp_path))


def test_claim_with_only_a_pid_is_judged_by_the_pid(tmp_path, live):
    _write(tmp_path, f"{live.pid}\n")
    assert claim_holder(claims.claim_path(_Job(), str(tmp_path))) == Holder(live.pid)
    assert not claim(_Job(), str(tmp_path))


@pytest.mark.parametrize("text", ["", "abc", "12 host boot notanint"])
def test_unreadable_claim_has_no_holder(tmp_path, text):
    assert claim_holder(_write(tmp_path, text)) is None


def test_release_removes_only_this_processs_claim(tmp_path, live):
    path = _write(tmp_path, live.line())
    claims.release(_Job(), str(tmp_path))
    assert path.exists()
    path.unlink()
    assert claim(_Job(), str(tmp_path))
    claims.release(_Job(), str(tmp_path))
    assert not path.exists()


@linux_proc
def test_claim_of_an_exited_process_not_yet_reaped_is_taken_over(tmp_path):
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        deadline = time.monotonic() + 30
        while claims.pid_alive(zombie.pid):  # exited, left unreaped: a zombie
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert os.path.exists(f"/proc/{zombie.pid}")
        _write(tmp_path, f"{zombie.pid}\n")
        assert claim(_Job(), str(tmp_path))
    finally:
        zombie.wait()


def test_claim_of_another_host_is_dead_once_its_holder_stops_touching_it(tmp_path):
    elsewhere = Holder(12345, socket.gethostname() + "-other", "x", 1)
    path = _write(tmp_path, elsewhere.line())
    assert not claim(_Job(), str(tmp_path))  # fresh: its sweep may be running there
    old = time.time() - claims.STALE_AFTER_S - 1
    os.utime(path, (old, old))
    assert not holder_alive(elsewhere, claims._age(path))
    assert claim(_Job(), str(tmp_path))  # stale: that machine went away
    assert claim_holder(path) == claims.this_holder()


def test_heartbeat_keeps_this_processs_claims_fresh_and_no_other(tmp_path, live):
    mine, theirs = _Job(key="mine-s0"), _Job(key="theirs-s0")
    assert claim(mine, str(tmp_path))
    other = claims.claim_path(theirs, str(tmp_path))
    other.write_text(live.line())
    old = time.time() - 3600
    for path in (claims.claim_path(mine, str(tmp_path)), other):
        os.utime(path, (old, old))
    with claims.Heartbeat([mine, theirs], str(tmp_path), interval=0.05):
        deadline = time.monotonic() + 10
        while claims._age(claims.claim_path(mine, str(tmp_path))) > 60:
            assert time.monotonic() < deadline, "the heartbeat never touched the claim"
            time.sleep(0.02)
    assert claims._age(other) > 3000  # another process's claim is left as it was


def aging_job(job):
    """A sweep job that backdates its own claim, waits, and reports the claim's age."""
    path = claims.claim_path(job, job.setting["cache"])
    old = time.time() - 3600
    os.utime(path, (old, old))
    time.sleep(float(job.setting["wait"]))
    return {"age": float(claims._age(path))}


def test_a_running_sweep_keeps_its_claims_fresh(tmp_path, monkeypatch):
    from pathlib import Path

    from gdc_wrappers.lab.runner.sweep import make_grid, run_sweep

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent))
    monkeypatch.setattr(claims, "HEARTBEAT_S", 0.05)
    cache = tmp_path / "cache"
    jobs = make_grid("test_claims:aging_job", ["a"], [0], fixed={"cache": str(cache), "wait": 1.0})
    (record,) = run_sweep(jobs, cache, backend="serial", progress=False)
    assert record["result"]["age"] < 60  # touched while the job ran, not an hour old
