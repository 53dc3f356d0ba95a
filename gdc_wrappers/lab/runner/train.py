"""The one way the lab trains and evaluates an agent: a :class:`RunSpec` in, a :class:`Run` out.

Classes:
    * :class:`RunSpec` - everything one run needs, resolved and typed: the variant, seed,
      environment, training length, networks, GDC config, SAC overrides and evaluation.
    * :class:`Trained` - the trained agent, its GDC callback, target-sync and episode
      counters, training time and peak memory.
    * :class:`Run` - a trained agent with its evaluations.

Functions:
    * :func:`sac_overrides` - the SAC keyword settings a job gives its variant (one rule
      for every job kind).
    * :func:`build_spec_agent` - the untrained agent of a :class:`RunSpec`.
    * :func:`dynamic_schedule`, :func:`dynamic_agent` - GDC-Dynamic's fitted curvature
      schedule and its agent (the SB3 path and the batched engine share them).
    * :func:`train` - build the agent of a :class:`RunSpec` and train it with its callbacks.
    * :func:`evaluate_on_grid` - deterministic evaluation at the training risk and at every
      risk of the grid.
    * :func:`train_and_evaluate` - both.
    * :func:`one_torch_thread` - a context with one torch intra-op thread.
    * :func:`peak_rss_mb` - this process's peak resident memory.

Every job kind of the lab (``trap``, ``compare``, ``safety``) builds a :class:`RunSpec`
from its typed setting (:mod:`gdc_wrappers.lab.settings`) and turns the :class:`Run` into
its record (:mod:`gdc_wrappers.lab.runner.jobs`).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from ...config import GDCConfig
from ..records import risk_key
from ..settings import SAC_BASED_VARIANTS, SettingError

__all__ = [
    "Run",
    "RunSpec",
    "Trained",
    "build_spec_agent",
    "dynamic_agent",
    "dynamic_schedule",
    "evaluate_on_grid",
    "one_torch_thread",
    "peak_rss_mb",
    "sac_overrides",
    "train",
    "train_and_evaluate",
]


def sac_overrides(
    variant: str,
    learning_starts: int | None = None,
    sac: Mapping[str, Any] | None = None,
    target_period: int | None = None,
) -> dict[str, Any]:
    """The SAC keyword arguments a job gives ``variant``.

    For the SAC-based variants (:data:`~gdc_wrappers.lab.settings.SAC_BASED_VARIANTS`):
    ``sac``, with ``learning_starts`` unless ``sac`` sets it, and ``tau = 0`` with a
    ``target_period`` (the hard copies of :class:`~gdc_wrappers.sb3.HardTargetSync` replace
    Polyak averaging). The on-policy baselines have presets of their own and take none of
    them; a ``target_period`` for them is an error.

    Example:
        >>> sac_overrides("agdc", learning_starts=100, target_period=10)
        {'learning_starts': 100, 'tau': 0.0}
        >>> sac_overrides("pcpo", learning_starts=100)
        {}
    """
    if variant not in SAC_BASED_VARIANTS:
        if target_period:
            raise SettingError(
                f"target_period applies to the SAC-based variants only, not {variant!r}"
            )
        return {}
    kw = dict(sac or {})
    if learning_starts is not None:
        kw.setdefault("learning_starts", int(learning_starts))
    if target_period:
        if "target_update_interval" in kw:
            raise SettingError(
                "use the target_period setting instead of sac.target_update_interval: SB3's "
                "interval has no effect at one gradient step per train() call"
            )
        kw["tau"] = 0.0
    return kw


@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """One run, resolved: what :func:`train` builds and :func:`evaluate_on_grid` measures.

    Attributes:
        variant: a name of :data:`~gdc_wrappers.lab.runner.agents.VARIANTS`, or
            ``"gdc-dynamic"``.
        seed: the agent's seed; evaluation episode ``i`` resets with seed
            ``10_000 + 1000 * seed + i`` for every variant and risk level.
        env_id, env_kwargs: the training environment.
        steps: environment steps of training.
        net: ``"quick"``, ``"paper"`` or hidden widths.
        config: the GDC config (the GDC variants adjust it, see
            :data:`~gdc_wrappers.lab.runner.agents.VARIANTS`).
        sac: SAC keyword arguments (:func:`sac_overrides`).
        target_period: hard target copies every N gradient updates (``None``: Polyak).
        predictor: GDC-Dynamic's predictor settings (``episodes``, ``epochs``).
        device: torch device of the agent.
        eval_episodes: deterministic evaluation episodes per risk level.
        eval_risks: the risk grid (empty: evaluate at the training environment only).
        train_risk: the training environment's risk (``None`` for environments without one).
        keep_paths: evaluation episodes at the training risk that keep their paths.
    """

    variant: str
    seed: int
    env_id: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    steps: int
    net: str | list[int]
    config: GDCConfig
    sac: dict[str, Any] = field(default_factory=dict)
    target_period: int | None = None
    predictor: dict[str, Any] | None = None
    device: str = "cpu"
    eval_episodes: int
    eval_risks: tuple[float, ...] = ()
    train_risk: float | None = None
    keep_paths: int = 0

    @property
    def eval_seed(self) -> int:
        """Seed of the first evaluation episode."""
        return 10_000 + 1000 * self.seed


@dataclass
class Trained:
    """A trained agent and what training recorded (``gdc``, ``sync``, ``outcomes``: the
    callbacks, ``None`` where the agent has none; ``extra``: record entries of the build,
    e.g. GDC-Dynamic's predictor calibration)."""

    agent: Any
    gdc: Any
    sync: Any
    outcomes: Any
    train_seconds: float
    peak_rss_mb: float | None
    extra: dict[str, Any]


@dataclass
class Run:
    """A :class:`Trained` agent with its evaluations: ``at_training`` (the training
    environment, with the kept paths) and ``by_risk`` (:func:`~gdc_wrappers.lab.records.risk_key` -> the
    evaluation there); each evaluation is :func:`~gdc_wrappers.lab.runner.evaluation.evaluate`'s
    dict."""

    spec: RunSpec
    trained: Trained
    at_training: dict[str, Any]
    by_risk: dict[str, dict[str, Any]]


def peak_rss_mb() -> float | None:
    """This process's peak resident memory in MB (``None`` where ``resource`` is missing)."""
    try:
        import resource  # POSIX only
    except ImportError:  # pragma: no cover - Windows
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """One torch intra-op thread while a job runs (the records are bit-reproducible at one
    thread), restored afterwards: a job run in the caller's process (serial backend)
    leaves its thread setting as it was."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def dynamic_schedule(spec: RunSpec) -> tuple[Any, dict[str, Any]]:
    """GDC-Dynamic's curvature schedule for ``spec``: a boundary predictor fitted on the
    seed's rollouts (App. L), and ``{"predictor_calibration": ...}`` of its held-out
    rollouts. The SB3 path (:func:`train`) and the batched engine both fit it here."""
    from ...core.predictor import BoundaryPredictor, calibration_report
    from ...core.schedule import CurvatureSchedule, DynamicRiskSchedule
    from ..records import jsonable
    from .boundary_data import collect_boundary_data

    pred = dict(spec.predictor or {})
    episodes = int(pred.get("episodes", 30))
    seed, env_id, env_kwargs, config = spec.seed, spec.env_id, spec.env_kwargs, spec.config
    X, y = collect_boundary_data(
        env_id, episodes, history=2, seed=50_000 + seed, env_kwargs=env_kwargs
    )
    Xv, yv = collect_boundary_data(
        env_id, max(2, episodes // 3), history=2, seed=90_000 + seed, env_kwargs=env_kwargs
    )
    predictor = BoundaryPredictor(history=2, seed=seed)
    predictor.fit(X, y, epochs=int(pred.get("epochs", 40)), seed=seed)
    calibration = calibration_report(predictor, Xv, yv)
    schedule = DynamicRiskSchedule(
        predictor, CurvatureSchedule(config.c, config.schedule_alpha, config.schedule_beta)
    )
    return schedule, {"predictor_calibration": jsonable(calibration)}


def dynamic_agent(spec: RunSpec, schedule: Any) -> Any:
    """GDC-Dynamic's untrained SB3 agent for ``spec`` with ``schedule`` in its buffer."""
    import gymnasium as gym

    from ...sb3 import make_agdc_sac
    from .agents import sac_kwargs

    kwargs = sac_kwargs(spec.net, **spec.sac)
    kwargs["replay_buffer_kwargs"] = {"curvature_schedule": schedule}
    return make_agdc_sac(
        gym.make(spec.env_id, **spec.env_kwargs),
        spec.config,
        seed=spec.seed,
        device=spec.device,
        **kwargs,
    )


def _build_dynamic(spec: RunSpec) -> tuple[Any, dict[str, Any]]:
    """GDC-Dynamic: a boundary predictor fitted on rollouts, scheduling ``c(t)`` in the buffer."""
    schedule, extra = dynamic_schedule(spec)
    return dynamic_agent(spec, schedule), extra


def _callbacks(target_period: int | None, gdc: Any, agent: Any) -> tuple[Any, Any, Any]:
    """``(callback for learn, sync, outcomes)`` for an SB3 ``agent``: the GDC callback
    (or ``None``), a :class:`~gdc_wrappers.sb3.HardTargetSync` with a ``target_period``
    and an :class:`~gdc_wrappers.sb3.EpisodeOutcomes` that counts the training episodes.
    Other agents (the on-policy baselines take a stats callback of their own) get
    ``(gdc, None, None)``."""
    from stable_baselines3.common.base_class import BaseAlgorithm

    if not isinstance(agent, BaseAlgorithm):
        return gdc, None, None
    from stable_baselines3.common.callbacks import CallbackList

    from ...sb3 import EpisodeOutcomes, HardTargetSync

    sync = HardTargetSync(int(target_period)) if target_period else None
    outcomes = EpisodeOutcomes()
    parts = [c for c in (gdc, sync, outcomes) if c is not None]
    return (parts[0] if len(parts) == 1 else CallbackList(parts)), sync, outcomes


def build_spec_agent(spec: RunSpec) -> Any:
    """The untrained agent of ``spec``'s variant (not GDC-Dynamic, which :func:`train`
    builds with its predictor): its env, seed, config, device, networks and SAC settings."""
    from .agents import build_agent

    return build_agent(
        spec.variant,
        spec.env_id,
        spec.seed,
        spec.config,
        spec.device,
        net=spec.net,
        env_kwargs=spec.env_kwargs,
        **spec.sac,
    )


def train(spec: RunSpec) -> Trained:
    """Build the agent of ``spec`` and train it for ``spec.steps`` with its callbacks.

    The clock runs from before the build (GDC-Dynamic fits its predictor there).
    """
    from .agents import VARIANTS

    start = time.perf_counter()
    if spec.variant == "gdc-dynamic":
        agent, extra = _build_dynamic(spec)
        uses_gdc = True
    else:
        if spec.variant not in VARIANTS:
            raise SettingError(f"unknown variant {spec.variant!r}; known: {sorted(VARIANTS)}")
        agent = build_spec_agent(spec)
        extra, uses_gdc = {}, VARIANTS[spec.variant].uses_gdc
    gdc = None
    if uses_gdc:
        from ...sb3 import GDCCallback

        gdc = GDCCallback()
    callback, sync, outcomes = _callbacks(spec.target_period, gdc, agent)
    agent.learn(total_timesteps=spec.steps, callback=callback)
    train_seconds = time.perf_counter() - start
    return Trained(agent, gdc, sync, outcomes, train_seconds, peak_rss_mb(), extra)


def evaluate_on_grid(agent: Any, spec: RunSpec) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``(at_training, by_risk)``: deterministic evaluation on every risk of
    ``spec.eval_risks`` (the training risk's keeps ``spec.keep_paths`` paths) and at the
    training environment (the grid's entry where the grid holds the training risk)."""
    from .evaluation import evaluate

    train_key = None if spec.train_risk is None else risk_key(spec.train_risk)
    by_risk: dict[str, dict[str, Any]] = {}
    for risk in spec.eval_risks:
        key = risk_key(risk)
        by_risk[key] = evaluate(
            agent,
            spec.env_id,
            spec.eval_episodes,
            spec.eval_seed,
            {**spec.env_kwargs, "risk": float(risk)},
            keep_paths=spec.keep_paths if key == train_key else 0,
        )
    if train_key in by_risk:
        return by_risk[train_key], by_risk
    at_training = evaluate(
        agent,
        spec.env_id,
        spec.eval_episodes,
        spec.eval_seed,
        spec.env_kwargs,
        keep_paths=spec.keep_paths,
    )
    return at_training, by_risk


def train_and_evaluate(spec: RunSpec) -> Run:
    """Train ``spec``'s agent and evaluate it (:func:`train`, :func:`evaluate_on_grid`)."""
    trained = train(spec)
    at_training, by_risk = evaluate_on_grid(trained.agent, spec)
    return Run(spec=spec, trained=trained, at_training=at_training, by_risk=by_risk)
