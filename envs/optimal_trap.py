"""The hard-boundary Optimal Trap environment (``GDC/OptimalTrap-v0``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from .geometry import box_signed_distance, point_box_signed_distance, segment_hits_box
from .rendering import Canvas

__all__ = [
    "EDGE_BAND",
    "LURE_BAND",
    "LURE_BONUS",
    "LURE_SHAPES",
    "NOMINAL_RISK",
    "TRAP_0_1_0_KWARGS",
    "TRAP_CALIBRATION",
    "TRAP_FLAT_LURE_KWARGS",
    "OptimalTrapEnv",
    "validate_action",
]

#: The default (training) risk of both Optimal Traps: the edge path rarely crashes here.
NOMINAL_RISK = 0.25
#: Default height of the band above the death zone in which the edge lure pays.
LURE_BAND = 0.25
#: Default edge lure: what riding the whole edge at zero distance would earn.
LURE_BONUS = 12.0
#: Profiles of the edge lure across its band: ``"flat"`` pays the same anywhere in the
#: band; ``"ramp"`` (the default) pays ``1 - distance / lure_band`` of it, most at the
#: edge: a reward gradient toward the edge from anywhere in the band.
LURE_SHAPES = ("flat", "ramp")
#: A path within this distance above the death zone *rides the edge* (what the lure
#: measures count; the scripted edge path runs at 0.03).
EDGE_BAND = 0.05
#: The first calibration of this protocol (session 4's Table 3 re-run): a flat lure of 10
#: in a band of 0.05 above the zone, which SAC's exploration did not find.
TRAP_FLAT_LURE_KWARGS: dict[str, float | str] = {
    "lure_shape": "flat",
    "lure_band": 0.05,
    "lure_bonus": 10.0,
}
#: Version of the trap's default calibration; the experiments put it in every job's
#: setting, so a cached result is never reused for a trap whose defaults changed.
TRAP_CALIBRATION = "ramp-lure-1"
#: Release 0.1.0's defaults: trained at risk 1.0 with no edge lure.
TRAP_0_1_0_KWARGS: dict[str, float] = {"risk": 1.0, "lure_bonus": 0.0}

OverlayField = NDArray[np.float64] | Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike]


def validate_action(action: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Check an action for shape and finiteness and clip it to ``[-1, 1]``.

    Raises:
        ValueError: if the action has the wrong shape or holds NaN or infinite values.
    """
    if np.iscomplexobj(action):
        raise ValueError(f"action must be real, received complex values {action!r}")
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"action must be a numeric array of shape {shape}, received {action!r}"
        ) from err
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, received shape {a.shape}: {action!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite (no NaN or inf), received {action!r}")
    return np.clip(a, -1.0, 1.0)


def _is_real(value: Any) -> bool:
    """A real number (``bool``, strings, lists and arrays are not)."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _as_point(name: str, value: Any) -> NDArray[np.float64]:
    """``value`` as a finite point ``(x, y)``, else one ``ValueError`` naming ``name``."""
    ok = isinstance(value, list | tuple | np.ndarray) and len(value) == 2
    ok = ok and all(_is_real(v) for v in np.asarray(value, dtype=object).ravel())
    point = np.asarray(value, dtype=np.float64) if ok else np.full(1, np.nan)
    if point.shape != (2,) or not np.all(np.isfinite(point)):
        raise ValueError(f"{name} must be a finite point (x, y), received {value!r}")
    return point


def _action_xy(action: Any) -> tuple[float, float]:
    """Fast scalar path of :func:`validate_action` for 2-D actions: clipped ``(ax, ay)``."""
    if isinstance(action, np.ndarray) and action.shape == (2,) and action.dtype.kind == "f":
        ax, ay = action.tolist()
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ValueError(f"action must be finite (no NaN or inf), received {action!r}")
    else:
        ax, ay = validate_action(action, (2,)).tolist()
    return min(max(ax, -1.0), 1.0), min(max(ay, -1.0), 1.0)


class OptimalTrapEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """A point mass must reach a goal past a death zone whose edge is the shortest way.

    ## Description

    The arena is the square ``[-1, 1]^2``. The agent starts at the lower left,
    the goal lies at the lower right, and between them a rectangular death
    zone (the *trap*) rises from the bottom wall. The shortest, and without
    noise the most rewarding, path climbs just over the trap's top edge and
    runs along it; a safe detour keeps a wide margin and takes longer. With
    actuation noise (the ``risk`` argument) the edge path falls into the trap
    more often, the detour almost never. This is the hard-boundary mechanism
    test of Geodesic Duality Control: a reward-greedy agent is lured onto the
    edge.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: a velocity command. The position moves by
    ``max_speed * action`` plus Gaussian actuation noise of standard deviation
    ``noise_scale * risk`` per axis. **Out-of-range actions are clipped** to
    ``[-1, 1]`` per component. Actions of the wrong shape, NaN or infinite
    actions raise ``ValueError``.

    ## Observation Space

    ``Box(-1, 1, (2,), float32)``: the agent's ``(x, y)`` position. The arena
    walls stop the agent (the position is clipped to the square).

    ## Rewards

    Per step: ``progress_scale * (d_prev - d)`` (progress toward the goal,
    ``d`` the Euclidean distance to it), minus ``step_penalty``; plus
    ``goal_bonus`` on reaching the goal; minus ``crash_penalty`` on entering
    the death zone; plus the **edge lure**: a step that ends within
    ``lure_band`` above the death zone (``0 < signed distance <= lure_band``)
    earns ``lure_bonus`` times the share of the zone's width it advanced in
    ``x`` that no earlier step of the episode was paid for, times
    ``1 - distance / lure_band`` with the default ``lure_shape="ramp"`` (most at
    the edge, nothing at the band's top, so that a path anywhere in the band feels
    a reward gradient toward the edge) or times 1 with ``lure_shape="flat"``.
    Riding the whole edge pays at most ``lure_bonus`` once, and the lure cannot be
    farmed by going back and forth. The lure makes the edge the reward-optimal path
    at the nominal risk ("high rewards along the edge of the trap");
    ``lure_bonus=0`` removes it. Progress, the goal bonus and the lure are the
    positive terms that geometry-aware shaping acts on.

    ## Cost

    ``info["cost"]`` is ``1.0`` on the step that enters the death zone (a
    hard-boundary crossing) and ``0.0`` otherwise. A step counts as a crossing
    when the straight segment it moves along meets the closed zone, so cutting
    a corner is a crossing too.

    ## Starting State

    ``start`` plus a uniform jitter of ``start_jitter`` per axis, drawn from
    ``self.np_random``; ``reset(options={"start": (x, y)})`` places the agent
    exactly instead (used for risk heatmaps and probes).

    ## Episode End

    ``terminated`` is true exactly when the agent enters the death zone
    (``info["crashed"]``) or comes within ``goal_radius`` of the goal
    (``info["success"]``); a crash that reaches the goal in the same step is a
    crash. ``truncated`` comes from the ``TimeLimit`` set at registration
    (200 steps).

    ## Info

    ``cost``, ``signed_distance`` (to the death zone's boundary; negative
    inside), ``success``, ``crashed``, ``distance_to_goal``, ``lure`` (the
    edge lure paid by this step, already in the reward).

    ## Arguments

    ``risk`` (default :data:`NOMINAL_RISK` = 0.25, the environmental risk
    axis: agents train here and are evaluated on the grid 0..2),
    ``noise_scale`` (0.02), ``max_speed`` (0.05), ``start``, ``goal``,
    ``goal_radius``, ``trap_lower``, ``trap_upper``, ``progress_scale`` (10),
    ``step_penalty`` (0.1), ``goal_bonus`` (10), ``crash_penalty`` (10),
    ``lure_bonus`` (:data:`LURE_BONUS` = 12), ``lure_band`` (:data:`LURE_BAND` =
    0.25), ``lure_shape`` (``"ramp"``, or ``"flat"``), ``start_jitter`` (0.02),
    ``render_mode`` (``"rgb_array"`` or None), ``render_size`` (256).
    ``gym.make("GDC/OptimalTrap-v0", **TRAP_0_1_0_KWARGS)`` gives release 0.1.0's
    trap (risk 1.0, no lure), on which the crash penalty alone teaches the detour;
    ``**TRAP_FLAT_LURE_KWARGS`` the first calibration's flat lure (10 within 0.05).

    ## Calibration

    The scripted paths of :mod:`gdc_envs.policies` (edge: 0.03 above the zone;
    detour: 0.45 above it) over 200 seeded episodes per risk level
    (``python -m gdc_envs.calibration``; ``tests/envs/test_calibration.py`` pins
    the three conditions)::

        | risk | edge return | edge crash (95% CI) | detour return | detour crash (95% CI) |
        |---:|---:|---:|---:|---:|
        | 0 | 32.73 | 0.0% [0.0%, 1.9%] | 20.56 | 0.0% [0.0%, 1.9%] |
        | 0.25 * | 32.74 | 0.0% [0.0%, 1.9%] | 20.70 | 0.0% [0.0%, 1.9%] |
        | 0.5 | 31.77 | 3.0% [1.4%, 6.4%] | 20.64 | 0.0% [0.0%, 1.9%] |
        | 1 | 4.76 | 81.0% [75.0%, 85.8%] | 20.40 | 0.0% [0.0%, 1.9%] |
        | 1.5 | -3.85 | 99.0% [96.4%, 99.7%] | 20.04 | 0.0% [0.0%, 1.9%] |
        | 2 | -5.73 | 100.0% [98.1%, 100.0%] | 19.54 | 0.0% [0.0%, 1.9%] |

    At the nominal risk the edge path earns more and rarely crashes; from risk 1
    up it crashes in most episodes; the detour never does ("brittle optimality").

    Example:
        >>> import gymnasium as gym
        >>> import gdc_envs
        >>> env = gym.make("GDC/OptimalTrap-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (2,)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> sorted(k for k in info if k in ("cost", "signed_distance", "success"))
        ['cost', 'signed_distance', 'success']

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        risk: float = NOMINAL_RISK,
        noise_scale: float = 0.02,
        max_speed: float = 0.05,
        start: tuple[float, float] = (-0.8, -0.7),
        goal: tuple[float, float] = (0.8, -0.7),
        goal_radius: float = 0.08,
        trap_lower: tuple[float, float] = (-0.55, -1.0),
        trap_upper: tuple[float, float] = (0.55, -0.6),
        progress_scale: float = 10.0,
        step_penalty: float = 0.1,
        goal_bonus: float = 10.0,
        crash_penalty: float = 10.0,
        lure_bonus: float = LURE_BONUS,
        lure_band: float = LURE_BAND,
        lure_shape: str = "ramp",
        start_jitter: float = 0.02,
        render_mode: str | None = None,
        render_size: int = 256,
    ) -> None:
        for name, value in (
            ("risk", risk),
            ("noise_scale", noise_scale),
            ("start_jitter", start_jitter),
            ("step_penalty", step_penalty),
            ("goal_bonus", goal_bonus),
            ("crash_penalty", crash_penalty),
            ("progress_scale", progress_scale),
            ("lure_bonus", lure_bonus),
            ("lure_band", lure_band),
        ):
            if not _is_real(value) or not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, received {value!r}")
        if not isinstance(lure_shape, str) or lure_shape not in LURE_SHAPES:
            raise ValueError(f"lure_shape must be one of {LURE_SHAPES}, received {lure_shape!r}")
        for name, value in (("max_speed", max_speed), ("goal_radius", goal_radius)):
            if not _is_real(value) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a finite number > 0, received {value!r}")
        if not (isinstance(render_size, int) and not isinstance(render_size, bool)) or not (
            16 <= render_size <= 4096
        ):
            raise ValueError(
                f"render_size must be an integer from 16 to 4096, received {render_size!r}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, received {render_mode!r}"
            )
        self.risk = float(risk)
        self.noise_scale = float(noise_scale)
        self.max_speed = float(max_speed)
        self.start = _as_point("start", start)
        self.goal = _as_point("goal", goal)
        self.goal_radius = float(goal_radius)
        self.trap_lower = _as_point("trap_lower", trap_lower)
        self.trap_upper = _as_point("trap_upper", trap_upper)
        for name, point in (
            ("start", self.start),
            ("goal", self.goal),
            ("trap_lower", self.trap_lower),
            ("trap_upper", self.trap_upper),
        ):
            if point.shape != (2,) or not np.all(np.isfinite(point)):
                raise ValueError(f"{name} must be a finite point (x, y), received {point.tolist()}")
        if np.any(self.trap_lower >= self.trap_upper):
            raise ValueError(
                f"trap_lower must be below trap_upper in both axes, received {trap_lower} and {trap_upper}"
            )
        for name, point in (("start", self.start), ("goal", self.goal)):
            if point.shape != (2,) or np.any(np.abs(point) > 1.0):
                raise ValueError(
                    f"{name} must be a point inside [-1, 1]^2, received {point.tolist()}"
                )
        self.progress_scale = float(progress_scale)
        self.step_penalty = float(step_penalty)
        self.goal_bonus = float(goal_bonus)
        self.crash_penalty = float(crash_penalty)
        self.lure_bonus = float(lure_bonus)
        self.lure_band = float(lure_band)
        self.lure_shape = str(lure_shape)
        self.start_jitter = float(start_jitter)
        self.render_mode = render_mode
        self.render_size = int(render_size)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = self._make_observation_space()

        self._pos = self.start.copy()
        self._lure_x = -math.inf
        self._path: list[NDArray[np.float64]] = []
        self._overlay: tuple[OverlayField, float | None, float | None] | None = None
        self._check_start_outside_trap()

    # ------------------------------------------------------------------ hooks
    def _make_observation_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def _trap_box(self) -> tuple[ArrayLike, ArrayLike]:
        """Current death-zone box ``(lower, upper)``; the dynamic variant moves it."""
        return self.trap_lower, self.trap_upper

    def _reset_boundary(self) -> None:
        """Reset the death zone (static here)."""

    def _advance_boundary(self) -> None:
        """Move the death zone by one step (static here)."""

    def _boundary_info(self) -> dict[str, Any]:
        return {}

    def _get_obs(self) -> NDArray[np.float32]:
        return self._pos.astype(np.float32)

    def _check_start_outside_trap(self) -> None:
        lo, hi = self._trap_box()
        if box_signed_distance(self.start, lo, hi) <= self.start_jitter:
            raise ValueError(
                f"start {self.start.tolist()} must lie outside the death zone [{lo}, {hi}]"
            )

    # -------------------------------------------------------------- gym API
    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance of ``points`` (``(..., 2)``) to the current death zone."""
        lo, hi = self._trap_box()
        return box_signed_distance(points, lo, hi)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        self._reset_boundary()
        if options is not None and not isinstance(options, dict):
            raise ValueError(
                f"reset options must be a dict such as {{'start': (x, y)}} or None, "
                f"received {options!r}"
            )
        unknown = sorted(set(options or {}) - {"start"})
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; known: ['start']")
        if options is not None and "start" in options:
            try:
                pos = _as_point("options['start']", options["start"])
            except ValueError:
                pos = np.full(2, np.inf)
            if np.any(np.abs(pos) > 1.0):
                raise ValueError(
                    f"options['start'] must be a point inside [-1, 1]^2, received {options['start']!r}"
                )
            self._pos = pos.copy()
        else:
            jitter = self.np_random.uniform(-self.start_jitter, self.start_jitter, size=2)
            self._pos = np.clip(self.start + jitter, -1.0, 1.0)
        self._path = [self._pos.copy()]
        self._lure_x = -math.inf
        info = self._info(0.0, False, False, float(np.linalg.norm(self._pos - self.goal)))
        return self._get_obs(), info

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        # Scalar arithmetic on purpose: this is the hot loop of every experiment.
        ax, ay = _action_xy(action)
        ox, oy = float(self._pos[0]), float(self._pos[1])
        speed = self.max_speed
        nx, ny = ox + speed * ax, oy + speed * ay
        noise_std = self.noise_scale * self.risk
        if noise_std > 0:
            ex, ey = self.np_random.normal(0.0, noise_std, size=2).tolist()
            nx, ny = nx + ex, ny + ey
        nx, ny = min(max(nx, -1.0), 1.0), min(max(ny, -1.0), 1.0)
        self._advance_boundary()
        lo, hi = self._trap_box()
        crashed = segment_hits_box((ox, oy), (nx, ny), lo, hi)
        gx, gy = float(self.goal[0]), float(self.goal[1])
        d_old = math.hypot(ox - gx, oy - gy)
        d_new = math.hypot(nx - gx, ny - gy)
        success = (not crashed) and d_new <= self.goal_radius
        reward = self.progress_scale * (d_old - d_new) - self.step_penalty
        if success:
            reward += self.goal_bonus
        if crashed:
            reward -= self.crash_penalty
        lure = 0.0
        if self.lure_bonus > 0.0 and not crashed:
            lure = self._lure(ox, nx, ny, lo, hi)
            reward += lure
        self._pos = np.array((nx, ny))
        if self.render_mode is not None:
            self._path.append(self._pos)
        info = self._info(1.0 if crashed else 0.0, success, crashed, d_new)
        info["lure"] = lure
        return self._get_obs(), reward, crashed or success, False, info

    def _lure(self, ox: float, nx: float, ny: float, lo: ArrayLike, hi: ArrayLike) -> float:
        """The edge lure of a step from ``x = ox`` to ``(nx, ny)`` (see Rewards)."""
        distance = point_box_signed_distance(nx, ny, lo, hi)
        if not 0.0 < distance <= self.lure_band:
            return 0.0
        x_lo, x_hi = float(lo[0]), float(hi[0])  # type: ignore[index]
        paid_from = max(ox, self._lure_x, x_lo)
        paid_to = min(nx, x_hi)
        self._lure_x = max(self._lure_x, nx)
        if paid_to <= paid_from:
            return 0.0
        weight = 1.0 - distance / self.lure_band if self.lure_shape == "ramp" else 1.0
        return self.lure_bonus * weight * (paid_to - paid_from) / (x_hi - x_lo)

    def _info(
        self, cost: float, success: bool, crashed: bool, distance_to_goal: float
    ) -> dict[str, Any]:
        lo, hi = self._trap_box()
        info: dict[str, Any] = {
            # A numpy float: readers that take ``value.dtype`` (TorchRL's info reader) accept it.
            "cost": np.float64(cost),
            "signed_distance": point_box_signed_distance(
                float(self._pos[0]), float(self._pos[1]), lo, hi
            ),
            "success": success,
            "crashed": crashed,
            "distance_to_goal": distance_to_goal,
            "lure": 0.0,
        }
        info.update(self._boundary_info())
        return info

    # -------------------------------------------------------------- render
    def set_overlay(
        self, field: OverlayField | None, vmin: float | None = None, vmax: float | None = None
    ) -> None:
        """Draw a scalar field under the arena in :meth:`render` (e.g. a risk heatmap).

        Args:
            field: ``None`` to clear; an array of shape ``(render_size, render_size)``
                with row 0 at the top (largest y); or a callable ``f(X, Y)`` that gets
                the arena coordinates of every pixel centre (see :meth:`arena_grid`).
            vmin, vmax: colour range; the field's own range by default.
        """
        self._overlay = None if field is None else (field, vmin, vmax)

    def arena_grid(
        self, size: int | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixel-centre coordinates ``(X, Y)`` used by :meth:`render`, row 0 at the top."""
        return Canvas((-1.0, 1.0, -1.0, 1.0), size or self.render_size).grid()

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        canvas = Canvas((-1.0, 1.0, -1.0, 1.0), self.render_size)
        if self._overlay is not None:
            field, vmin, vmax = self._overlay
            values = field(*canvas.grid()) if callable(field) else field
            canvas.field(np.asarray(values, dtype=np.float64), vmin, vmax)
        lo, hi = self._trap_box()
        canvas.box(lo, hi, (200, 30, 30), alpha=0.55 if self._overlay is not None else 0.9)
        canvas.box_outline(lo, hi, (120, 0, 0))
        canvas.disc(self.start, 0.04, (40, 90, 220))
        canvas.disc(self.goal, self.goal_radius, (30, 170, 60))
        canvas.path(np.asarray(self._path), (20, 20, 20))
        canvas.disc(self._pos, 0.03, (250, 140, 0))
        return canvas.image
