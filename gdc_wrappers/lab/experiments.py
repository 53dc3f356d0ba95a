"""The source's proof-of-concept experiments: their jobs at a budget, run and summarised.

The jobs are ``"trap"`` and ``"safety"`` jobs of :mod:`gdc_wrappers.lab.runner.jobs`
with typed settings (:mod:`gdc_wrappers.lab.settings`); :func:`run_experiment` runs them
through the sweep runner (or reads what is cached) and writes the summary of
:mod:`gdc_wrappers.lab.reports`.

Classes and functions:
    * :class:`Experiment` - one experiment: its jobs at a budget, its cache, its summary.
    * :func:`run_experiment` - run (or resume) one and write ``<results>/<name>.json``.
    * :func:`trap_setting` - the setting every trap experiment starts from at a budget.
    * :func:`safety_jobs` - the jobs of a Safety-Gymnasium table.
    * :func:`job_time_left` - the job seconds the missing jobs will take.
    * :func:`jobs_for_seeds` - an experiment's jobs for chosen seeds.
    * :func:`on_engine` - the jobs with the batched engine where it trains them.

Experiments (:data:`EXPERIMENTS`, run by :func:`run_experiment` and ``gdc experiment``):
    * ``"table3"`` - Table 3 (success rate of every variant), and from the same runs
      Fig. 2(c) (failure rate against kappa bins), Fig. 2(d) (success against the
      environment's risk level), Fig. 3 (risk heatmap with trajectories) and a Table 4-style
      cost line (training time and peak memory on the trap, SAC vs A-GDC-SAC).
    * ``"sensitivity"`` - Fig. 5 (eta and c) and Table 6 (Lanczos steps, target period).
    * ``"dynamic"`` - Table 5 (A-GDC vs GDC-Dynamic on the dynamic trap) and Fig. 4
      (the safety-margin bounds against the measured distance to failure).
    * ``"horizon"`` - not in the source: SAC, A-GDC, A-GDC with a running cap and the
      fixed threshold at 1x and 4x the budget's steps, to tell budget effects from
      method effects in Table 3.
    * ``"warmstart"`` - not in the source: A-GDC with the source's warm-up (``kappa0 = 0``),
      A-GDC holding ``kappa0 = 1`` through warm-up, and the fixed threshold, same seeds.
    * ``"table1"``, ``"table2"``, ``"table4"`` - the source's Safety-Gymnasium tables
      (Humanoid velocity, PointGoal1, CarGoal1; Figs. 2(a)/(b) with ``table1``), with
      budgets of their own (:data:`~gdc_wrappers.lab.settings.SAFETY_BUDGETS`); the three
      share one set of runs. The Goal tasks need the Python 3.10 Safety-Gymnasium worker
      (``gdc setup safety-gymnasium``).

Budgets (:data:`~gdc_wrappers.lab.settings.BUDGETS`, re-exported): ``tiny`` (a smoke run, used by CI through the notebooks),
``small`` (the reproduced numbers of ``RESULTS.md``, 12,000 steps; ``--cached-only``
estimates the time the missing jobs will take from the finished ones) and
``paper`` (the source's scale: Table 8 networks, 30 seeds). Every result records its budget and the exact command.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gdc_envs import NOMINAL_RISK, TRAP_CALIBRATION
from gdc_envs.calibration import RISK_GRID

from .records import jsonable
from .reports.safety import summarize_safety
from .reports.summaries import summarize_experiment
from .runner.sweep import Job, load_results, run_sweep
from .settings import (
    BUDGETS,
    CAR_GOAL,
    DEFAULT_ESTIMATOR,
    ESTIMATORS,
    ONPOLICY_VARIANTS,
    POINT_GOAL,
    SAFETY_BUDGETS,
    SAFETY_CACHE,
    SAFETY_EXPERIMENTS,
    SAFETY_ROWS,
    SOURCE_SEEDS,
    TABLE_TASKS,
    Budget,
    SafetyBudget,
    SafetySetting,
    TrapSetting,
    row_label,
)

__all__ = [
    "BUDGETS",
    "EVAL_RISKS",
    "EXPERIMENTS",
    "FIG2C_RISK",
    "HORIZON_VARIANTS",
    "ONPOLICY_VARIANTS",
    "TABLE3_ABLATIONS",
    "TABLE3_VARIANTS",
    "WARMSTART_ROWS",
    "Budget",
    "Experiment",
    "budget_from_env",
    "job_time_left",
    "jobs_for_seeds",
    "on_engine",
    "run_experiment",
    "safety_jobs",
    "seeds_of",
    "trap_setting",
]

#: Risk levels of the evaluation (Fig. 2(d)); training runs at the env's nominal risk.
EVAL_RISKS = RISK_GRID


# -------------------------------------------------------------- experiments
def trap_setting(b: Budget, **extra: Any) -> TrapSetting:
    """The setting every trap experiment starts from at budget ``b``, with ``extra``
    fields: train at the nominal risk with the default estimator.

    Example:
        >>> trap_setting(BUDGETS["tiny"], label="x1").to_dict()["label"]
        'x1'
    """
    base = TrapSetting(
        steps=b.steps,
        eval_episodes=b.eval_episodes,
        learning_starts=b.learning_starts,
        warmup_steps=b.warmup_steps,
        net=b.net,
        env_kwargs={"risk": NOMINAL_RISK},
        estimator=DEFAULT_ESTIMATOR,
        # The trap's default calibration is part of every job's key: a cached result
        # is never reused for a trap whose defaults changed.
        calibration=TRAP_CALIBRATION,
    )
    return dataclasses.replace(base, **extra)


TABLE3_VARIANTS = (
    "agdc",
    "gdc-grad",
    "gdc-hess",
    "gdc-fixed",
    "sac",
    "agdc-paper",
    "agdc-running",
    "pcpo",
    "focops",
    "sac-lag",
)
#: Table 3's ablation rows that are a variant under another setting: row label ->
#: (variant, setting overrides). ``agdc-stein`` is A-GDC with the Monte-Carlo estimator.
TABLE3_ABLATIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "agdc-stein": ("agdc", {"estimator": "stein-n4"}),
}
#: Rows whose trajectories (first seeds) and, at seed 0, risk field Fig. 3 shows.
FIG3_ROWS = ("sac", "agdc")
FIG3_SEEDS = 3


def _table3_jobs(b: Budget) -> list[Job]:
    """Table 3 under the calibrated protocol: train at the nominal risk, evaluate on the grid.

    Every row has ``b.seeds`` seeds; the on-policy baselines train for
    ``b.onpolicy_steps``. The first seeds of SAC and A-GDC keep evaluation paths, seed 0
    also its risk field (Fig. 3).
    """
    from .runner.agents import VARIANTS

    base = trap_setting(b, eval_risks=list(EVAL_RISKS), kappa_episodes=b.kappa_episodes)
    rows: list[tuple[str, str, dict[str, Any]]] = [
        (v, v, {}) for v in TABLE3_VARIANTS if v in VARIANTS
    ]
    rows += [
        (label, v, {**extra, "label": label}) for label, (v, extra) in TABLE3_ABLATIONS.items()
    ]
    jobs = []
    for seed in range(b.seeds):
        for label, variant, extra in rows:
            setting = dataclasses.replace(base, **extra, steps=b.steps_for(variant))
            if label in FIG3_ROWS and seed < FIG3_SEEDS:
                setting = dataclasses.replace(
                    setting, keep_paths=5, field_size=b.field_size if seed == 0 else None
                )
            jobs.append(Job("trap", variant, seed, setting))
    return jobs


def _sensitivity_jobs(b: Budget) -> list[Job]:
    seeds = range(b.sensitivity_seeds)
    base = trap_setting(b)
    grid: list[tuple[str, dict[str, Any]]] = []
    for eta in (0.01, 0.05, 0.1):
        grid.append((f"eta={eta:g}", {"config": {"eta": eta}}))
    for c in (0.25, 0.5, 1.0):
        grid.append((f"c={c:g}", {"config": {"c": c}}))
    # Lanczos steps: the action is 2-D, so "auto" is exact; force Lanczos to see m.
    for m in (1, 2, 5):
        grid.append((f"m={m}", {"config": {"curvature_method": "lanczos", "lanczos_steps": m}}))
    # Target period: hard copies every N gradient updates instead of Polyak averaging.
    for period in (10, 100, 1000):
        grid.append((f"target={period}", {"target_period": period}))
    jobs = []
    for label, extra in grid:
        setting = dataclasses.replace(base, **extra, label=label)
        jobs.extend(Job("trap", "agdc", s, setting) for s in seeds)
    return jobs


def _dynamic_jobs(b: Budget) -> list[Job]:
    setting = trap_setting(
        b,
        steps=b.dynamic_steps,
        env_id="GDC/DynamicOptimalTrap-v0",
        env_kwargs={"risk": NOMINAL_RISK, "pattern": "random"},
        eval_risks=list(EVAL_RISKS),
        predictor={
            "episodes": 30 if b.name != "tiny" else 3,
            "epochs": 40 if b.name != "tiny" else 2,
        },
    )
    jobs = []
    for variant in ("agdc", "gdc-dynamic"):
        for seed in range(b.dynamic_seeds):
            margin = True if variant == "agdc" and seed == 0 else None
            jobs.append(
                Job("trap", variant, seed, dataclasses.replace(setting, margin_check=margin))
            )
    return jobs


#: Variants of the training-length check (the ones Table 3 cannot separate at ``small``).
HORIZON_VARIANTS = ("sac", "agdc", "agdc-running", "gdc-fixed")


def _horizon_jobs(b: Budget) -> list[Job]:
    """Does the Table 3 picture change with training length? ``steps x factor`` per variant.

    The ``x1`` jobs train exactly as Table 3's jobs of the same seeds (only the
    evaluation extras differ), so at the commit and on the CPU kind of Table 3's records
    their success must match Table 3's (records of another commit or CPU kind are other
    draws, see :func:`gdc_wrappers.lab.runner.sweep.cpu_identity` and
    :mod:`gdc_wrappers.lab.reports.draws`); the longer ones differ only in ``steps``. Run at a
    commit that records ``training_episodes``, the jobs also tell whether a seed that
    fails at ``x1`` never reached the goal while training, and whether more steps let it.
    """
    jobs = []
    for factor in b.horizon_factors:
        setting = trap_setting(b, steps=b.steps * factor, label=f"x{factor}")
        jobs.extend(
            Job("trap", v, s, setting) for v in HORIZON_VARIANTS for s in range(b.horizon_seeds)
        )
    return jobs


#: Risk of the Fig. 2(c) rollouts of the ``fig2c`` experiment: the top of the evaluation grid.
FIG2C_RISK = max(RISK_GRID)


def _fig2c_jobs(b: Budget) -> list[Job]:
    """Fig. 2(c) where failures happen: SAC and A-GDC trained as in Table 3, their kappa
    rollouts (twice Table 3's episodes) run at :data:`FIG2C_RISK`.

    Trained at the nominal risk, the agents rarely fail there, so Table 3's own rollouts
    (at the training risk) leave Spearman(kappa, failure) undefined. This is a measurement
    choice, not in the source: kappa is still each agent's own critic at the visited states.
    """
    setting = trap_setting(b, kappa_episodes=2 * b.kappa_episodes, kappa_risk=FIG2C_RISK)
    return [Job("trap", v, s, setting) for v in ("sac", "agdc") for s in range(b.sensitivity_seeds)]


def _estimator_jobs(b: Budget) -> list[Job]:
    """A-GDC with each curvature estimator, same seeds and budget (issue: which estimator).

    Every job records kappa along rollouts (Fig. 2(c)'s Spearman); seed 0 also stores the
    risk field and trajectories (Fig. 3).
    """
    jobs = []
    for label in ESTIMATORS:
        # The estimator is named by the explicit config; no "estimator" key, so the jobs
        # keep the cache keys of the recorded comparison (results/cache/small/estimator).
        setting = trap_setting(
            b,
            label=label,
            config=dict(ESTIMATORS[label]),  # explicit per job, whatever the default is
            eval_risks=list(EVAL_RISKS),
            kappa_episodes=b.kappa_episodes,
            estimator=None,
        )
        for seed in range(b.sensitivity_seeds):
            extra = {"field_size": b.field_size, "keep_paths": 5} if seed == 0 else {}
            jobs.append(Job("trap", "agdc", seed, dataclasses.replace(setting, **extra)))
    return jobs


#: Rows of the ``warmstart`` experiment: label -> (variant, setting overrides).
WARMSTART_ROWS: dict[str, tuple[str, dict[str, Any]]] = {
    "agdc": ("agdc", {}),
    "agdc-warm-start": ("agdc", {"config": {"warmup_kappa0": 1.0, "kappa0": 1.0}}),
    "gdc-fixed": ("gdc-fixed", {}),
}


def _warmstart_jobs(b: Budget) -> list[Job]:
    """Is it the warm-up? A-GDC, A-GDC holding ``kappa0 = 1`` through warm-up and starting
    control there (clipped to the cap), and the fixed threshold ``kappa0 = 1``, on the
    same seeds, commit and machine (not in the source).

    In Table 3 every controller row fails more often than the fixed threshold, whatever
    share of positive reward it removes; the source's warm-up holds ``kappa0 = 0``
    (``sigma >= 1/2`` everywhere) while the critic first learns, and control starts there.
    """
    jobs = []
    for label, (variant, extra) in WARMSTART_ROWS.items():
        setting = trap_setting(b, label=label, eval_risks=list(EVAL_RISKS), **extra)
        jobs.extend(Job("trap", variant, seed, setting) for seed in range(b.seeds))
    return jobs


def safety_jobs(name: str, budget: str, n_seeds: int | None = None) -> list[Job]:
    """The jobs of a Safety-Gymnasium table (``table1``, ``table2``, ``table4``) at ``budget``,
    for seeds ``0 .. n_seeds - 1`` (default: the budget's).

    Every job of one (task, variant, seed) has the same key whichever table asks for
    it, so the tables share their runs.
    """
    if name not in TABLE_TASKS:
        raise ValueError(
            f"unknown Safety-Gymnasium experiment {name!r}; known: {sorted(TABLE_TASKS)}"
        )
    if budget not in SAFETY_BUDGETS:
        raise ValueError(f"unknown budget {budget!r}; known: {sorted(SAFETY_BUDGETS)}")
    b = SAFETY_BUDGETS[budget]
    return [
        Job("safety", variant, seed, safety_setting(task, b, b.steps_for(variant)))
        for task in TABLE_TASKS[name]
        for seed in range(b.seeds if n_seeds is None else n_seeds)
        for variant in SAFETY_ROWS
    ]


def safety_setting(task: str, b: SafetyBudget, steps: int, **extra: Any) -> SafetySetting:
    """The setting of a Safety-Gymnasium job on ``task`` at budget ``b`` with ``steps``:
    ``"paper"`` networks, the budget's evaluation size, ``learning_starts`` and GDC warm-up,
    Table 9's learning rate for the SAC-based rows (the baselines' own Table 9 presets
    already use 3e-4); ``extra`` fields (e.g. ``engine``) are added."""
    return SafetySetting(
        env_id=task,
        steps=steps,
        eval_episodes=b.eval_episodes,
        net="paper",
        learning_starts=b.learning_starts,
        warmup_steps=b.warmup_steps,
        sac={"learning_rate": 3e-4},
        **extra,
    )


#: ``safety-scale``: the Tables 1/2 goal tasks and rows it trains, and its training length
#: in multiples of the Safety budget's off-policy steps.
SAFETY_SCALE_TASKS = (POINT_GOAL, CAR_GOAL)
SAFETY_SCALE_ROWS = ("sac", "agdc")
SAFETY_SCALE_FACTOR = 10


def safety_scale_jobs(budget: str, n_seeds: int | None = None) -> list[Job]:
    """Tables 1/2's SAC and A-GDC rows on PointGoal1 and CarGoal1 at
    :data:`SAFETY_SCALE_FACTOR` times the Safety budget's steps, the budget's seeds, on the
    batched engine with the risk's closed form compiled (one seed group per task and row);
    otherwise (and ``n_seeds``) as :func:`safety_jobs`."""
    if budget not in SAFETY_BUDGETS:
        raise ValueError(f"unknown budget {budget!r}; known: {sorted(SAFETY_BUDGETS)}")
    b = SAFETY_BUDGETS[budget]
    steps = SAFETY_SCALE_FACTOR * b.steps
    return [
        Job(
            "safety",
            variant,
            seed,
            safety_setting(task, b, steps, engine="batched", compile_risk=True),
        )
        for task in SAFETY_SCALE_TASKS
        for variant in SAFETY_SCALE_ROWS
        for seed in range(b.seeds if n_seeds is None else n_seeds)
    ]


def _row_label(job: Job) -> str:
    """The table row a job belongs to: its ablation label, else its variant."""
    return row_label(job.variant, job.setting)


#: Table 3's rows that run at the source's seed count (``scale``).
SCALE_ROWS = ("sac", "agdc", "agdc-running", "gdc-fixed")
#: ``scale``'s training lengths, in multiples of the budget's steps.
SCALE_FACTORS = (1, 4)


def _scale_jobs(b: Budget) -> list[Job]:
    """Table 3's SAC, A-GDC, running-cap and fixed-threshold rows at :data:`SOURCE_SEEDS`
    seeds, at each of :data:`SCALE_FACTORS` times the budget's steps, evaluated on the risk
    grid, on the batched engine with the risk's closed form compiled (one seed group per
    row and length; the shortest first)."""
    jobs = []
    for factor in SCALE_FACTORS:
        setting = trap_setting(
            b,
            eval_risks=list(EVAL_RISKS),
            steps=factor * b.steps,
            engine="batched",
            compile_risk=True,
        )
        for variant in SCALE_ROWS:
            jobs.extend(Job("trap", variant, seed, setting) for seed in range(SOURCE_SEEDS))
    return jobs


def _scale_row(job: Job) -> str:
    return f"{job.variant}@{job.setting['steps']}"


#: The threshold study's bandwidths (the softplus surrogate's eps, absolute).
THRESHOLD_EPS = (1e-3, 0.05, 0.2)
#: Its controller warm-ups (gradient updates).
THRESHOLD_WARMUPS = (500, 2000)
#: Its cost targets: Table 9's 0.01 per sample, and 0.01 per episode written per sample at
#: the trap's 200-step horizon (a crash ends an episode, so a per-sample rate of 1/200 is
#: one crash per episode).
THRESHOLD_COST_TARGETS = {"per-sample 0.01": 0.01, "per-episode 0.01": 0.01 / 200}


def _threshold_jobs(b: Budget) -> list[Job]:
    """What sets A-GDC's threshold (issue #31): A-GDC over :data:`THRESHOLD_EPS` x
    :data:`THRESHOLD_WARMUPS` x :data:`THRESHOLD_COST_TARGETS`, the running cap at the
    defaults, and SAC, ``b.seeds`` seeds each at Table 3's settings with kappa rollouts,
    on the batched engine."""
    base = trap_setting(
        b, eval_risks=list(EVAL_RISKS), kappa_episodes=b.kappa_episodes, engine="batched"
    )
    cells: list[tuple[str, str, dict[str, Any]]] = [("sac", "sac", {})]
    for eps in THRESHOLD_EPS:
        for warmup in THRESHOLD_WARMUPS:
            for name, target in THRESHOLD_COST_TARGETS.items():
                label = f"eps={eps:g} warmup={warmup} {name}"
                extra = {"config": {"eps": eps, "cost_target": target}, "warmup_steps": warmup}
                cells.append((label, "agdc", extra))
    cells.append(("running cap", "agdc-running", {}))
    return [
        Job("trap", variant, seed, dataclasses.replace(base, label=label, **extra))
        for label, variant, extra in cells
        for seed in range(b.seeds)
    ]


#: The engine check's rows: Table 3's SAC and A-GDC, and SAC on Pendulum-v1.
ENGINE_CHECK_ROWS = ("sac", "agdc")
#: Pendulum-v1's training steps in the engine check.
ENGINE_CHECK_PENDULUM_STEPS = 20_000


def _engine_jobs(b: Budget) -> list[Job]:
    """The engine check (issue #27's equivalence): Table 3's SAC and A-GDC jobs exactly as
    ``table3`` runs them (so the SB3 ones are ``table3``'s records), each also with
    ``engine="batched"``, and SAC on ``Pendulum-v1`` for
    :data:`ENGINE_CHECK_PENDULUM_STEPS` steps (no risk grid) on both engines; ``b.seeds``
    seeds each."""
    table3 = [
        j for j in _table3_jobs(b) if j.variant in ENGINE_CHECK_ROWS and "label" not in j.setting
    ]
    pendulum = TrapSetting(
        env_id="Pendulum-v1",
        env_kwargs={},
        steps=ENGINE_CHECK_PENDULUM_STEPS if b.name != "tiny" else b.steps,
        eval_episodes=b.eval_episodes,
        learning_starts=b.learning_starts,
        net=b.net,
        eval_risks=[],
    )
    sb3 = table3 + [Job("trap", "sac", seed, pendulum) for seed in range(b.seeds)]
    batched, _ = on_engine(sb3, "batched")
    return batched + sb3


def _engine_row(job: Job) -> str:
    env = job.setting.get("env_id") or "GDC/OptimalTrap-v0"
    return f"{env} {job.variant} {job.setting.get('engine') or 'sb3'}"


def _summarize_trap(
    name: str, records: list[dict[str, Any]], out: Path, b: Budget
) -> dict[str, Any]:
    return summarize_experiment(name, records, out, budget=b)


@dataclass(frozen=True)
class Experiment:
    """One runnable experiment: its jobs at a budget, their cache, their summary.

    Calling it with a :class:`Budget` gives the jobs. ``cache`` names the folder under
    ``<results>/cache/<budget>/`` (default: the experiment's own name; experiments that
    share runs share a folder), ``row`` the table row a job counts toward in the
    missing-jobs report, and ``summarize(name, records, out, budget)`` writes the tables
    and figures and returns the summary.
    """

    jobs: Callable[[Budget], list[Job]]
    summarize: Callable[[str, list[dict[str, Any]], Path, Budget], dict[str, Any]] = _summarize_trap
    cache: str | None = None
    row: Callable[[Job], str] = _row_label
    #: ``(budget, n) -> jobs`` of seeds ``0 .. n - 1``, for an experiment whose seed count
    #: is not one of the (trap) budget's (the Safety tables); ``None``: :func:`jobs_for_seeds`
    #: raises the budget's seed counts.
    seeded: Callable[[Budget, int], list[Job]] | None = None

    def __call__(self, b: Budget) -> list[Job]:
        return self.jobs(b)


def _safety(name: str) -> Experiment:
    """A Safety-Gymnasium table: one shared set of runs and cache (:func:`safety_jobs`)."""
    return Experiment(
        jobs=lambda b: safety_jobs(name, b.name),
        summarize=lambda n, records, out, b: summarize_safety(n, records, out, b.name),
        cache=SAFETY_CACHE,
        row=_safety_row,
        seeded=lambda b, n: safety_jobs(name, b.name, n),
    )


def _safety_row(job: Job) -> str:
    """The task of a Safety-Gymnasium job and its row."""
    return f"{job.setting['env_id']} {_row_label(job)}"


EXPERIMENTS: dict[str, Experiment] = {
    "table3": Experiment(_table3_jobs),
    "sensitivity": Experiment(_sensitivity_jobs),
    "dynamic": Experiment(_dynamic_jobs),
    "horizon": Experiment(_horizon_jobs),
    "estimator": Experiment(_estimator_jobs),
    "fig2c": Experiment(_fig2c_jobs),
    "warmstart": Experiment(_warmstart_jobs),
    "engine": Experiment(_engine_jobs, cache="table3", row=_engine_row),
    "scale": Experiment(_scale_jobs, row=_scale_row),
    "threshold": Experiment(_threshold_jobs),
    **{name: _safety(name) for name in SAFETY_EXPERIMENTS},
    "safety-scale": Experiment(
        jobs=lambda b: safety_scale_jobs(b.name),
        summarize=lambda n, records, out, b: summarize_safety(
            n, records, out, b.name, tasks=SAFETY_SCALE_TASKS
        ),
        cache=SAFETY_CACHE,
        row=_safety_row,
        seeded=lambda b, n: safety_scale_jobs(b.name, n),
    ),
}


def jobs_for_seeds(name: str, b: Budget, seeds: Sequence[int] | None = None) -> list[Job]:
    """The jobs of experiment ``name`` at budget ``b``, for ``seeds`` only (default: the
    budget's seeds). Seeds past the budget's count are added by raising every seed count
    of the budget to ``max(seeds) + 1`` (the jobs of seeds the budget has are unchanged).

    Raises:
        ValueError: an unknown experiment, or seeds the experiment has no jobs for.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    spec = EXPERIMENTS[name]
    if seeds is None:
        return spec(b)
    wanted = set(int(s) for s in seeds)
    n = max(wanted) + 1
    if spec.seeded is not None:
        jobs = [job for job in spec.seeded(b, n) if job.seed in wanted]
    else:
        counts = {
            f.name: max(getattr(b, f.name), n)
            for f in dataclasses.fields(b)
            if f.name.endswith("seeds")
        }
        jobs = [job for job in spec(dataclasses.replace(b, **counts)) if job.seed in wanted]
    missing = sorted(wanted - {job.seed for job in jobs})
    if missing:
        raise ValueError(
            f"experiment {name!r} has no jobs for seeds {missing} at budget {b.name!r}"
        )
    return jobs


def on_engine(jobs: Sequence[Job], engine: str) -> tuple[list[Job], list[str]]:
    """``(jobs, rows left on SB3)``: with ``engine="batched"``, every trap and safety job
    the batched engine trains (:func:`~gdc_wrappers.lab.runner.engine.engine_problem`) gets
    ``engine="batched"`` in its setting (a job of its own, cached beside the SB3 one); the
    others stay as they are and their rows are listed. ``"sb3"`` changes nothing.

    Raises:
        ValueError: an unknown engine.
    """
    from .runner.engine import engine_problem
    from .runner.jobs import ENGINE_KINDS
    from .settings import ENGINES

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, received {engine!r}")
    if engine == "sb3":
        return list(jobs), []
    out, kept = [], set()
    for job in jobs:
        if job.experiment in ENGINE_KINDS:
            setting_class, make_spec = ENGINE_KINDS[job.experiment]
            setting = setting_class.from_dict(job.setting)
            if engine_problem([make_spec(job.variant, job.seed, setting)]) is None:
                batched = dataclasses.replace(setting, engine="batched")
                out.append(Job(job.experiment, job.variant, job.seed, batched))
                continue
        out.append(job)
        kept.add(_row_label(job))
    return out, sorted(kept)


def run_experiment(
    name: str,
    budget: str = "small",
    results_dir: str | os.PathLike[str] = "results",
    *,
    backend: str = "process",
    max_workers: int | None = None,
    progress: bool = True,
    cached_only: bool = False,
    engine: str = "sb3",
    seeds: Sequence[int] | None = None,
    group_size: int | None = None,
) -> dict[str, Any]:
    """Run (or resume) one experiment and write ``<results_dir>/<name>.json`` and its figures.

    Returns the summary that was written. Cached job results live under
    ``<results_dir>/cache/<budget>/`` and are reused. With ``cached_only`` nothing runs:
    the summary covers the jobs already cached and lists the missing ones
    (``missing_jobs``, ``missing_by_row``), so a long experiment can be reported while
    it is still being run. ``seeds`` picks the seeds (:func:`jobs_for_seeds`);
    ``engine="batched"`` trains the trap jobs it can on the seed-batched engine
    (:func:`on_engine`; the summary lists the rows left on SB3 as ``sb3_rows``) and writes
    the summary and figures under ``<results_dir>/batched/`` (the cache is shared: the
    batched jobs' records are their own); ``group_size`` caps the seeds one engine group
    trains at once (:func:`~gdc_wrappers.lab.runner.sweep.run_sweep`).
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    if budget not in BUDGETS:
        raise ValueError(f"unknown budget {budget!r}; known: {sorted(BUDGETS)}")
    b = BUDGETS[budget]
    spec = EXPERIMENTS[name]
    jobs, sb3_rows = on_engine(jobs_for_seeds(name, b, seeds), engine)
    command = f"gdc experiment {name} --budget {budget} --results {results_dir}"
    if engine != "sb3":
        command += f" --engine {engine}"
    if seeds is not None:
        command += f" --seeds {','.join(str(s) for s in sorted(set(seeds)))}"
    start = time.perf_counter()
    cache = Path(results_dir) / "cache" / budget / (spec.cache or name)
    out = Path(results_dir) if engine == "sb3" else Path(results_dir) / engine
    if cached_only:
        keys = {job.key for job in jobs}
        records = [
            r
            for experiment in sorted({job.experiment for job in jobs})
            for r in load_results(cache, experiment)
            if r["key"] in keys
        ]
        if not records:
            raise ValueError(f"no cached jobs of {name!r} at budget {budget!r} under {cache}")
        for r in records:
            r["cached"] = True
    else:
        records = run_sweep(
            jobs,
            cache,
            backend=backend,
            max_workers=max_workers,
            progress=progress,
            command=command,
            group_size=group_size,
        )
    done = {r["key"] for r in records}
    missing: dict[str, int] = {}
    for job in jobs:
        if job.key not in done:
            row = spec.row(job)
            missing[row] = missing.get(row, 0) + 1
    left_seconds, unknown_rows, borrowed_rows = job_time_left(spec, jobs, records, missing)
    out.mkdir(parents=True, exist_ok=True)
    summary = spec.summarize(name, records, out, b)
    if engine != "sb3":
        summary["engine"] = engine
        summary["sb3_rows"] = sb3_rows
    summary.update(
        {
            "experiment": name,
            "budget": b.__dict__,
            "command": command,
            "argv": " ".join(sys.argv),
            "n_jobs": len(records),
            "missing_jobs": sum(missing.values()),
            "missing_by_row": missing,
            "missing_job_seconds_estimate": left_seconds,
            "missing_rows_without_estimate": unknown_rows,
            "missing_rows_estimated_per_step": borrowed_rows,
            "n_cached": sum(bool(r.get("cached")) for r in records),
            "wall_seconds_this_call": time.perf_counter() - start,
            "job_seconds_total": float(sum(r["wall_time_s"] for r in records)),
        }
    )
    from .._checks import atomic_write_text

    atomic_write_text(out / f"{name}.json", json.dumps(jsonable(summary), indent=1, sort_keys=True))
    return summary


def job_time_left(
    spec: Experiment,
    jobs: Sequence[Job],
    records: Sequence[dict[str, Any]],
    missing: dict[str, int],
) -> tuple[float, list[str], list[str]]:
    """Job seconds the missing jobs will take (one worker; divide by the workers for wall
    time), the rows with no estimate, and the rows estimated from other rows.

    A row with finished jobs: its median finished job per missing job. A row with none:
    its training steps times the median seconds per step of the finished jobs of its
    variant (at other lengths), else of every finished job (``steps`` from the row's
    setting; a row without one gets no estimate).
    """
    by_key = {job.key: job for job in jobs}
    times: dict[str, list[float]] = {}
    per_step: dict[str, list[float]] = {}
    for r in records:
        job = by_key.get(r["key"])
        if job is None:
            continue
        wall = float(r["wall_time_s"])
        times.setdefault(spec.row(job), []).append(wall)
        steps = job.setting.get("steps")
        if isinstance(steps, int) and steps > 0:
            per_step.setdefault(job.variant, []).append(wall / steps)
    every = [t for ts in per_step.values() for t in ts]
    first = {}
    for job in jobs:
        first.setdefault(spec.row(job), job)
    left, unknown, borrowed = 0.0, [], []
    for row, count in missing.items():
        if row in times:
            left += count * float(np.median(times[row]))
            continue
        job = first.get(row)
        steps = None if job is None else job.setting.get("steps")
        rates = [] if job is None else per_step.get(job.variant) or every
        if isinstance(steps, int) and steps > 0 and rates:
            left += count * steps * float(np.median(rates))
            borrowed.append(row)
        else:
            unknown.append(row)
    return left, sorted(unknown), sorted(borrowed)


def budget_from_env(default: str = "small") -> str:
    """The budget named by ``GDC_BUDGET`` (notebooks and CI use it), else ``default``."""
    name = os.environ.get("GDC_BUDGET", default)
    if name not in BUDGETS:
        raise ValueError(f"GDC_BUDGET must be one of {sorted(BUDGETS)}, received {name!r}")
    return name


def seeds_of(records: Sequence[dict[str, Any]]) -> list[int]:
    return sorted({int(r["job"]["seed"]) for r in records})
