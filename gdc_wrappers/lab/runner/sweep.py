"""A resumable sweep runner: a grid of (experiment, variant, seed, setting) jobs.

Classes and functions:
    * :class:`Job` - one job of a sweep, with a stable content key.
    * :func:`register_job` - decorator that registers a job function under a name.
    * :func:`make_grid` - the cross product of variants, seeds and settings.
    * :func:`run_sweep` - run jobs serially, in a local process pool or on Ray, caching each result.
    * :class:`GroupFailure` - seeds of a seed group that failed (the others are cached).
    * :func:`~gdc_wrappers.lab.records.load_results` (re-exported) - read every cached
      record of an experiment.

Every finished job is written to ``<cache_dir>/<experiment>/<key>.json`` at once
(atomically), so a killed sweep resumes where it stopped: jobs whose result is
on disk are not run again.

Seed groups: the jobs of a kind in :data:`GROUP_JOBS` whose setting has
``"engine": "batched"`` and that differ only in seed form one unit of work, run by the
kind's group function (``jobs -> results``, one per job) in one process, on one Ray
worker or serially: the batched engine trains their seeds together. Each job of a
group is still its own record; a group is claimed, run and cached as a whole, so a
resumed sweep keeps every finished group and regroups the seeds that are left. Each
result records the job, its config, the seed, the package version, library versions,
the wall time and the command line. Two sweeps on one cache directory split the jobs
through claim files (:mod:`~gdc_wrappers.lab.runner.claims`).

Job functions take a :class:`Job` and return a JSON-serialisable dict. They are
found by name in :data:`JOB_FUNCTIONS` (filled by :func:`register_job`), by the
``"module:function"`` references of :data:`BUILTIN_JOBS` (the experiments' jobs, so
that ``gdc sweep --experiment trap`` works without importing them first), or given as
``"module:function"``. Imports run one way: the experiments import this runner; the
runner imports a job's module only when it runs the job (worker processes receive
the ``"module:function"`` reference the parent resolved).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import itertools
import json
import multiprocessing as mp
import multiprocessing.connection
import os
import platform
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..records import bad_result, load_results
from . import claims

__all__ = [
    "BUILTIN_JOBS",
    "GROUP_JOBS",
    "JOB_FUNCTIONS",
    "GroupFailure",
    "Job",
    "JobFunction",
    "cpu_identity",
    "job_reference",
    "load_results",
    "make_grid",
    "register_job",
    "resolve_job_function",
    "run_sweep",
]

JobFunction = Callable[["Job"], dict[str, Any]]

#: Registered job functions, name -> callable.
JOB_FUNCTIONS: dict[str, JobFunction] = {}

BACKENDS = ("serial", "process", "ray")


@dataclass(frozen=True)
class Job:
    """One job: an experiment name, a variant, a seed and a setting.

    The setting is a flat JSON-able mapping, or a typed setting with a ``to_dict()``
    (:class:`~gdc_wrappers.lab.settings.JobSetting`), stored as that mapping.
    """

    experiment: str
    variant: str
    seed: int
    setting: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise TypeError(f"Job.seed must be an int, received {self.seed!r}")
        setting = self.setting
        if not isinstance(setting, Mapping) and hasattr(setting, "to_dict"):
            setting = setting.to_dict()
        try:
            json.dumps(dict(setting), sort_keys=True)
        except TypeError as err:
            raise TypeError(f"Job.setting must be JSON-serialisable, received {setting!r}") from err
        object.__setattr__(self, "setting", dict(setting))

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "variant": self.variant,
            "seed": self.seed,
            "setting": dict(self.setting),
        }

    @property
    def key(self) -> str:
        """A stable content hash (the cache file name), readable prefix first."""
        blob = json.dumps(self.to_dict(), sort_keys=True)
        digest = hashlib.sha1(blob.encode()).hexdigest()[:12]
        return f"{self.variant}-s{self.seed}-{digest}"


#: Job kinds whose ``"engine": "batched"`` jobs run as seed groups -> ``"module:function"``
#: of the group function (a list of :class:`Job` in, one result or exception per job out).
GROUP_JOBS: dict[str, str] = {
    "trap": "gdc_wrappers.lab.runner.jobs:trap_group_job",
    "safety": "gdc_wrappers.lab.runner.jobs:safety_group_job",
    "compare": "gdc_wrappers.lab.runner.jobs:compare_group_job",
}

#: Job names of the experiments -> ``"module:function"``, resolved when a job runs.
BUILTIN_JOBS: dict[str, str] = {
    "trap": "gdc_wrappers.lab.runner.jobs:trap_job",
    "scripted": "gdc_wrappers.lab.runner.jobs:scripted_job",
    "compare": "gdc_wrappers.lab.runner.jobs:compare_job",
    "safety": "gdc_wrappers.lab.runner.jobs:safety_job",
}


def register_job(name: str) -> Callable[[JobFunction], JobFunction]:
    """Register a job function under ``name`` (idempotent for the same function)."""

    def decorate(fn: JobFunction) -> JobFunction:
        existing = JOB_FUNCTIONS.get(name)
        if existing is not None and existing.__qualname__ != fn.__qualname__:
            raise ValueError(f"a different job function is already registered as {name!r}")
        JOB_FUNCTIONS[name] = fn
        return fn

    return decorate


def resolve_job_function(name: str) -> JobFunction:
    """Find a job function by registered name or ``"module:function"``."""
    if ":" in name:
        module, _, attr = name.partition(":")
        return getattr(importlib.import_module(module), attr)
    if name in JOB_FUNCTIONS:
        return JOB_FUNCTIONS[name]
    if name in BUILTIN_JOBS:
        return resolve_job_function(BUILTIN_JOBS[name])
    known = sorted({*JOB_FUNCTIONS, *BUILTIN_JOBS})
    raise ValueError(f"unknown experiment {name!r}; known: {known}")


def job_reference(name: str) -> str:
    """``"module:function"`` of the job function ``name`` resolves to (for worker processes)."""
    fn = resolve_job_function(name)
    return f"{fn.__module__}:{fn.__qualname__}"


def make_grid(
    experiment: str,
    variants: Sequence[str],
    seeds: Iterable[int],
    settings: Mapping[str, Sequence[Any]] | None = None,
    fixed: Mapping[str, Any] | None = None,
) -> list[Job]:
    """All jobs of the cross product ``variants x seeds x settings`` (``fixed`` added to each setting).

    Example:
        >>> jobs = make_grid("scripted", ["edge", "detour"], range(2), {"risk": [0.0, 1.0]})
        >>> len(jobs), jobs[0].setting
        (8, {'risk': 0.0})
    """
    if not variants:
        raise ValueError("make_grid needs at least one variant")
    seeds = list(seeds)
    if not seeds:
        raise ValueError("make_grid needs at least one seed")
    settings = dict(settings or {})
    names = sorted(settings)
    combos = list(itertools.product(*(settings[n] for n in names))) if names else [()]
    jobs = []
    for variant, combo, seed in itertools.product(variants, combos, seeds):
        setting = dict(fixed or {})
        setting.update(zip(names, combo, strict=True))
        jobs.append(Job(experiment, variant, int(seed), setting))
    return jobs


def _environment() -> dict[str, Any]:
    from ... import __version__

    versions: dict[str, Any] = {"gdc": __version__, "python": platform.python_version()}
    for lib in ("numpy", "torch", "gymnasium", "stable_baselines3"):
        module = sys.modules.get(lib)
        if module is not None:
            versions[lib] = getattr(module, "__version__", "?")
    source = source_revision()
    if source is not None:
        versions["gdc_source"] = source
    versions["cpu"] = cpu_identity()
    return versions


def cpu_identity() -> dict[str, str | None]:
    """The processor a record was computed on, and the kernel paths torch takes on it.

    A seeded run is bit-reproducible on one kind of CPU, not across kinds: torch's
    matrix products go through oneMKL, which picks its code path by processor (AVX2,
    AVX-512, ...) and rounds differently on each, and an RL run amplifies a last-bit
    difference into another trajectory. ``MKL_CBWR`` (oneMKL's conditional numerical
    reproducibility setting, read when MKL starts) pins the path; it is recorded as set.

    Example:
        >>> sorted(cpu_identity())
        ['cpu', 'machine', 'mkl_cbwr', 'torch_cpu_capability']
    """
    capability = None
    torch = sys.modules.get("torch")
    if torch is not None:
        try:
            capability = str(torch.backends.cpu.get_cpu_capability())
        except (AttributeError, RuntimeError):  # pragma: no cover - older torch
            capability = None
    return {
        "machine": platform.machine() or None,
        "cpu": _processor(),
        "torch_cpu_capability": capability,
        "mkl_cbwr": os.environ.get("MKL_CBWR"),
    }


@functools.cache
def _processor() -> str | None:
    """The processor's model, vendor, family and model number (``/proc/cpuinfo`` on
    Linux, else :func:`platform.processor`); read once per process, like the source."""
    model = platform.processor() or None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            fields = dict(
                (k.strip(), v.strip())
                for k, _, v in (line.partition(":") for line in f)
                if k.strip() in ("vendor_id", "model name", "cpu family", "model")
            )
    except OSError:  # not Linux
        return model
    if "model name" in fields:
        model = (
            f"{fields['model name']} ({fields.get('vendor_id', '?')}, family "
            f"{fields.get('cpu family', '?')}, model {fields.get('model', '?')})"
        )
    return model


_SOURCE_REVISION: list[str | None] = []


def source_revision() -> str | None:
    """The git commit of the source tree this package was imported from, ``+dirty`` when
    its tracked files differ from it, or ``None`` (an installed wheel, no git).

    Recorded with every job result (``versions["gdc_source"]``), so a result says which
    code produced it even when the package version did not change. Read once per process,
    at its first call (a job's worker calls it when its first record is written).
    """
    if not _SOURCE_REVISION:
        import subprocess

        import gdc_wrappers

        root = Path(gdc_wrappers.__file__).resolve().parents[1]
        value: str | None = None
        if (root / ".git").exists():
            # GIT_OPTIONAL_LOCKS=0: `git status` would otherwise refresh (and lock) the
            # index, racing a user's commit and leaving index.lock behind when killed.
            env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}
            try:
                git = ["git", "-C", str(root)]
                commit = subprocess.run(
                    [*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, env=env
                )
                dirty = subprocess.run(
                    [*git, "status", "--porcelain", "--untracked-files=no"],
                    capture_output=True,
                    text=True,
                    timeout=10,
                    env=env,
                )
                if commit.returncode == 0:
                    value = commit.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
            except (OSError, subprocess.SubprocessError):
                value = None
        _SOURCE_REVISION.append(value)
    return _SOURCE_REVISION[0]


class GroupFailure(RuntimeError):
    """Jobs of a seed group that failed; the group's other jobs were cached.

    Attributes:
        failures: ``(job key, error)`` of each failed job.
    """

    def __init__(self, failures: list[tuple[str, BaseException]]) -> None:
        self.failures = failures
        lines = "; ".join(f"{key}: {err}" for key, err in failures)
        super().__init__(f"{len(failures)} job(s) of a seed group failed ({lines})")

    def __reduce__(self) -> tuple[Any, ...]:  # back from a worker process intact
        return (type(self), (self.failures,))


def _grouped(job: Job) -> bool:
    return job.experiment in GROUP_JOBS and job.setting.get("engine") == "batched"


def _units(
    jobs: Sequence[Job], todo: Sequence[int], group_size: int | None = None
) -> list[list[int]]:
    """``todo`` as units of work: one job each, except the seed groups (module docstring),
    in order of first appearance; a group of more than ``group_size`` seeds is cut into
    consecutive groups of at most ``group_size`` (``None``: no limit)."""
    units: list[list[int]] = []
    groups: dict[tuple[str, str, str], list[int]] = {}
    for i in todo:
        job = jobs[i]
        if not _grouped(job):
            units.append([i])
            continue
        key = (job.experiment, job.variant, json.dumps(dict(job.setting), sort_keys=True))
        if key not in groups:
            groups[key] = []
            units.append(groups[key])
        groups[key].append(i)
    if group_size is None:
        return units
    return [unit[k : k + group_size] for unit in units for k in range(0, len(unit), group_size)]


def _unit_target(jobs: Sequence[Job], unit: Sequence[int], targets: dict[str, str]) -> str:
    """The ``"module:function"`` that runs ``unit``: its kind's group function (prefixed
    ``"group="``) for a seed group, else the job function; resolved here, in the parent,
    and sent to the worker."""
    job = jobs[unit[0]]
    return f"group={GROUP_JOBS[job.experiment]}" if _grouped(job) else targets[job.experiment]


def _execute_unit(
    unit: Sequence[Job], cache_dir: str | None, command: str, target: str
) -> list[dict[str, Any]]:
    """Run one unit of work (a job, or a seed group when ``target`` is ``"group=..."``,
    see :func:`_unit_target`) and write each job's cache file.

    Raises:
        GroupFailure: some jobs of a group failed (the records of the others are written).
    """
    if not target.startswith("group="):
        (job,) = unit
        return [_execute(job, cache_dir, command, target)]
    fn = resolve_job_function(target.removeprefix("group="))
    start = time.perf_counter()
    results = fn(list(unit))
    share = (time.perf_counter() - start) / len(unit)  # each seed's share of the group
    if len(results) != len(unit):
        raise RuntimeError(
            f"the group function of {unit[0].experiment!r} returned {len(results)} results "
            f"for {len(unit)} jobs"
        )
    records, failed = [], []
    for job, result in zip(unit, results, strict=True):
        if isinstance(result, BaseException):
            failed.append((job.key, result))
        else:
            records.append(_store(job, result, share, cache_dir, command))
    if failed:
        raise GroupFailure(failed)
    return records


def _execute(
    job: Job, cache_dir: str | None, command: str, target: str | None = None
) -> dict[str, Any]:
    """Run one job (in whatever process) and write its cache file.

    ``target`` is the ``"module:function"`` the parent resolved ``job.experiment`` to.
    """
    fn = resolve_job_function(target or job.experiment)
    start = time.perf_counter()
    result = fn(job)
    return _store(job, result, time.perf_counter() - start, cache_dir, command)


def _store(
    job: Job, result: dict[str, Any], wall: float, cache_dir: str | None, command: str
) -> dict[str, Any]:
    """The record of ``job``'s ``result``, written to its cache file."""
    record = {
        "job": job.to_dict(),
        "key": job.key,
        "result": result,
        "wall_time_s": wall,
        "versions": _environment(),
        "command": command,
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if cache_dir is not None:
        from ..._checks import atomic_write_text

        path = Path(cache_dir) / job.experiment / f"{job.key}.json"
        atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True, default=_json_default))
    return record


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"job result holds a value that is not JSON-serialisable: {value!r}")


