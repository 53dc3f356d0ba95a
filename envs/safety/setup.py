"""The Python 3.10 interpreter that runs Safety-Gymnasium for :mod:`gdc_envs.safety.bridge`.

Safety-Gymnasium 1.0.0 (its last release) installs and imports on Python 3.10
only (it pins ``gymnasium==0.28.1``, ``mujoco==2.3.3``, ``pygame==2.1.0``).
:func:`setup_safety_gymnasium` makes a virtual environment for it under the
user's cache; :func:`resolve_python` finds the interpreter the bridge uses:

1. the ``python`` argument, if given;
2. the ``GDC_SAFETY_PYTHON`` environment variable (a Python 3.10 with
   ``safety-gymnasium==1.0.0`` installed);
3. the virtual environment :func:`setup_safety_gymnasium` made,
   ``$XDG_CACHE_HOME/gdc/safety-gymnasium-1.0.0`` (``~/.cache/...`` without
   ``XDG_CACHE_HOME``).

This module uses the standard library only.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = [
    "ENV_VAR",
    "SAFETY_GYMNASIUM_REQUIREMENT",
    "SafetyGymnasiumUnavailable",
    "default_venv_dir",
    "find_python310",
    "resolve_python",
    "setup_safety_gymnasium",
]

#: Environment variable naming the worker interpreter.
ENV_VAR = "GDC_SAFETY_PYTHON"
#: What the virtual environment installs.
SAFETY_GYMNASIUM_REQUIREMENT = "safety-gymnasium==1.0.0"

SETUP_HINT = (
    "run `gdc setup safety-gymnasium` (or `python -c 'from gdc_envs.safety.setup import "
    f"setup_safety_gymnasium; setup_safety_gymnasium()'`), or set {ENV_VAR} to a Python 3.10 "
    f"with {SAFETY_GYMNASIUM_REQUIREMENT} installed"
)


class SafetyGymnasiumUnavailable(RuntimeError):
    """No interpreter that can run Safety-Gymnasium was found."""


def default_venv_dir() -> Path:
    """Where :func:`setup_safety_gymnasium` puts the virtual environment."""
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(cache) / "gdc" / "safety-gymnasium-1.0.0"


def _venv_python(venv: Path) -> Path:
    if os.name == "nt":
        return venv / "Scripts" / "python.exe"
    return venv / "bin" / "python"


def find_python310() -> str | None:
    """A ``python3.10`` on PATH, else the newest pyenv 3.10; None if there is none."""
    found = shutil.which("python3.10")
    if found and _python_version(found) == (3, 10):
        return found
    pattern = os.path.join(
        os.path.expanduser("~"), ".pyenv", "versions", "3.10*", "bin", "python3.10"
    )
    candidates = sorted(glob.glob(pattern), key=_version_key)
    for candidate in reversed(candidates):
        if _python_version(candidate) == (3, 10):
            return candidate
    return None


def _version_key(path: str) -> tuple[int, ...]:
    name = Path(path).parents[1].name  # e.g. 3.10.13
    return tuple(int(p) if p.isdigit() else -1 for p in name.split("."))


def _probe(python: str, code: str, timeout: float) -> str | None:
    """Stdout of ``python -I -c code``, or ``None`` if it cannot run, fails or times out.

    ``-I`` and a neutral cwd: a project checkout in the cwd (its ``*.egg-info`` names this
    project's ``gymnasium.envs`` entry point) must not reach gymnasium 0.28's plugin
    loader in the worker interpreter.
    """
    try:
        out = subprocess.run(
            [python, "-I", "-c", code],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=tempfile.gettempdir(),
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout if out.returncode == 0 else None


def _python_version(python: str) -> tuple[int, int] | None:
    out = _probe(python, "import sys; print(sys.version_info[0], sys.version_info[1])", 30)
    parts = (out or "").split()
    if len(parts) != 2:
        return None
    return int(parts[0]), int(parts[1])


def _has_safety_gymnasium(python: str) -> bool:
    out = _probe(python, "import safety_gymnasium; print(safety_gymnasium.__version__)", 120)
    return out is not None and out.strip().endswith("1.0.0")


def resolve_python(python: str | os.PathLike[str] | None = None) -> str:
    """The worker interpreter (argument, ``GDC_SAFETY_PYTHON``, cache venv, in that order).

    Raises:
        SafetyGymnasiumUnavailable: if none is set up (the one-line message says how).
    """
    for source, candidate in (("python", python), (ENV_VAR, os.environ.get(ENV_VAR))):
        if candidate:
            path = str(candidate)
            if not (os.path.isfile(path) and os.access(path, os.X_OK)):
                raise SafetyGymnasiumUnavailable(
                    f"{source} names no executable interpreter (received {path!r}); {SETUP_HINT}"
                )
            return path
    venv_python = _venv_python(default_venv_dir())
    if venv_python.exists():
        return str(venv_python)
    raise SafetyGymnasiumUnavailable(
        f"Safety-Gymnasium's Python 3.10 worker is not set up ({venv_python} does not exist): "
        f"{SETUP_HINT}"
    )


def setup_safety_gymnasium(
    python: str | os.PathLike[str] | None = None,
    venv_dir: str | os.PathLike[str] | None = None,
) -> str:
    """Make the Python 3.10 virtual environment that runs Safety-Gymnasium; return its python.

    Finds a ``python3.10`` (the ``python`` argument, else PATH, else
    ``~/.pyenv/versions/3.10*/bin/python3.10``), makes a virtual environment at
    ``venv_dir`` (default :func:`default_venv_dir`) and pip-installs
    ``safety-gymnasium==1.0.0`` into it (about 30 s with a warm pip cache; it
    needs the package index). An environment that already imports
    Safety-Gymnasium 1.0.0 is kept. Prints its progress. The bridge finds this
    environment by itself; ``GDC_SAFETY_PYTHON`` overrides it.

    Returns:
        The path of the virtual environment's python.

    Raises:
        SafetyGymnasiumUnavailable: if no Python 3.10 is found or the install fails.
        ValueError: if ``python`` is not a Python 3.10.
    """
    venv = Path(venv_dir) if venv_dir is not None else default_venv_dir()
    target = _venv_python(venv)
    if target.exists() and _has_safety_gymnasium(str(target)):
        print(f"Safety-Gymnasium 1.0.0 is already set up: {target}", flush=True)
        return str(target)
    if python is None:
        base = find_python310()
        if base is None:
            raise SafetyGymnasiumUnavailable(
                "no Python 3.10 found (looked for python3.10 on PATH and in "
                "~/.pyenv/versions/3.10*); install one (e.g. `pyenv install 3.10`) or pass python="
            )
    else:
        base = str(python)
        version = _python_version(base)
        if version != (3, 10):
            raise ValueError(
                f"python must be a Python 3.10 interpreter. Received {base!r} ({version})"
            )
    print(f"Using {base}; making a virtual environment at {venv}", flush=True)
    venv.parent.mkdir(parents=True, exist_ok=True)
    _run([base, "-m", "venv", "--clear", str(venv)])
    print(f"Installing {SAFETY_GYMNASIUM_REQUIREMENT} (about 30 s) ...", flush=True)
    _run(
        [
            str(target),
            "-m",
            "pip",
            "install",
            "--disable-pip-version-check",
            SAFETY_GYMNASIUM_REQUIREMENT,
        ]
    )
    if not _has_safety_gymnasium(str(target)):
        raise SafetyGymnasiumUnavailable(
            f"{target} does not import safety_gymnasium 1.0.0 after the install"
        )
    print(f"Safety-Gymnasium is set up: {target}", flush=True)
    return str(target)


def _run(cmd: list[str]) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    sys.stdout.flush()
    result = subprocess.run(cmd, env=env)
    if result.returncode != 0:
        raise SafetyGymnasiumUnavailable(
            f"`{' '.join(cmd)}` failed with exit code {result.returncode}"
        )
