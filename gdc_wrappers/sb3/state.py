"""The A-GDC state of one SB3 model (controller and next-action sampler), saved with it.

Classes:
    * :class:`GDCState` - plain-data state: config, controller ``state_dict()``, sampler.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from ..config import GDCConfig
from ..core.controller import AdaptiveThreshold

__all__ = ["GDCState"]


class GDCState:
    """The mutable A-GDC state of one model: controller, next-action sampler, risk generator.

    ``model.save`` stores :meth:`state_dict` - ``{"config": ..., "adaptive": ...,
    "controller": controller.state_dict(), "sampler_seed": ..., "sampler_state": [...],
    "risk_state": [...]}``, plain data taken at save time, so a checkpoint saved
    mid-training holds the controller exactly as it was - twice: as plain JSON (under
    ``_gdc_plain``, what the safe ``AGDCSAC.load`` reads) and pickled (pickling writes the
    same dict; SB3's own ``load`` reads it). Both ways in go through
    :meth:`from_state_dict`, which checks every value.

    Two generators, both seeded from ``sampler_seed``: ``generator`` draws ``a' ~ pi(s')``;
    ``risk_generator`` (CPU) draws the Stein mollifier's directions and Lanczos start
    vectors, so consecutive batches are smoothed along fresh directions and a run is
    reproducible from its seed. A state without ``risk_state`` loads with the risk
    generator freshly seeded.

    Args:
        config: GDC settings.
        adaptive: use an :class:`AdaptiveThreshold` (A-GDC); ``False`` keeps ``config.kappa0`` fixed.
        sampler_seed: seed of the generator that draws ``a' ~ pi(s')``.
    """

    def __init__(self, config: GDCConfig, adaptive: bool = True, sampler_seed: int = 0) -> None:
        self.config = config
        self.adaptive = bool(adaptive)
        self.controller: AdaptiveThreshold | None = AdaptiveThreshold(config) if adaptive else None
        self.sampler_seed = int(sampler_seed)
        self.generator = torch.Generator().manual_seed(self.sampler_seed)
        self.risk_generator = torch.Generator().manual_seed(_risk_seed(self.sampler_seed))
        self._batch_sums: dict[str, float] = {}
        self._n_batches = 0

    def generator_for(self, device: torch.device) -> torch.Generator:
        """The sampler generator on ``device`` (a device change re-seeds it from ``sampler_seed``)."""
        if self.generator.device != torch.device(device):
            self.generator = torch.Generator(device=device).manual_seed(self.sampler_seed)
        return self.generator

    def record_batch(self, stats: Mapping[str, float]) -> None:
        """Add one shaped batch's statistics to the sums :meth:`pop_stats` averages."""
        for key, value in stats.items():
            self._batch_sums[key] = self._batch_sums.get(key, 0.0) + value
        self._n_batches += 1

    def pop_stats(self) -> dict[str, float]:
        """Means of the batch statistics recorded since the last call, plus the current threshold.

        Keys: those of :func:`~gdc_wrappers.sb3.buffers.batch_stats` (``kappa_mean``,
        ``sigma_mean``, ``grad_norm_mean``, ``curvature_mean``, ``fallback_share``,
        ``batch_cost``, ``positive_removed``), then ``n_batches``, ``kappa0`` and, with a
        controller, ``cost_ema``, ``kappa_max`` (NaN before it is set) and ``in_warmup``.
        Empty when no batch was recorded since the last call. The sums are not part of
        :meth:`state_dict`.
        """
        if self._n_batches == 0:
            return {}
        out = {k: v / self._n_batches for k, v in self._batch_sums.items()}
        out["n_batches"] = float(self._n_batches)
        ctrl = self.controller
        if ctrl is not None:
            out["kappa0"] = float(ctrl.kappa0)
            out["cost_ema"] = float(ctrl.cost_ema)
            kmax = ctrl.kappa_max
            out["kappa_max"] = math.nan if kmax is None else float(kmax)
            out["in_warmup"] = float(ctrl.in_warmup)
        else:
            out["kappa0"] = float(self.config.kappa0)
        self._batch_sums, self._n_batches = {}, 0
        return out

    def state_dict(self) -> dict[str, Any]:
        """Plain, JSON-serialisable state."""
        state: dict[str, Any] = {
            "config": self.config.to_dict(),
            "adaptive": self.adaptive,
            "controller": None if self.controller is None else self.controller.state_dict(),
            "sampler_seed": self.sampler_seed,
            "sampler_state": None,
        }
        if self.generator.device.type == "cpu":
            state["sampler_state"] = self.generator.get_state().tolist()
        state["risk_state"] = self.risk_generator.get_state().tolist()
        return state

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> GDCState:
        """Inverse of :meth:`state_dict`; every field is checked.

        Raises:
            ValueError: a missing or unknown key, or a value that is not what
                :meth:`state_dict` writes (the message names the field), e.g. a tampered
                controller state (see :meth:`AdaptiveThreshold.load_state_dict`).
        """
        if not isinstance(state, dict):
            raise ValueError(f"GDCState state must be a dict, received {type(state).__name__}")
        missing = _REQUIRED_KEYS - set(state)
        unknown = set(state) - _REQUIRED_KEYS - {"risk_state"}
        if missing or unknown:
            raise ValueError(
                f"GDCState state is missing keys {sorted(missing)} / has unknown keys {sorted(unknown)}"
            )
        if not isinstance(state["config"], dict):
            raise ValueError(
                f"GDCState state['config'] must be a dict, received {state['config']!r}"
            )
        try:
            config = GDCConfig.from_dict(dict(state["config"]))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"GDCState state['config']: {exc}") from None
        adaptive, seed = state["adaptive"], state["sampler_seed"]
        if not isinstance(adaptive, bool):
            raise ValueError(f"GDCState state['adaptive'] must be a bool, received {adaptive!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**64:
            raise ValueError(
                f"GDCState state['sampler_seed'] must be an int in [0, 2**64), received {seed!r}"
            )
        out = cls(config, adaptive, seed)
        if out.controller is None:
            if state["controller"] is not None:
                raise ValueError("GDCState state['controller'] must be None when adaptive is False")
        else:
            try:
                out.controller.load_state_dict(state["controller"])
            except (TypeError, ValueError) as exc:
                raise ValueError(f"GDCState state['controller']: {exc}") from None
        _set_generator(out.generator, state, "sampler_state")
        _set_generator(out.risk_generator, state, "risk_state")
        return out

    def __getstate__(self) -> dict[str, Any]:
        return self.state_dict()

    def __setstate__(self, state: dict[str, Any]) -> None:
        # Only ValueError: SB3's load turns other errors into a warning and drops the key,
        # which would silently resume with a fresh controller.
        self.__dict__.update(GDCState.from_state_dict(state).__dict__)


_REQUIRED_KEYS = frozenset({"config", "adaptive", "controller", "sampler_seed", "sampler_state"})


def _set_generator(generator: torch.Generator, state: dict[str, Any], key: str) -> None:
    """Restore ``state[key]`` (a byte list from ``get_state().tolist()``; ``None``/absent: keep)."""
    values = state.get(key)
    if values is None:
        return
    ok = isinstance(values, list) and all(
        isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 255 for x in values
    )
    if not ok:
        raise ValueError(f"GDCState state[{key!r}] must be a list of ints in [0, 255]")
    try:
        generator.set_state(torch.tensor(values, dtype=torch.uint8))
    except RuntimeError as exc:
        raise ValueError(f"GDCState state[{key!r}] is not a torch generator state: {exc}") from None


def _risk_seed(sampler_seed: int) -> int:
    """A seed for the risk generator, independent of the sampler's stream."""
    return int(np.random.SeedSequence([int(sampler_seed), 1]).generate_state(1)[0])
