"""Claims: two sweeps on one cache directory split the jobs between them.

Functions:
    * :func:`claim` - claim a job for this process (``<cache>/<experiment>/<key>.claim``,
      created exclusively, naming this process: :class:`Holder`).
    * :func:`release` - remove this process's claim of a job.
    * :func:`clear_stale_claim` - remove a claim a killed sweep left.
    * :func:`claimed_by_other` - whether a live process other than this one holds a job.
    * :func:`claim_path`, :func:`claim_owner`, :func:`pid_alive` - the claim file, the pid
      in it, whether that process lives.
    * :func:`claim_holder`, :func:`holder_alive`, :func:`this_holder` - who holds a claim
      (:class:`Holder`), whether that process still runs, this process as a holder.
    * :func:`refresh`, :class:`Heartbeat` - touch this process's claims, once or every
      :data:`HEARTBEAT_S` seconds.

A job is anything with an ``experiment`` (its folder) and a ``key`` (its file name), as
:class:`~gdc_wrappers.lab.runner.sweep.Job`.

A claim names its holder by more than its pid: pids are reused, and a cache directory
outlives the machine's boot (a sweep killed with its machine leaves claims whose pids, on
the next boot, belong to unrelated processes). The claim file holds ``pid host boot
started``: the host name, the kernel's boot id (``/proc/sys/kernel/random/boot_id``) and
the process's start time in clock ticks since boot (``/proc/<pid>/stat``), ``-`` where the
platform has none. A claim of this host is dead when the boot id differs, the pid is gone
or a zombie, or the pid now belongs to a process started at another time. A claim of
another host cannot be checked from here: it counts as live while its holder keeps it
fresh (a running sweep touches its claims every :data:`HEARTBEAT_S` seconds) and as dead
once it is :data:`STALE_AFTER_S` seconds old (a machine that went away, a host name that
changed with a restart). A claim holding only a pid (an older format) is judged by the pid
alone.
"""

from __future__ import annotations

import functools
import os
import socket
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

__all__ = [
    "HEARTBEAT_S",
    "STALE_AFTER_S",
    "Heartbeat",
    "Holder",
    "claim",
    "claim_holder",
    "claim_owner",
    "claim_path",
    "claimed_by_other",
    "clear_stale_claim",
    "holder_alive",
    "pid_alive",
    "refresh",
    "release",
    "this_holder",
]

#: How often a running sweep touches its claims (seconds).
HEARTBEAT_S = 60.0
#: The age (seconds since last touched) at which another host's claim counts as dead.
STALE_AFTER_S = 900.0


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
    """Whether process ``pid`` runs (``False`` for a pid <= 0, and for a zombie: a process
    that exited and that its parent has not reaped yet)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, owned by someone else
    fields = _stat_fields(pid)
    if not fields:
        return True  # no /proc: existence is all that can be told
    return fields[0] not in ("Z", "X")


def _stat_fields(pid: int) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (state first; ``None``
    where it cannot be read). The name (field 2) is in parentheses and may hold spaces,
    so the split starts after its closing one."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
        return stat[stat.rindex(")") + 2 :].split()
    except (OSError, ValueError):
        return None


@dataclass(frozen=True)
class Holder:
    """The process a claim names: its pid, and where known its host, the boot it ran in
    and its start time (clock ticks after boot)."""

    pid: int
    host: str | None = None
    boot: str | None = None
    started: int | None = None

    def line(self) -> str:
        """The claim file's text."""
        fields = (self.pid, self.host, self.boot, self.started)
        return " ".join("-" if f is None else str(f) for f in fields) + "\n"


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text(encoding="ascii").strip() or None
    except (OSError, UnicodeDecodeError):
        return None


def _started(pid: int) -> int | None:
    """Process ``pid``'s start time in clock ticks after boot (``/proc/<pid>/stat`` field 22)."""
    fields = _stat_fields(pid)
    try:
        return None if fields is None else int(fields[19])
    except (ValueError, IndexError):
        return None


def this_holder() -> Holder:
    """This process, as its claims name it (read once per process: a forked or spawned
    child, with its own pid, reads its own)."""
    return _holder_of(os.getpid())


@functools.lru_cache(maxsize=4)
def _holder_of(pid: int) -> Holder:
    return Holder(pid, socket.gethostname() or None, _boot_id(), _started(pid))


