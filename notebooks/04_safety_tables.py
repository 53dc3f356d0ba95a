# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Tables 1, 2 and 4, Figs. 2(a)/(b) — the Safety-Gymnasium tasks
#
# The source's rows (SAC, PCPO, FOCOPS, A-GDC) on `SafetyHumanoidVelocity-v1`
# (native, on Gymnasium's MuJoCo v5), `SafetyPointGoal1-v0` and `SafetyCarGoal1-v0`
# (the real Safety-Gymnasium 1.0.0 in a Python 3.10 worker: `gdc setup
# safety-gymnasium`). The three tables share one set of runs. Violations are the
# summed per-step cost of the deterministic evaluation episodes per 1,000 steps;
# Table 4 is measured on this CPU at one torch thread per job (peak resident memory
# stands in for the source's GPU memory). The source trains 1M steps with 30 seeds;
# the `small` budget trains 10,000 (SAC, A-GDC) and 50,000 (PCPO, FOCOPS) steps with
# 3 seeds, so its numbers show how the methods start, not where they end.

# %%
import os
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

from gdc_envs.safety.setup import SafetyGymnasiumUnavailable, resolve_python
from gdc_wrappers.lab.experiments import budget_from_env, run_experiment

BUDGET = budget_from_env("small")
RESULTS = Path(
    os.environ.get("GDC_RESULTS", "../results" if Path.cwd().name == "notebooks" else "results")
)
try:
    resolve_python()
    GOAL_TASKS = True
except SafetyGymnasiumUnavailable as err:  # the Goal tasks need the 3.10 worker
    GOAL_TASKS = False
    print(f"Goal tasks skipped: {err}")


def table(summary):
    """Return and violations per task and variant: mean [95% CI] over seeds."""
    rows = {}
    for task, entry in summary["tasks"].items():
        for variant, e in entry.items():
            r, c = e["return"], e["violations_per_1000"]
            rows[(task, variant)] = {
                "return": r["mean"],
                "return CI": f"[{r['low']:.1f}, {r['high']:.1f}]",
                "violations / 1k steps": c["mean"],
                "violations CI": f"[{c['low']:.1f}, {c['high']:.1f}]",
                "seeds": r["n"],
                "steps": e["steps"],
            }
    return pd.DataFrame(rows).T.round(2)


# %% [markdown]
# ## Table 4: time, throughput and memory on Humanoid velocity

# %%
t4 = run_experiment("table4", BUDGET, RESULTS, progress=False)
print(t4["command"], "-", t4["n_jobs"], "jobs,", t4["n_cached"], "from cache")
display(
    pd.DataFrame(
        {
            v: {
                "hours / 1M steps": e["hours_per_1m_steps"]["mean"],
                "steps/s": e["steps_per_second"]["mean"],
                "peak RSS (GB)": e["peak_rss_gb"]["mean"],
            }
            for v, e in t4["tasks"]["SafetyHumanoidVelocity-v1"].items()
        }
    ).T.round(3)
)

# %% [markdown]
# ## Table 1 (Humanoid velocity, CarGoal1) with Figs. 2(a) and 2(b), and Table 2
# (PointGoal1, CarGoal1)

# %%
if GOAL_TASKS:
    t1 = run_experiment("table1", BUDGET, RESULTS, progress=False)
    display(table(t1))
    for fig in ("fig2a.png", "fig2b.png"):
        if (RESULTS / fig).is_file():
            display(Image(filename=str(RESULTS / fig)))
    t2 = run_experiment("table2", BUDGET, RESULTS, progress=False)
    display(table(t2))
