"""Worker process of :mod:`gdc_envs.safety.bridge`: hosts one environment behind a pipe.

Runs as a script file (``python _worker.py --parent-pid PID``) under any
Python >= 3.10 with numpy; it imports nothing of this project. It reads requests
on stdin and writes replies on stdout; everything the hosted code prints goes
to stderr (file descriptor 1 is pointed at 2 at start).

Wire format, both directions: a frame is a 4-byte big-endian length ``n``,
``n`` bytes of a UTF-8 JSON header, then the raw C-order bytes of every array
that the header lists under ``"arrays"`` (``[dtype, shape]`` pairs, in order).
Inside the header an array appears as ``{"__nd__": k}`` (the k-th listed
array). No pickles cross the pipe, so the two sides may run different Python
and numpy versions.

Requests (``"op"``): ``make`` (``backend``, ``id``, ``kwargs``, ``fast_reset``),
``reset`` (``seed``, ``options``), ``step`` (``action``), ``close``. Every reply
has ``"ok"``; a failed request answers ``{"ok": false, "error": ...,
"traceback": ...}`` and the worker goes on serving.

Backends:

* ``safety_gymnasium``: ``safety_gymnasium.make(id, **kwargs)``; ``step`` returns
  Safety-Gymnasium's 6-tuple, whose cost is sent as ``cost``.
* ``gymnasium``: ``gymnasium.make(id, **kwargs)``; the cost is ``info["cost"]``
  (0 without one).
* ``probe``: a tiny deterministic environment defined here (numpy only) whose
  reset options make the worker crash, hang or fail at a given step, for
  testing the bridge under any interpreter.

Reset cost (``fast_reset``, the default): Safety-Gymnasium rebuilds its world on
every reset, recompiling the MuJoCo model from XML; the XML names a skybox of
six PNG files (~24 MB, ``assets/textures/star_hd.*.png``) that MuJoCo decodes
at each compile, which dominates the reset (1.2-2.3 s). With ``fast_reset`` the
worker hands ``safety_gymnasium.world`` a YAML loader that parses
``configs/assets.yaml`` once and returns copies of it in which only the skybox
texture is replaced by a builtin 32x32 gradient. Textures are used by nothing
but rendering (no physics, no lidar, no observation of the vector tasks), so
observations, rewards and costs stay bit-identical; only camera images differ.
``fast_reset: false`` keeps the stock assets.

Lifetime: the worker exits on EOF on stdin (the parent closed the pipe or
died), and on Linux it asks the kernel for SIGKILL when its parent dies
(``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import copy
import ctypes
import json
import os
import signal
import struct
import sys
import time
import traceback

import numpy as np

_LEN = struct.Struct(">I")


# --------------------------------------------------------------------------- wire


def _encode(obj, arrays):
    """JSON-ready copy of ``obj``; arrays go to ``arrays`` and become references."""
    if isinstance(obj, np.ndarray):
        arrays.append(np.ascontiguousarray(obj))
        return {"__nd__": len(arrays) - 1}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {str(k): _encode(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_encode(v, arrays) for v in obj]
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    return repr(obj)


def _decode(obj, arrays):
    if isinstance(obj, dict):
        if len(obj) == 1 and "__nd__" in obj:
            return arrays[obj["__nd__"]]
        return {k: _decode(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode(v, arrays) for v in obj]
    return obj


def pack(message):
    """One frame for ``message`` (a dict that may hold numpy arrays)."""
    arrays = []
    header = _encode(message, arrays)
    header["arrays"] = [[a.dtype.str, list(a.shape)] for a in arrays]
    raw = json.dumps(header, separators=(",", ":")).encode()
    return b"".join([_LEN.pack(len(raw)), raw, *(a.tobytes() for a in arrays)])


def unpack_header(raw):
    """The header dict and the byte sizes of the arrays that follow it."""
    header = json.loads(raw)
    sizes = [int(np.dtype(d).itemsize * np.prod(s, dtype=np.int64)) for d, s in header["arrays"]]
    return header, sizes


def finish(header, blobs):
    """The message of ``header`` with its arrays rebuilt from ``blobs``."""
    arrays = [
        np.frombuffer(b, dtype=np.dtype(d)).reshape(s)
        for b, (d, s) in zip(blobs, header.pop("arrays"), strict=False)
    ]
    return _decode(header, arrays)


def _read_exact(stream, n):
    chunks = []
    while n:
        chunk = stream.read(n)
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def read_message(stream):
    """The next message from a blocking binary stream; None at EOF."""
    head = _read_exact(stream, _LEN.size)
    if head is None:
        return None
    raw = _read_exact(stream, _LEN.unpack(head)[0])
    if raw is None:
        return None
    header, sizes = unpack_header(raw)
    blobs = []
    for size in sizes:
        blob = _read_exact(stream, size) if size else b""
        if blob is None:
            return None
        blobs.append(bytearray(blob))
    return finish(header, blobs)


# --------------------------------------------------------------------------- spaces


def describe_space(space):
    """A plain description of a Box or Discrete space."""
    name = type(space).__name__
    if name == "Box":
        return {
            "type": "Box",
            "low": np.asarray(space.low),
            "high": np.asarray(space.high),
            "dtype": np.dtype(space.dtype).str,
        }
    if name == "Discrete":
        return {"type": "Discrete", "n": int(space.n), "start": int(getattr(space, "start", 0))}
    raise TypeError(f"the bridge carries Box and Discrete spaces only. Received {space!r}")


# --------------------------------------------------------------------------- backends


def _fast_reset_assets():
    """Make Safety-Gymnasium's world builds load a cached assets config with a small skybox."""
    import safety_gymnasium.world as world
    import yaml

    cache = {}

    def load(stream, Loader=yaml.FullLoader):
        key = getattr(stream, "name", None)
        if key is None or key not in cache:
            config = yaml.load(stream, Loader=Loader)
            textures = config.get("textures", {}) if isinstance(config, dict) else {}
            if "skybox" in textures:
                textures["skybox"] = {
                    "@type": "skybox",
                    "@builtin": "gradient",
                    "@rgb1": "0.4 0.6 0.8",
                    "@rgb2": "0 0 0",
                    "@width": "32",
                    "@height": "32",
                }
            if key is None:
                return config
            cache[key] = config
        return copy.deepcopy(cache[key])

    shim = type(sys)("yaml_with_small_skybox")
    shim.load = load
    shim.FullLoader = yaml.FullLoader
    world.yaml = shim