def _worker_init() -> None:
    # One thread per worker: the pool already uses the cores.
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _cache_path(job: Job, cache_dir: str) -> Path:
    return Path(cache_dir) / job.experiment / f"{job.key}.json"


def _bad_record(record: Any, job: Job) -> str | None:
    """Why ``record`` (a parsed cache file) cannot stand for ``job``'s result, or ``None``."""
    if not isinstance(record, dict):
        return f"not a JSON object but {type(record).__name__}"
    if record.get("job") != job.to_dict():
        return "it records a different job"
    if "result" not in record or record["result"] is None:
        return "no 'result' object"
    return bad_result(record["result"], record["job"])


def _move_aside(path: Path, why: str) -> None:
    """Rename an unusable cache file to ``<name>.bad-<timestamp>`` and warn once about it."""
    stamp = time.strftime("%Y%m%dT%H%M%S")
    target = path.with_name(f"{path.name}.bad-{stamp}")
    n = 1
    while target.exists():
        target = path.with_name(f"{path.name}.bad-{stamp}-{n}")
        n += 1
    try:
        path.replace(target)
    except FileNotFoundError:
        return  # another sweep moved it first (and warned)
    warnings.warn(
        f"sweep cache file {path} is unusable ({why}); moved to {target.name}, the job runs again",
        stacklevel=3,
    )


