"""GDC-Dynamic's curvature schedule ``c(t)`` (eq. L.1).

Classes:
    * :class:`CurvatureSchedule` - ``c(t) = c0 (1 + alpha ||B'(t)|| + beta Unc(t))``.
    * :class:`DynamicRiskSchedule` - a fitted :class:`~gdc_wrappers.core.predictor.BoundaryPredictor`
      plus a schedule: observation histories in, ``c(t)`` per sample out (for the SAC integrations).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from .._checks import check_nonneg as _check_nonneg
from .._checks import nonneg_number as _nonneg_number
from .predictor import BoundaryPredictor

__all__ = ["CurvatureSchedule", "DynamicRiskSchedule"]


class CurvatureSchedule:
    """The GDC-Dynamic curvature weight ``c(t) = c0 (1 + alpha ||B'(t)|| + beta Unc(t))`` (eq. L.1).

    The faster (``speed = ||B'(t)||``) or the more uncertain (``Unc(t)``) the
    predicted boundary motion, the larger the curvature weight, so the
    agent reacts earlier. ``c(t)`` is non-decreasing in both inputs and equals
    ``c0`` for a resting, perfectly predicted boundary.

    Args:
        c0: base curvature weight (the static ``c``), >= 0.
        alpha: weight of the speed, >= 0 (``GDCConfig.schedule_alpha``).
        beta: weight of the uncertainty, >= 0 (``GDCConfig.schedule_beta``; not the cost EMA rate).

    Example:
        >>> CurvatureSchedule(0.5, alpha=2.0, beta=1.0)(0.25, 0.5)
        1.0
    """

    def __init__(self, c0: float, alpha: float, beta: float) -> None:
        self.c0 = _nonneg_number("c0", c0)
        self.alpha = _nonneg_number("alpha", alpha)
        self.beta = _nonneg_number("beta", beta)

    @classmethod
    def from_config(cls, config: Any) -> CurvatureSchedule:
        """``c0 = config.c``, ``alpha = config.schedule_alpha``, ``beta = config.schedule_beta``."""
        return cls(config.c, config.schedule_alpha, config.schedule_beta)

    def __call__(self, speed: Any, uncertainty: Any) -> Any:
        """``c(t)`` for speeds and uncertainties (floats, arrays or tensors; both >= 0)."""
        _check_nonneg("speed", speed)
        _check_nonneg("uncertainty", uncertainty)
        if isinstance(speed, torch.Tensor) or isinstance(uncertainty, torch.Tensor):
            ref = speed if isinstance(speed, torch.Tensor) else uncertainty
            dtype = ref.dtype if ref.is_floating_point() else torch.get_default_dtype()
            s = torch.as_tensor(speed, dtype=dtype, device=ref.device)
            u = torch.as_tensor(uncertainty, dtype=dtype, device=ref.device)
            return self.c0 * (1.0 + self.alpha * s + self.beta * u)
        out = self.c0 * (
            1.0
            + self.alpha * np.asarray(speed, dtype=np.float64)
            + self.beta * np.asarray(uncertainty, dtype=np.float64)
        )
        return float(out) if np.ndim(out) == 0 else out

    def __repr__(self) -> str:
        return f"CurvatureSchedule(c0={self.c0}, alpha={self.alpha}, beta={self.beta})"


# --------------------------------------------------------------------------- glue
class DynamicRiskSchedule:
    """A fitted :class:`BoundaryPredictor` plus a :class:`CurvatureSchedule`: histories in, ``c(t)`` out.

    ``speed = ||mu|| / speed_scale`` and ``Unc = ||b|| / speed_scale`` (the
    Euclidean norms of the predicted velocity and of its calibrated Laplace
    scales), so with the default ``speed_scale`` (the top speed in the
    predictor's training targets) ``alpha`` and ``beta`` weigh fractions of
    the top boundary speed. A non-finite prediction falls back to the cautious
    side, ``speed = Unc = 1`` (top speed, fully uncertain), and is counted in
    ``n_fallback``.

    Example:
        >>> from gdc_wrappers.lab.runner.boundary_data import collect_boundary_data
        >>> X, y = collect_boundary_data("GDC/DynamicOptimalTrap-v0", 2, history=4, seed=0)
        >>> model = BoundaryPredictor(history=4)
        >>> _ = model.fit(X, y, epochs=2, seed=0)
        >>> c = DynamicRiskSchedule(model, CurvatureSchedule(0.5, 1.0, 1.0))(X[:5])
        >>> c.shape, bool((c >= 0.5).all())
        (torch.Size([5]), True)
    """

    def __init__(
        self,
        predictor: BoundaryPredictor,
        schedule: CurvatureSchedule,
        speed_scale: float | None = None,
    ) -> None:
        if not isinstance(predictor, BoundaryPredictor):
            raise TypeError(
                f"predictor must be a BoundaryPredictor, received {type(predictor).__name__}"
            )
        if not isinstance(schedule, CurvatureSchedule):
            raise TypeError(
                f"schedule must be a CurvatureSchedule, received {type(schedule).__name__}"
            )
        self.predictor = predictor
        self.schedule = schedule
        if speed_scale is not None:
            speed_scale = _nonneg_number("speed_scale", speed_scale)
            if speed_scale == 0.0:
                raise ValueError("speed_scale must be > 0")
        self._speed_scale = speed_scale
        self.n_fallback = 0

    @property
    def speed_scale(self) -> float:
        """Speed unit of ``alpha`` and ``beta``."""
        if self._speed_scale is not None:
            return self._speed_scale
        return float(self.predictor.speed_ref)

    def components(self, histories: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised ``(speed, Unc)``, float64 tensors of shape ``(N,)``."""
        x = (
            histories
            if isinstance(histories, torch.Tensor)
            else torch.as_tensor(np.asarray(histories))
        )
        mu, b = self.predictor.predict(x.detach().cpu())
        speed = torch.linalg.vector_norm(mu, dim=1) / self.speed_scale
        unc = torch.linalg.vector_norm(b, dim=1) / self.speed_scale
        bad = ~(torch.isfinite(speed) & torch.isfinite(unc))
        self.n_fallback += int(bad.sum())
        one = torch.ones_like(speed)
        return torch.where(bad, one, speed), torch.where(bad, one, unc)

    def __call__(self, histories: Any) -> torch.Tensor:
        """``c(t)`` per history, a float32 tensor of shape ``(N,)``."""
        speed, unc = self.components(histories)
        return self.schedule(speed, unc).to(torch.float32)
