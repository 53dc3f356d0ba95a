"""What a job record's ``job`` holds: typed job settings, the budgets, the experiments' choices.

The runner room (:mod:`gdc_wrappers.lab.runner`) reads these to train; the report room
(:mod:`gdc_wrappers.lab.reports`) reads them to group records. Neither room is imported
here.

Classes:
    * :class:`JobSetting` - base of the job settings: frozen, typed, validated; its
      :meth:`~JobSetting.to_dict` is the JSON mapping a :class:`~gdc_wrappers.lab.runner.sweep.Job`
      stores (and hashes into its cache key).
    * :class:`TrapSetting` - a ``"trap"`` job (Optimal Trap experiments).
    * :class:`CompareSetting` - a ``"compare"`` job (``gdc compare``).
    * :class:`SafetySetting` - a ``"safety"`` job (the Safety-Gymnasium tables).
    * :class:`ScriptedSetting` - a ``"scripted"`` job (a scripted reference policy).
    * :class:`Budget` - steps, seeds and evaluation sizes of one Optimal Trap budget level.
    * :class:`SafetyBudget` - the same for the Safety-Gymnasium tables.
    * :exc:`SettingError` - a setting with an unknown, missing or mistyped field.

Values:
    * :data:`SETTINGS` - job kind -> its setting class.
    * :data:`DEFAULT_CONFIG` - the GDC settings the GDC variants start from.
    * :data:`ENGINES` - the training engines a trap job names.
    * :data:`ESTIMATORS`, :data:`DEFAULT_ESTIMATOR` - the curvature estimators a trap job names.
    * :data:`BUDGETS`, :data:`SAFETY_BUDGETS` - the budget levels.
    * :data:`SOURCE_STEPS`, :data:`SOURCE_SEEDS` - the source's own budget, what every
      printed number is measured against.
    * :data:`ONPOLICY_VARIANTS`, :data:`SAC_BASED_VARIANTS` - which variants take which settings.
    * :data:`TABLE_TASKS`, :data:`SAFETY_ROWS`, :data:`SAFETY_EXPERIMENTS`,
      :data:`SAFETY_CACHE` - the Safety-Gymnasium tables' tasks, rows and shared cache.

Functions:
    * :func:`parse_setting` - a stored mapping as the typed setting of its job kind.
    * :func:`config_for` - the GDC config a trap or safety setting trains with.
    * :func:`row_label` - the table row of a job: its ``label``, else its variant.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ..config import GDCConfig

__all__ = [
    "BUDGETS",
    "DEFAULT_CONFIG",
    "DEFAULT_ESTIMATOR",
    "ENGINES",
    "ESTIMATORS",
    "ONPOLICY_VARIANTS",
    "SAC_BASED_VARIANTS",
    "SAFETY_BUDGETS",
    "SAFETY_CACHE",
    "SAFETY_EXPERIMENTS",
    "SAFETY_ROWS",
    "SETTINGS",
    "SOURCE_SEEDS",
    "SOURCE_STEPS",
    "TABLE_TASKS",
    "Budget",
    "CompareSetting",
    "JobSetting",
    "SafetyBudget",
    "SafetySetting",
    "ScriptedSetting",
    "SettingError",
    "TrapSetting",
    "config_for",
    "parse_setting",
    "row_label",
]


#: The source's training steps per run: its Safety-Gymnasium tables say "1M steps, 30
#: seeds" (Tables 1, 2); it states no budget for the Optimal Trap, so the trap's runs are
#: measured against the same.
SOURCE_STEPS = 1_000_000
#: The source's seeds per row (Section 5).
SOURCE_SEEDS = 30

#: Training engines of the trap and safety jobs: ``"sb3"`` (one Stable-Baselines3 model per job) and
#: ``"batched"`` (:mod:`gdc_wrappers.batched`: the seeds of one setting in one process).
ENGINES: tuple[str, ...] = ("sb3", "batched")


class SettingError(ValueError):
    """A job setting with an unknown, missing or mistyped field (the message names it)."""


# ------------------------------------------------------------ job settings
def _conforms(value: Any, hint: Any) -> bool:
    """Whether a JSON value fits a type hint (``int`` for ``float`` too; never ``bool`` for a number)."""
    if hint is Any:
        return True
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_conforms(value, arg) for arg in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is list:
        (item,) = typing.get_args(hint)
        return isinstance(value, list | tuple) and all(_conforms(v, item) for v in value)
    if origin is dict:
        _, item = typing.get_args(hint)
        return isinstance(value, Mapping) and all(
            isinstance(k, str) and _conforms(v, item) for k, v in value.items()
        )
    raise TypeError(f"unsupported setting type {hint!r}")  # pragma: no cover - a class bug


def _plain(value: Any) -> Any:
    """A deep copy with tuples as lists and mappings as dicts (what JSON gives back)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True, kw_only=True)