def _cached(job: Job, cache_dir: str | None) -> dict[str, Any] | None:
    """The cached record of ``job``, or ``None``; an unusable file is moved aside."""
    if cache_dir is None:
        return None
    path = _cache_path(job, cache_dir)
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"), parse_constant=_nonfinite)
    except UnicodeDecodeError:
        _move_aside(path, "not UTF-8")
        return None
    except json.JSONDecodeError as err:
        _move_aside(path, f"not JSON: {err.msg} at line {err.lineno}")
        return None
    except OSError as err:
        _move_aside(path, f"unreadable: {err.strerror or err}")
        return None
    why = _bad_record(record, job)
    if why is not None:
        _move_aside(path, why)
        return None
    return record


def _nonfinite(name: str) -> float:
    # json accepts NaN / Infinity; they are read, then refused by _bad_record.
    return float(name)


def run_sweep(
    jobs: Sequence[Job],
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    backend: str = "process",
    max_workers: int | None = None,
    progress: bool = True,
    command: str | None = None,
    wait_timeout: float | None = None,
    poll_interval: float = 0.5,
    group_size: int | None = None,
) -> list[dict[str, Any]]:
    """Run ``jobs`` (skipping those already cached) and return their records in job order.

    Args:
        jobs: the jobs, e.g. from :func:`make_grid`.
        cache_dir: where results are written (``None``: nothing is cached).
        backend: ``"serial"``, ``"process"`` (a local spawn-based process pool, one fresh
            process per job) or ``"ray"`` (needs the optional ``ray`` extra; connects to a
            running cluster when ``RAY_ADDRESS`` is set, else starts a local one).
        max_workers: pool size (default: the number of CPUs).
        progress: show a tqdm progress bar.
        command: the command line recorded in each result (default: ``sys.argv``).
        wait_timeout: seconds to wait for jobs another live sweep has claimed
            (default: no limit); :class:`TimeoutError` after that.
        poll_interval: seconds between looks at jobs another sweep runs.
        group_size: the most seeds one seed group trains at once (``None``: every seed of
            a setting in one group); smaller groups lose less to a kill (a group is kept
            whole or not at all) and spread over more workers, larger ones share more.

    Each record has ``cached: True`` when it was read from disk rather than run.

    A cache file that cannot be used (not UTF-8, not JSON, not an object, another job,
    no ``result`` object, a NaN or infinite number in ``result``) is renamed to
    ``<name>.bad-<timestamp>`` with a warning, and the job runs again. Before running a
    job the sweep claims it (``<key>.claim``, created exclusively, naming its process: pid, host,
    boot and start time; :mod:`~gdc_wrappers.lab.runner.claims`), so
    that two sweeps on one cache directory split the jobs (claims a killed sweep left,
    of finished jobs or dead owners, are removed at the start): a job claimed by a live
    process is not run again here, its result is read when it lands; the claim of a dead
    process is taken over.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, received {backend!r}")
    if group_size is not None and (
        isinstance(group_size, bool) or not isinstance(group_size, int) or group_size < 1
    ):
        raise ValueError(f"group_size must be a positive integer or None, received {group_size!r}")
    cache = None if cache_dir is None else os.fspath(cache_dir)
    cmd = command if command is not None else " ".join(sys.argv)
    records: list[dict[str, Any] | None] = []
    todo: list[int] = []
    for i, job in enumerate(jobs):
        found = _cached(job, cache)
        if found is not None:
            found["cached"] = True
        else:
            todo.append(i)
        records.append(found)
        claims.clear_stale_claim(job, cache, finished=found is not None)
    # Resolve every experiment name here (fails fast on an unknown one); workers get the
    # "module:function" reference, so they need no registry of their own.
    targets = {name: job_reference(name) for name in {jobs[i].experiment for i in todo}}

    from tqdm.auto import tqdm

    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), disable=not progress, desc="sweep")
    mine: list[int] = []
    heartbeat = claims.Heartbeat([jobs[i] for i in todo], cache).start()  # keeps claims fresh
    try:
        theirs: list[int] = []
        seen: set[str] = set()
        if backend == "serial":
            # Claimed one unit at a time, just before it runs: a second sweep started
            # meanwhile takes the jobs not yet claimed.
            for unit in _units(jobs, todo, group_size):
                ready = []
                for i in unit:
                    if cache is not None and jobs[i].key in seen:  # listed twice: run it once
                        theirs.append(i)
                        continue
                    seen.add(jobs[i].key)
                    found = _cached(jobs[i], cache)  # another sweep may have finished it
                    if found is not None:
                        found["cached"] = True
                        records[i] = found
                        bar.update()
                    elif claims.claim(jobs[i], cache):
                        mine.append(i)
                        ready.append(i)
                    else:
                        theirs.append(i)
                _run_jobs(
                    jobs, ready, records, cache, cmd, backend, max_workers, bar, targets, group_size
                )
        else:
            # A pool takes every job at once, so every job is claimed up front.
            for i in todo:
                if cache is not None and jobs[i].key in seen:
                    theirs.append(i)
                    continue
                seen.add(jobs[i].key)
                (mine if claims.claim(jobs[i], cache) else theirs).append(i)
            _run_jobs(
                jobs, mine, records, cache, cmd, backend, max_workers, bar, targets, group_size
            )
        _wait_for_others(
            jobs, theirs, records, cache, cmd, bar, targets, wait_timeout, poll_interval, group_size
        )
    finally:
        heartbeat.stop()
        for i in mine:
            claims.release(jobs[i], cache)
        bar.close()
    for record in records:
        if record is not None:
            record.setdefault("cached", False)
    return [r for r in records if r is not None]


def _run_jobs(
    jobs, todo, records, cache, cmd, backend, max_workers, bar, targets, group_size
) -> None:
    """Run the jobs ``todo`` (indices into ``jobs``) on ``backend``, filling ``records``."""
    if not todo:
        return
    if backend == "serial":
        for unit in _units(jobs, todo, group_size):
            target = _unit_target(jobs, unit, targets)
            done = _execute_unit([jobs[i] for i in unit], cache, cmd, target)
            _finish(jobs, unit, done, records, cache, bar)
    elif backend == "process":
        _run_processes(jobs, todo, records, cache, cmd, max_workers, bar, targets, group_size)
    else:
        _run_ray(jobs, todo, records, cache, cmd, max_workers, bar, targets, group_size)


def _finish(jobs, unit, done, records, cache, bar) -> None:
    """Enter a finished unit's records (in the unit's order) and release its claims."""
    for i, record in zip(unit, done, strict=True):
        records[i] = record
        claims.release(jobs[i], cache)
        bar.update()


def _job_child(conn, unit: list[Job], cache_dir: str | None, command: str, target: str) -> None:
    """Body of one unit's worker process: run it, send ``(status, payload, traceback)``."""
    # SIGTERM (the runner stopping its workers on Ctrl-C) unwinds the job like an
    # exception, so that an atomic write in progress removes its temporary file.
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    _stop_when_orphaned()
    _worker_init()
    try:
        record = _execute_unit(unit, cache_dir, command, target)
    except (SystemExit, KeyboardInterrupt):  # stopped (SIGTERM, Ctrl-C): exit quietly
        raise SystemExit(130) from None
    except BaseException as exc:  # every failure goes back to the parent
        text = traceback.format_exc()
        try:
            conn.send(("error", exc, text))
        except Exception:  # an exception that does not pickle: its text still goes
            conn.send(("error", None, text))
    else:
        conn.send(("ok", record, None))
    finally:
        conn.close()


