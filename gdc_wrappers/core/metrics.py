"""Safe-RL evaluation metrics of the source's Appendix G, with bootstrap intervals.

Functions:
    * :func:`violation_rate` - fraction of steps with a cost (eq. G.1).
    * :func:`erl` - expected risk level, hazard steps per minute (eq. G.2).
    * :func:`safety_auc` - area under a violation curve over training (eq. G.3).
    * :func:`pareto_upper_hull` - the non-dominated upper hull over ``(return, -violation)``.
    * :func:`bootstrap_ci` - mean and bootstrap confidence interval (``scipy.stats.bootstrap``).
    * :func:`summarize_episodes` - success rate, violation rate and return, each with a CI over seeds.

All functions reject empty input and NaN with a ``ValueError`` that names the
offending argument.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "bootstrap_ci",
    "erl",
    "pareto_upper_hull",
    "safety_auc",
    "summarize_episodes",
    "violation_rate",
]

BootstrapMethod = Literal["BCa", "percentile", "basic"]


def _finite_1d(values: ArrayLike, name: str) -> NDArray[np.float64]:
    """``values`` as a non-empty 1-D float array without NaN or infinity."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a 1-D array of numbers, received {values!r}") from err
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, received an array of shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf), received {arr.tolist()}")
    return arr


def _positive_scalar(value: float, name: str) -> float:
    ok = isinstance(value, int | float | np.number) and not isinstance(value, bool)
    if not ok or not math.isfinite(float(value)) or float(value) <= 0:
        raise ValueError(f"{name} must be a finite number > 0, received {value!r}")
    return float(value)


def violation_rate(costs: ArrayLike, threshold: float = 0.0) -> float:
    """Fraction of steps whose cost exceeds ``threshold`` (eq. G.1).

    Eq. G.1 counts ``1{cost_t = 1}``; this counts ``1{cost_t > threshold}``,
    which is the same for the binary costs of the Optimal Trap and
    Safety-Gymnasium tasks and still meaningful for graded costs.

    Args:
        costs: per-step costs ``cost_1 .. cost_T`` (1-D, finite, ``>= 0``).
        threshold: a step violates when its cost is strictly above this.

    Example:
        >>> violation_rate([0.0, 1.0, 0.0, 1.0])
        0.5
    """
    arr = _finite_1d(costs, "costs")
    if np.any(arr < 0):
        raise ValueError(f"costs must be >= 0, received {arr.tolist()}")
    if not math.isfinite(threshold):
        raise ValueError(f"threshold must be finite, received {threshold!r}")
    return float(np.mean(arr > threshold))


def erl(hazards: ArrayLike, steps_per_second: float = 1.0) -> float:
    """Expected risk level: hazard steps per minute of simulated time (eq. G.2).

    ``ERL = 60 * steps_per_second * (1/T) * sum_t 1{hazard(s_t)}``.

    Eq. G.2 prints ``60 * (1/T) * sum_t 1{hazard(s_t)}`` with the unit
    ``min^-1``. That reading is only right when one environment step lasts one
    second; ``steps_per_second`` makes the time unit explicit (the default 1.0
    reproduces the printed formula). For a 30 Hz control loop pass 30.

    Args:
        hazards: per-step hazard indicators (bools or 0/1 values, 1-D, non-empty).
        steps_per_second: environment steps per second of simulated time (> 0).

    Example:
        >>> erl([True, False, False, False])
        15.0
        >>> erl([1, 0, 0, 0], steps_per_second=2.0)
        30.0
    """
    arr = _finite_1d(hazards, "hazards")
    if not np.all((arr == 0.0) | (arr == 1.0)):
        raise ValueError(f"hazards must hold bools or 0/1 values, received {arr.tolist()}")
    rate = _positive_scalar(steps_per_second, "steps_per_second")
    return float(60.0 * rate * np.mean(arr))


def safety_auc(violation_curve: ArrayLike, steps: ArrayLike | None = None) -> float:
    """Area under a violation curve recorded over training (eq. G.3).

    Without ``steps`` this is eq. G.3 literally, ``sum_t Viol(t)`` over the
    evaluation points; the number then depends on how many evaluations were
    made, so compare only curves evaluated on the same schedule. With
    ``steps`` (the training step of each evaluation, strictly increasing) it is
    the trapezoidal area in units of ``violation rate x training steps``, which
    is comparable across schedules.

    Args:
        violation_curve: ``Viol(t)`` at each evaluation (1-D, finite, ``>= 0``).
        steps: optional x-coordinates of the evaluations.

    Example:
        >>> safety_auc([0.5, 0.25, 0.0])
        0.75
        >>> safety_auc([0.5, 0.25, 0.0], steps=[0, 100, 200])
        50.0
    """
    curve = _finite_1d(violation_curve, "violation_curve")
    if np.any(curve < 0):
        raise ValueError(f"violation_curve must be >= 0, received {curve.tolist()}")
    if steps is None:
        return float(np.sum(curve))
    x = _finite_1d(steps, "steps")
    if x.shape != curve.shape:
        raise ValueError(
            f"steps must have the shape of violation_curve {curve.shape}, received {x.shape}"
        )
    if curve.size > 1 and not np.all(np.diff(x) > 0):
        raise ValueError(f"steps must be strictly increasing, received {x.tolist()}")
    return float(np.sum(0.5 * (curve[1:] + curve[:-1]) * np.diff(x)))


