"""Safety-Gymnasium's goal tasks as Gymnasium 1.x environments, through a worker process.

Safety-Gymnasium 1.0.0 runs on Python 3.10 only, so :class:`SafetyGymnasiumEnv`
starts ``_worker.py`` (beside this file) under a Python 3.10 interpreter that
has it installed (:func:`gdc_envs.safety.setup.resolve_python`) and talks to
it over the worker's stdin and stdout: length-prefixed JSON headers followed by
raw array bytes with their dtype and shape (no pickles, so the numpy versions
on the two sides do not matter; see :mod:`gdc_envs.safety._worker`).

Lifetime and failures: every read from the worker has a timeout; a worker that
exits (or crashes) raises :class:`SafetyWorkerError` naming its exit code and
its last stderr lines, one that does not answer in time is killed and raises
the same error: never a hang. ``close()`` (also called on garbage collection
and at interpreter exit) asks the worker to exit and reaps it. The worker
exits by itself when its stdin closes, and on Linux when the parent dies.
"""

from __future__ import annotations

import atexit
import collections
import math
import os
import select
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from . import _worker as wire
from .setup import resolve_python

__all__ = ["WORKER_PATH", "SafetyGymnasiumEnv", "SafetyWorkerError", "WorkerProcess"]

#: The worker script (stdlib + numpy; it imports nothing of this project).
WORKER_PATH = Path(__file__).with_name("_worker.py")

_STDERR_LINES = 20
_LIVE: weakref.WeakSet[WorkerProcess] = weakref.WeakSet()


class SafetyWorkerError(RuntimeError):
    """The worker process failed: it exited, timed out, or reported an error."""


