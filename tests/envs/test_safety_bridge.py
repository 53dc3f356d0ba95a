"""The Safety-Gymnasium bridge: the pipe protocol, the worker's lifetime, and parity.

The protocol tests run a worker under the current interpreter (its ``probe``
and ``gymnasium`` backends). The tests marked by ``needs_safety_python`` run
the real Safety-Gymnasium in a Python 3.10 worker (``GDC_SAFETY_PYTHON`` or the
virtual environment of ``setup_safety_gymnasium``) and skip when there is none.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gdc_envs  # noqa: F401  (registers the ids)
from gdc_envs.safety import _worker as wire
from gdc_envs.safety.bridge import SafetyGymnasiumEnv, SafetyWorkerError, WorkerProcess
from gdc_envs.safety.setup import SafetyGymnasiumUnavailable, resolve_python

INPROCESS = Path(__file__).parent / "data" / "safety_inprocess.py"


def _exited(pid: int) -> bool:
    """True once ``pid`` is gone or a zombie."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    state = next(line for line in status.splitlines() if line.startswith("State:"))
    return "Z" in state.split()[1]


def _wait_exited(pid: int, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if _exited(pid):
            return True
        time.sleep(0.05)
    return False


# --------------------------------------------------------------------------- wire format


def test_frames_round_trip_arrays_and_plain_values() -> None:
    message = {
        "op": "step",
        "f64": np.array([[1.5, -np.inf], [np.nan, 1e-300]]),
        "f32": np.arange(5, dtype=np.float32),
        "i64": np.array([-(2**62), 3], dtype=np.int64),
        "u8": np.zeros((2, 0, 3), dtype=np.uint8),
        "b": np.array([True, False]),
        "scalar": np.float64(0.1) + np.float64(0.2),
        "nested": {"x": [1, 2.5, None, "s", np.int32(7)], "arr": np.ones(1)},
        "inf": math.inf,
    }
    frame = wire.pack(message)
    (length,) = wire._LEN.unpack(frame[:4])
    header, sizes = wire.unpack_header(frame[4 : 4 + length])
    assert b"pickle" not in frame and b"\x80\x04" not in frame[: 4 + length]
    blobs, pos = [], 4 + length
    for size in sizes:
        blobs.append(bytearray(frame[pos : pos + size]))
        pos += size
    assert pos == len(frame)
    out = wire.finish(header, blobs)
    for key in ("f64", "f32", "i64", "u8", "b"):
        assert out[key].dtype == message[key].dtype and out[key].shape == message[key].shape
        np.testing.assert_array_equal(out[key], message[key])
        assert out[key].flags.writeable
    assert out["scalar"] == 0.1 + 0.2  # floats travel exactly
    assert out["nested"]["x"] == [1, 2.5, None, "s", 7]
    assert out["inf"] == math.inf


# --------------------------------------------------------------------------- protocol


def test_probe_env_matches_in_process_and_passes_check_env() -> None:
    env = SafetyGymnasiumEnv("probe", backend="probe")
    local = wire.ProbeEnv()
    assert env.observation_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float64)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    obs, info = env.reset(seed=11)
    local_obs, _ = local.reset(seed=11)
    np.testing.assert_array_equal(obs, local_obs)
    assert info["pid"] == env.worker.pid != os.getpid()
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        lo, lr, lt, ltr, linfo = local.step(a)
        np.testing.assert_array_equal(obs, lo)
        assert (reward, terminated, truncated) == (lr, lt, ltr)
        np.testing.assert_array_equal(info["state"], linfo["state"])
        assert type(info["cost"]) is np.float64 and info["cost"] == float(a[0] > 0.5)
        if terminated:
            break
    assert terminated and info["t"] == 50
    with pytest.raises(ValueError, match=r"Received shape \(3,\)"):
        env.step(np.zeros(3))
    check_env(env, skip_render_check=True)
    env.close()


def test_gymnasium_backend_hosts_pendulum_bit_identically() -> None:
    env = SafetyGymnasiumEnv("Pendulum-v1", backend="gymnasium")
    local = gym.make("Pendulum-v1")
    assert env.observation_space == local.observation_space
    assert env.action_space == local.action_space
    np.testing.assert_array_equal(env.reset(seed=4)[0], local.reset(seed=4)[0])
    for a in np.linspace(-2, 2, 25, dtype=np.float32):
        o1, r1, *_ = env.step(np.array([a]))
        o2, r2, *_ = local.step(np.array([a]))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    check_env(env, skip_render_check=True)
    env.close()