class SafetyGymnasiumBackend:
    def __init__(self, env_id, kwargs, fast_reset=True):
        import safety_gymnasium

        if fast_reset:
            _fast_reset_assets()
        self.env = safety_gymnasium.make(env_id, **kwargs)
        self.versions = {"safety_gymnasium": safety_gymnasium.__version__}

    def step(self, action):
        obs, reward, cost, terminated, truncated, info = self.env.step(action)
        return obs, reward, cost, terminated, truncated, info


class GymnasiumBackend:
    def __init__(self, env_id, kwargs, fast_reset=True):
        import gymnasium

        self.env = gymnasium.make(env_id, **kwargs)
        self.versions = {"gymnasium": gymnasium.__version__}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, info.get("cost", 0.0), terminated, truncated, info


class _ProbeBox:
    def __init__(self, low, high, shape, dtype):
        self.dtype = np.dtype(dtype)
        self.low = np.full(shape, low, dtype=self.dtype)
        self.high = np.full(shape, high, dtype=self.dtype)


_ProbeBox.__name__ = "Box"


class ProbeEnv:
    """A numpy-only test environment: a 3-D observation driven by a 2-D action.

    ``obs = tanh(state)``, ``state += 0.1 * [a0, a1, a0 * a1] + noise``,
    ``reward = -|a|^2``, ``cost = float(a0 > 0.5)``; the episode terminates
    after ``horizon`` steps. Reset options (JSON): ``crash_at`` (the worker
    writes a line to stderr and exits with code 3 at that step), ``hang_at`` with
    ``seconds`` (it sleeps), ``raise_at`` (the step raises ``ValueError``).
    """

    def __init__(self, horizon=50):
        self.observation_space = _ProbeBox(-1.0, 1.0, (3,), np.float64)
        self.action_space = _ProbeBox(-1.0, 1.0, (2,), np.float32)
        self.horizon = int(horizon)
        self.rng = np.random.default_rng()
        self.options = {}
        self.state = np.zeros(3)
        self.t = 0

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.options = dict(options or {})
        self.state = self.rng.uniform(-0.5, 0.5, 3)
        self.t = 0
        return np.tanh(self.state), {"t": 0, "pid": os.getpid()}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,). Received shape {a.shape}")
        self.t += 1
        opts = self.options
        if opts.get("crash_at") == self.t:
            sys.stderr.write(f"probe: crashing on purpose at step {self.t}\n")
            sys.stderr.flush()
            os._exit(3)
        if opts.get("hang_at") == self.t:
            time.sleep(float(opts.get("seconds", 60)))
        if opts.get("raise_at") == self.t:
            raise ValueError(f"probe: failing on purpose at step {self.t}")
        self.state = self.state + 0.1 * np.array([a[0], a[1], a[0] * a[1]])
        self.state += 0.01 * self.rng.standard_normal(3)
        info = {"t": self.t, "state": self.state.copy(), "tag": np.float32(0.5)}
        return np.tanh(self.state), -float(a @ a), self.t >= self.horizon, False, info


