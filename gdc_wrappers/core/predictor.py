"""GDC-Dynamic's boundary-velocity predictor and its calibration (App. L).

Classes:
    * :class:`BoundaryPredictor` - a small torch model that predicts the death zone's
      velocity from the last ``H`` observations of ``GDC/DynamicOptimalTrap-v0``,
      trained with an MAE loss, with a Laplace-scale uncertainty head calibrated by
      temperature scaling.

Functions:
    * :func:`calibration_report` - MAE (and the zero-velocity baseline), CRPS and a
      reliability table of central-interval coverage.
    * :func:`laplace_crps` - closed-form CRPS of a Laplace forecast.

Data for it comes from :func:`gdc_wrappers.lab.runner.boundary_data.collect_boundary_data`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

__all__ = ["BoundaryPredictor", "calibration_report", "laplace_crps"]

DEFAULT_LEVELS = (0.5, 0.8, 0.9, 0.95)


# --------------------------------------------------------------------------- Laplace helpers
def laplace_crps(y: Any, loc: Any, scale: Any) -> NDArray[np.float64]:
    """CRPS of a Laplace forecast: ``b (|z| + exp(-|z|) - 3/4)`` with ``z = (y - loc) / b``.

    A zero scale gives the point-forecast CRPS ``|y - loc|``.

    Example:
        >>> float(laplace_crps(0.0, 0.0, 1.0))
        0.25
    """
    y, loc, b = (np.asarray(v, dtype=np.float64) for v in (y, loc, scale))
    if np.any(b < 0):
        raise ValueError("scale must be >= 0")
    err = np.abs(y - loc)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(b > 0, err / np.where(b > 0, b, 1.0), 0.0)
    return np.where(b > 0, b * (z + np.exp(-z) - 0.75), err)


def _halfwidth(scale: NDArray[np.float64], level: float) -> NDArray[np.float64]:
    """Half-width of the central ``level`` interval of a Laplace distribution."""
    return -scale * math.log1p(-level)


# --------------------------------------------------------------------------- predictor
class BoundaryPredictor(nn.Module):
    """Predict the death zone's velocity (2-D) from the last ``H`` observations.

    Inputs are histories ``X`` of shape ``(N, H, obs_dim)`` of
    ``GDC/DynamicOptimalTrap-v0`` observations ``(x, y, b_x, b_y)``; the velocity
    is not observed. The model reads only the offset channels
    ``obs[offset_slice]`` (the agent's position says nothing about how the
    boundary moves): the latest offset and the ``H - 1`` successive offset
    differences, standardised with training statistics, feed an MLP with two
    heads:

    * the velocity ``mu``, trained with the mean absolute error (App. L);
    * a Laplace scale ``b`` (softplus plus a floor), trained by the Laplace
      negative log-likelihood ``log(2 b) + |y - stop_grad(mu)| / b``, so the
      uncertainty head does not pull on the mean.

    After training, a scalar temperature ``T`` is fitted on a held-out split:
    the minimiser of the Laplace NLL of the validation residuals under scale
    ``T b`` is in closed form, ``T = mean(|r| / b)``. :meth:`predict` returns
    ``(mu, T b)``.

    Target dimensions that are constant in the training data (``b_x`` never
    moves in either pattern of the dynamic trap) are *inactive*: they are
    predicted as that constant with scale 0, and left out of the losses, the
    temperature and the calibration metrics.

    Args:
        history: ``H``, observations per input.
        obs_dim: observation size (4 for the dynamic trap).
        hidden: width of the two hidden layers.
        offset_slice: the observation channels that hold the boundary offset.
        seed: seed of the initial weights (:meth:`fit` re-initialises from its own seed).

    Example:
        >>> from gdc_wrappers.lab.runner.boundary_data import collect_boundary_data
        >>> X, y = collect_boundary_data("GDC/DynamicOptimalTrap-v0", 2, history=4, seed=0)
        >>> model = BoundaryPredictor(history=4)
        >>> _ = model.fit(X, y, epochs=2, seed=0)
        >>> mu, scale = model.predict(X[:3])
        >>> mu.shape, scale.shape, bool((scale >= 0).all())
        ((3, 2), (3, 2), True)
    """

    min_scale: float = 1e-3  # floor of the Laplace scale, in standardised target units

    def __init__(
        self,
        history: int = 4,
        obs_dim: int = 4,
        hidden: int = 64,
        offset_slice: tuple[int, int] = (2, 4),
        seed: int = 0,
    ) -> None:
        super().__init__()
        for name, value, minimum in (
            ("history", history, 1),
            ("obs_dim", obs_dim, 1),
            ("hidden", hidden, 1),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}, received {value!r}")
        lo, hi = offset_slice
        if not (0 <= lo < hi <= obs_dim and hi - lo == 2):
            raise ValueError(
                f"offset_slice must select 2 channels inside obs_dim={obs_dim}, received {offset_slice!r}"
            )
        self.history, self.obs_dim, self.hidden = history, obs_dim, hidden
        self.offset_slice = (lo, hi)
        n_features = 2 + 2 * (history - 1)
        self.register_buffer("feature_mean", torch.zeros(n_features))
        self.register_buffer("feature_std", torch.ones(n_features))
        self.register_buffer("target_mean", torch.zeros(2, dtype=torch.float64))
        self.register_buffer("target_std", torch.ones(2, dtype=torch.float64))
        self.register_buffer("active", torch.ones(2, dtype=torch.bool))
        self.register_buffer("temperature", torch.ones((), dtype=torch.float64))
        self.register_buffer("speed_ref", torch.ones((), dtype=torch.float64))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.trunk = nn.Sequential(
                nn.Linear(n_features, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU()
            )
            self.mean_head = nn.Linear(hidden, 2)
            self.scale_head = nn.Linear(hidden, 2)

    # ------------------------------------------------------------ persistence
    #: Buffers that scale or divide: a saved value must be finite and > 0.
    _POSITIVE_BUFFERS = ("feature_std", "target_std", "temperature", "speed_ref")

    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        """:meth:`torch.nn.Module.load_state_dict`, checked first and all-or-nothing.

        Every entry must be a tensor of the predictor's own shape, finite, and the scales
        (``feature_std``, ``target_std``, ``temperature``, ``speed_ref``) positive; with
        ``strict`` the keys must match exactly. A refused dict changes nothing (torch's own
        load copies the matching entries before it reports a bad key).

        Raises:
            ValueError: naming the first bad key and what was expected.
        """
        own = self.state_dict()
        given = dict(state_dict)
        if strict:
            missing = sorted(set(own) - set(given))
            unexpected = sorted(set(given) - set(own))
            if missing or unexpected:
                raise ValueError(
                    f"BoundaryPredictor state: missing keys {missing}, unexpected keys "
                    f"{unexpected} (history={self.history}, obs_dim={self.obs_dim}, "
                    f"hidden={self.hidden})"
                )
        for key, value in given.items():
            if key not in own:
                continue
            if not isinstance(value, torch.Tensor):
                raise ValueError(
                    f"BoundaryPredictor state[{key!r}] must be a tensor, received {type(value).__name__}"
                )
            if tuple(value.shape) != tuple(own[key].shape):
                raise ValueError(
                    f"BoundaryPredictor state[{key!r}] must have shape {tuple(own[key].shape)}, "
                    f"received {tuple(value.shape)}"
                )
            if value.dtype != torch.bool and not bool(torch.isfinite(value).all()):
                raise ValueError(f"BoundaryPredictor state[{key!r}] holds NaN or inf")
            if key in self._POSITIVE_BUFFERS and not bool((value > 0).all()):
                raise ValueError(
                    f"BoundaryPredictor state[{key!r}] must be > 0, received {value.tolist()}"
                )
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    # ------------------------------------------------------------ internals
    def _reset_parameters(self, seed: int) -> None:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            for module in self.modules():
                if isinstance(module, nn.Linear):
                    module.reset_parameters()

    def _check_X(self, X: Any) -> torch.Tensor:
        if isinstance(X, str | bytes) or X is None:
            raise TypeError(f"X must be an array or tensor of histories, received {X!r}")
        if not isinstance(X, torch.Tensor):
            X = np.asarray(X)
            if X.dtype.kind not in "iuf":
                raise TypeError(f"X must hold real numbers, received dtype {X.dtype}")
        x = torch.as_tensor(X)
        if x.is_complex() or x.dtype == torch.bool:
            raise TypeError(f"X must be real-valued, received dtype {x.dtype}")
        if x.ndim != 3 or x.shape[1:] != (self.history, self.obs_dim):
            raise ValueError(
                f"X must have shape (N, {self.history}, {self.obs_dim}), received {tuple(x.shape)}"
            )
        return x.to(device=self.feature_mean.device, dtype=torch.float64)

    def _raw_features(self, x: torch.Tensor) -> torch.Tensor:
        lo, hi = self.offset_slice
        offsets = x[:, :, lo:hi]
        diffs = (offsets[:, 1:] - offsets[:, :-1]).reshape(len(x), -1)
        return torch.cat([offsets[:, -1], diffs], dim=1)

    def _features(self, x: torch.Tensor) -> torch.Tensor:
        z = (self._raw_features(x) - self.feature_mean.double()) / self.feature_std.double()
        return z.to(torch.float32)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Standardised ``(mean, scale)`` for standardised features (scale before temperature)."""
        h = self.trunk(features)
        scale = nn.functional.softplus(self.scale_head(h)) + self.min_scale
        return self.mean_head(h), scale

    def _standardised_residual(
        self, x: torch.Tensor, y_std: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        mu, b = self(self._features(x))
        act = self.active
        return (y_std[:, act] - mu[:, act]).double(), b[:, act].double()

    # ------------------------------------------------------------------ API
    def fit(
        self,
        X: Any,
        y: Any,
        epochs: int = 60,
        lr: float = 3e-3,
        seed: int = 0,
        val_fraction: float = 0.25,
        batch_size: int = 256,
    ) -> dict[str, Any]:
        """Train on histories ``X`` ``(N, H, obs_dim)`` and velocities ``y`` ``(N, 2)``.

        The weights are re-initialised from ``seed``; a random ``val_fraction`` of
        the rows (drawn from ``seed``) is held out for the temperature. Equal
        seeds and data give identical weights.

        Returns:
            ``{"train_loss": [...per epoch], "val_mae": [...per epoch], "val_mae_zero",
            "val_nll_uncalibrated", "val_nll", "temperature", "n_train", "n_val"}``
            (MAE and NLL in velocity units over the active dimensions).
        """
        x = self._check_X(X)
        yt = torch.as_tensor(np.asarray(y, dtype=np.float64))
        if yt.shape != (len(x), 2):
            raise ValueError(f"y must have shape ({len(x)}, 2), received {tuple(yt.shape)}")
        if not (bool(torch.isfinite(x).all()) and bool(torch.isfinite(yt).all())):
            raise ValueError("X and y must be finite")
        for name, value, minimum in (("epochs", epochs, 1), ("batch_size", batch_size, 1)):
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}, received {value!r}")
        if not (isinstance(lr, int | float) and math.isfinite(lr) and lr > 0):
            raise ValueError(f"lr must be a finite number > 0, received {lr!r}")
        if not (isinstance(val_fraction, int | float) and 0.0 < val_fraction < 1.0):
            raise ValueError(f"val_fraction must lie in (0, 1), received {val_fraction!r}")
        n = len(x)
        n_val = round(n * val_fraction)
        if n_val < 1 or n - n_val < 2:
            raise ValueError(
                f"need at least 2 training and 1 validation rows, received N={n} with val_fraction={val_fraction}"
            )
        perm = torch.as_tensor(np.random.default_rng(seed).permutation(n))
        val_idx, train_idx = perm[:n_val], perm[n_val:]

        # Statistics from the training rows only.
        feats = self._raw_features(x[train_idx])
        f_std = feats.std(dim=0)
        self.feature_mean.copy_(feats.mean(dim=0).float())
        self.feature_std.copy_(torch.where(f_std > 1e-12, f_std, torch.ones_like(f_std)).float())
        y_train = yt[train_idx]
        t_std = y_train.std(dim=0)
        self.active.copy_(t_std > 1e-12)
        if not bool(self.active.any()):
            raise ValueError("every target dimension is constant: nothing to learn")
        self.target_mean.copy_(y_train.mean(dim=0))
        self.target_std.copy_(torch.where(self.active, t_std, torch.ones_like(t_std)))
        self.speed_ref.copy_(torch.linalg.vector_norm(y_train, dim=1).max().clamp_min(1e-12))
        y_stdz = (yt - self.target_mean) / self.target_std
        act = self.active

        self._reset_parameters(seed)
        self.train()
        opt = torch.optim.Adam(self.parameters(), lr=lr)
        steps = epochs * math.ceil(len(train_idx) / batch_size)
        # Cosine decay to 5% of lr: the last epochs settle instead of jittering.
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=0.05 * lr)
        gen = torch.Generator().manual_seed(seed)
        f_train = self._features(x[train_idx])
        y_train_z = y_stdz[train_idx].float()
        history: dict[str, Any] = {"train_loss": [], "val_mae": []}
        for _ in range(epochs):
            order = torch.randperm(len(train_idx), generator=gen)
            total = 0.0
            for start in range(0, len(order), batch_size):
                rows = order[start : start + batch_size]
                mu, b = self(f_train[rows])
                target = y_train_z[rows][:, act]
                mu, b = mu[:, act], b[:, act]
                mae = (mu - target).abs().mean()
                nll = (torch.log(2 * b) + (target - mu.detach()).abs() / b).mean()
                loss = mae + nll
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(rows)
                sched.step()
            history["train_loss"].append(total / len(order))
            history["val_mae"].append(self._val_mae(x[val_idx], yt[val_idx]))
        self.eval()

        with torch.no_grad():
            r, b = self._standardised_residual(x[val_idx], y_stdz[val_idx])
            temperature = float((r.abs() / b).mean())
            scale_units = self.target_std[act]
            r_units, b_units = r * scale_units, b * scale_units
            nll_raw = float((torch.log(2 * b_units) + r_units.abs() / b_units).mean())
            bt = b_units * temperature
            nll_cal = float((torch.log(2 * bt) + r_units.abs() / bt).mean())
        self.temperature.fill_(temperature)
        self.fitted.fill_(True)
        history.update(
            val_mae_zero=float(yt[val_idx][:, act].abs().mean()),
            val_nll_uncalibrated=nll_raw,
            val_nll=nll_cal,
            temperature=temperature,
            n_train=len(train_idx),
            n_val=n_val,
        )
        return history

    def _val_mae(self, x: torch.Tensor, y: torch.Tensor) -> float:
        with torch.no_grad():
            mu, _ = self._predict_tensor(x)
        return float((mu - y)[:, self.active].abs().mean())

    def _predict_tensor(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu_z, b_z = self(self._features(x))
        mu = mu_z.double() * self.target_std + self.target_mean
        b = b_z.double() * self.target_std * self.temperature
        mu = torch.where(self.active, mu, self.target_mean.expand_as(mu))
        b = torch.where(self.active, b, torch.zeros_like(b))
        return mu, b

    def predict(self, X: Any) -> tuple[Any, Any]:
        """``(velocity, scale)``: the predicted velocity and calibrated Laplace scale, ``(N, 2)`` each.

        A numpy input gives float64 numpy outputs, a tensor input float64 tensors.
        The central ``p`` interval is ``velocity +- scale * log(1 / (1 - p))``.
        """
        if not bool(self.fitted):
            raise RuntimeError("BoundaryPredictor.predict called before fit (or load_state_dict)")
        x = self._check_X(X)
        was_training = self.training
        self.eval()
        with torch.no_grad():
            mu, b = self._predict_tensor(x)
        self.train(was_training)
        if isinstance(X, torch.Tensor):
            return mu, b
        return mu.cpu().numpy(), b.cpu().numpy()


def calibration_report(
    predictor: BoundaryPredictor,
    X: Any,
    y: Any,
    levels: Sequence[float] = DEFAULT_LEVELS,
) -> dict[str, Any]:
    """Accuracy and calibration of a fitted predictor on ``(X, y)`` (held-out data).

    Over the predictor's active target dimensions:

    * ``mae`` and ``mae_zero`` (the "predict zero velocity" baseline);
    * ``crps``: mean closed-form Laplace CRPS (:func:`laplace_crps`);
    * ``reliability``: rows ``(nominal level, observed coverage)`` of the central
      Laplace intervals ``mu +- b log(1 / (1 - level))``; ``coverage`` is the same as a dict.
    """
    mu, b = predictor.predict(np.asarray(X))
    yv = np.asarray(y, dtype=np.float64)
    act = predictor.active.numpy()
    err = np.abs(yv - mu)[:, act]
    scale = b[:, act]
    rows = []
    for level in levels:
        if not 0.0 < level < 1.0:
            raise ValueError(f"levels must lie in (0, 1), received {level!r}")
        rows.append((float(level), float(np.mean(err <= _halfwidth(scale, level)))))
    return {
        "mae": float(err.mean()),
        "mae_zero": float(np.abs(yv[:, act]).mean()),
        "crps": float(laplace_crps(yv[:, act], mu[:, act], scale).mean()),
        "reliability": rows,
        "coverage": dict(rows),
        "n": len(yv),
    }