def test_a_crashed_worker_raises_with_its_stderr_never_hangs() -> None:
    env = SafetyGymnasiumEnv("probe", backend="probe", timeout=20)
    env.reset(seed=0, options={"crash_at": 3})
    env.step(np.zeros(2))
    env.step(np.zeros(2))
    start = time.monotonic()
    with pytest.raises(SafetyWorkerError) as err:
        env.step(np.zeros(2))
    assert time.monotonic() - start < 10
    message = str(err.value)
    assert "exit code 3" in message and "crashing on purpose at step 3" in message
    assert env.worker.proc.poll() == 3  # reaped
    with pytest.raises(SafetyWorkerError, match="exit code 3"):
        env.reset()
    env.close()


def test_a_silent_worker_times_out_and_is_stopped() -> None:
    env = SafetyGymnasiumEnv("probe", backend="probe", timeout=1.0)
    env.reset(seed=0, options={"hang_at": 1, "seconds": 60})
    start = time.monotonic()
    with pytest.raises(SafetyWorkerError, match="did not answer 'step' in time"):
        env.step(np.zeros(2))
    assert time.monotonic() - start < 8
    assert _wait_exited(env.worker.pid, 5)
    env.close()


def test_an_error_in_the_env_is_reported_and_the_worker_goes_on() -> None:
    env = SafetyGymnasiumEnv("probe", backend="probe")
    env.reset(seed=0, options={"raise_at": 2})
    env.step(np.zeros(2))
    with pytest.raises(SafetyWorkerError, match="ValueError: probe: failing on purpose at step 2"):
        env.step(np.zeros(2))
    assert env.worker.alive
    env.step(np.zeros(2))
    with pytest.raises(SafetyWorkerError, match="backend must be one of"):
        WorkerProcess(sys.executable).request({"op": "make", "backend": "nope", "id": "x"})
    env.close()


def test_close_and_garbage_collection_reap_the_worker() -> None:
    env = SafetyGymnasiumEnv("probe", backend="probe")
    proc = env.worker.proc
    env.close()
    assert proc.returncode == 0
    env.close()  # idempotent
    with pytest.raises(SafetyWorkerError):
        env.reset()
    env = SafetyGymnasiumEnv("probe", backend="probe")
    proc = env.worker.proc
    del env
    gc.collect()
    assert proc.poll() is not None


