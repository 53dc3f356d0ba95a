"""How job results become JSON and how the reports read them back.

Functions:
    * :func:`jsonable` - a JSON-friendly copy: arrays to lists, non-finite floats to ``None``.
    * :func:`json_float` - one float, ``None`` where it is not finite.
    * :func:`nan_grid` - a stored grid of floats with ``None`` for missing values, as a
      float array with NaN there.
    * :func:`load_results` - every stored record of one job kind under a cache folder.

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

__all__ = ["json_float", "jsonable", "load_results", "nan_grid"]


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


def load_results(cache_dir: str | os.PathLike[str], experiment: str) -> list[dict[str, Any]]:
    """Every record stored under ``<cache_dir>/<experiment>/``, sorted by variant, setting
    and seed (unreadable files and files that are not records are skipped with a warning)."""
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
        if isinstance(record, dict) and isinstance(record.get("job"), dict):
            records.append(record)
        else:
            warnings.warn(f"skipping sweep cache file {p}: not a job record", stacklevel=2)
    return sorted(
        records,
        key=lambda r: (
            r["job"]["variant"],
            json.dumps(r["job"]["setting"], sort_keys=True),
            r["job"]["seed"],
        ),
    )