def _exit_on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def _stop_when_orphaned(interval: float = 0.5) -> None:
    """Stop this worker (SIGTERM to itself) once its parent sweep is gone.

    A sweep killed outright (SIGKILL, SIGTERM, its machine's OOM killer) cannot stop its
    workers, and an orphaned worker would go on training a unit whose claim died with
    the sweep, beside the resumed sweep that takes it over. Its finished units are on
    disk already; the one in progress is the resumed sweep's.
    """
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="gdc-orphan-watch", daemon=True).start()


def _run_processes(
    jobs, todo, records, cache, cmd, max_workers, bar, targets, group_size=None
) -> None:
    """Run each job of ``todo`` in a fresh spawned process, at most ``max_workers`` at once.

    A fresh process per job: no state leaks between jobs, and each job's peak resident
    memory (ru_maxrss) is its own. A failed job stops new jobs from starting; the
    running ones finish (and are cached), then its error is raised. Ctrl-C stops the
    running ones at once; every finished job is already on disk, so the same sweep
    resumes from there. The processes are this function's own (no executor threads
    to join at exit), so an interrupted sweep returns within seconds. A sweep killed
    outright (SIGKILL, a plain SIGTERM) cannot stop them: each worker watches its parent
    and stops itself within a second of it going.
    """
    ctx = mp.get_context("spawn")
    if max_workers is None:  # as ProcessPoolExecutor: one worker per core
        max_workers = os.cpu_count() or 1
    queue = _units(jobs, todo, group_size)
    running: dict[Any, tuple[list[int], Any]] = {}  # result pipe -> (job indices, process)
    failure: BaseException | None = None
    try:
        while queue or running:
            while queue and failure is None and len(running) < max_workers:
                unit = queue.pop(0)
                reader, writer = ctx.Pipe(duplex=False)
                target = _unit_target(jobs, unit, targets)
                process = ctx.Process(
                    target=_job_child,
                    args=(writer, [jobs[i] for i in unit], cache, cmd, target),
                    name=f"gdc-job-{jobs[unit[0]].key[:12]}",
                )
                running[reader] = (unit, process)
                process.start()
                writer.close()
            if not running:
                break
            for reader in mp.connection.wait(list(running)):
                unit, process = running.pop(reader)
                try:
                    status, payload, text = reader.recv()
                except EOFError:
                    status, payload, text = "died", None, None
                reader.close()
                process.join()
                if status == "ok":
                    _finish(jobs, unit, payload, records, cache, bar)
                elif failure is None:
                    failure = _job_failure(
                        jobs[unit[0]], status, payload, text, process.exitcode, len(unit)
                    )
        if failure is not None:
            raise failure
    except BaseException:
        _stop_processes([process for _, process in running.values()])
        raise


