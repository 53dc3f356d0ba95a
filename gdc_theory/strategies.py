"""Hypothesis strategies for the theory checks.

Contents:
    * :func:`action_grids` - uniform 1-D action grids on ``[-1, 1]``.
    * :func:`finite_mdps` - small finite MDPs ``(P, R, gamma, grid)`` with a 1-D action grid.
    * :func:`gdc_operators` - :class:`gdc_theory.contraction.GDCOperator` on such MDPs.
    * :func:`q_tables` - Q tables of a given shape.
    * :func:`quadratic_models` - :class:`gdc_theory.safety_margin.QuadraticModel` instances
      (curvature, slope, drop, boundary speed, lag, predictor error).

hypothesis is imported when available; without it the module still imports and each
strategy raises ``ModuleNotFoundError`` when called.

Sizes are kept small so that each example costs milliseconds (the ``-k theory``
selection runs on 2 cores).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .contraction import GDCOperator
from .safety_margin import QuadraticModel

try:  # hypothesis is a test dependency: the module imports without it
    from hypothesis import strategies as st

    _composite: Callable[..., Any] = st.composite
except ModuleNotFoundError:  # pragma: no cover - exercised in a subprocess test
    st = None  # type: ignore[assignment]

    def _composite(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def missing(*args: Any, **kwargs: Any) -> Any:
            raise ModuleNotFoundError(
                f"gdc_theory.strategies.{fn.__name__} needs hypothesis (pip install hypothesis)"
            )

        return missing


__all__ = ["action_grids", "finite_mdps", "gdc_operators", "q_tables", "quadratic_models"]


def _unit() -> Any:
    return st.floats(0.0, 1.0, allow_nan=False)


@_composite
def action_grids(draw: Any, min_points: int = 5, max_points: int = 25) -> NDArray[np.float64]:
    """A uniform grid of ``min_points..max_points`` actions on ``[-1, 1]``."""
    n = draw(st.integers(min_points, max_points))
    return np.linspace(-1.0, 1.0, n)


@_composite
def finite_mdps(
    draw: Any, max_states: int = 3, max_points: int = 25, reward_scale: float = 2.0
) -> dict[str, Any]:
    """A finite MDP: ``P`` ``(S, n, S)`` (rows on the simplex), ``R`` ``(S, n)``, ``gamma``, ``grid``.

    Drawn through a seed so that shrinking stays cheap; ``gamma`` in ``[0, 0.99]``.
    """
    S = draw(st.integers(1, max_states))
    grid = draw(action_grids(max_points=max_points))
    seed = draw(st.integers(0, 2**31 - 1))
    gamma = draw(st.floats(0.0, 0.99))
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.full(S, draw(st.sampled_from([0.2, 1.0, 5.0]))), size=(S, grid.size))
    R = rng.uniform(-reward_scale, reward_scale, size=(S, grid.size))
    return {"P": P, "R": R, "gamma": gamma, "grid": grid, "seed": seed}


@_composite
def gdc_operators(draw: Any, evaluate_at: str = "current", **mdp_kwargs: Any) -> GDCOperator:
    """A :class:`GDCOperator` on a :func:`finite_mdps` MDP with ``k, c, kappa0, eps`` drawn.

    ``eps`` is drawn relative to the grid spacing (0.5 to 4 spacings), so the mollifier is
    resolved; with ``evaluate_at="next"`` the next action is a fixed index per state.
    """
    mdp = draw(finite_mdps(**mdp_kwargs))
    h = float(mdp["grid"][1] - mdp["grid"][0])
    kwargs: dict[str, Any] = {
        "k": draw(st.floats(0.1, 5.0)),
        "c": draw(st.floats(0.0, 2.0)),
        "kappa0": draw(st.floats(0.0, 5.0)),
        "eps": h * draw(st.floats(0.5, 4.0)),
        "evaluate_at": evaluate_at,
    }
    if evaluate_at == "next":
        S, n = mdp["R"].shape
        kwargs["next_action"] = draw(st.lists(st.integers(0, n - 1), min_size=S, max_size=S))
    return GDCOperator(mdp["P"], mdp["R"], mdp["gamma"], mdp["grid"], **kwargs)


@_composite
def q_tables(draw: Any, shape: tuple[int, int], scale: float = 2.0) -> NDArray[np.float64]:
    """A Q table of ``shape`` with entries in ``[-scale, scale]`` (through a seed)."""
    seed = draw(st.integers(0, 2**31 - 1))
    kind = draw(st.sampled_from(["uniform", "smooth", "sparse"]))
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.uniform(-scale, scale, size=shape)
    if kind == "smooth":
        x = np.linspace(-1, 1, shape[1])
        w = rng.uniform(0.5, 8.0, size=(shape[0], 1))
        return scale * np.sin(w * x[None, :] + rng.uniform(0, 6.3, size=(shape[0], 1)))
    q = np.zeros(shape)
    idx = rng.integers(0, shape[1], size=shape[0])
    q[np.arange(shape[0]), idx] = rng.uniform(-scale, scale, size=shape[0])
    return q


@_composite
def quadratic_models(draw: Any, slope: bool = True, extreme: bool = False) -> QuadraticModel:
    """A :class:`QuadraticModel`: curvature, slope, drop, boundary speed, lag, errors.

    With ``extreme=True`` the boundary moves at ``+-V_max`` for the whole lag and the
    position error is ``+-eps_pos`` (the equality cases of the corrected bounds), and
    ``eta = 0``.
    """
    lam = draw(st.floats(1e-2, 1e2))
    G = draw(st.floats(0.0, 5.0)) if slope else 0.0
    dQ = draw(st.floats(1e-2, 20.0))
    V = draw(st.floats(0.0, 0.2))
    tau = draw(st.floats(0.0, 20.0))
    eps_pos = draw(st.floats(0.0, 0.1))
    if extreme:
        sign = draw(st.sampled_from([-1.0, 1.0]))
        velocity, pos_error, eta, dQ_error = sign * V, sign * eps_pos, 0.0, 0.0
    else:
        velocity = V * (2 * draw(_unit()) - 1)
        pos_error = eps_pos * (2 * draw(_unit()) - 1)
        eta = draw(st.floats(0.0, 0.5))
        dQ_error = eta * (2 * draw(_unit()) - 1)
    return QuadraticModel(
        lam=lam,
        slope=G,
        dQ=dQ,
        V_max=V,
        velocity=velocity,
        tau_a=tau,
        eps_pos=eps_pos,
        pos_error=pos_error,
        eta=eta,
        dQ_error=dQ_error,
        gamma=draw(st.floats(0.0, 0.999)),
        eps_p=draw(st.floats(0.0, 0.05)),
    )
