# %% [markdown]
# # 04 — Ablation of belief calibration: Bayesian filter vs vanilla classifier (Fig. transient, Table episodic)
#
# COLA (fast path, K from the preset) driven by three beliefs on the same dynamic-weather episode seeds: the paper's
# Bayesian filter (eq. bf), the classifier alone, and the switching (HMM) filter that is not in the paper. Transient
# accuracy at t and episodic accuracy as defined in the paper (over the episodes still running at t), and the
# average reward.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from colalib.adapt import belief
from colalib.adapt.baselines import COLAAgent
from colalib.adapt.cola import COLAConfig, FastCOLA
from colalib.learn import models
from colalib.learn.classifier import load_model
from colalib.learn.trajectories import DzStore
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds
from colalib.report import stats, tables
from colalib.sim.rollout import evaluate

stage = notebook.open_stage(PRESET, "04_filter_ablation", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = cola_seeds(preset)  # the same seeds as notebook 03
FILTERS = ("Bayesian filter", "vanilla classifier", "switching filter")

# %%
# %%compute
mdir = models.model_dir(preset)
meta, _, _ = models.load_actor_critic(preset, "theta_meta")
classifier = load_model(mdir / "classifier.pt")
fast = FastCOLA(meta, DzStore(mdir / "D_z"), COLAConfig(K=preset.cola_K, max_kl=preset.cola_max_kl))
fast.precompute(preset.horizon, cache_dir=mdir / "cola_fast")  # stage 03's, when it is there
beliefs = {"vanilla classifier": belief.VanillaBelief(),
           "switching filter": belief.SwitchingBayesFilter(rate=0.01, floor=0.01)}
# Stage 03's COLA run is this experiment's Bayesian-filter run (same seeds, K, delta, filter floor, D_z
# precompute): it is read, not run again.
stage.reuse_upstream("03_cola_vs_baselines", seeds, K=preset.cola_K, max_kl=preset.cola_max_kl)
up_ep = pd.read_csv(results.require(PRESET, "03_cola_vs_baselines", "episodes.csv"))
up_st = pd.read_parquet(results.require(PRESET, "03_cola_vs_baselines", "steps.parquet"))
episodes = [up_ep[up_ep["method"] == "COLA"].drop(columns="method").assign(filter="Bayesian filter")]
steps = [up_st[up_st["method"] == "COLA"].drop(columns="method").assign(filter="Bayesian filter")]
for name in FILTERS[1:]:
    ep, st = evaluate(preset, "dynamic", COLAAgent(fast, classifier, beliefs[name]), seeds, keep_steps=True, desc=name)
    episodes.append(ep.assign(filter=name))
    steps.append(st.assign(filter=name))
results.write_csv(out / "episodes.csv", pd.concat(episodes, ignore_index=True))
with results.atomic_path(out / "steps.parquet") as tmp:
    pd.concat(steps, ignore_index=True).to_parquet(tmp, index=False)

# %%
episodes = pd.read_csv(out / "episodes.csv")
steps = pd.read_parquet(out / "steps.parquet")
T = preset.horizon
rows, transient = [], {}
for name in FILTERS:
    g = steps[steps["filter"] == name]
    ep_index = {s: i for i, s in enumerate(seeds)}
    shape = (len(seeds), T)
    mask, true, pred = np.zeros(shape, bool), np.zeros(shape, int), np.zeros(shape, int)
    i, t = g["seed"].map(ep_index).to_numpy(), g["t"].to_numpy()
    mask[i, t], true[i, t], pred[i, t] = True, g["label"], (g["belief"] > 0.5).astype(int)
    transient[name] = belief.transient_accuracy(pred, true, mask)
    per_ep = [belief.episodic_accuracy(pred[k:k + 1], true[k:k + 1], mask[k:k + 1]) for k in range(len(seeds))]
    r = episodes[episodes["filter"] == name]["reward"]
    rows.append({"filter": name, "episodic_accuracy": belief.episodic_accuracy(pred, true, mask),
                 "acc_ci_lo": stats.bootstrap_ci(per_ep)[0], "acc_ci_hi": stats.bootstrap_ci(per_ep)[1],
                 **{f"reward_{k}": v for k, v in stats.summarize(r).items()}})
summary = pd.DataFrame(rows)
results.write_csv(out / "summary.csv", summary)
results.write_csv(out / "transient.csv", pd.DataFrame({"t": np.arange(T), **transient}))
summary.round(3)

# %%
fig, ax = plt.subplots(figsize=(3.6, 2.3))
for name, acc in transient.items():
    ax.plot(np.arange(T) * 0.05, pd.Series(acc).rolling(20, min_periods=1).mean(), lw=1, label=name)
ax.set_xlabel("t (s)")
ax.set_ylabel("transient accuracy (1 s mean)")
ax.legend(fontsize=6, frameon=False)
fig.tight_layout()
fig_paths = stage.save_figure(fig, "fig_transient")
paper = {"Bayesian filter": ("91.18 %", "152.37 ± 49.58"), "vanilla classifier": ("90.41 %", "122.44 ± 54.80"),
         "switching filter": ("(not in the paper)", "")}
table = pd.DataFrame([{"belief": r.filter, "episodic accuracy (paper)": paper[r.filter][0],
                       "episodic accuracy (ours)": f"{100 * r.episodic_accuracy:.2f} %",
                       "average reward (paper)": paper[r.filter][1],
                       "average reward (ours, mean ± std [95 % CI])":
                           f"{r.reward_mean:.2f} ± {r.reward_std:.2f} [{r.reward_ci_lo:.1f}, {r.reward_ci_hi:.1f}]"}
                      for r in summary.itertuples()])
tab_paths = tables.save_table(table, "tab_episodic", PRESET)
bf, vc = summary.set_index("filter").loc["Bayesian filter"], summary.set_index("filter").loc["vanilla classifier"]
frac = float(np.nanmean(transient["Bayesian filter"] > transient["vanilla classifier"]))
display(Markdown(f"Bayesian filter above the classifier at {100 * frac:.0f} % of the steps "
                 "(paper: most of the horizon); "
                 f"episodic accuracy {100 * bf.episodic_accuracy:.2f} % vs {100 * vc.episodic_accuracy:.2f} %; "
                 f"average reward {bf.reward_mean:.1f} vs {vc.reward_mean:.1f}."))
table

# %%
# %%compute
stage.finish({"beliefs": {"bayes_floor": 0.01, "switching_rate": 0.01}, "cola_K": preset.cola_K,
              "reused": "03_cola_vs_baselines COLA (Bayesian filter)", "filter_above_classifier_fraction": frac},
             seeds, [*fig_paths, *tab_paths, out / "episodes.csv", out / "steps.parquet", out / "summary.csv",
                     out / "transient.csv"])

# %%
# NBVAL_CHECK_OUTPUT
for row in summary.itertuples():
    print(row.filter, "episodic accuracy", round(row.episodic_accuracy, 3), "reward", round(row.reward_mean, 1))

# %%
# NBVAL_CHECK_OUTPUT
print("filter above classifier at a fraction of steps", round(frac, 3))