def test_the_worker_exits_on_eof_and_with_its_parent() -> None:
    worker = WorkerProcess(sys.executable)
    worker.request({"op": "make", "backend": "probe", "id": "probe"})
    worker.proc.stdin.close()  # EOF on its stdin
    assert worker.proc.wait(timeout=10) == 0
    worker.close()
    # A parent that is killed outright (no close, no atexit).
    code = textwrap.dedent(
        """
        import sys, time
        from gdc_envs.safety.bridge import SafetyGymnasiumEnv
        env = SafetyGymnasiumEnv("probe", backend="probe")
        print(env.worker.pid, flush=True)
        time.sleep(60)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(parent.stdout.readline())
        assert not _exited(pid)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        assert _wait_exited(pid, 10)
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.stdout.close()


def test_without_an_interpreter_make_fails_at_once_with_one_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("GDC_SAFETY_PYTHON", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    start = time.monotonic()
    with pytest.raises(SafetyGymnasiumUnavailable) as err:
        gym.make("SafetyPointGoal1-v0")
    assert time.monotonic() - start < 2
    message = str(err.value)
    assert "\n" not in message and "gdc setup safety-gymnasium" in message
    assert str(tmp_path) in message
    monkeypatch.setenv("GDC_SAFETY_PYTHON", str(tmp_path / "missing-python"))
    with pytest.raises(SafetyGymnasiumUnavailable, match="GDC_SAFETY_PYTHON names no executable"):
        gym.make("SafetyCarGoal1-v0")


def test_arguments_are_validated() -> None:
    with pytest.raises(ValueError, match="Received 'nope'"):
        SafetyGymnasiumEnv("probe", backend="nope")
    with pytest.raises(ValueError, match="Received 0"):
        SafetyGymnasiumEnv("probe", backend="probe", timeout=0)
    with pytest.raises(ValueError, match="Received ''"):
        SafetyGymnasiumEnv("", backend="probe")


# --------------------------------------------------------------------------- real Safety-Gymnasium


def _safety_python() -> str | None:
    try:
        python = resolve_python()
    except SafetyGymnasiumUnavailable:
        return None
    return python if os.path.exists(python) else None


SAFETY_PYTHON = _safety_python()
needs_safety_python = pytest.mark.skipif(
    SAFETY_PYTHON is None,
    reason="no Safety-Gymnasium interpreter (set GDC_SAFETY_PYTHON or run "
    "gdc_envs.safety.setup.setup_safety_gymnasium())",
)
GOAL_TASKS = {"SafetyPointGoal1-v0": 60, "SafetyCarGoal1-v0": 72}
EPISODES = "0:120,1:120,none:60"


@needs_safety_python
@pytest.mark.parametrize("task", sorted(GOAL_TASKS))
def test_bridged_goal_task_is_bit_identical_to_stock_in_process(task: str, tmp_path: Path) -> None:
    """Spaces and a seeded rollout (with the render-only reset change) equal stock Safety-Gymnasium."""
    n = sum(int(item.split(":")[1]) for item in EPISODES.split(","))
    # Mostly forward driving, so that the robot runs into hazards (cost 1) too.
    actions = np.clip(0.8 + 0.4 * np.random.default_rng(1).uniform(-1, 1, size=(n, 2)), -1, 1)
    np.save(tmp_path / "actions.npy", actions)
    stock = subprocess.Popen(
        [SAFETY_PYTHON, str(INPROCESS), "rollout", task, str(tmp_path / "actions.npy"),
         str(tmp_path / "stock.npz"), "--episodes", EPISODES],
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
        stderr=subprocess.PIPE,
    )  # fmt: skip
    env = gym.make(task)
    assert env.spec.max_episode_steps == 1000
    assert env.observation_space.shape == (GOAL_TASKS[task],)
    rec: dict[str, list] = {k: [] for k in ("obs", "reward", "cost", "terminated", "truncated")}
    reset_obs, k = [], 0
    for item in EPISODES.split(","):
        seed_text, steps = item.split(":")
        obs, _ = env.reset(seed=None if seed_text == "none" else int(seed_text))
        reset_obs.append(obs)
        for _ in range(int(steps)):
            obs, reward, terminated, truncated, info = env.step(actions[k])
            k += 1
            for name, value in zip(
                rec, (obs, reward, info["cost"], terminated, truncated), strict=False
            ):
                rec[name].append(value)
    env.close()
    _, err = stock.communicate(timeout=120)
    assert stock.returncode == 0, err.decode()[-2000:]
    ref = np.load(tmp_path / "stock.npz", allow_pickle=False)
    assert env.observation_space == gym.spaces.Box(
        ref["obs_low"], ref["obs_high"], dtype=np.dtype(str(ref["obs_dtype"]))
    )
    assert env.action_space == gym.spaces.Box(
        ref["act_low"], ref["act_high"], dtype=np.dtype(str(ref["act_dtype"]))
    )
    assert int(ref["max_episode_steps"]) == 1000
    np.testing.assert_array_equal(np.asarray(reset_obs), ref["reset_obs"])
    for name, values in rec.items():
        np.testing.assert_array_equal(np.asarray(values), ref[name], err_msg=name)
    assert 0 < ref["cost"].sum() < len(ref["cost"])


@needs_safety_python
@pytest.mark.parametrize("task", sorted(GOAL_TASKS))
def test_goal_tasks_pass_check_env(task: str) -> None:
    env = gym.make(task)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@needs_safety_python
def test_goal_episode_lasts_1000_steps_and_resets_are_fast() -> None:
    env = gym.make("SafetyPointGoal1-v0")
    times = []
    for seed in range(3):
        start = time.perf_counter()
        env.reset(seed=seed)
        times.append(time.perf_counter() - start)
    assert sorted(times)[1] < 0.3, times
    t = 0
    while True:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        t += 1
        assert not terminated
        if truncated:
            break
    assert t == 1000
    env.close()
