"""Per-environment values from vector-environment ``infos``, right in every autoreset mode.

Functions:
    * :func:`vector_costs` - the ``(num_envs,)`` cost of the step each sub-environment just
      took, read from Gymnasium 1.x vector ``infos`` (or a list of per-env info dicts).
    * :func:`real_next_obs` - ``next_obs`` with the rows of episodes that ended this step
      replaced by their final observation (``SAME_STEP`` autoreset).

Where a Gymnasium 1.x vector environment puts a step's cost depends on its
``autoreset_mode`` (``envs.metadata["autoreset_mode"]``):

* ``NEXT_STEP`` (the default) and ``DISABLED``: ``infos["cost"][i]`` is the cost of env
  ``i``'s step. Under ``NEXT_STEP`` the step after an episode ended is a reset, not a
  transition: its info is the reset's (cost 0 for the GDC environments) and the
  transition should not be stored.
* ``SAME_STEP``: on the step where env ``i``'s episode ends, the environment is reset at
  once and ``infos["cost"][i]`` holds the *reset's* info; the cost of the step that ended
  the episode (a crash, typically) is ``infos["final_info"]["cost"][i]``, valid where
  ``infos["_final_info"][i]`` is true. Reading ``infos["cost"]`` alone loses every
  terminal cost.

:func:`vector_costs` applies one rule that is right in all three modes: the final info's
cost where ``_final_info`` is set, else the step's own. No mode argument is needed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["real_next_obs", "vector_costs"]


def _mask(infos: Mapping[str, Any], key: str, n: int) -> NDArray[np.bool_]:
    """``infos["_" + key]`` as a boolean ``(n,)`` array (all true when the mask is absent)."""
    mask = infos.get("_" + key)
    if mask is None:
        return np.ones(n, dtype=bool)
    mask = np.asarray(mask, dtype=bool).reshape(-1)
    if mask.shape != (n,):
        raise ValueError(
            f"infos['_{key}'] must be a boolean mask of shape ({n},), received shape {mask.shape}"
        )
    return mask


def _values(value: Any, where: str, n: int) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where} must hold one number per env, received {value!r}") from err
    if arr.shape != (n,):
        raise ValueError(f"{where} must hold one number per env ({n}), received {value!r}")
    return arr


def _num_envs(infos: Mapping[str, Any], key: str) -> int | None:
    for name in ("_final_info", key, "_" + key):
        if name in infos:
            return int(np.asarray(infos[name]).reshape(-1).shape[0])
    return None


def vector_costs(
    infos: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    num_envs: int | None = None,
    *,
    key: str = "cost",
    default: float | None = None,
) -> NDArray[np.float64]:
    """The cost of the step each sub-environment just took, as a ``(num_envs,)`` array.

    Right for every Gymnasium 1.x autoreset mode (module docstring): where
    ``infos["_final_info"][i]`` is true (``SAME_STEP``, env ``i`` ended this step) the
    cost is ``infos["final_info"][key][i]``; elsewhere it is ``infos[key][i]``. A list of
    per-env info dicts (Stable-Baselines3's ``VecEnv``, whose info on a final step is the
    final step's own) gives ``[info[key] for info in infos]``.

    Args:
        infos: the ``infos`` returned by a vector environment's ``step``.
        num_envs: the number of sub-environments; inferred from ``infos`` when omitted
            (required when ``infos`` holds neither the key nor ``_final_info``).
        key: the info key of the per-step cost.
        default: the cost of an env whose info lacks ``key``; without it, a missing cost
            is an error.

    Returns:
        ``(num_envs,)`` float64 costs, each finite and ``>= 0``.

    Raises:
        ValueError: a cost is missing (and no ``default``), not finite, negative, or the
            arrays do not have one entry per env.
        TypeError: ``infos`` is neither a mapping nor a sequence of mappings.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import gdc_envs
        >>> envs = gym.make_vec("GDC/OptimalTrap-v0", num_envs=2, vectorization_mode="sync",
        ...                     vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
        >>> _ = envs.reset(seed=0)
        >>> down = np.array([[1.0, -1.0], [-1.0, 1.0]], dtype=np.float32)  # env 0 dives
        >>> for _ in range(6):
        ...     _, _, terminated, _, infos = envs.step(down)
        ...     if terminated[0]:
        ...         break
        >>> infos["cost"], vector_costs(infos)  # the reset's info, and the crash's cost
        (array([0., 0.]), array([1., 0.]))
    """
    if default is not None and (
        isinstance(default, bool)
        or not isinstance(default, int | float | np.number)
        or not math.isfinite(default)
        or default < 0
    ):
        raise ValueError(f"default must be a finite number >= 0 or None, received {default!r}")
    if num_envs is not None and (
        isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1
    ):
        raise ValueError(f"num_envs must be an integer >= 1 or None, received {num_envs!r}")

    if isinstance(infos, Mapping):
        costs = _from_vector_infos(infos, num_envs, key, default)
    elif isinstance(infos, Sequence) and not isinstance(infos, str | bytes):
        costs = _from_info_list(infos, num_envs, key, default)
    else:
        raise TypeError(
            "infos must be a vector environment's infos dict or a sequence of per-env info "
            f"dicts, received {type(infos).__name__}"
        )
    bad = ~np.isfinite(costs) | (costs < 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"the cost of env {i} must be a finite number >= 0, received {costs[i]!r}")
    return costs


def _from_info_list(
    infos: Sequence[Mapping[str, Any]], num_envs: int | None, key: str, default: float | None
) -> NDArray[np.float64]:
    if num_envs is not None and len(infos) != num_envs:
        raise ValueError(f"infos must hold one dict per env ({num_envs}), received {len(infos)}")
    if not infos:
        raise ValueError("infos is an empty sequence: expected one info dict per env")
    out = np.empty(len(infos), dtype=np.float64)
    for i, info in enumerate(infos):
        if not isinstance(info, Mapping):
            raise TypeError(f"infos[{i}] must be a dict, received {type(info).__name__}")
        if key in info:
            out[i] = _values(info[key], f"infos[{i}][{key!r}]", 1)[0]
        elif default is not None:
            out[i] = default
        else:
            raise ValueError(
                f"infos[{i}] has no {key!r} (keys: {sorted(info)}); the environment must "
                f"report info[{key!r}] at every step, or pass default="
            )
    return out


def _from_vector_infos(
    infos: Mapping[str, Any], num_envs: int | None, key: str, default: float | None
) -> NDArray[np.float64]:
    n = _num_envs(infos, key)
    if n is None:
        n = num_envs
    if n is None:
        raise ValueError(
            f"infos has neither {key!r} nor '_final_info' (keys: {sorted(infos)}); pass "
            "num_envs= (and default=) to read costs from it"
        )
    if num_envs is not None and n != num_envs:
        raise ValueError(f"infos holds {n} envs, but num_envs={num_envs}")

    out = np.full(n, np.nan, dtype=np.float64)
    have = np.zeros(n, dtype=bool)
    if key in infos:
        have = _mask(infos, key, n)
        values = _values(infos[key], f"infos[{key!r}]", n)
        out[have] = values[have]

    if "_final_info" in infos:
        final = _mask(infos, "final_info", n)
        final_info = infos.get("final_info", {})
        if final.any() and not isinstance(final_info, Mapping):
            raise ValueError(
                "infos['final_info'] must be the batched info dict of the episodes that "
                f"ended (Gymnasium 1.x SAME_STEP autoreset), received {type(final_info).__name__}"
            )
        if final.any() and key in final_info:
            fhave = _mask(final_info, key, n) & final
            fvalues = _values(final_info[key], f"infos['final_info'][{key!r}]", n)
            out[fhave] = fvalues[fhave]
        else:
            fhave = np.zeros(n, dtype=bool)
        missing_final = final & ~fhave
        if missing_final.any():
            if default is None:
                i = int(np.flatnonzero(missing_final)[0])
                raise ValueError(
                    f"infos['final_info'][{key!r}] is missing for env {i}, whose episode ended "
                    "this step (SAME_STEP autoreset keeps the ended step's info there, "
                    f"infos[{key!r}] holds the reset's); the environment must report "
                    f"info[{key!r}] at every step, or pass default="
                )
            out[missing_final] = default
        have = have | final

    missing = ~have
    if missing.any():
        if default is None:
            i = int(np.flatnonzero(missing)[0])
            raise ValueError(
                f"infos[{key!r}] is missing for env {i} (keys: {sorted(infos)}); the "
                f"environment must report info[{key!r}] at every step (SafetyToGymnasium "
                "converts a 6-tuple environment), or pass default="
            )
        out[missing] = default
    return out


def real_next_obs(next_obs: NDArray[Any], infos: Mapping[str, Any]) -> NDArray[Any]:
    """``next_obs`` with each ended episode's row replaced by its final observation.

    Under ``SAME_STEP`` autoreset the ``next_obs`` row of an env whose episode ended this
    step is the reset's first observation; the transition's next observation is
    ``infos["final_obs"][i]`` (where ``infos["_final_obs"][i]``). Under ``NEXT_STEP`` and
    ``DISABLED`` there is no ``final_obs`` and a copy of ``next_obs`` is returned.

    Args:
        next_obs: the ``(num_envs, ...)`` observations returned by ``step``.
        infos: the ``infos`` returned by the same ``step``.

    Returns:
        A new array of ``next_obs``'s shape and dtype.
    """
    if not isinstance(infos, Mapping):
        raise TypeError(f"infos must be a vector environment's infos dict, received {infos!r}")
    out = np.array(next_obs, copy=True)
    if out.ndim < 1:
        raise ValueError(f"next_obs must have a batch dimension, received shape {out.shape}")
    if "final_obs" not in infos:
        return out
    mask = _mask(infos, "final_obs", out.shape[0])
    for i in np.flatnonzero(mask):
        final = np.asarray(infos["final_obs"][i])
        if final.shape != out.shape[1:]:
            raise ValueError(
                f"infos['final_obs'][{i}] must have shape {out.shape[1:]} (one observation), "
                f"received {final.shape}"
            )
        out[i] = final
    return out
