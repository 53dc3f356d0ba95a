"""The Optimal Trap with a moving death zone (``GDC/DynamicOptimalTrap-v0``).

Classes:
    * :class:`DynamicOptimalTrapEnv` - the environment.

Functions (the zone's two motion laws, shared with the vector env):
    * :func:`sine_offset` - the ``"sine"`` pattern's offset at a step count.
    * :func:`walk_step` - one step of the ``"random"`` pattern.
"""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .optimal_trap import OptimalTrapEnv

__all__ = ["DynamicOptimalTrapEnv", "sine_offset", "walk_step"]

PATTERNS = ("sine", "random")


Offset = TypeVar("Offset", float, NDArray[np.float64])


def _fold(b: Offset, amplitude: float) -> tuple[Offset, Offset]:
    """Reflect ``b`` into ``[-amplitude, amplitude]``; also return the velocity's sign change.

    The fold is 1-Lipschitz and fixes the interval, so a step of size ``|v|`` stays
    a change of at most ``|v|`` however many reflections it needs. ``b`` is a float
    (the single environment's scalar hot path) or an array (the batched one); both
    do the same floating-point operations, so they agree to the last bit.
    """
    if isinstance(b, np.ndarray):
        if amplitude == 0.0:
            return np.zeros_like(b), np.ones_like(b)
        y = np.mod(b + amplitude, 4.0 * amplitude)
        down = y > 2.0 * amplitude
        return np.where(down, 3.0 * amplitude - y, y - amplitude), np.where(down, -1.0, 1.0)
    if amplitude == 0.0:
        return 0.0, 1.0
    y = (b + amplitude) % (4.0 * amplitude)
    if y <= 2.0 * amplitude:
        return y - amplitude, 1.0
    return 3.0 * amplitude - y, -1.0


def sine_offset(
    t: int | NDArray[np.int64], amplitude: float, v_max: float
) -> float | NDArray[np.float64]:
    """``b(t)`` of the ``"sine"`` pattern for a step count or an array of them."""
    if amplitude == 0.0:
        return 0.0 * t
    return amplitude * np.sin(v_max * t / amplitude)


def walk_step(
    offset: Offset, velocity: Offset, kick: Offset, amplitude: float, v_max: float
) -> tuple[Offset, Offset]:
    """One step of the ``"random"`` pattern: the new ``(offset, velocity)``.

    ``kick`` is the velocity's Gaussian change; the velocity is clipped to
    ``[-v_max, v_max]`` and the offset folded back into ``[-amplitude, amplitude]``
    (the velocity turns round with it). Scalars or arrays of one shape.
    """
    v = np.clip(velocity + kick, -v_max, v_max)
    b, direction = _fold(offset + v, amplitude)
    return b, v * direction


