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

from colalib.adapt import belief, selection
from colalib.adapt.baselines import COLAAgent
from colalib.adapt.cola import FastCOLA
from colalib.learn import dz, models
from colalib.learn.classifier import load_model
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds
from colalib.report import stats, tables
from colalib.sim.rollout import evaluate

stage = notebook.open_stage(PRESET, "04_filter_ablation", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = cola_seeds(preset)  # the same seeds as notebook 03
FILTERS = ("Bayesian filter", "vanilla classifier", "switching filter")
CLASSIFIERS = {"full": "classifier.pt", "weak": "classifier_weak.pt"}  # weak: nearest the paper's 91.7 % (stage 02)

# %%
# %%compute
mdir = models.model_dir(preset)
theta_meta = models.load_actor_critic(preset, "theta_meta")
meta, meta_critic, _ = theta_meta
classifiers = {name: load_model(mdir / file) for name, file in CLASSIFIERS.items()}
cfg = selection.chosen_config(preset)  # stage 03's step rule, chosen on validation seeds
fast = FastCOLA(meta, dz.store(preset, theta_meta), cfg, meta_critic)
fast.precompute(preset.horizon, cache_dir=mdir / "cola_fast")  # stage 03's, when it is there
beliefs = {"Bayesian filter": belief.BayesFilter(), "vanilla classifier": belief.VanillaBelief(),
           "switching filter": belief.SwitchingBayesFilter(rate=0.01, floor=0.01)}
# Stage 03's COLA run is this experiment's Bayesian-filter run (same seeds, COLA config, filter floor, D_z
# precompute): it is read, not run again.
stage.reuse_upstream("03_cola_vs_baselines", seeds, **vars(cfg))
up_ep = pd.read_csv(results.require(PRESET, "03_cola_vs_baselines", "episodes.csv"))
up_st = pd.read_parquet(results.require(PRESET, "03_cola_vs_baselines", "steps.parquet"))
reused = {"filter": "Bayesian filter", "classifier": "full"}
episodes = [up_ep[(up_ep["method"] == "COLA") & up_ep["seed"].isin(seeds)].drop(columns="method").assign(**reused)]
steps = [up_st[(up_st["method"] == "COLA") & up_st["seed"].isin(seeds)].drop(columns="method").assign(**reused)]
for cls_name, clf in classifiers.items():
    for name in FILTERS:
        if (cls_name, name) == ("full", "Bayesian filter"):
            continue  # stage 03's run
        ep, st = evaluate(preset, "dynamic", COLAAgent(fast, clf, beliefs[name]), seeds, keep_steps=True,
                          desc=f"{name} ({cls_name} classifier)")
        episodes.append(ep.assign(filter=name, classifier=cls_name))
        steps.append(st.assign(filter=name, classifier=cls_name))
results.write_csv(out / "episodes.csv", pd.concat(episodes, ignore_index=True))
with results.atomic_path(out / "steps.parquet") as tmp:
    pd.concat(steps, ignore_index=True).to_parquet(tmp, index=False)

# %%
episodes = pd.read_csv(out / "episodes.csv")
steps = pd.read_parquet(out / "steps.parquet")
T = preset.horizon
rows, transient = [], {}
for cls_name in CLASSIFIERS:
    for name in FILTERS:
        g = steps[(steps["filter"] == name) & (steps["classifier"] == cls_name)]
        ep_index = {s: i for i, s in enumerate(seeds)}
        shape = (len(seeds), T)
        mask, true, pred = np.zeros(shape, bool), np.zeros(shape, int), np.zeros(shape, int)
        i, t = g["seed"].map(ep_index).to_numpy(), g["t"].to_numpy()
        mask[i, t], true[i, t], pred[i, t] = True, g["label"], (g["belief"] > 0.5).astype(int)
        transient[f"{name} ({cls_name})"] = belief.transient_accuracy(pred, true, mask)
        r = episodes[(episodes["filter"] == name) & (episodes["classifier"] == cls_name)]["reward"]
        lo, hi = belief.episodic_accuracy_ci(pred, true, mask)
        rows.append({"classifier": cls_name, "filter": name,
                     "episodic_accuracy": belief.episodic_accuracy(pred, true, mask), "acc_ci_lo": lo, "acc_ci_hi": hi,
                     **{f"reward_{k}": v for k, v in stats.summarize(r).items()}})
summary = pd.DataFrame(rows)
results.write_csv(out / "summary.csv", summary)
results.write_csv(out / "transient.csv", pd.DataFrame({"t": np.arange(T), **transient}))
summary.round(3)

# %% [markdown]
# Episodic accuracy is the paper's, pooled: correct steps over all steps of the episodes while they run
# (`belief.episodic_accuracy`); its CI resamples episodes (`belief.episodic_accuracy_ci`), and the claims' paired
# difference resamples the same statistic.

# %%
fig, axes = plt.subplots(1, 2, figsize=(7.2, 2.3), sharey=True)
for ax, cls_name in zip(axes, CLASSIFIERS):
    for name in FILTERS:
        acc = transient[f"{name} ({cls_name})"]
        ax.plot(np.arange(T) * 0.05, pd.Series(acc).rolling(20, min_periods=1).mean(), lw=1, label=name)
    ax.set_title(f"{cls_name} classifier", fontsize=7)
    ax.set_xlabel("t (s)")
axes[0].set_ylabel("transient accuracy (1 s mean)")
axes[0].legend(fontsize=6, frameon=False)
fig.tight_layout()
fig_paths = stage.save_figure(fig, "fig_transient")
paper = {"Bayesian filter": ("91.18 %", "152.37 ± 49.58"), "vanilla classifier": ("90.41 %", "122.44 ± 54.80"),
         "switching filter": ("(not in the paper)", "")}
table = pd.DataFrame([{"belief": r.filter, "classifier": r.classifier,
                       "episodic accuracy (paper)": paper[r.filter][0],
                       "episodic accuracy (ours)": f"{100 * r.episodic_accuracy:.2f} %",
                       "average reward (paper)": paper[r.filter][1],
                       "average reward (ours, mean ± std [95 % CI])":
                           f"{r.reward_mean:.2f} ± {r.reward_std:.2f} [{r.reward_ci_lo:.1f}, {r.reward_ci_hi:.1f}]"}
                      for r in summary.itertuples()])
tab_paths = tables.save_table(table, "tab_episodic", PRESET)
fracs = {c: float(np.nanmean(transient[f"Bayesian filter ({c})"] > transient[f"vanilla classifier ({c})"]))
         for c in CLASSIFIERS}
by = summary.set_index(["classifier", "filter"])
display(Markdown("; ".join(
    f"{c} classifier: Bayesian filter above the classifier at {100 * fracs[c]:.0f} % of the steps, episodic accuracy "
    f"{100 * by.loc[(c, 'Bayesian filter'), 'episodic_accuracy']:.2f} % vs "
    f"{100 * by.loc[(c, 'vanilla classifier'), 'episodic_accuracy']:.2f} %, average reward "
    f"{by.loc[(c, 'Bayesian filter'), 'reward_mean']:.1f} vs {by.loc[(c, 'vanilla classifier'), 'reward_mean']:.1f}"
    for c in CLASSIFIERS) + " (paper: the filter above for most of the horizon)."))
table

# %%
# %%compute
stage.finish({"beliefs": {"bayes_floor": 0.01, "switching_rate": 0.01}, "cola_K": preset.cola_K,
              "reused": "03_cola_vs_baselines COLA (Bayesian filter, full classifier)",
              "classifiers": CLASSIFIERS, "filter_above_classifier_fraction": fracs},
             seeds, [*fig_paths, *tab_paths, out / "episodes.csv", out / "steps.parquet", out / "summary.csv",
                     out / "transient.csv"])

# %%
# NBVAL_CHECK_OUTPUT
for row in summary.itertuples():
    print(row.classifier, row.filter, "episodic accuracy", round(row.episodic_accuracy, 3), "reward",
          round(row.reward_mean, 1))

# %%
# NBVAL_CHECK_OUTPUT
print("filter above classifier at a fraction of steps", {c: round(f, 3) for c, f in fracs.items()})
