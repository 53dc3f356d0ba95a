"""Argument checks and atomic file writes shared by the ``gdc`` subcommands.

Every bad argument ends the same way: one line on stderr that names the value and what
is expected, exit status 2, before any training starts. Checks that need no import run
as argparse ``type=`` converters (they raise :class:`argparse.ArgumentTypeError`); the
ones that need torch or gymnasium run at the start of a command's ``run`` and raise
:class:`UsageError`, which :func:`gdc_wrappers.cli.main.main` reports like argparse does.

Functions:
    * :func:`positive_int` / :func:`nonnegative_int` - count and seed converters
      (:data:`MAX_SEED` bounds a seed, :data:`MAX_STEPS` a training length).
    * :func:`device` - a torch device that exists on this machine.
    * :func:`check_env` - a Gymnasium id with a ``Box`` action space that reports ``info["cost"]``.
    * :func:`check_output_file` / :func:`check_output_dir` - output paths that can be written.
    * :func:`atomic_write_text` / :func:`atomic_path` - write beside the target, then
      ``os.replace`` (:func:`gdc_wrappers._checks.atomic_path`); a failed write (not a
      regular file, disk full, file too large) is a :class:`UsageError`.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import stat
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from .._checks import OutputError
from .._checks import atomic_path as shared_atomic_path
from .._checks import atomic_write_text as shared_atomic_write_text

__all__ = [
    "MAX_SEED",
    "MAX_STEPS",
    "UsageError",
    "atomic_path",
    "atomic_write_text",
    "check_env",
    "check_output_dir",
    "check_output_file",
    "check_variants",
    "device",
    "nonnegative_int",
    "positive_int",
    "steps_int",
]

MAX_SEED = 2**32 - 1
"""The largest seed: numpy's legacy seeding (which SB3 calls) takes 0 to 2**32 - 1."""
MAX_STEPS = 10**9
"""The most environment steps one ``gdc`` training run takes."""


class UsageError(ValueError):
    """A bad command-line value found after parsing; reported as one line, exit status 2."""


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """:func:`gdc_wrappers._checks.atomic_path`, its failures as a :class:`UsageError`."""
    try:
        with shared_atomic_path(path) as tmp:
            yield tmp
    except OutputError as err:
        raise UsageError(str(err)) from None


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`gdc_wrappers._checks.atomic_write_text`, its failures as a :class:`UsageError`."""
    try:
        shared_atomic_write_text(path, text)
    except OutputError as err:
        raise UsageError(str(err)) from None


def _int(text: str) -> int:
    if isinstance(text, str) and len(text.strip()) > 40:
        raise argparse.ArgumentTypeError(f"expected an integer, received {text[:40]!r}...")
    try:
        return int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer, received {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1 (a count: steps, episodes, workers)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, received {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """A seed: an integer from 0 to :data:`MAX_SEED` (what numpy and torch both accept)."""
    value = _int(text)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(
            f"expected a seed >= 0 and at most {MAX_SEED} (2**32 - 1), received {text!r}"
        )
    return value


def steps_int(text: str) -> int:
    """A training length: an integer from 1 to :data:`MAX_STEPS`."""
    value = _int(text)
    if not 1 <= value <= MAX_STEPS:
        raise argparse.ArgumentTypeError(
            f"expected a number of steps >= 1 and at most {MAX_STEPS}, received {text!r}"
        )
    return value


def finite_nonnegative_float(text: str) -> float:
    """A finite float >= 0 (a noise scale)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, received {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, received {text!r}")
    return value


def device(text: str) -> str:
    """A torch device name that parses and is available here (``auto`` is always accepted)."""
    if text in ("cpu", "auto"):
        return text  # no torch import for the defaults
    import torch

    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(
            f"expected a torch device such as cpu, cuda, cuda:0 or auto, received {text!r}"
        ) from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise argparse.ArgumentTypeError(
                f"device {text!r} asked for, but CUDA is not available here"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise argparse.ArgumentTypeError(
                f"device {text!r}: this machine has {torch.cuda.device_count()} CUDA device(s)"
            )
    elif dev.type == "mps":
        if not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
            raise argparse.ArgumentTypeError(f"device {text!r} asked for, but MPS is not available")
    elif dev.type != "cpu":
        raise argparse.ArgumentTypeError(
            f"expected a torch device such as cpu, cuda, cuda:0 or auto, received {text!r}"
        )
    return text


def check_variants(text: str, known: Sequence[str], option: str = "--variants") -> list[str]:
    """Comma-separated variant names: at least one, each known, none twice."""
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise UsageError(f"{option} {text!r}: expected one or more comma-separated variant names")
    unknown = [v for v in names if v not in known]
    if unknown:
        raise UsageError(
            f"{option}: unknown variant {unknown[0]!r}; expected one of {', '.join(sorted(known))}"
        )
    twice = sorted({v for v in names if names.count(v) > 1})
    if twice:
        raise UsageError(f"{option} {text!r}: variant {twice[0]!r} given twice; list each once")
    return names


def check_env(env_id: str, option: str = "--env", require_cost: bool = True) -> None:
    """``env_id`` makes an environment with a ``Box`` action space whose ``step`` reports cost.

    The environment is made once, reset with seed 0 and stepped once with a sampled
    action; ``require_cost=False`` accepts one without ``info["cost"]``.
    """
    import gymnasium as gym

    import gdc_envs  # noqa: F401 - registers the GDC/... ids

    try:
        env = gym.make(env_id)
    except Exception as err:  # gymnasium raises several error types for a bad id
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise UsageError(
            f"{option} {env_id!r}: cannot make this Gymnasium environment ({first})"
        ) from None
    try:
        if not isinstance(env.action_space, gym.spaces.Box):
            raise UsageError(
                f"{option} {env_id!r}: expected a continuous (Box) action space, "
                f"this one is {type(env.action_space).__name__}"
            )
        env.reset(seed=0)
        env.action_space.seed(0)
        info = env.step(env.action_space.sample())[4]
        if require_cost and "cost" not in info:
            raise UsageError(
                f"{option} {env_id!r}: expected an environment whose step() reports "
                "info['cost'] (the safety cost GDC and the constrained baselines train on)"
            )
    finally:
        env.close()


def _writable_dir(folder: Path, option: str, value: str) -> None:
    """``folder`` exists (created here if not) and accepts a new file."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(
            f"{option} {value!r}: cannot create folder {str(folder)!r} ({err.strerror or err})"
        ) from None
    if not folder.is_dir():
        raise UsageError(f"{option} {value!r}: {str(folder)!r} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".gdc-write-check-")
    except OSError as err:
        raise UsageError(
            f"{option} {value!r}: cannot write in {str(folder)!r} ({err.strerror or err})"
        ) from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(value: str, option: str) -> Path:
    """An output file whose folder can be created and written, and which is not a folder."""
    path = Path(value)
    if path.is_dir():
        raise UsageError(f"{option} {value!r}: expected a file path, this is a folder")
    if os.path.lexists(path) and not stat.S_ISREG(os.lstat(path).st_mode):
        raise UsageError(
            f"{option} {value!r}: exists and is not a regular file (a link, pipe or device); "
            "expected a new or regular file"
        )
    _writable_dir(path.parent if str(path.parent) else Path("."), option, value)
    return path


def check_output_dir(value: str, option: str) -> Path:
    """An output folder that can be created and written."""
    path = Path(value)
    _writable_dir(path, option, value)
    return path


def one_line(err: BaseException) -> str:
    """The first line of an error message (argparse-style reporting wants one line)."""
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]