class ProbeBackend:
    def __init__(self, env_id, kwargs, fast_reset=True):
        self.env = ProbeEnv(**kwargs)
        self.versions = {"numpy": np.__version__}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, float(action[0] > 0.5), terminated, truncated, info


BACKENDS = {
    "safety_gymnasium": SafetyGymnasiumBackend,
    "gymnasium": GymnasiumBackend,
    "probe": ProbeBackend,
}


# --------------------------------------------------------------------------- serving


def _handle(backend, request):
    op = request.get("op")
    if op == "make":
        cls = BACKENDS.get(request["backend"])
        if cls is None:
            raise ValueError(
                f"backend must be one of {sorted(BACKENDS)}. Received {request['backend']!r}"
            )
        backend = cls(request["id"], request.get("kwargs") or {}, request.get("fast_reset", True))
        env = backend.env
        spec = getattr(env, "spec", None)
        reply = {
            "ok": True,
            "observation_space": describe_space(env.observation_space),
            "action_space": describe_space(env.action_space),
            "max_episode_steps": getattr(spec, "max_episode_steps", None),
            "versions": {
                "python": sys.version.split()[0],
                "numpy": np.__version__,
                **backend.versions,
            },
        }
        return backend, reply
    if backend is None:
        raise RuntimeError(f"the first request must be 'make'. Received {op!r}")
    if op == "reset":
        obs, info = backend.env.reset(seed=request.get("seed"), options=request.get("options"))
        return backend, {"ok": True, "obs": np.asarray(obs), "info": info}
    if op == "step":
        obs, reward, cost, terminated, truncated, info = backend.step(request["action"])
        return backend, {
            "ok": True,
            "obs": np.asarray(obs),
            "reward": float(reward),
            "cost": float(cost),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "info": info,
        }
    raise ValueError(f"op must be make, reset, step or close. Received {op!r}")


def _die_with_parent(parent_pid):
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(0)  # the parent died before the request above took effect


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    parent_pid = int(argv[argv.index("--parent-pid") + 1]) if "--parent-pid" in argv else None
    _die_with_parent(parent_pid)
    requests = os.fdopen(os.dup(0), "rb", buffering=0)
    replies = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)  # whatever the hosted code prints goes to stderr
    sys.stdout = sys.stderr
    backend = None
    while True:
        request = read_message(requests)
        if request is None or request.get("op") == "close":
            break
        try:
            backend, reply = _handle(backend, request)
        except Exception as err:  # reported to the parent, which raises it
            reply = {
                "ok": False,
                "error": f"{type(err).__name__}: {err}",
                "traceback": traceback.format_exc(),
            }
        try:
            frame = pack(reply)
        except Exception as err:
            frame = pack({"ok": False, "error": f"reply not encodable: {err}", "traceback": ""})
        view = memoryview(frame)
        while view:
            view = view[replies.write(view) :]
    if backend is not None:
        try:
            backend.env.close()
        except Exception:
            traceback.print_exc()


if __name__ == "__main__":
    main()
