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
# # Fig. 5 and Table 6 — sensitivity of A-GDC
#
# One-at-a-time changes around the default A-GDC settings: the adaptive rate
# `eta`, the curvature weight `c`, the Lanczos steps `m` (forced Lanczos: the
# action is 2-D, so the default exact path makes `m` irrelevant, and `m = 1`
# under-reports negative curvature) and the target-network period (hard copies
# every N steps).

# %%
import os
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

from gdc_wrappers.lab.experiments import budget_from_env, run_experiment

BUDGET = budget_from_env("small")
RESULTS = Path(
    os.environ.get("GDC_RESULTS", "../results" if Path.cwd().name == "notebooks" else "results")
)
summary = run_experiment("sensitivity", BUDGET, RESULTS, progress=False)
print(summary["command"], "-", summary["n_jobs"], "jobs,", summary["n_cached"], "from cache")

# %%
display(Image(filename=str(RESULTS / "fig5.png")))
display(pd.DataFrame(summary["fig5"]).T.round(2))

# %% [markdown]
# ## Table 6 (our rows: m = 1, 2, 5 and target periods 10, 100, 1000), next to the source

# %%
t6 = pd.DataFrame(summary["table6"]).T
t6["source %"] = [summary["paper_table6"].get(k) for k in t6.index]
display(t6.round(2))

# %% [markdown]
# ## Where the controller ended, per setting
#
# A-GDC's known failure is a threshold pinned at its warm-up cap with most of the
# positive reward removed; this shows whether any setting escapes it.

# %%
ended = pd.DataFrame(
    {
        "violation %": {k: v["mean"] for k, v in summary["violation_pct"].items()},
        "positive reward removed": {k: v["mean"] for k, v in summary["positive_removed"].items()},
        "kappa0 at its cap": {
            k: f"{v['pinned']}/{v['n']}" for k, v in summary["kappa0_pinned"].items()
        },
    }
)
display(ended.round(3))
