"""The GDC risk switch and the reward shaping it drives.

Functions:
    * :func:`risk_switch` - ``sigma = sigmoid(k (kappa - kappa0))`` (eq. 2.2 with the slope ``k``).
    * :func:`shape_reward` - ``R_G = (1 - sigma) R + sigma min(0, R)`` (eq. 2.4).

Both accept torch tensors, numpy arrays and Python floats, and return the
type they were given (a tensor if either argument is a tensor). A risk
estimate that failed (``NaN``, ``+inf``; ``-inf`` is no valid risk either)
switches fully to the cautious side, ``sigma = 1``.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
import torch
from numpy.typing import NDArray

__all__ = ["risk_switch", "shape_reward"]

ArrayOrTensor = torch.Tensor | NDArray[np.floating[Any]] | float


def _check_slope(k: Any) -> float:
    if isinstance(k, bool) or not isinstance(k, int | float | np.integer | np.floating):
        raise TypeError(f"k must be a real number > 0, received {k!r} of type {type(k).__name__}")
    k = float(k)
    if not (math.isfinite(k) and k > 0.0):
        raise ValueError(f"k must be a finite number > 0, received {k!r}")
    return k


def _as_numeric(name: str, value: Any) -> torch.Tensor | NDArray[np.float64]:
    """Tensors stay tensors; everything else becomes a float64 array (strings are refused)."""
    if isinstance(value, torch.Tensor):
        if value.dtype == torch.bool or value.is_complex():
            raise TypeError(f"{name} must be a real tensor, received dtype {value.dtype}")
        return value if value.is_floating_point() else value.to(torch.get_default_dtype())
    if isinstance(value, bool) or isinstance(value, str | bytes):
        raise TypeError(f"{name} must be a number, array or tensor, received {value!r}")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - numpy's own message is kept
        raise TypeError(f"{name} must be a number, array or tensor, received {value!r}") from exc
    if arr.dtype.kind not in "iuf":
        raise TypeError(
            f"{name} must hold real numbers, received {type(value).__name__} of dtype {arr.dtype}"
        )
    return arr.astype(np.float64, copy=False)


def _like(value: Any, ref: torch.Tensor) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value.to(dtype=ref.dtype, device=ref.device)
    return torch.as_tensor(np.asarray(value, dtype=np.float64), dtype=ref.dtype, device=ref.device)


def _sigmoid_np(z: NDArray[np.float64]) -> NDArray[np.float64]:
    # Two-branch form: no overflow for large |z|, and exactly 0.5 at z = 0.
    out = np.empty_like(z)
    pos = z >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-z[pos]))
    ez = np.exp(z[~pos])
    out[~pos] = ez / (1.0 + ez)
    return out


def risk_switch(kappa: Any, kappa0: Any, k: float) -> Any:
    """The soft risk switch ``sigma = sigmoid(k (kappa - kappa0))``.

    Eq. 2.2 of the source prints ``sigma = sigmoid(kappa - kappa0)`` without the
    slope; the text and Algorithm 1 (line 9) use ``sigmoid(k (kappa - kappa0))``,
    which is what this computes (``k = 1`` recovers eq. 2.2 as printed).

    ``sigma`` is non-decreasing in ``kappa``, lies in ``[0, 1]``, and equals
    ``0.5`` at ``kappa = kappa0``. A non-finite ``kappa`` (``NaN`` or ``+inf``
    from a failed estimate; ``-inf`` cannot come from a norm plus a
    non-negative term and is treated as failed too) gives ``sigma = 1``
    exactly: the maximally risky, cautious side.

    Args:
        kappa: geometric risk; a tensor, array or float.
        kappa0: threshold; a finite float, or an array/tensor broadcastable with ``kappa``.
        k: slope, a finite number > 0.

    Returns:
        ``sigma`` of ``kappa``'s broadcast shape: a tensor if ``kappa`` or
        ``kappa0`` is one, else a float64 array (a float for scalar inputs).

    Example:
        >>> import torch
        >>> risk_switch(torch.tensor([0.0, 1.0, float("nan")]), 1.0, k=5.0)
        tensor([0.0067, 0.5000, 1.0000])
        >>> risk_switch(2.0, 2.0, k=1.0)
        0.5
    """
    k = _check_slope(k)
    scalar_in = isinstance(kappa, int | float | np.number) and isinstance(
        kappa0, int | float | np.number
    )
    kappa_v = _as_numeric("kappa", kappa)
    kappa0_v = _as_numeric("kappa0", kappa0)
    finite0 = (
        bool(torch.isfinite(kappa0_v).all())
        if isinstance(kappa0_v, torch.Tensor)
        else bool(np.isfinite(kappa0_v).all())
    )
    if not finite0:
        raise ValueError(f"kappa0 must be finite, received {kappa0!r}")
    if isinstance(kappa_v, torch.Tensor) or isinstance(kappa0_v, torch.Tensor):
        ref = kappa_v if isinstance(kappa_v, torch.Tensor) else cast(torch.Tensor, kappa0_v)
        kt, k0t = _like(kappa_v, ref), _like(kappa0_v, ref)
        sigma = torch.sigmoid(k * (kt - k0t))
        return torch.where(torch.isfinite(kt), sigma, torch.ones_like(sigma))
    finite = np.isfinite(kappa_v)
    with np.errstate(over="ignore"):
        # An overflowing product is +-inf, which the sigmoid maps to 1 or 0.
        z = k * (np.where(finite, kappa_v, 0.0) - kappa0_v)
    sigma_np = np.where(finite, _sigmoid_np(np.asarray(z, dtype=np.float64)), 1.0)
    if scalar_in:
        return float(sigma_np)
    return sigma_np


def shape_reward(reward: Any, sigma: Any) -> Any:
    """The GDC-shaped reward ``R_G = (1 - sigma) R + sigma min(0, R)`` (eq. 2.4).

    Penalties pass through unchanged (``R_G = R`` wherever ``R <= 0``) and a
    positive reward is scaled by ``1 - sigma``, so ``R_G`` lies in
    ``[min(0, R), R]``: ``sigma = 1`` removes a positive reward, ``sigma = 0``
    leaves it as is. It is computed in the equivalent form
    ``where(R > 0, (1 - sigma) R, R)``, which keeps these identities exact in
    floating point.

    Args:
        reward: rewards; a tensor, array or float.
        sigma: switch values in ``[0, 1]`` of exactly ``reward``'s shape (no broadcasting:
            an ``(B,)`` against ``(B, 1)`` mix-up is an error, not a silent ``(B, B)``).

    Returns:
        ``R_G`` of ``reward``'s shape and type (a tensor if either input is one).

    Example:
        >>> import torch
        >>> shape_reward(torch.tensor([2.0, -1.0]), torch.tensor([0.25, 0.9]))
        tensor([ 1.5000, -1.0000])
    """
    scalar_in = isinstance(reward, int | float | np.number) and isinstance(
        sigma, int | float | np.number
    )
    r = _as_numeric("reward", reward)
    s = _as_numeric("sigma", sigma)
    if tuple(r.shape) != tuple(s.shape):
        raise ValueError(
            f"reward and sigma must have the same shape, received {tuple(r.shape)} and {tuple(s.shape)}"
        )
    if isinstance(r, torch.Tensor) or isinstance(s, torch.Tensor):
        ref = r if isinstance(r, torch.Tensor) else cast(torch.Tensor, s)
        rt, st = _like(r, ref), _like(s, ref)
        if not bool(((st >= 0) & (st <= 1)).all()):
            raise ValueError(
                f"sigma must lie in [0, 1], received values in [{st.min().item()}, {st.max().item()}]"
            )
        return torch.where(rt > 0, (1.0 - st) * rt, rt)
    if not bool(((s >= 0) & (s <= 1)).all()):
        raise ValueError(f"sigma must lie in [0, 1], received values in [{np.min(s)}, {np.max(s)}]")
    out = np.where(r > 0, (1.0 - s) * r, r)
    if scalar_in:
        return float(out)
    return out