def claim_holder(path: Path) -> Holder | None:
    """Who a claim file names (``None``: missing, empty, torn or unreadable)."""
    try:
        fields = path.read_text(encoding="utf-8").split()
        pid = int(fields[0])
        rest = [None if f == "-" else f for f in fields[1:4]]
        rest += [None] * (3 - len(rest))
        host, boot, started = rest
        return Holder(pid, host, boot, None if started is None else int(started))
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None


def _age(path: Path) -> float | None:
    """Seconds since ``path`` was last written or touched (``None``: it is gone)."""
    try:
        return time.time() - path.stat().st_mtime
    except FileNotFoundError:
        return None


def holder_alive(holder: Holder, age: float | None = None) -> bool:
    """Whether the process ``holder`` names still runs. A claim of another host cannot be
    checked from here: live unless its file's ``age`` is :data:`STALE_AFTER_S` or more."""
    if holder.host is not None and holder.host != socket.gethostname():
        return age is None or age < STALE_AFTER_S
    if holder.boot is not None:
        boot = _boot_id()
        if boot is not None and boot != holder.boot:
            return False  # the machine was restarted since
    if not pid_alive(holder.pid):
        return False
    if holder.started is not None:
        started = _started(holder.pid)
        if started is not None and started != holder.started:
            return False  # the pid was reused by a later process
    return True


def _is_mine(holder: Holder | None) -> bool:
    if holder is None or holder.pid != os.getpid():
        return False
    me = this_holder()
    return all(
        theirs is None or ours is None or theirs == ours
        for theirs, ours in ((holder.boot, me.boot), (holder.started, me.started))
    )


def claim_owner(path: Path) -> int | None:
    """The pid a claim file holds (``None``: missing, empty, torn or unreadable)."""
    holder = claim_holder(path)
    return None if holder is None else holder.pid


def claim(job: Job, cache_dir: str | None) -> bool:
    """Claim ``job`` for this process (``True``), or ``False`` while a live process holds it.

    The claim file is created with ``O_CREAT | O_EXCL`` and names this process
    (:class:`Holder`); a claim whose holder is dead (a killed sweep, a restarted machine)
    is taken over.
    """
    if cache_dir is None:
        return True
    path = claim_path(job, cache_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = claim_holder(path)
            if _is_mine(owner):
                return True
            if owner is not None and holder_alive(owner, _age(path)):
                return False
            if owner is None:
                # Being written right now, or torn: give a writer a moment before taking over.
                age = _age(path)
                if age is None:
                    continue
                if age < 5.0:
                    return False
            try:
                path.unlink()  # stale: its owner is dead
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(this_holder().line())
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
    owner = claim_holder(path)
    if owner is None:
        age = _age(path)
        if age is None:
            return
        stale = age >= 5.0  # not one being written now
    else:
        stale = not _is_mine(owner) and not holder_alive(owner, _age(path))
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
    if _is_mine(claim_holder(path)):
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def claimed_by_other(job: Job, cache_dir: str) -> bool:
    """Whether a live process other than this one holds ``job``'s claim."""
    path = claim_path(job, cache_dir)
    owner = claim_holder(path)
    return owner is not None and not _is_mine(owner) and holder_alive(owner, _age(path))


def refresh(jobs: Iterable[Job], cache_dir: str | None) -> int:
    """Touch this process's claims among ``jobs`` (their files' mtime to now), so that
    another host reads them as live; the number touched."""
    if cache_dir is None:
        return 0
    touched = 0
    for job in jobs:
        path = claim_path(job, cache_dir)
        if _is_mine(claim_holder(path)):
            try:
                os.utime(path)
                touched += 1
            except OSError:
                pass
    return touched


class Heartbeat:
    """A daemon thread that :func:`refresh` es this process's claims among ``jobs`` every
    ``interval`` seconds (default :data:`HEARTBEAT_S`) between :meth:`start` and
    :meth:`stop` (or in a ``with`` block)."""

    def __init__(
        self, jobs: Iterable[Job], cache_dir: str | None, interval: float | None = None
    ) -> None:
        self.jobs, self.cache_dir = list(jobs), cache_dir
        self.interval = HEARTBEAT_S if interval is None else interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            refresh(self.jobs, self.cache_dir)

    def start(self) -> Heartbeat:
        """Start the thread (nothing to touch without a cache directory)."""
        if self.cache_dir is not None and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="gdc-claims", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> Heartbeat:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