def _job_failure(
    job: Job, status: str, exc: Any, text: str | None, exitcode: Any, size: int = 1
) -> BaseException:
    """The error to raise for a unit whose worker failed (``exc`` if it came back);
    ``job`` is the unit's first job, ``size`` its number of jobs."""
    if status == "died":
        group = f" and the {size - 1} other seed(s) of its group" if size > 1 else ""
        return RuntimeError(
            f"the worker of job {job.key} ({job.experiment}, variant {job.variant!r}, "
            f"seed {job.seed}){group} exited with code {exitcode} before returning a result"
        )
    if not isinstance(exc, BaseException):
        exc = RuntimeError(f"job {job.key} ({job.experiment}) failed:\n{text}")
    elif text:
        exc.add_note(f"in the worker of job {job.key} ({job.experiment}):\n{text}")
    return exc


def _stop_processes(processes: list[Any], grace: float = 5.0) -> None:
    """Terminate ``processes`` (SIGTERM, then SIGKILL after ``grace`` seconds) and reap them."""
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + grace
    for process in processes:
        process.join(timeout=max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join(timeout=grace)


def _wait_for_others(
    jobs, waiting, records, cache, cmd, bar, targets, timeout, interval, group_size=None
) -> None:
    """Read the results of jobs another sweep claimed as they land; run those it left
    (its owner died or gave up), here, as units: the seeds of a group it left train
    together, not one by one."""
    deadline = None if timeout is None else time.monotonic() + timeout
    waiting = list(waiting)
    while waiting:
        left, freed = [], []
        for i in waiting:
            job = jobs[i]
            found = _cached(job, cache)
            if found is not None:
                found["cached"] = True
                records[i] = found
                bar.update()
            elif not claims.claimed_by_other(job, cache) and claims.claim(job, cache):
                freed.append(i)
            else:
                left.append(i)
        try:
            _run_jobs(jobs, freed, records, cache, cmd, "serial", None, bar, targets, group_size)
        finally:
            for i in freed:
                claims.release(jobs[i], cache)
        waiting = left
        if not waiting:
            break
        if deadline is not None and time.monotonic() > deadline:
            keys = ", ".join(jobs[i].key for i in waiting[:3])
            raise TimeoutError(
                f"{len(waiting)} job(s) claimed by another sweep did not finish within "
                f"{timeout} s ({keys}{', ...' if len(waiting) > 3 else ''})"
            )
        bar.set_postfix_str(f"waiting for {len(waiting)} job(s) of another sweep")
        time.sleep(interval)


def _run_ray(jobs, todo, records, cache, cmd, max_workers, bar, targets, group_size=None):
    try:
        import ray
    except ImportError as err:
        raise ImportError("backend='ray' needs the optional extra: pip install 'gdc[ray]'") from err
    started = False
    if not ray.is_initialized():
        ray.init(num_cpus=max_workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_execute_unit)
        refs = {
            remote.remote(
                [jobs[i] for i in unit], cache, cmd, _unit_target(jobs, unit, targets)
            ): unit
            for unit in _units(jobs, todo, group_size)
        }
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                _finish(jobs, refs[ref], ray.get(ref), records, cache, bar)
    finally:
        if started:
            ray.shutdown()
    return records
