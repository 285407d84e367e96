# %% [markdown]
# # 02 — Belief calibration: the weather classifier and the Bayesian filter
#
# Paper Sec. "Belief Calibration" and Appendix "Image Classifier": a ResNet with two residual blocks classifies the
# current camera frame as cloudy or rainy (label: z closer to CARLA's MidRainyNoon than to CloudyNoon); the belief
# b_t over {z_c, z_r} is the classifier alone, the paper's Bayesian filter (eq. bf), or, as an extra, a switching
# (HMM) filter. The paper reports a test accuracy of 91.7 %.
#
# The dataset is independent of the policies: frames of env episodes driven by the scripted lane follower.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from colalib.adapt import belief
from colalib.learn import classifier
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import spawn_seeds
from colalib.report import stats
from colalib.sim.weather import MODES

PAPER_ACCURACY = 0.917
stage = notebook.open_stage(PRESET, "02_classifier", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = spawn_seeds(preset.seed, preset.belief_episodes, 3)  # the dynamic episodes the beliefs are run on
FILTERS = ("classifier", "bayes", "switching")
models = results.results_dir(PRESET, "models")

# %% [markdown]
# ## Data: frames under cloudy, rainy and dynamic weather, split by episode seed

# %%
# %%compute
t0 = time.perf_counter()
data = classifier.build_dataset(preset)
t_data = time.perf_counter() - t0
balance = (pd.DataFrame({"split": data["split"], "mode": data["mode"], "label": data["label"]})
           .groupby(["split", "mode", "label"]).size().rename("frames").reset_index())
results.write_csv(out / "dataset_balance.csv", balance)
print(f"{len(data['label'])} frames from {len(classifier.episode_plan(preset))} episodes in {t_data:.0f} s; "
      f"rainy fraction {data['label'].mean():.3f}")

# %%
balance = pd.read_csv(out / "dataset_balance.csv")
by_split = balance.groupby(["split", "label"])["frames"].sum().unstack(fill_value=0)
by_split.columns = ["cloudy (0)", "rainy (1)"]
by_split

# %%
# %%compute
rng = np.random.default_rng(0)
fig, axes = plt.subplots(2, 6, figsize=(7.5, 2.8))
test = np.flatnonzero(data["split"] == "test")
for row, lab in enumerate((0, 1)):
    pick = rng.choice(test[data["label"][test] == lab], size=6, replace=False)
    for ax, i in zip(axes[row], pick):
        ax.imshow(data["frames"][i].transpose(1, 2, 0))
        z = data["z"][i]
        ax.set_title(f"{data['mode'][i]} z=({z[0]:.0f},{z[1]:.0f},{z[2]:.0f})", fontsize=5)
        ax.axis("off")
    axes[row, 0].text(-10, 42, MODES[lab], rotation=90, va="center", ha="right", fontsize=8)
fig.tight_layout()
stage.save_png(fig, out / "dataset_examples.png")

# %%
if REUSE:
    display(Image(filename=str(out / "dataset_examples.png")))

# %% [markdown]
# ## Training (Adam, cross-entropy, OneCycleLR with max lr 1e-3 over the preset's epochs)

# %%
# %%compute
cfg = classifier.TrainConfig(epochs=preset.cls_epochs, seed=spawn_seeds(preset.seed, 1, 2, 9)[0] % 2**31)
t0 = time.perf_counter()
model, curve = classifier.train(data, cfg, checkpoint=models / "classifier.ckpt")
t_train = time.perf_counter() - t0
model_path = classifier.save_model(model, models / "classifier.pt")
results.write_csv(out / "training_curve.csv", pd.DataFrame(curve).drop(columns="seconds"))  # times: manifest
print(f"trained {cfg.epochs} epochs in {t_train:.0f} s")

# %%
curve = pd.read_csv(out / "training_curve.csv")
fig, ax = plt.subplots(1, 2, figsize=(6, 2.2))
ax[0].plot(curve["epoch"], curve["train_loss"], "o-", label="train")
ax[0].plot(curve["epoch"], curve["val_loss"], "o-", label="validation")
ax[0].set_xlabel("epoch")
ax[0].set_ylabel("cross-entropy")
ax[0].legend(frameon=False)
ax[1].plot(curve["epoch"], curve["val_accuracy"], "o-")
ax[1].set_xlabel("epoch")
ax[1].set_ylabel("validation accuracy")
fig.tight_layout()
stage.save_png(fig, out / "training_curve.png")

# %% [markdown]
# ## Test accuracy, confusion matrix, and where the errors are

# %%
# %%compute
te = data["split"] == "test"
ev = classifier.evaluate(model, data["frames"][te], data["label"][te])
results.write_csv(out / "test_predictions.csv", pd.DataFrame({
    "mode": data["mode"][te], "seed": data["seed"][te], "t": data["t"][te], "clouds": data["z"][te][:, 0],
    "rain": data["z"][te][:, 1], "puddles": data["z"][te][:, 2], "label": data["label"][te],
    "p_rainy": ev["p_rainy"].round(5)}))

# %%
pred = pd.read_csv(out / "test_predictions.csv")  # every test-set number below comes from this file
y, p_rainy = pred["label"].to_numpy(), pred["p_rainy"].to_numpy()
yhat = (p_rainy > 0.5).astype(int)
confusion = pd.DataFrame([[int(((y == a) & (yhat == b)).sum()) for b in (0, 1)] for a in (0, 1)],
                         index=["true cloudy", "true rainy"], columns=["pred cloudy", "pred rainy"])
correct = (yhat == y).astype(float)
acc = float(correct.mean())
acc_ci = stats.bootstrap_ci(correct)
# Frames of one episode are correlated: the CI resamples whole test episodes.
ep_ids = pd.factorize(pred["mode"] + pred["seed"].astype(str))[0]
per_ep = pd.DataFrame({"ep": ep_ids, "c": correct}).groupby("ep")["c"].agg(["sum", "count"]).to_numpy()
boot = np.random.default_rng(0).integers(0, len(per_ep), (10_000, len(per_ep)))
ep_ci = tuple(np.quantile(per_ep[boot, 0].sum(1) / per_ep[boot, 1].sum(1), [0.025, 0.975]))
by_margin = classifier.accuracy_by_margin(pred[["clouds", "rain", "puddles"]].to_numpy(), y, p_rainy)
by_mode = pd.DataFrame({"mode": pred["mode"], "correct": correct}).groupby("mode")["correct"].agg(["mean", "size"])
results.write_csv(out / "confusion.csv", confusion.reset_index())
results.write_csv(out / "accuracy_by_margin.csv", by_margin)
display(confusion)
display(by_mode)
by_margin

# %%
fig, ax = plt.subplots(figsize=(3.4, 2.2))
mid = (by_margin["margin_lo"] + by_margin["margin_hi"]) / 2
ax.plot(range(len(by_margin)), by_margin["accuracy"], "o-")
ax.set_xticks(range(len(by_margin)),
              [f"{a:.0f}-{b:.0f}" for a, b in zip(by_margin["margin_lo"], by_margin["margin_hi"])])
ax.set_xlabel("|distance to the label boundary| in z (CARLA units)")
ax.set_ylabel("test accuracy")
ax.axhline(PAPER_ACCURACY, color="k", ls=":", lw=0.8, label="paper 91.7 %")
ax.legend(frameon=False, fontsize=6)
fig.tight_layout()
stage.save_png(fig, out / "accuracy_by_margin.png")
verdict = ("meets (the whole CI is at or above)" if ep_ci[0] >= PAPER_ACCURACY
           else "is inconclusive against (the CI contains)" if ep_ci[1] >= PAPER_ACCURACY
           else "falls short of (the whole CI is below)")
display(Markdown(
    f"Test accuracy **{acc:.4f}** on {len(pred)} frames (95 % CI over test episodes [{ep_ci[0]:.4f}, {ep_ci[1]:.4f}]; "
    f"over frames [{acc_ci[0]:.4f}, {acc_ci[1]:.4f}]); it {verdict} the paper's 91.7 %. "
    f"Accuracy nearest the label boundary (|margin| < {by_margin['margin_hi'][0]:.0f}): "
    f"{by_margin['accuracy'][0]:.3f} on {by_margin['n'][0]} frames; "
    f"farthest bin: {by_margin['accuracy'].iloc[-1]:.3f}."))

# %% [markdown]
# ## A classifier that errs as often as the paper's (for the filter ablation)
#
# The classifier above is more accurate than the paper's 91.7 %, which leaves the Bayesian filter little to correct.
# Stage 04 also runs the ablation with a weaker classifier: the same training on a subset of the training episodes
# (`preset.cls_weak_subsets`), the one whose **validation** accuracy is nearest 91.7 % kept
# (`classifier.train_weak`); its test accuracy is reported here.

# %%
# %%compute
t0 = time.perf_counter()
weak, weak_table = classifier.train_weak(data, cfg, preset.cls_weak_subsets)
t_weak = time.perf_counter() - t0
weak_path = classifier.save_model(weak, models / "classifier_weak.pt")
weak_ev = classifier.evaluate(weak, data["frames"][te], data["label"][te])
weak_table["test_accuracy"] = np.where(weak_table["chosen"], weak_ev["accuracy"], np.nan)
results.write_csv(out / "weak_classifier.csv", weak_table)

# %%
weak_table = pd.read_csv(out / "weak_classifier.csv")
weak_acc = float(weak_table.loc[weak_table["chosen"], "test_accuracy"].iloc[0])
weak_table.round(4)

# %% [markdown]
# ## Beliefs over dynamic-weather episodes
#
# Dynamic episodes (horizon H) driven by the slow scripted lane follower; every frame is classified, and the three
# beliefs are run over the same classifier outputs. Transient accuracy at t and episodic accuracy as defined in
# the paper's ablation (over the episodes still running at t). The paper's Fig. transient compares them with
# COLA driving; that figure is drawn in notebook 04.

# %%
# %%compute
t0 = time.perf_counter()
steps = classifier.record_belief_episodes(preset, model, seeds)
t_belief = time.perf_counter() - t0
filters = {"classifier": belief.VanillaBelief(), "bayes": belief.BayesFilter(floor=0.01),
           "switching": belief.SwitchingBayesFilter(rate=0.01, floor=0.01)}
for name, f in filters.items():
    b = np.concatenate([belief.run_belief(f, np.c_[1 - g["p_rainy"], g["p_rainy"]])
                        for _, g in steps.groupby("episode", sort=True)])
    steps[f"b_{name}"] = b[:, 1]
results.write_csv(out / "belief_steps.csv", steps.round(5))

# %%
steps = pd.read_csv(out / "belief_steps.csv")
T = preset.horizon + 1
shape = (len(seeds), T)
mask = np.zeros(shape, bool)
true = np.zeros(shape, int)
mask[steps["episode"], steps["t"]] = True
true[steps["episode"], steps["t"]] = steps["label"]
summary, transient = [], {}
for name in FILTERS:
    pred_b = np.zeros(shape, int)
    pred_b[steps["episode"], steps["t"]] = (steps[f"b_{name}"] > 0.5).astype(int)
    transient[name] = belief.transient_accuracy(pred_b, true, mask)
    per_episode = [belief.episodic_accuracy(pred_b[i:i + 1], true[i:i + 1], mask[i:i + 1]) for i in range(len(seeds))]
    lo, hi = stats.bootstrap_ci(per_episode)
    summary.append({"belief": name, "episodic_accuracy": belief.episodic_accuracy(pred_b, true, mask),
                    "ci_lo": lo, "ci_hi": hi, "episodes": len(seeds)})
summary = pd.DataFrame(summary)
results.write_csv(out / "belief_transient.csv", pd.DataFrame({"t": np.arange(T), **transient}))
results.write_csv(out / "belief_summary.csv", summary)
fig, ax = plt.subplots(figsize=(4, 2.3))
for name, acc_t in transient.items():
    ax.plot(np.arange(T) * 0.05, pd.Series(acc_t).rolling(20, min_periods=1).mean(), label=name, lw=1)
ax.set_xlabel("t (s)")
ax.set_ylabel("transient accuracy (1 s mean)")
ax.legend(frameon=False, fontsize=6)
fig.tight_layout()
stage.save_png(fig, out / "belief_transient.png")
summary.round(4)

# %%
ranked = summary.set_index("belief")["episodic_accuracy"]
display(Markdown(
    f"Episodic accuracy: Bayesian filter {ranked['bayes']:.4f}, classifier {ranked['classifier']:.4f}, "
    f"switching filter {ranked['switching']:.4f} (paper: filter 91.18 %, classifier 90.41 %). "
    + ("The filter is above the classifier here." if ranked["bayes"] > ranked["classifier"] else
       "**The filter is not above the classifier here.**")))

# %%
# %%compute
outputs = [out / f for f in ("dataset_balance.csv", "dataset_examples.png", "training_curve.csv",
                             "training_curve.png", "confusion.csv", "accuracy_by_margin.csv",
                             "accuracy_by_margin.png", "test_predictions.csv", "belief_steps.csv",
                             "belief_transient.csv", "belief_transient.png", "belief_summary.csv",
                             "weak_classifier.csv")]
stage.finish({"train": vars(cfg), "filters": {"bayes_floor": 0.01, "switching_rate": 0.01, "switching_floor": 0.01},
             "test_accuracy": acc, "test_accuracy_ci_episodes": ep_ci, "frames": int(len(data["label"])),
             "weak_test_accuracy": weak_acc, "weak_subsets": list(preset.cls_weak_subsets),
             "seconds": {"data": t_data, "train": t_train, "weak": t_weak, "beliefs": t_belief},
             "model": str(model_path.name), "weak_model": str(weak_path.name)},
    [cfg.seed, *seeds], outputs)

# %%
# NBVAL_CHECK_OUTPUT
print("frames", int(balance["frames"].sum()), "rainy", int(balance.loc[balance["label"] == 1, "frames"].sum()))
print("test accuracy", round(acc, 3), "weak classifier", round(weak_acc, 3))
for row in summary.itertuples():
    print(row.belief, "episodic accuracy", round(row.episodic_accuracy, 3))
