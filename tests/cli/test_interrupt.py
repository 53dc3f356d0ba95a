"""Ctrl-C in the commands that run jobs: workers stop within seconds, finished runs are kept."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.2)


def _finished(folder: Path) -> list[str]:
    """Result files (atomic writes in progress are dot-files and are not results)."""
    return sorted(p.name for p in folder.glob("*.json") if not p.name.startswith("."))


def _interrupt_after_first_result(cmd: list[str], results: Path) -> tuple[int, float]:
    """Start ``cmd``, send SIGINT to it (not its workers) once a result file lands."""
    # A background shell starts its jobs with SIGINT ignored; give the command the
    # default disposition a terminal's Ctrl-C would meet.
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        _wait_for(lambda: bool(_finished(results)), 240, f"a first result in {results}")
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
        return rc, time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()


def test_compare_interrupted_stops_quickly_keeps_runs_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = [sys.executable, "-m", "gdc_wrappers.cli", "compare", "--variants", "sac"]
    args += ["--seeds", "0-11", "--steps", "300", "--eval-episodes", "1", "--eval-risks"]
    args += ["none", "--jobs", "2", "--no-plot", "--out", str(out)]
    runs = out / "runs" / "compare"
    rc, seconds = _interrupt_after_first_result(args, runs)
    assert rc == 130 and seconds < 20
    done = _finished(runs)
    assert 1 <= len(done) < 12
    report = json.loads((out / "compare.json").read_text())
    assert report["partial"] is True and len(report["runs"]) == len(done)
    time.sleep(3)  # the workers are gone: no run finishes after the command returned
    assert _finished(runs) == done
    assert not list(runs.glob("*.claim"))
    assert not list(runs.glob(".*"))  # a stopped worker leaves no half-written file
    # The same command resumes: the finished runs are read, the others run.
    finished = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert finished.returncode == 0, finished.stderr[-2000:]
    report = json.loads((out / "compare.json").read_text())
    assert report["partial"] is False and report["n_cached_runs"] == len(done)
    assert len(report["runs"]) == 12


def test_sweep_interrupted_keeps_finished_jobs(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    args = [sys.executable, "-m", "gdc_wrappers.cli", "sweep", "--experiment", "scripted"]
    args += ["--seeds", "0-39", "--set", "episodes=40", "--cache", str(cache), "--jobs", "2"]
    args += ["--no-progress"]
    rc, seconds = _interrupt_after_first_result(args, cache / "scripted")
    assert rc == 130 and seconds < 20
    done = _finished(cache / "scripted")
    time.sleep(3)
    assert _finished(cache / "scripted") == done
    assert not list((cache / "scripted").glob(".*"))
    assert 1 <= len(done) < 80 and not list((cache / "scripted").glob("*.claim"))
    for name in done:
        assert "result" in json.loads((cache / "scripted" / name).read_text())
