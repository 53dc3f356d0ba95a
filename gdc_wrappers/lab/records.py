"""How job results become JSON and how the reports read them back.

Functions:
    * :func:`jsonable` - a JSON-friendly copy: arrays to lists, non-finite floats to ``None``.
    * :func:`json_float` - one float, ``None`` where it is not finite.
    * :func:`nan_grid` - a stored grid of floats with ``None`` for missing values, as a
      float array with NaN there.
    * :func:`load_results` - every stored record of one job kind under a cache folder.
    * :func:`bad_result` - why a stored result breaks the results' schema, or ``None``.
    * :func:`risk_key` - the key of a risk level in a result's ``by_risk``.

A record is what :func:`~gdc_wrappers.lab.runner.sweep.run_sweep` writes: the job, its
key, the job function's result, the versions and the wall time. It is the only thing the
report room sees of a run.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "RESULT_FIELDS",
    "bad_result",
    "json_float",
    "jsonable",
    "load_results",
    "nan_grid",
    "risk_key",
]


def risk_key(risk: float) -> str:
    """The key of a risk level in a result's ``by_risk``: ``f"{risk:g}"``.

    Example:
        >>> risk_key(0.25), risk_key(2)
        ('0.25', '2')
    """
    return f"{float(risk):g}"


def json_float(value: float) -> float | None:
    """``float(value)``, or ``None`` where it is not finite (JSON has no NaN).

    Example:
        >>> json_float(1), json_float(float("nan"))
        (1.0, None)
    """
    return float(value) if math.isfinite(value) else None


def jsonable(value: Any) -> Any:
    """A JSON-friendly copy: mappings with string keys, arrays and tuples to lists,
    non-finite floats to ``None``.

    Example:
        >>> jsonable({"a": np.array([1.0, np.inf]), 2: (3, float("nan"))})
        {'a': [1.0, None], '2': [3, None]}
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def nan_grid(rows: Sequence[Sequence[float | None]]) -> NDArray[np.float64]:
    """A stored grid (``None`` where a value was missing) as a float array with NaN there.

    Example:
        >>> nan_grid([[1.0, None]]).tolist()
        [[1.0, nan]]
    """
    return np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)


def _rate(v: Any) -> bool:
    return _number(v) and 0.0 <= v <= 1.0


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and all(map(_number, v))


RESULT_FIELDS: dict[str, tuple[str, Any]] = {
    "success_rate": ("a number in [0, 1]", _rate),
    "violation_rate": ("a number in [0, 1]", _rate),
    "crash_rate": ("a number in [0, 1]", _rate),
    "mean_return": ("a finite number", _number),
    "train_seconds": ("a finite number", _number),
    "steps_per_second": ("a finite number", _number),
    "peak_rss_mb": ("a finite number", _number),
    "median_edge_ridden": ("a finite number or null", lambda v: v is None or _number(v)),
    "median_clearance": ("a finite number or null", lambda v: v is None or _number(v)),
    "episodes": ("an integer >= 0", _count),
    "steps": ("an integer >= 0", _count),
    "seed": ("an integer >= 0", _count),
    "returns": ("a list of finite numbers", _numbers),
    "episode_costs": ("a list of finite numbers", _numbers),
    "lengths": ("a list of integers >= 0", lambda v: isinstance(v, list) and all(map(_count, v))),
    "by_risk": ("an object", lambda v: isinstance(v, dict)),
}
"""The fields job results share, at any depth: name -> (what it must be, its check).

The job functions write non-finite numbers as ``null`` (:func:`jsonable`), so a NaN or
infinity anywhere in a stored result means the file was edited."""


def bad_result(result: Any, job: dict[str, Any] | None = None) -> str | None:
    """Why ``result`` (a stored job result) breaks the schema, or ``None`` where it holds.

    ``result`` is an object; no number in it is NaN or infinite; every field of
    :data:`RESULT_FIELDS`, at any depth, is what it must be; and ``seed``, ``variant`` at
    its top level are the ``job``'s.

    Example:
        >>> bad_result({"success_rate": 1.5})
        "result['success_rate'] is 1.5, expected a number in [0, 1]"
    """
    if not isinstance(result, dict):
        return f"the result is {type(result).__name__}, expected an object"
    stack: list[tuple[str, Any]] = [("result", result)]
    while stack:
        where, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            return f"{where} is {value}"
        if isinstance(value, dict):
            for key, item in value.items():
                here = f"{where}[{key!r}]"
                if key in RESULT_FIELDS:
                    expected, check = RESULT_FIELDS[key]
                    if not check(item):
                        return f"{here} is {str(item)[:40]}, expected {expected}"
                stack.append((here, item))
        elif isinstance(value, list):
            stack.extend((f"{where}[{i}]", item) for i, item in enumerate(value))
    for key in ("seed", "variant"):
        if job is not None and key in result and key in job and result[key] != job[key]:
            return f"result[{key!r}] is {result[key]!r}, the job's is {job[key]!r}"
    return None


def load_results(cache_dir: str | os.PathLike[str], experiment: str) -> list[dict[str, Any]]:
    """Every record stored under ``<cache_dir>/<experiment>/``, sorted by variant, setting
    and seed (unreadable files, files that are not records and results that break
    :func:`bad_result`'s schema are skipped with a warning)."""
    folder = Path(cache_dir) / experiment
    records = []
    for p in sorted(folder.glob("*.json")):
        if p.name.startswith("."):  # a write in progress (atomic_path's temporary file)
            continue
        try:
            record = json.loads(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            warnings.warn(f"skipping unreadable sweep cache file {p} ({err})", stacklevel=2)
            continue
        if not (isinstance(record, dict) and isinstance(record.get("job"), dict)):
            warnings.warn(f"skipping sweep cache file {p}: not a job record", stacklevel=2)
        elif (why := bad_result(record.get("result"), record["job"])) is not None:
            warnings.warn(f"skipping sweep cache file {p}: {why}", stacklevel=2)
        else:
            records.append(record)
    return sorted(
        records,
        key=lambda r: (
            r["job"]["variant"],
            json.dumps(r["job"]["setting"], sort_keys=True),
            r["job"]["seed"],
        ),
    )
