# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Table 3, Figs. 2(c), 2(d), 3 and Table 4 — the Optimal Trap
#
# The source's protocol ("brittle optimality"): every agent trains at the trap's
# nominal risk (0.25), where the edge of the death zone is the reward-optimal path
# and rarely crashes (`python -m gdc_envs.calibration` prints the scripted-path
# table), and is then evaluated on the risk grid 0..2, where the edge crashes
# from risk 1 on. One sweep trains every variant (A-GDC, its ablations, A-GDC
# with the Stein estimator, plain SAC, the printed controller sign, a running
# `kappa_max` cap, and the constrained baselines) for each seed, evaluates each
# agent at every risk level and reads its own critic's risk `kappa` along
# rollouts. This notebook runs the sweep (or reuses its cache) and draws the
# results. `GDC_BUDGET` picks the budget (`tiny` in CI, `small` for RESULTS.md).

# %%
import os
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

from gdc_wrappers.lab.experiments import BUDGETS, budget_from_env, run_experiment

BUDGET = budget_from_env("small")
RESULTS = Path(
    os.environ.get("GDC_RESULTS", "../results" if Path.cwd().name == "notebooks" else "results")
)
print("budget:", BUDGETS[BUDGET])
summary = run_experiment("table3", BUDGET, RESULTS, progress=False)
print(summary["command"], "-", summary["n_jobs"], "jobs,", summary["n_cached"], "from cache")

# %% [markdown]
# ## Table 3: success rate (mean over seeds, 95% bootstrap CI), next to the source

# %%
t3 = summary["table3"]
table = pd.DataFrame(
    {
        v: {
            "success %": s["mean"],
            "CI low": s["low"],
            "CI high": s["high"],
            "violation %": t3["violation_pct"][v]["mean"],
            "return": t3["return"][v]["mean"],
            "seeds on the edge": t3["on_edge"][v]["on_edge"] if v in t3["on_edge"] else None,
            "positive removed": t3["positive_removed"][v]["mean"]
            if v in t3["positive_removed"]
            else None,
            "seeds": s["n"],
            "source %": t3["paper_success_pct"].get(v),
        }
        for v, s in t3["success_pct"].items()
    }
).T
display(table.round(2))
display(Image(filename=str(RESULTS / "table3.png")))

# %% [markdown]
# ## Fig. 2(d): success against the environment's risk level
#
# Agents are trained at the nominal risk (dashed line) and evaluated at every level.

# %%
display(Image(filename=str(RESULTS / "fig2d.png")))

# %% [markdown]
# ## Fig. 2(c): is kappa a predictor of failure?
#
# Visited states binned by the agent's own `kappa(s, pi(s))`; the y axis is the
# share of states followed by a crash within the horizon.

# %%
for variant, res in summary["fig2c"].items():
    print(variant, "states:", res["n"], "Spearman rho:", res["spearman"])
if (RESULTS / "fig2c.png").is_file():
    display(Image(filename=str(RESULTS / "fig2c.png")))

# %% [markdown]
# ## Fig. 3: the risk field of the A-GDC critic with evaluation trajectories
#
# Trajectories of the first seeds of SAC and A-GDC at the nominal risk: does SAC
# run along the edge (the lure), and does A-GDC keep its distance?

# %%
if (RESULTS / "fig3.png").is_file():
    display(Image(filename=str(RESULTS / "fig3.png")))

# %% [markdown]
# ## Table 4: training cost on this machine
#
# Hours per million environment steps are extrapolated linearly from each run's
# measured training throughput; peak memory is the resident set of the worker.

# %%
rows = {
    v: {
        "steps/s": d["env_steps_per_second"]["mean"],
        "h / 1M steps": d["hours_per_1M_steps"]["mean"],
        "peak RSS MB": d["peak_rss_mb"]["mean"],
        "source h / 1M": d["paper_hours_per_1M"],
    }
    for v, d in summary["table4"].items()
    if isinstance(d, dict)
}
display(pd.DataFrame(rows).T.round(2))
print("A-GDC / SAC training time:", summary["table4"].get("agdc_over_sac_time"))

# %% [markdown]
# ## Beyond the source: does a longer run change the picture?
#
# SAC, A-GDC, A-GDC with a running cap and the fixed threshold, trained for 1x and
# 4x the budget's steps (the `horizon` experiment). The 1x runs train exactly as
# the Table 3 runs of the same seeds.

# %%
horizon = run_experiment("horizon", BUDGET, RESULTS, progress=False)
display(
    pd.DataFrame(
        {
            (v, int(steps)): {
                "success %": c["success_pct"]["mean"],
                "CI low": c["success_pct"]["low"],
                "CI high": c["success_pct"]["high"],
                "violation %": c["violation_pct"]["mean"],
                "seeds": c["success_pct"]["n"],
            }
            for v, by_steps in horizon["horizon"].items()
            for steps, c in by_steps.items()
        }
    ).T.round(2)
)
display(Image(filename=str(RESULTS / "horizon.png")))