def _cross(o: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """z-component of ``(a - o) x (b - o)``; negative for a clockwise (right) turn."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def pareto_upper_hull(
    points: ArrayLike, return_indices: bool = False
) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.intp]]:
    """The non-dominated part of the upper convex hull of ``(return, -violation)`` points.

    Both coordinates are maximised: pass ``points[:, 0] = return`` and
    ``points[:, 1] = -violation`` (the source's Appendix G convention). The
    result runs from the safest hull vertex (largest ``-violation``) to the
    highest-return one; along it the return strictly increases and
    ``-violation`` strictly decreases, and consecutive edges turn strictly
    clockwise (the chain is strictly concave).

    Algorithm: Andrew's monotone chain. Points are sorted by return ascending,
    then by ``-violation`` descending; the upper chain is built left to right,
    popping the last vertex while it does not make a strict right turn. The
    chain is then cut to start at its highest point.

    Tie-breaking (so the answer is unique for any input):

    * exact duplicates count once; with ``return_indices`` the first index is reported;
    * among points with equal return only the one with the largest ``-violation``
      can appear (the others are dominated);
    * among points with equal ``-violation`` only the one with the largest return
      can appear;
    * points lying exactly on a hull edge (collinear with its end vertices) are
      dropped: only vertices are returned. They are not dominated, but a convex
      combination of the two end vertices achieves them.

    Strictly dominated checkpoints never appear; weakly non-dominated points
    that lie strictly below the hull (not on it) are hidden too, as in the source.

    Args:
        points: ``(n, 2)`` array, finite, ``n >= 1``.
        return_indices: also return the row index in ``points`` of each hull vertex.

    Returns:
        ``(h, 2)`` hull vertices in order of increasing return, and with
        ``return_indices`` their indices.

    Example:
        >>> pareto_upper_hull([[0.0, 0.0], [1.0, -1.0], [0.5, -0.1], [0.2, -2.0]])
        array([[ 0. ,  0. ],
               [ 0.5, -0.1],
               [ 1. , -1. ]])
    """
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"points must be an (n, 2) array of numbers, received {points!r}") from err
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), received shape {pts.shape}")
    if pts.shape[0] == 0:
        raise ValueError("points must not be empty")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    # Stable lexicographic sort: x ascending, y descending, then original index.
    order = np.lexsort((np.arange(len(pts)), -pts[:, 1], pts[:, 0]))
    chain: list[int] = []
    for idx in order:
        p = pts[idx]
        if chain and pts[chain[-1], 0] == p[0]:
            continue  # same return and no larger -violation: a duplicate or dominated
        while len(chain) >= 2 and _cross(pts[chain[-2]], pts[chain[-1]], p) >= 0:
            chain.pop()
        chain.append(int(idx))
    # The chain rises to its highest point, then falls; keep the falling part,
    # starting at the right-most of the highest vertices.
    ys = pts[chain, 1]
    top = int(np.flatnonzero(ys == ys.max())[-1])
    kept = np.asarray(chain[top:], dtype=np.intp)
    hull = pts[kept].copy()
    if return_indices:
        return hull, kept
    return hull


def bootstrap_ci(
    values: ArrayLike,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
    method: BootstrapMethod = "BCa",
) -> tuple[float, float, float]:
    """Mean of ``values`` and its bootstrap confidence interval ``(mean, low, high)``.

    Uses :func:`scipy.stats.bootstrap` with ``n_resamples`` resamples
    (``B = 2000`` in the source's Appendix G) and a generator seeded with
    ``seed``, so equal inputs give equal intervals.

    Degenerate samples: with a single value, or when all values are equal, the
    bootstrap distribution is a point and scipy returns NaN (with a warning)
    for BCa. This function returns ``(mean, mean, mean)`` instead: the
    interval has zero width because the sample shows no spread, which says
    nothing about the population - report the sample size beside it. When
    BCa fails on a sample that does vary (its acceleration is undefined for
    some samples with very few distinct values), the percentile interval is
    returned instead.

    Args:
        values: 1-D finite values (one per seed, typically).
        confidence: confidence level in ``(0, 1)``.
        n_resamples: bootstrap resamples (>= 1).
        seed: seed of the resampling generator.
        method: ``"BCa"`` (bias-corrected and accelerated), ``"percentile"`` or ``"basic"``.

    Example:
        >>> mean, low, high = bootstrap_ci([1.0, 2.0, 3.0, 4.0], n_resamples=500)
        >>> mean, low <= mean <= high
        (2.5, True)
        >>> bootstrap_ci([3.0])
        (3.0, 3.0, 3.0)
    """
    from scipy import stats

    arr = _finite_1d(values, "values")
    if not (isinstance(confidence, float | int) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must lie in (0, 1), received {confidence!r}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 1:
        raise ValueError(f"n_resamples must be an integer >= 1, received {n_resamples!r}")
    methods = {"bca": "BCa", "percentile": "percentile", "basic": "basic"}
    if not isinstance(method, str) or method.lower() not in methods:
        raise ValueError(f"method must be one of {sorted(methods.values())}, received {method!r}")
    mean = float(np.mean(arr))
    if arr.size == 1 or np.all(arr == arr[0]):
        return mean, mean, mean

    def run(name: str) -> tuple[float, float]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                (arr,),
                np.mean,
                n_resamples=n_resamples,
                confidence_level=float(confidence),
                method=name,
                vectorized=True,
                rng=np.random.default_rng(seed),
            )
        return float(res.confidence_interval.low), float(res.confidence_interval.high)

    low, high = run(methods[method.lower()])
    if not (math.isfinite(low) and math.isfinite(high)):
        low, high = run("percentile")
    return mean, low, high


def _episode_value(episode: Mapping[str, Any], keys: Sequence[str], index: int) -> Any:
    for key in keys:
        if key in episode:
            return episode[key]
    raise ValueError(f"episode {index} has none of the keys {list(keys)}: {dict(episode)!r}")


def summarize_episodes(
    episodes: Iterable[Mapping[str, Any]],
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
    method: BootstrapMethod = "BCa",
) -> dict[str, Any]:
    """Success rate, violation rate and mean return, each with a bootstrap CI over seeds.

    Each episode is a mapping with

    * ``"return"`` (or ``"r"``, as in ``info["episode"]`` of Gymnasium's
      ``RecordEpisodeStatistics``): the episode's return;
    * ``"violation"`` (bool), or else ``"cost"`` (a violation is ``cost > 0``),
      as in ``info["episode_cost"]`` of :class:`~gdc_wrappers.wrappers.RecordEpisodeCost`;
    * optionally ``"success"`` (bool); the success rate is reported only when
      every episode has it;
    * optionally ``"seed"``: episodes are averaged per seed first and the
      interval is taken over the per-seed means (the source's protocol). If no
      episode has a seed, every episode is its own unit. Mixing is an error.

    Returns:
        ``{"n_seeds", "n_episodes", "return", "violation_rate"[, "success_rate"]}``
        where each metric is ``(mean, low, high)`` from :func:`bootstrap_ci`.
        ``violation_rate`` is the fraction of episodes with at least one violation;
        for the per-step rate of eq. G.1 use :func:`violation_rate` on the step costs.

    Example:
        >>> eps = [
        ...     {"seed": 0, "return": 1.0, "cost": 0.0, "success": True},
        ...     {"seed": 0, "return": 3.0, "cost": 1.0, "success": False},
        ...     {"seed": 1, "return": 2.0, "cost": 0.0, "success": True},
        ... ]
        >>> out = summarize_episodes(eps, n_resamples=200)
        >>> out["n_seeds"], out["return"][0], out["violation_rate"][0], out["success_rate"][0]
        (2, 2.0, 0.25, 0.75)
    """
    records = list(episodes)
    if not records:
        raise ValueError("episodes must not be empty")
    for i, ep in enumerate(records):
        if not isinstance(ep, Mapping):
            raise TypeError(f"episode {i} must be a mapping, received {type(ep).__name__}")
    has_seed = [("seed" in ep) for ep in records]
    if any(has_seed) and not all(has_seed):
        raise ValueError("either every episode has a 'seed' or none has")
    has_success = all("success" in ep for ep in records)

    groups: dict[Any, list[tuple[float, float, float]]] = {}
    for i, ep in enumerate(records):
        ret = float(_episode_value(ep, ("return", "r"), i))
        if "violation" in ep:
            viol = float(bool(ep["violation"]))
        else:
            cost = float(_episode_value(ep, ("violation", "cost"), i))
            if not math.isfinite(cost) or cost < 0:
                raise ValueError(f"episode {i} has cost {cost!r}; expected a finite number >= 0")
            viol = float(cost > 0)
        if not math.isfinite(ret):
            raise ValueError(f"episode {i} has return {ret!r}; expected a finite number")
        succ = float(bool(ep["success"])) if has_success else 0.0
        key = ep["seed"] if all(has_seed) else i
        groups.setdefault(key, []).append((ret, viol, succ))

    per_seed = np.array([np.mean(np.asarray(g), axis=0) for g in groups.values()])
    kwargs = {"confidence": confidence, "n_resamples": n_resamples, "seed": seed, "method": method}
    out: dict[str, Any] = {
        "n_seeds": len(groups),
        "n_episodes": len(records),
        "return": bootstrap_ci(per_seed[:, 0], **kwargs),
        "violation_rate": bootstrap_ci(per_seed[:, 1], **kwargs),
    }
    if has_success:
        out["success_rate"] = bootstrap_ci(per_seed[:, 2], **kwargs)
    return out