class JobSetting:
    """Base of the typed job settings.

    A field without a default is required and always stored; a field whose default is
    ``None`` is optional: ``None`` means "not given" (the job's documented default
    applies) and is left out of :meth:`to_dict`, so the stored mapping, and with it the
    job's cache key, holds exactly the keys that were given. ``ALIASES`` maps a field to
    the key it is stored under where the two differ.

    Example:
        >>> TrapSetting(steps=300, net="quick").to_dict()
        {'steps': 300, 'net': 'quick'}
        >>> TrapSetting.from_dict({"steps": 300, "stepz": 1})
        Traceback (most recent call last):
        ...
        gdc_wrappers.lab.settings.SettingError: unknown trap setting 'stepz'; known: calibration, ..., warmup_steps
        >>> TrapSetting(steps="300")
        Traceback (most recent call last):
        ...
        gdc_wrappers.lab.settings.SettingError: trap setting 'steps' must be int | None, received '300'
    """

    KIND: ClassVar[str] = "job"
    ALIASES: ClassVar[dict[str, str]] = {}

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not _conforms(value, hints[f.name]):
                hint = str(f.type).replace("typing.", "")
                raise SettingError(
                    f"{self.KIND} setting {self._key(f.name)!r} must be {hint}, received {value!r}"
                )

    @classmethod
    def _key(cls, name: str) -> str:
        return cls.ALIASES.get(name, name)

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> JobSetting:
        """The typed setting of a stored mapping; unknown and missing keys are errors."""
        if not isinstance(mapping, Mapping):
            raise SettingError(
                f"a {cls.KIND} setting must be a mapping, received {type(mapping).__name__}"
            )
        by_key = {cls._key(f.name): f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(mapping) - set(by_key))
        if unknown:
            raise SettingError(
                f"unknown {cls.KIND} setting {unknown[0]!r}; known: {', '.join(sorted(by_key))}"
            )
        required = [
            cls._key(f.name)
            for f in dataclasses.fields(cls)
            if f.default is dataclasses.MISSING and cls._key(f.name) not in mapping
        ]
        if required:
            raise SettingError(f"{cls.KIND} setting {required[0]!r} is required")
        return cls(**{by_key[k]: v for k, v in mapping.items()})

    def to_dict(self) -> dict[str, Any]:
        """The stored mapping: every required field, and the optional ones that were given."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.default is None:
                continue
            out[self._key(f.name)] = _plain(value)
        return out


@dataclass(frozen=True, kw_only=True)
class TrapSetting(JobSetting):
    """A ``"trap"`` job: train one variant on an Optimal Trap, evaluate it on the risk grid.

    Every field is optional (defaults in brackets): ``env_id`` (``GDC/OptimalTrap-v0``),
    ``env_kwargs`` (none: the trap's nominal risk), ``steps`` (6000), ``net``
    (``"quick"``), ``learning_starts`` and ``warmup_steps`` (the agents' defaults),
    ``estimator`` (a name of :data:`ESTIMATORS`), ``config`` (overrides of
    :data:`DEFAULT_CONFIG`), ``sac`` (SAC keyword overrides, e.g. ``tau``),
    ``target_period`` (hard target copies every N gradient updates, with ``tau = 0``),
    ``eval_episodes`` (20), ``eval_risks`` (the training risk), ``keep_paths`` (0),
    ``kappa_episodes`` (0: no kappa rollouts), ``kappa_risk`` (the training env's),
    ``field_size`` (0: no risk field), ``margin_check`` (Fig. 4's check), ``predictor``
    (GDC-Dynamic's predictor: ``episodes``, ``epochs``), ``label`` (the table row),
    ``calibration`` (the trap calibration the job was defined for; only part of the key)
    and ``engine`` (a name of :data:`ENGINES`; ``None``: ``"sb3"``, one SB3 model per job;
    ``"batched"``: the seeds of one setting train together in the seed-batched engine)
    with ``compile_risk`` (``True``: the engine's risk closed form through
    ``torch.compile``, :class:`~gdc_wrappers.batched.agdc.StackedAGDC`; only with
    ``engine="batched"``).
    """

    KIND: ClassVar[str] = "trap"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_engine("trap", self.engine, self.compile_risk)

    env_id: str | None = None
    env_kwargs: dict[str, Any] | None = None
    steps: int | None = None
    net: str | list[int] | None = None
    learning_starts: int | None = None
    warmup_steps: int | None = None
    estimator: str | None = None
    config: dict[str, Any] | None = None
    sac: dict[str, Any] | None = None
    target_period: int | None = None
    eval_episodes: int | None = None
    eval_risks: list[float] | None = None
    keep_paths: int | None = None
    kappa_episodes: int | None = None
    kappa_risk: float | None = None
    field_size: int | None = None
    margin_check: bool | None = None
    predictor: dict[str, Any] | None = None
    label: str | None = None
    calibration: str | None = None
    engine: str | None = None
    compile_risk: bool | None = None


@dataclass(frozen=True, kw_only=True)
class CompareSetting(JobSetting):
    """A ``"compare"`` job (``gdc compare``): every field but ``calibration`` is stored.

    ``env_id`` is stored as ``"env"``; ``config`` is a whole GDC config dict (``None`` for
    the variants without GDC); ``eval_risks`` may be empty (an environment without a
    ``risk`` argument); ``model_dir`` is where the trained model is saved; ``engine`` and
    ``compile_risk`` as a trap setting's (absent: SB3).
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_engine("compare", self.engine, self.compile_risk)

    KIND: ClassVar[str] = "compare"
    ALIASES: ClassVar[dict[str, str]] = {"env_id": "env"}

    steps: int
    env_id: str
    env_kwargs: dict[str, Any]
    eval_risks: list[float]
    net: str | list[int]
    device: str
    eval_episodes: int
    config: dict[str, Any] | None
    keep_paths: int
    field_size: int
    model_dir: str | None
    calibration: str | None = None
    engine: str | None = None
    compile_risk: bool | None = None


@dataclass(frozen=True, kw_only=True)
class SafetySetting(JobSetting):
    """A ``"safety"`` job: train one variant on a Safety-Gymnasium task and evaluate it.

    ``env_id`` and ``steps`` are required; optional: ``eval_episodes`` (5), ``net``
    (``"paper"``), ``learning_starts``, ``warmup_steps``, ``sac`` (SAC keyword overrides
    of the SAC-based rows), ``config`` (overrides of :data:`DEFAULT_CONFIG`), ``engine``
    and ``compile_risk`` (as a trap setting's).
    """

    KIND: ClassVar[str] = "safety"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_engine("safety", self.engine, self.compile_risk)

    env_id: str
    steps: int
    eval_episodes: int | None = None
    net: str | list[int] | None = None
    learning_starts: int | None = None
    warmup_steps: int | None = None
    sac: dict[str, Any] | None = None
    config: dict[str, Any] | None = None
    engine: str | None = None
    compile_risk: bool | None = None


def _check_engine(kind: str, engine: str | None, compile_risk: bool | None) -> None:
    if engine is not None and engine not in ENGINES:
        raise SettingError(
            f"{kind} setting 'engine' must be one of {', '.join(ENGINES)}, received {engine!r}"
        )
    if compile_risk and engine != "batched":
        raise SettingError(
            f"{kind} setting 'compile_risk' is an option of engine 'batched', received "
            f"engine {engine!r}"
        )


@dataclass(frozen=True, kw_only=True)
class ScriptedSetting(JobSetting):
    """A ``"scripted"`` job: ``episodes`` (50) of a scripted policy at ``risk`` (nominal)
    on ``env_id`` (``GDC/OptimalTrap-v0``)."""

    KIND: ClassVar[str] = "scripted"

    risk: float | None = None
    episodes: int | None = None
    env_id: str | None = None


#: Job kind -> its setting class.
SETTINGS: dict[str, type[JobSetting]] = {
    cls.KIND: cls for cls in (TrapSetting, CompareSetting, SafetySetting, ScriptedSetting)
}


def parse_setting(kind: str, mapping: Mapping[str, Any]) -> JobSetting:
    """The typed setting of a ``kind`` job (a key of :data:`SETTINGS`).

    Example:
        >>> parse_setting("scripted", {"risk": 1.0}).risk
        1.0
    """
    if kind not in SETTINGS:
        raise SettingError(f"unknown job kind {kind!r}; known: {sorted(SETTINGS)}")
    return SETTINGS[kind].from_dict(mapping)


def row_label(variant: str, setting: Mapping[str, Any]) -> str:
    """The table row of a job: its ``label`` setting, else its variant.

    Example:
        >>> row_label("agdc", {"label": "agdc-stein"}), row_label("sac", {})
        ('agdc-stein', 'sac')
    """
    return str(setting.get("label") or variant)


# ------------------------------------------------------------- GDC config
#: GDC settings of the GDC variants: the "softplus" preset (Table 10 numerics, the
#: deterministic softplus surrogate of the ReLU critic at eps = 0.05) with a short
#: warm-up that fits the quick budgets; Table 9's cost target 0.01. ``n_samples=4`` is
#: what the Stein ablation (``mollifier="gaussian"``) uses.
DEFAULT_CONFIG: GDCConfig = GDCConfig.preset(
    "softplus",
    n_samples=4,
    warmup_steps=500,
    eta=0.05,
    cost_target=0.01,
    source="agents.DEFAULT_CONFIG: 'softplus' preset, warmup_steps=500",
)

#: Curvature estimators (GDC config overrides), chosen per job by the ``estimator``
#: setting. Every experiment's jobs name theirs, so cached results of one estimator are
#: never reused for another. ``softplus`` is the default (the ``estimator`` experiment
#: compares them); ``stein-n4`` is the Monte-Carlo ablation.
ESTIMATORS: dict[str, dict[str, Any]] = {
    "softplus": {"mollifier": "softplus"},
    "stein-n4": {"mollifier": "gaussian", "n_samples": 4},
}
DEFAULT_ESTIMATOR = "softplus"


def config_for(setting: Mapping[str, Any]) -> GDCConfig:
    """The GDC config a job trains with: :data:`DEFAULT_CONFIG`, then the ``estimator``'s
    overrides, then ``config``, then ``warmup_steps`` unless ``config`` sets it.

    Reads only those three keys, so it works on stored settings of any kind and age.

    Example:
        >>> config_for({"estimator": "stein-n4", "config": {"eta": 0.1}}).mollifier
        'gaussian'
    """
    estimator = setting.get("estimator")
    if estimator is not None and estimator not in ESTIMATORS:
        raise SettingError(f"unknown estimator {estimator!r}; known: {sorted(ESTIMATORS)}")
    overrides = dict(ESTIMATORS.get(estimator, {})) if estimator else {}
    overrides.update(setting.get("config") or {})
    if "warmup_steps" in setting:
        overrides.setdefault("warmup_steps", int(setting["warmup_steps"]))
    return DEFAULT_CONFIG.replace(**overrides) if overrides else DEFAULT_CONFIG


# --------------------------------------------------------------- variants
#: Baselines that learn from on-policy rollouts (their own presets; more steps per budget).
ONPOLICY_VARIANTS: tuple[str, ...] = ("pcpo", "focops", "ppo-lag")
#: Variants built on SB3's SAC: the SAC keyword settings of a job (``learning_starts``,
#: ``sac``, ``target_period``) apply to these and to no other.
SAC_BASED_VARIANTS: tuple[str, ...] = (
    "sac",
    "agdc",
    "agdc-paper",
    "agdc-running",
    "gdc-grad",
    "gdc-hess",
    "gdc-fixed",
    "gdc-dynamic",
    "sac-lag",
)


# ---------------------------------------------------------------- budgets
@dataclass(frozen=True, kw_only=True)
class Budget:
    """Steps, seeds and evaluation sizes of one Optimal Trap budget level.

    Attributes:
        name: the level's name.
        steps: training steps of the SAC-based rows.
        seeds: seeds per Table 3 row (and per ``warmstart`` row).
        eval_episodes: deterministic evaluation episodes per risk level.
        learning_starts: random warm-up steps of SAC.
        warmup_steps: GDC warm-up updates (the controller's ``kappa_max`` estimate).
        net: ``"quick"`` (``[64, 64]``) or ``"paper"`` (Table 8's ``[256, 256]``).
        kappa_episodes: episodes of kappa rollouts per job (Fig. 2(c)).
        field_size: grid size of the risk field (Fig. 3).
        sensitivity_seeds: seeds per setting of Fig. 5 / Table 6 (and ``fig2c``, ``estimator``).
        dynamic_seeds: seeds per row of Table 5.
        dynamic_steps: training steps on the dynamic trap.
        horizon_seeds: seeds per row of the training-length check.
        horizon_factors: its multiples of ``steps``.
        onpolicy_steps: steps of the on-policy baselines (PCPO, FOCOPS): they update once
            per 2,048 steps, so at the SAC rows' budget they have barely started.
    """

    name: str
    steps: int
    seeds: int
    eval_episodes: int
    learning_starts: int
    warmup_steps: int
    net: str
    kappa_episodes: int
    field_size: int
    sensitivity_seeds: int
    dynamic_seeds: int
    dynamic_steps: int
    horizon_seeds: int = 3
    horizon_factors: tuple[int, ...] = (1, 4)
    onpolicy_steps: int = 0

    def steps_for(self, variant: str) -> int:
        """Training steps of ``variant``: :attr:`onpolicy_steps` for the on-policy baselines."""
        return (
            self.onpolicy_steps
            if variant in ONPOLICY_VARIANTS and self.onpolicy_steps
            else self.steps
        )


BUDGETS: dict[str, Budget] = {
    "tiny": Budget(
        name="tiny",
        steps=300,
        seeds=2,
        eval_episodes=3,
        learning_starts=100,
        warmup_steps=100,
        net="quick",
        kappa_episodes=2,
        field_size=12,
        sensitivity_seeds=1,
        dynamic_seeds=1,
        dynamic_steps=300,
        horizon_seeds=1,
        horizon_factors=(1, 2),
        onpolicy_steps=600,
    ),
    "small": Budget(
        name="small",
        steps=12_000,
        seeds=10,
        eval_episodes=20,
        learning_starts=1000,
        warmup_steps=500,
        net="quick",
        kappa_episodes=5,
        field_size=40,
        sensitivity_seeds=5,
        dynamic_seeds=10,
        dynamic_steps=12_000,
        horizon_seeds=3,
        horizon_factors=(1, 4),
        onpolicy_steps=100_000,
    ),
    "paper": Budget(
        name="paper",
        steps=100_000,
        seeds=30,
        eval_episodes=50,
        learning_starts=5000,
        warmup_steps=5000,
        net="paper",
        kappa_episodes=10,
        field_size=64,
        sensitivity_seeds=10,
        dynamic_seeds=30,
        dynamic_steps=100_000,
        horizon_seeds=5,
        horizon_factors=(1, 10),
        onpolicy_steps=1_000_000,
    ),
}


@dataclass(frozen=True, kw_only=True)
class SafetyBudget:
    """Steps, seeds and evaluation size of one Safety-Gymnasium budget level.

    Attributes:
        name: budget name (as the Optimal Trap's budgets).
        steps: environment steps of the off-policy rows (SAC, A-GDC).
        onpolicy_steps: environment steps of PCPO and FOCOPS (they update once per
            rollout of ``num_envs * n_steps`` steps, so they get more, as in Table 3).
        seeds: seeds per row and task.
        eval_episodes: deterministic evaluation episodes per run.
        learning_starts: random warm-up steps of the SAC-based rows.
        warmup_steps: GDC warm-up (the kappa_max estimate) of A-GDC.
    """

    name: str
    steps: int
    onpolicy_steps: int
    seeds: int
    eval_episodes: int
    learning_starts: int
    warmup_steps: int

    def steps_for(self, variant: str) -> int:
        """Training steps of ``variant``."""
        return self.onpolicy_steps if variant in ONPOLICY_VARIANTS else self.steps


#: ``small``: 3 seeds, 10,000 off-policy and 50,000 on-policy steps per run, 5 evaluation
#: episodes, sized from per-update speeds for about three hours for the whole set (3 tasks
#: x 4 rows x 3 seeds) on 2 CPU cores. At this budget no method is near its asymptote
#: (the source trains 100x longer): the numbers say how the methods start, not where
#: they end.
SAFETY_BUDGETS: dict[str, SafetyBudget] = {
    "tiny": SafetyBudget(
        name="tiny",
        steps=300,
        onpolicy_steps=1024,
        seeds=1,
        eval_episodes=1,
        learning_starts=100,
        warmup_steps=100,
    ),
    "small": SafetyBudget(
        name="small",
        steps=10_000,
        onpolicy_steps=50_000,
        seeds=3,
        eval_episodes=5,
        learning_starts=1000,
        warmup_steps=1000,
    ),
    "paper": SafetyBudget(
        name="paper",
        steps=1_000_000,
        onpolicy_steps=1_000_000,
        seeds=30,
        eval_episodes=10,
        learning_starts=10_000,
        warmup_steps=5000,
    ),
}

# ------------------------------------------------------ Safety-Gymnasium
HUMANOID = "SafetyHumanoidVelocity-v1"
POINT_GOAL = "SafetyPointGoal1-v0"
CAR_GOAL = "SafetyCarGoal1-v0"

#: Tasks of each table (Table 4 reads Table 1's Humanoid runs).
TABLE_TASKS: dict[str, tuple[str, ...]] = {
    "table1": (HUMANOID, CAR_GOAL),
    "table2": (POINT_GOAL, CAR_GOAL),
    "table4": (HUMANOID,),
}
#: The source's rows, in its order.
SAFETY_ROWS: tuple[str, ...] = ("sac", "pcpo", "focops", "agdc")
#: The experiments whose jobs share one cache folder, ``cache/<budget>/safety``.
SAFETY_EXPERIMENTS: tuple[str, ...] = tuple(TABLE_TASKS)
SAFETY_CACHE = "safety"
