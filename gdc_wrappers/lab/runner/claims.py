"""Claims: two sweeps on one cache directory split the jobs between them.

Functions:
    * :func:`claim` - claim a job for this process (``<cache>/<experiment>/<key>.claim``,
      created exclusively, holding the owner's pid).
    * :func:`release` - remove this process's claim of a job.
    * :func:`clear_stale_claim` - remove a claim a killed sweep left.
    * :func:`claimed_by_other` - whether a live process other than this one holds a job.
    * :func:`claim_path`, :func:`claim_owner`, :func:`pid_alive` - the claim file, the pid
      in it, whether that process lives.

A job is anything with an ``experiment`` (its folder) and a ``key`` (its file name), as
:class:`~gdc_wrappers.lab.runner.sweep.Job`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Protocol

__all__ = [
    "claim",
    "claim_owner",
    "claim_path",
    "claimed_by_other",
    "clear_stale_claim",
    "pid_alive",
    "release",
]


class Job(Protocol):
    """What a claim reads of a job."""

    @property
    def experiment(self) -> str: ...

    @property
    def key(self) -> str: ...


def claim_path(job: Job, cache_dir: str) -> Path:
    """``<cache_dir>/<experiment>/<key>.claim``."""
    return Path(cache_dir) / job.experiment / f"{job.key}.claim"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (``False`` for a pid <= 0)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


def claim_owner(path: Path) -> int | None:
    """The pid a claim file holds (``None``: missing, empty, torn or unreadable)."""
    try:
        return int(path.read_text(encoding="utf-8").split()[0])
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None


def claim(job: Job, cache_dir: str | None) -> bool:
    """Claim ``job`` for this process (``True``), or ``False`` while a live process holds it.

    The claim file is created with ``O_CREAT | O_EXCL`` and holds the owner's pid; a claim
    whose pid is dead (a killed sweep) is taken over.
    """
    if cache_dir is None:
        return True
    path = claim_path(job, cache_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = claim_owner(path)
            if owner == os.getpid():
                return True
            if owner is not None and pid_alive(owner):
                return False
            if owner is None:
                # Being written right now, or torn: give a writer a moment before taking over.
                try:
                    age = time.time() - path.stat().st_mtime
                except FileNotFoundError:
                    continue
                if age < 5.0:
                    return False
            try:
                path.unlink()  # stale: its owner is dead
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"{os.getpid()}\n")
        return True
    return False


def clear_stale_claim(job: Job, cache_dir: str | None, *, finished: bool) -> None:
    """Remove ``job``'s claim left by a killed sweep: its owner is dead, or the job is done.

    A claim of a finished job whose owner still lives is that sweep's to release.
    """
    if cache_dir is None:
        return
    path = claim_path(job, cache_dir)
    if not path.exists():
        return
    owner = claim_owner(path)
    if owner is None:
        try:
            stale = time.time() - path.stat().st_mtime >= 5.0  # not one being written now
        except FileNotFoundError:
            return
    else:
        stale = owner != os.getpid() and not pid_alive(owner)
    if stale or (finished and owner is None):
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def release(job: Job, cache_dir: str | None) -> None:
    """Remove ``job``'s claim if this process holds it."""
    if cache_dir is None:
        return
    path = claim_path(job, cache_dir)
    if claim_owner(path) == os.getpid():
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def claimed_by_other(job: Job, cache_dir: str) -> bool:
    """Whether a live process other than this one holds ``job``'s claim."""
    owner = claim_owner(claim_path(job, cache_dir))
    return owner is not None and owner != os.getpid() and pid_alive(owner)