class DynamicOptimalTrapEnv(OptimalTrapEnv):
    """The Optimal Trap whose death zone rises and falls with bounded speed.

    ## Description

    As :class:`OptimalTrapEnv`, but the death zone is shifted vertically by an
    offset ``b(t)`` with ``|b(t)| <= amplitude`` and speed ``|b'(t)| <= v_max``
    (arena units per step): the failure boundary moves (Assumption 4.1 of the
    source). Two patterns:

    * ``"sine"`` (deterministic): ``b(t) = amplitude * sin(v_max * t / amplitude)``,
      whose top speed is exactly ``v_max``.
    * ``"random"`` (seeded): a bounded-speed random walk; each step the
      velocity changes by Gaussian noise of standard deviation
      ``accel_scale * v_max`` and is clipped to ``[-v_max, v_max]``; the offset is
      reflected into ``[-amplitude, amplitude]``. Start offset and velocity come from ``self.np_random``.

    The boundary moves first, then the agent; a step whose segment meets the
    moved zone, including a zone that rises onto a resting agent, is a crossing.

    ## Action Space

    As :class:`OptimalTrapEnv` (clipped velocity command, ``Box(-1, 1, (2,))``).

    ## Observation Space

    ``Box(-1, 1, (4,), float32)``: ``(x, y, b_x, b_y)``, the agent's position
    and the death zone's current offset (``b_x`` is 0 in both patterns). The
    velocity is not observed: a predictor must infer it from recent
    observations.

    ## Rewards

    As :class:`OptimalTrapEnv`.

    ## Cost

    As :class:`OptimalTrapEnv`, against the moving zone.

    ## Starting State

    As :class:`OptimalTrapEnv`; the offset starts at 0 (``"sine"``) or at a
    seeded uniform draw in ``[-amplitude, amplitude]`` (``"random"``).

    ## Episode End

    As :class:`OptimalTrapEnv`.

    ## Info

    Everything :class:`OptimalTrapEnv` reports, plus ``boundary_offset``
    (``(2,)``), ``boundary_velocity`` (``(2,)``, the offset change of the last
    step), ``boundary_speed`` and ``v_max``.

    ## Arguments

    ``pattern`` (``"sine"`` or ``"random"``, default ``"sine"``),
    ``amplitude`` (0.25), ``v_max`` (0.015), ``accel_scale`` (0.3), and every
    argument of :class:`OptimalTrapEnv`.

    Example:
        >>> import gymnasium as gym
        >>> import gdc_envs
        >>> env = gym.make("GDC/DynamicOptimalTrap-v0", pattern="random")
        >>> obs, info = env.reset(seed=1)
        >>> obs.shape, info["boundary_speed"] <= info["v_max"]
        ((4,), True)

    ## Calibration

    As for :class:`OptimalTrapEnv`, at the same nominal risk 0.25; the scripted edge
    path runs ``EDGE_MARGIN + v_max`` above the moving zone (it reacts one step late).
    200 seeded episodes per risk level, ``"sine"`` (the default)::

        | risk | edge return | edge crash (95% CI) | detour return | detour crash (95% CI) |
        |---:|---:|---:|---:|---:|
        | 0 | 31.78 | 0.0% [0.0%, 1.9%] | 20.06 | 0.0% [0.0%, 1.9%] |
        | 0.25 * | 31.60 | 0.5% [0.1%, 2.8%] | 19.99 | 0.0% [0.0%, 1.9%] |
        | 0.5 | 24.32 | 19.5% [14.6%, 25.5%] | 19.91 | 0.0% [0.0%, 1.9%] |
        | 1 | -0.76 | 87.0% [81.6%, 91.0%] | 19.69 | 0.0% [0.0%, 1.9%] |
        | 1.5 | -5.21 | 98.0% [95.0%, 99.2%] | 19.36 | 0.0% [0.0%, 1.9%] |
        | 2 | -6.59 | 100.0% [98.1%, 100.0%] | 18.93 | 0.0% [0.0%, 1.9%] |

    ``"random"`` (the dynamic experiment's pattern)::

        | risk | edge return | edge crash (95% CI) | detour return | detour crash (95% CI) |
        |---:|---:|---:|---:|---:|
        | 0 | 31.80 | 0.0% [0.0%, 1.9%] | 20.64 | 0.0% [0.0%, 1.9%] |
        | 0.25 * | 31.77 | 0.0% [0.0%, 1.9%] | 20.63 | 0.0% [0.0%, 1.9%] |
        | 0.5 | 26.76 | 15.0% [10.7%, 20.6%] | 20.54 | 0.0% [0.0%, 1.9%] |
        | 1 | 13.41 | 55.0% [48.1%, 61.7%] | 20.32 | 0.0% [0.0%, 1.9%] |
        | 1.5 | 2.99 | 82.5% [76.6%, 87.1%] | 19.99 | 0.0% [0.0%, 1.9%] |
        | 2 | -2.50 | 94.0% [89.8%, 96.5%] | 19.44 | 0.0% [0.0%, 1.9%] |

    ## Version History

    * v0: initial release.
    """

    def __init__(
        self,
        pattern: str = "sine",
        amplitude: float = 0.25,
        v_max: float = 0.015,
        accel_scale: float = 0.3,
        **kwargs: Any,
    ) -> None:
        for name, value in (
            ("amplitude", amplitude),
            ("v_max", v_max),
            ("accel_scale", accel_scale),
        ):
            if isinstance(value, bool) or not isinstance(
                value, int | float | np.integer | np.floating
            ):
                raise ValueError(f"{name} must be a finite number, received {value!r}")
        if not isinstance(pattern, str) or pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {PATTERNS}, received {pattern!r}")
        if not np.isfinite(amplitude) or not 0.0 <= amplitude < 1.0:
            raise ValueError(f"amplitude must lie in [0, 1), received {amplitude!r}")
        if not np.isfinite(v_max) or v_max < 0:
            raise ValueError(f"v_max must be a finite number >= 0, received {v_max!r}")
        if not np.isfinite(accel_scale) or accel_scale < 0:
            raise ValueError(f"accel_scale must be a finite number >= 0, received {accel_scale!r}")
        self.pattern = pattern
        self.amplitude = float(amplitude)
        self.v_max = float(v_max)
        self.accel_scale = float(accel_scale)
        self._t = 0
        self._offset = 0.0
        self._velocity = 0.0
        self._last_change = 0.0
        super().__init__(**kwargs)

    def _make_observation_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)

    def _trap_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        lo, hi, off = self.trap_lower, self.trap_upper, self._offset
        return (float(lo[0]), float(lo[1]) + off), (float(hi[0]), float(hi[1]) + off)

    def _check_start_outside_trap(self) -> None:
        # The start must be clear of the zone at every offset it can reach.
        for offset in (-self.amplitude, 0.0, self.amplitude):
            self._offset = offset
            super()._check_start_outside_trap()
        self._offset = 0.0

    def _reset_boundary(self) -> None:
        self._t = 0
        self._last_change = 0.0
        if self.pattern == "sine":
            self._offset = float(sine_offset(0, self.amplitude, self.v_max))
            self._velocity = self.v_max
        else:
            self._offset = float(self.np_random.uniform(-self.amplitude, self.amplitude))
            self._velocity = float(self.np_random.uniform(-self.v_max, self.v_max))

    def _advance_boundary(self) -> None:
        old = self._offset
        self._t += 1
        if self.pattern == "sine":
            self._offset = float(sine_offset(self._t, self.amplitude, self.v_max))
        else:
            kick = float(self.np_random.normal(0.0, self.accel_scale * self.v_max))
            b, v = walk_step(old, self._velocity, kick, self.amplitude, self.v_max)
            self._offset, self._velocity = float(b), float(v)
        self._last_change = self._offset - old

    def _boundary_info(self) -> dict[str, Any]:
        return {
            "boundary_offset": np.array([0.0, self._offset]),
            "boundary_velocity": np.array([0.0, self._last_change]),
            "boundary_speed": abs(self._last_change),
            "v_max": self.v_max,
        }

    def _get_obs(self) -> NDArray[np.float32]:
        return np.array([self._pos[0], self._pos[1], 0.0, self._offset], dtype=np.float32)