def _positive(name: str, value: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{name} must be a finite number of seconds > 0. Received {value!r}")
    return float(value)


class WorkerProcess:
    """One worker process and the framed request/reply protocol to it.

    Args:
        python: the interpreter that runs ``_worker.py``.
        timeout: seconds to wait for each reply (:meth:`request` can override it).
    """

    def __init__(self, python: str, timeout: float = 60.0) -> None:
        self.python = str(python)
        self.timeout = _positive("timeout", timeout)
        self._owner = os.getpid()
        self._stderr: collections.deque[str] = collections.deque(maxlen=_STDERR_LINES)
        self._buffer = bytearray()
        self._failure: str | None = None
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        try:
            self.proc = subprocess.Popen(
                [self.python, str(WORKER_PATH), "--parent-pid", str(os.getpid())],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                bufsize=0,
                env=env,
                start_new_session=True,  # Ctrl-C reaches the parent, which closes the worker
            )
        except OSError as err:
            raise SafetyWorkerError(f"cannot start the worker with {self.python!r}: {err}") from err
        self._drain = threading.Thread(target=self._read_stderr, daemon=True)
        self._drain.start()
        _LIVE.add(self)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def alive(self) -> bool:
        return self._failure is None and self.proc.poll() is None

    def _read_stderr(self) -> None:
        stream = self.proc.stderr
        if stream is None:
            return
        for line in iter(stream.readline, b""):
            self._stderr.append(line.decode(errors="replace").rstrip())

    def stderr_tail(self) -> str:
        """The worker's last stderr lines."""
        return "\n".join(self._stderr)

    def _fail(self, what: str) -> SafetyWorkerError:
        """Stop the worker (if still running) and build the error that says why."""
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            code = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            code = None
        self._drain.join(timeout=2)
        tail = self.stderr_tail() or "(nothing)"
        self._failure = (
            f"Safety-Gymnasium worker (pid {self.proc.pid}, {self.python}) {what}; exit code "
            f"{code}. Its last stderr lines:\n{tail}"
        )
        self._close_pipes()
        return SafetyWorkerError(self._failure)

    def _send(self, message: dict[str, Any]) -> None:
        frame = memoryview(wire.pack(message))
        fd = self.proc.stdin.fileno()  # type: ignore[union-attr]
        try:
            while frame:
                frame = frame[os.write(fd, frame) :]
        except (BrokenPipeError, OSError) as err:
            raise self._fail(f"exited before the request {message.get('op')!r} ({err})") from None

    def _read(self, n: int, deadline: float, op: str) -> bytearray:
        fd = self.proc.stdout.fileno()  # type: ignore[union-attr]
        while len(self._buffer) < n:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._fail(f"did not answer {op!r} in time and was stopped")
            ready, _, _ = select.select([fd], [], [], remaining)
            if not ready:
                continue
            chunk = os.read(fd, max(1 << 16, n - len(self._buffer)))
            if not chunk:
                raise self._fail(f"exited while answering {op!r}")
            self._buffer += chunk
        out = self._buffer[:n]
        del self._buffer[:n]
        return out

    def request(self, message: dict[str, Any], timeout: float | None = None) -> dict[str, Any]:
        """Send one request and return the worker's reply (a dict with numpy arrays)."""
        if os.getpid() != self._owner:
            raise SafetyWorkerError("this worker belongs to another process (the env was forked)")
        if self._failure is not None:
            raise SafetyWorkerError(self._failure)
        if self.proc.poll() is not None and self.proc.stdin is None:
            raise SafetyWorkerError("the worker was closed")
        op = str(message.get("op"))
        self._send(message)
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        (length,) = wire._LEN.unpack(self._read(wire._LEN.size, deadline, op))
        header, sizes = wire.unpack_header(bytes(self._read(length, deadline, op)))
        blobs = [self._read(size, deadline, op) for size in sizes]
        reply = wire.finish(header, blobs)
        if not reply.get("ok"):
            raise SafetyWorkerError(
                f"the worker failed on {op!r}: {reply.get('error')}\n{reply.get('traceback', '')}".rstrip()
            )
        return reply

    def _close_pipes(self) -> None:
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                try:
                    stream.close()
                except OSError:
                    pass
        self.proc.stdin = None

    def close(self, timeout: float = 5.0) -> int | None:
        """Ask the worker to exit, wait for it (kill it after ``timeout`` s); its exit code."""
        if os.getpid() != self._owner:
            return None
        if self.proc.poll() is None and self.proc.stdin is not None and self._failure is None:
            try:
                self._send({"op": "close"})
            except SafetyWorkerError:
                pass
        self._close_pipes()
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        self._drain.join(timeout=2)
        if self.proc.stderr is not None:
            self.proc.stderr.close()
        _LIVE.discard(self)
        return code


@atexit.register
def _close_all() -> None:
    for worker in list(_LIVE):
        try:
            worker.close(timeout=2.0)
        except Exception:  # interpreter shutdown: best effort
            pass


def _space(description: dict[str, Any]) -> spaces.Space:
    kind = description.get("type")
    if kind == "Box":
        low, high = description["low"], description["high"]
        return spaces.Box(low=low, high=high, shape=low.shape, dtype=np.dtype(description["dtype"]))
    if kind == "Discrete":
        return spaces.Discrete(description["n"], start=description.get("start", 0))
    raise SafetyWorkerError(f"the worker sent an unsupported space: {description!r}")


class SafetyGymnasiumEnv(gym.Env[NDArray[np.float64], NDArray[np.float64]]):
    """A Safety-Gymnasium 1.0.0 task, run in a Python 3.10 worker, as a Gymnasium 1.x env.

    ## Description

    ``SafetyPointGoal1-v0`` and ``SafetyCarGoal1-v0`` (registered by
    :func:`gdc_envs.safety.register_safety_envs`) are Safety-Gymnasium's own
    tasks: a Point (or Car) robot must reach a goal while eight hazard regions
    cost it when it is inside them. The task runs, unchanged, in a worker
    process (see the module docstring); its spaces, episode length and seeded
    rollouts are those of ``safety_gymnasium.make(task)`` in-process.

    ## Action Space

    Safety-Gymnasium's: ``Box(-1, 1, (2,), float64)`` for Point and Car. The
    action is sent as an array of that dtype; a wrong shape raises ``ValueError``.

    ## Observation Space

    Safety-Gymnasium's flattened vector: 60 entries for PointGoal1, 72 for
    CarGoal1 (accelerometer, velocimeter, gyro, magnetometer, goal and hazard
    lidars).

    ## Rewards

    Safety-Gymnasium's: progress toward the goal plus a bonus when it is reached.

    ## Cost

    ``info["cost"]`` (``numpy.float64``) is the sixth element of
    Safety-Gymnasium's ``step``: for the Goal1 tasks 1.0 while the agent is
    within 0.2 (in the plane) of any of the eight hazards, else 0.0. Safety-
    Gymnasium's own info entries (``cost_hazards``, ``cost_sum``, ...) are kept.

    ## Episode End

    Safety-Gymnasium's: the Goal tasks do not terminate (a reached goal is
    moved); truncation after 1000 steps.

    ## Arguments

    ``task`` (a Safety-Gymnasium id), ``python`` (the worker interpreter;
    default :func:`~gdc_envs.safety.setup.resolve_python`: ``GDC_SAFETY_PYTHON``,
    else the virtual environment that ``gdc setup safety-gymnasium`` makes),
    ``backend`` (``"safety_gymnasium"``; ``"gymnasium"`` and ``"probe"`` host a
    plain Gymnasium env or the worker's test env, under ``sys.executable`` unless
    ``python`` is given), ``fast_reset`` (True: the render-only skybox change
    that cuts a reset from ~1.5 s to a few tens of ms), ``timeout`` (seconds
    per reply, default 60), ``startup_timeout`` (seconds for the worker to
    import and build the task, default 300), ``env_kwargs`` (passed to the
    task's ``make``).

    With no interpreter set up, construction fails at once with a
    :class:`~gdc_envs.safety.setup.SafetyGymnasiumUnavailable` whose one-line
    message says how to set it up.

    ## Version History

    * v0: Safety-Gymnasium 1.0.0's ``v0`` tasks.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: str,
        *,
        python: str | os.PathLike[str] | None = None,
        backend: str = "safety_gymnasium",
        fast_reset: bool = True,
        timeout: float = 60.0,
        startup_timeout: float = 300.0,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(task, str) or not task:
            raise ValueError(f"task must be a non-empty environment id. Received {task!r}")
        if backend not in wire.BACKENDS:
            raise ValueError(
                f"backend must be one of {sorted(wire.BACKENDS)}. Received {backend!r}"
            )
        if env_kwargs is not None and not isinstance(env_kwargs, dict):
            raise ValueError(f"env_kwargs must be a dict or None. Received {env_kwargs!r}")
        startup_timeout = _positive("startup_timeout", startup_timeout)
        if backend == "safety_gymnasium":
            interpreter = resolve_python(python)
        else:
            interpreter = str(python) if python is not None else sys.executable
        self.task = task
        self.backend = backend
        self._worker: WorkerProcess | None = None
        self._worker = WorkerProcess(interpreter, timeout=timeout)
        try:
            reply = self._worker.request(
                {
                    "op": "make",
                    "backend": backend,
                    "id": task,
                    "kwargs": env_kwargs or {},
                    "fast_reset": bool(fast_reset),
                },
                timeout=startup_timeout,
            )
        except BaseException:
            self._worker.close()
            raise
        self.observation_space = _space(reply["observation_space"])
        self.action_space = _space(reply["action_space"])
        self.worker_max_episode_steps: int | None = reply.get("max_episode_steps")
        self.worker_versions: dict[str, str] = reply.get("versions", {})

    @property
    def worker(self) -> WorkerProcess:
        if self._worker is None:
            raise SafetyWorkerError("the environment was not started")
        return self._worker

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        reply = self.worker.request({"op": "reset", "seed": seed, "options": options})
        return reply["obs"], reply["info"]

    def step(self, action: Any) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        space = self.action_space
        a = np.asarray(action, dtype=space.dtype)
        if isinstance(space, spaces.Box) and a.shape != space.shape:
            raise ValueError(f"action must have shape {space.shape}. Received shape {a.shape}")
        reply = self.worker.request({"op": "step", "action": a})
        info = reply["info"]
        info["cost"] = np.float64(reply["cost"])
        return reply["obs"], reply["reward"], reply["terminated"], reply["truncated"], info

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
        super().close()

    def __del__(self) -> None:
        worker = getattr(self, "_worker", None)
        if worker is not None:
            try:
                worker.close(timeout=1.0)
            except Exception:
                pass
