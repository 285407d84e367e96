# %% [markdown]
# # 05 — The lookahead horizon K (Table K, Table speed) and which parameters adapt
#
# Appendix "The Tradeoff of Lookahead Horizon": COLA's average reward +- std for K = 5, 10, 20 in cloudy, rainy and
# dynamic weather (the paper: K = 10 best in dynamic weather, K = 5 the largest variance). COLA here is the same as
# in notebook 03 (fast path, Bayesian filter, the step rule chosen there), on the same paired seeds in every cell; the
# K = 10 dynamic cell is notebook 03's COLA run, read from its results instead of rerun. Table speed is COLA's
# mean speed in each weather from the K = 10 cells.
#
# Second part: COLA adapting every actor parameter (as the authors' code) against the output head (our default),
# reward and cost per step on a few short episodes (the exact all-parameter solve takes seconds per step).

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import copy
import dataclasses
import time

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from colalib.adapt import selection
from colalib.adapt.baselines import COLAAgent, MAMLAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import ExactCOLA, FastCOLA
from colalib.learn import dz, models
from colalib.learn.classifier import load_model
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds
from colalib.report import plots, stats, sweep, tables
from colalib.sim.rollout import evaluate
from colalib.sim.weather import WEATHERS as MODES

stage = notebook.open_stage(PRESET, "05_k_tradeoff", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = cola_seeds(preset)

# %% [markdown]
# ## Reuse notebook 03's K = 10 dynamic-weather COLA episodes
#
# Only when they are the same experiment: the same seeds and the same COLA configuration (else this stops and
# says which `make` target brings them up to date).

# %%
# %%compute
mdir = models.model_dir(preset)
theta_meta = models.load_actor_critic(preset, "theta_meta")
meta, meta_critic, _ = theta_meta
classifier = load_model(mdir / "classifier.pt")
store = dz.store(preset, theta_meta, cache_episodes=1024)  # the all-parameter path reads raw frames: keep them all
cfg_main = selection.chosen_config(preset)  # stage 03's step rule, chosen on validation seeds
stage.reuse_upstream("03_cola_vs_baselines", seeds, **vars(cfg_main))
up = pd.read_csv(results.require(PRESET, "03_cola_vs_baselines", "episodes.csv"))
reused = up[(up["method"] == "COLA") & up["seed"].isin(seeds)].drop(columns="method").assign(
    K=preset.cola_K, mode="dynamic", source="03")
print(f"reused {len(reused)} K={preset.cola_K} dynamic episodes from stage 03")

# %% [markdown]
# ## COLA for every K and weather

# %%
# %%compute
episodes, seconds, fast_by_K = [reused], {}, {}
for K in preset.k_values:
    cfg = dataclasses.replace(cfg_main, K=K)
    t0 = time.perf_counter()
    fast = FastCOLA(meta, store, cfg, meta_critic)
    fast.precompute(preset.horizon, cache_dir=mdir / "cola_fast")
    fast_by_K[K] = fast
    seconds[f"precompute K={K}" + (" (cached)" if fast.from_cache else "")] = time.perf_counter() - t0
    for mode in MODES:
        if K == preset.cola_K and mode == "dynamic":
            continue
        t0 = time.perf_counter()
        ep, _ = evaluate(preset, mode, COLAAgent(fast, classifier, BayesFilter()), seeds, desc=f"K={K} {mode}")
        seconds[f"K={K} {mode}"] = time.perf_counter() - t0
        episodes.append(ep.assign(K=K, mode=mode, source="05"))
        print(f"K={K:2d} {mode:7s} reward {ep['reward'].mean():8.1f}  {seconds[f'K={K} {mode}']:5.0f} s")
results.write_csv(out / "episodes.csv", pd.concat(episodes, ignore_index=True))

# %%
episodes = pd.read_csv(out / "episodes.csv")
rows = []
for (K, mode), g in episodes.groupby(["K", "mode"]):
    r = g.set_index("seed").loc[seeds, "reward"].to_numpy()
    std_lo, std_hi = stats.bootstrap_ci(r, stat=lambda x, axis=None: np.std(x, axis=axis, ddof=1))
    rows.append({"K": K, "mode": mode, **stats.summarize(r), "std_ci_lo": std_lo, "std_ci_hi": std_hi,
                 "mean_speed": g["mean_speed"].mean(), "crash_rate": g["collided"].mean()})
summary = pd.DataFrame(rows)
results.write_csv(out / "summary.csv", summary)
summary.round(2)

# %% [markdown]
# ## Table K
#
# Mean +- std over the paired episodes, as the paper reports; the CSV beside it has the 95 % bootstrap CIs of the
# mean and of the std. Paired differences on the same seeds say whether K = 10 beats K = 5 and K = 20.

# %%
table = pd.DataFrame([{"K": K, **{m.capitalize(): "{:.1f} ± {:.1f}".format(
    *summary.set_index(["K", "mode"]).loc[(K, m), ["mean", "std"]]) for m in MODES}} for K in preset.k_values])
tab_paths = tables.save_table(table, "tab_k_tradeoff", PRESET)
by = {(K, m): g.set_index("seed").loc[seeds, "reward"].to_numpy() for (K, m), g in episodes.groupby(["K", "mode"])}
paired = pd.DataFrame([{"mode": m, "comparison": f"K={preset.cola_K} - K={K}",
                        **stats.paired_difference(by[(preset.cola_K, m)], by[(K, m)])}
                       for m in MODES for K in preset.k_values if K != preset.cola_K])
results.write_csv(out / "paired_differences.csv", paired)
display(table)
paired.round(2)

# %% [markdown]
# ## Table speed: COLA's mean speed per weather
#
# From the K = 10 (the preset's K) episodes above: the paper's Table speed (notebook 06 has the speed figures).

# %%
# Table speed: COLA's average speed per weather, from its K = cola_K episodes (stage 03's run in dynamic weather).
k_eps = episodes[episodes["K"] == preset.cola_K]
speed_rows = {m: stats.summarize(k_eps[k_eps["mode"] == m]["mean_speed"]) for m in MODES}
speed_table = pd.DataFrame([{"Algorithm": "COLA",
                             **{m.capitalize(): f"{speed_rows[m]['mean']:.2f} ± {speed_rows[m]['std']:.2f}"
                                for m in MODES}}])
tab_paths += tables.save_table(speed_table, "tab_speed", PRESET)
results.write_csv(out / "cola_speed.csv", pd.DataFrame([{"mode": m, **s} for m, s in speed_rows.items()]))
speed_table

# %% [markdown]
# ## Which parameters adapt: all actor parameters vs the output head
#
# The same dynamic-weather seeds (the first few of the stream) and a short horizon, one process, so seconds per
# step are comparable. The fast path stores d_{z,t} for the head only: for all 1.68 M parameters it would need
# about 16 GB at H = 1200, so the all-parameter variant runs the exact path (CG online at every step).

# %%
# %%compute
ap_seeds = seeds[:preset.all_params_episodes]
variants = {
    "head, fast path": fast_by_K[preset.cola_K],
    "head, exact path": ExactCOLA(meta, store, cfg_main, meta_critic),
    "all, exact path": ExactCOLA(meta, store, dataclasses.replace(cfg_main, params="all"), meta_critic),
}
ap_rows, ap_episodes = [], []
for name, cola in variants.items():
    # One episode per worker; the cost is each episode's own wall time in its worker (after the worker's one-time
    # read of D_z, ``warm_up``), so it does not depend on how many episodes ran side by side.
    ep, _ = evaluate(preset, "dynamic", COLAAgent(cola, classifier, BayesFilter()), ap_seeds,
                     horizon=preset.all_params_horizon, desc=name, timed=True)
    ap_episodes.append(ep.drop(columns="seconds").assign(variant=name))
    ap_rows.append({"variant": name, "adapted_parameters": int(cola.theta.numel()),
                    "episodes": len(ep), "steps": int(ep["steps"].sum()), "reward_mean": ep["reward"].mean(),
                    "reward_std": ep["reward"].std(ddof=1) if len(ep) > 1 else np.nan,
                    "mean_speed": ep["mean_speed"].mean(), "seconds_per_step": ep["seconds"].sum() / ep["steps"].sum()})
results.write_csv(out / "params_episodes.csv", pd.concat(ap_episodes, ignore_index=True))
# The reward columns reproduce; the measured cost goes to a timing file of its own (the manifest's "timings").
ap_rows = pd.DataFrame(ap_rows)
results.write_csv(out / "params_cost.csv", ap_rows.drop(columns="seconds_per_step"))
results.write_csv(out / "params_timing.csv", ap_rows[["variant", "seconds_per_step"]])

# %%
ap = pd.read_csv(out / "params_cost.csv").merge(pd.read_csv(out / "params_timing.csv"), on="variant")
display(Markdown(f"Horizon {preset.all_params_horizon}, {preset.all_params_episodes} episode(s) per variant. "
                 "Seconds per step include the env, the classifier and the filter; the fast path's offline precompute "
                 "(once per K for the whole horizon; stage 03 measured it) is not in them."))
ap.round(4)

# %% [markdown]
# ## The step sweep: how far adaptation moves the policy, and what it does
#
# COLA's step rule was chosen on validation seeds (stage 03) from these candidates; here every candidate, and step 0
# (alpha = 0: theta_meta itself), runs on the evaluation seeds, so a reader sees how far each step moves the policy
# and where adaptation helps or hurts (the fast path's stored d_{z,t} and G_t do not depend on the step, only its
# size does). Per step: the mean over the visited states of KL(pi(.|s_t; theta_t) || pi(.|s_t; theta)), the mean
# speed and its paired difference to theta_meta's, and the return. The MAML baseline's online step alpha is its
# meta-training value; other alphas (alpha = 0 is theta_MAML without online adaptation) run beside it. The main
# results use the row marked "(main)".

# %%
# %%compute
maml, maml_critic, maml_info = models.load_actor_critic(preset, "theta_maml")
alpha0 = maml_info["config"]["maml_alpha"]
up_steps = pd.read_parquet(results.require(PRESET, "03_cola_vs_baselines", "steps.parquet"))


def with_kl(ep, st):
    """An episode table with each episode's mean per-step KL(adapted || meta) from its step records."""
    return ep.merge(st.groupby("seed", as_index=False)["kl"].mean().rename(columns={"kl": "mean_kl"}), on="seed")


main_dyn = episodes[(episodes["K"] == preset.cola_K) & (episodes["mode"] == "dynamic")]
main_steps = up_steps[(up_steps["method"] == "COLA") & up_steps["seed"].isin(seeds)]
sens = []  # in the sweep's order: step 0, then the candidates, the main one among them
for rule, size in [("fixed", 0.0), *preset.cola_steps]:
    cola_d = copy.copy(fast_by_K[preset.cola_K])
    cola_d.cfg = selection.candidate_config(cfg_main, rule, size)
    if cola_d.cfg == cfg_main:  # the main run, read from stage 03
        sens.append(with_kl(main_dyn, main_steps).assign(method="COLA", setting=f"{cfg_main.label()} (main)"))
        continue
    setting = cola_d.cfg.label() + (" (= theta_meta)" if rule == "fixed" and size == 0 else "")
    ep, st = evaluate(preset, "dynamic", COLAAgent(cola_d, classifier, BayesFilter()), seeds, keep_steps=True,
                      desc=setting)
    sens.append(with_kl(ep, st).assign(method="COLA", setting=setting))
sens.append(up[(up["method"] == "MAML") & up["seed"].isin(seeds)].drop(columns="method").assign(
    method="MAML", setting=f"alpha={alpha0} (main)"))
for alpha in preset.sens_maml_alpha:  # the main alpha's episodes are stage 03's MAML run
    agent = MAMLAgent.from_info(maml, maml_critic, maml_info, K=preset.cola_K)
    agent.alpha = alpha
    ep, _ = evaluate(preset, "dynamic", agent, seeds, desc=f"alpha={alpha}")
    sens.append(ep.assign(method="MAML", setting=f"alpha={alpha}"))
results.write_csv(out / "sensitivity_episodes.csv", pd.concat(sens, ignore_index=True))

# %%
sens = pd.read_csv(out / "sensitivity_episodes.csv")
sens_summary = sweep.sweep_table(sens, seeds)
results.write_csv(out / "sensitivity.csv", sens_summary)
fig = plots.fig_step_sweep(sens_summary[sens_summary["method"] == "COLA"])
sweep_paths = stage.save_figure(fig, "fig_step_sweep")
sens_summary.round(3)

# %%
# %%compute
outputs = [*tab_paths, *sweep_paths, out / "episodes.csv", out / "summary.csv", out / "paired_differences.csv",
           out / "params_episodes.csv", out / "params_cost.csv", out / "sensitivity_episodes.csv",
           out / "sensitivity.csv", out / "cola_speed.csv"]
stage.finish({
    "k_values": list(preset.k_values), "cola": {**vars(cfg_main), "path": "fast"},
    "reused": "03_cola_vs_baselines COLA (K = cola_K, dynamic) and MAML (main alpha)", "seconds": seconds,
    "all_params": {"episodes": preset.all_params_episodes, "horizon": preset.all_params_horizon},
    "sensitivity": {"cola_steps": [["fixed", 0.0], *map(list, preset.cola_steps)],
                    "maml_alpha": [alpha0, *preset.sens_maml_alpha]}},
    seeds, outputs, timings=[out / "params_timing.csv"])

# %%
# NBVAL_CHECK_OUTPUT
for row in summary.itertuples():
    print("K", row.K, row.mode, "reward", round(row.mean, 1), "std", round(row.std, 1))
for row in ap.itertuples():
    print(row.variant, "reward", round(row.reward_mean, 1))
for row in sens_summary.itertuples():
    print(row.method, row.setting, "reward", round(row.mean, 1), "speed", round(row.mean_speed, 3), "KL",
          f"{row.mean_kl:.3g}")
for m in MODES:
    print("COLA", m, "speed", round(speed_rows[m]["mean"], 2))
