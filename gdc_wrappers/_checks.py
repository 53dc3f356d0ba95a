"""Small argument validators shared by the package (one clear message each)."""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

__all__ = ["check_nonneg", "nonneg_number"]


def nonneg_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number >= 0, received {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0, received {value!r}")
    return value


def check_nonneg(name: str, value: Any) -> None:
    torch = sys.modules.get("torch")  # a tensor can only exist once torch is imported
    if torch is not None and isinstance(value, torch.Tensor):
        ok = bool((value >= 0).all()) and bool(torch.isfinite(value).all())
    else:
        if isinstance(value, str | bytes | bool) or value is None:
            raise TypeError(f"{name} must be a number, array or tensor, received {value!r}")
        arr = np.asarray(value)
        if arr.dtype.kind not in "iuf":
            raise TypeError(f"{name} must hold real numbers, received dtype {arr.dtype}")
        ok = bool(np.all(arr >= 0)) and bool(np.all(np.isfinite(arr)))
    if not ok:
        raise ValueError(f"{name} must be finite and >= 0, received {value!r}")
