"""The A-GDC state of one SB3 model (controller and next-action sampler), saved with it.

Classes:
    * :class:`GDCState` - plain-data state: config, controller ``state_dict()``, sampler.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..config import GDCConfig
from ..core.controller import AdaptiveThreshold

__all__ = ["GDCState"]


class GDCState:
    """The mutable A-GDC state of one model: controller, next-action sampler, risk generator.

    Pickling (which is how ``model.save`` stores it) writes only plain data -
    ``{"config": ..., "adaptive": ..., "controller": controller.state_dict(),
    "sampler_seed": ..., "sampler_state": [...], "risk_state": [...]}`` - taken at save
    time, so a checkpoint saved mid-training holds the controller exactly as it was.

    Two generators, both seeded from ``sampler_seed``: ``generator`` draws ``a' ~ pi(s')``;
    ``risk_generator`` (CPU) draws the Stein mollifier's directions and Lanczos start
    vectors, so consecutive batches are smoothed along fresh directions and a run is
    reproducible from its seed. A state saved before ``risk_state`` existed loads with
    the risk generator freshly seeded.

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

    def generator_for(self, device: torch.device) -> torch.Generator:
        """The sampler generator on ``device`` (a device change re-seeds it from ``sampler_seed``)."""
        if self.generator.device != torch.device(device):
            self.generator = torch.Generator(device=device).manual_seed(self.sampler_seed)
        return self.generator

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
        """Inverse of :meth:`state_dict`."""
        missing = {"config", "adaptive", "controller", "sampler_seed", "sampler_state"} - set(state)
        if missing:
            raise ValueError(f"GDCState state is missing keys {sorted(missing)}")
        out = cls(
            GDCConfig.from_dict(dict(state["config"])), state["adaptive"], state["sampler_seed"]
        )
        if out.controller is not None:
            out.controller.load_state_dict(state["controller"])
        if state["sampler_state"] is not None:
            out.generator.set_state(torch.tensor(state["sampler_state"], dtype=torch.uint8))
        if state.get("risk_state") is not None:
            out.risk_generator.set_state(torch.tensor(state["risk_state"], dtype=torch.uint8))
        return out

    def __getstate__(self) -> dict[str, Any]:
        return self.state_dict()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(GDCState.from_state_dict(state).__dict__)


def _risk_seed(sampler_seed: int) -> int:
    """A seed for the risk generator, independent of the sampler's stream."""
    return int(np.random.SeedSequence([int(sampler_seed), 1]).generate_state(1)[0])
