# %% [markdown]
# # 03 — COLA against the baselines under dynamic weather (Fig. compare, Fig. regret)
#
# COLA (Algorithm 2, fast path, K from the preset, Bayesian filter, g_hat from theta_meta's critic) adapts the meta
# policy theta at every step from D_z, with the step rule chosen first on validation seeds; the baselines are
# theta_base, theta_MAML adapted on the past K steps by its training inner step, Q-mix, and the oracle (eq. CLO on
# K-step futures rolled out from clones of the live env). The unadapted theta_meta runs beside them, so
# "COLA - meta" shows what adaptation itself does. Every method sees the same episode seeds. Regret is against the
# oracle over the paired episodes. Beside the paper's arms, three reference arms (not methods of the paper): *switch*
# (theta_c while the true label is cloudy, theta_r while rainy: what perfect mode knowledge buys with these
# specialists), *switch (belief)* (the same by the filter's most likely mode) and *aware* (theta_aware, a camera policy
# distilled from the mode-aware expert, that may have learned to see the rain). The main arms run
# `preset.cola_main_episodes` paired episodes; the oracle and MAML, the costliest, the first `preset.cola_episodes`.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import time

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from colalib.adapt import selection
from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent, QMixAgent, SwitchAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA
from colalib.learn import dz, models, qmodels
from colalib.learn.agents import PolicyAgent
from colalib.learn.classifier import load_model
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds, cola_validation_seeds
from colalib.report import plots, stats
from colalib.sim.actions import ACTION_NAMES
from colalib.sim.rollout import evaluate

stage = notebook.open_stage(PRESET, "03_cola_vs_baselines", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = cola_seeds(preset, preset.cola_main_episodes)
METHODS = ("COLA", "meta", "base", "MAML", "Q-mix", "oracle", "switch", "switch (belief)", "aware")
FEWER = ("oracle", "MAML")  # on the first preset.cola_episodes seeds
method_seeds = {m: seeds[:preset.cola_episodes] if m in FEWER else seeds for m in METHODS}

# %% [markdown]
# ## COLA's fast path: precompute d_{z,t} and G_t over the horizon

# %%
# %%compute
mdir = models.model_dir(preset)
theta_meta = models.load_actor_critic(preset, "theta_meta")
meta, meta_critic, _ = theta_meta
base, _, _ = models.load_actor_critic(preset, "theta_base")
aware, _, _ = models.load_actor_critic(preset, "theta_aware")
maml, maml_critic, maml_info = models.load_actor_critic(preset, "theta_maml")
(q_c, pi_c), (q_r, pi_r) = qmodels.load_q(preset, "Q_c"), qmodels.load_q(preset, "Q_r")
classifier = load_model(mdir / "classifier.pt")
store = dz.store(preset, theta_meta)  # recorded again from theta_meta when it is not here (colalib.learn.dz)
t0 = time.perf_counter()
fast = FastCOLA(meta, store, COLAConfig(K=preset.cola_K), meta_critic)
fast.precompute(preset.horizon, cache_dir=mdir / "cola_fast")  # shared with stages 04-06
t_pre = time.perf_counter() - t0
print(f"precomputed {fast.valid.sum()} of {len(fast.valid)} steps in {t_pre:.0f} s"
      f"{' (read from the cache)' if fast.from_cache else ''}; store {fast.nbytes() / 1e6:.1f} MB")

# %% [markdown]
# ## The step rule, chosen on validation seeds
#
# Every candidate of `preset.cola_steps` (the paper's fixed step alpha A^-1 g, and the trust-region step with a
# line search) runs on dynamic-weather validation seeds disjoint from the evaluation seeds; the best mean return is
# kept (`colalib.adapt.selection`).

# %%
# %%compute
val_seeds = cola_validation_seeds(preset)
cfg, step_table = selection.choose_step(preset, fast, lambda f: COLAAgent(f, classifier, BayesFilter()), val_seeds)
fast.cfg = cfg
results.write_csv(out / "step_choice.csv", step_table)
results.write_json(out / selection.CHOICE_FILE, selection.config_record(cfg, val_seeds))

# %%
step_table = pd.read_csv(out / "step_choice.csv")
step_table.round(3)

# %% [markdown]
# ## Evaluation on paired dynamic-weather episodes

# %%
# %%compute
agents = {
    "COLA": COLAAgent(fast, classifier, BayesFilter()),
    "meta": PolicyAgent(meta),
    "base": PolicyAgent(base),
    "MAML": MAMLAgent.from_info(maml, maml_critic, maml_info, K=preset.cola_K),
    "Q-mix": QMixAgent(q_c, q_r, classifier, BayesFilter(), behaviours=(pi_c, pi_r),
                       threshold=qmodels.q_config(preset).support_threshold),
    "oracle": OracleAgent(ExactCOLA(meta, None, cfg, meta_critic), rollouts=preset.oracle_rollouts,
                          replan=preset.oracle_replan),
    "switch": SwitchAgent(pi_c, pi_r),  # the specialists theta_c, theta_r (stored with Q_c, Q_r)
    "switch (belief)": SwitchAgent(pi_c, pi_r, by="belief", classifier=classifier, belief=BayesFilter()),
    "aware": PolicyAgent(aware),
}
episodes, steps, seconds = [], [], {}
for name in METHODS:
    t0 = time.perf_counter()
    ep, st = evaluate(preset, "dynamic", agents[name], method_seeds[name], keep_steps=True, desc=name)
    seconds[name] = time.perf_counter() - t0
    episodes.append(ep.assign(method=name))
    steps.append(st.assign(method=name))
    print(f"{name:7s} {seconds[name]:6.0f} s")
results.write_csv(out / "episodes.csv", pd.concat(episodes, ignore_index=True))
with results.atomic_path(out / "steps.parquet") as tmp:
    pd.concat(steps, ignore_index=True).to_parquet(tmp, index=False)

# %%
episodes = pd.read_csv(out / "episodes.csv")
steps = pd.read_parquet(out / "steps.parquet")
summary = pd.DataFrame([{"method": m, **stats.summarize(g["reward"]), "mean_speed": g["mean_speed"].mean(),
                         "crash_rate": g["collided"].mean()} for m, g in episodes.groupby("method", sort=False)])
results.write_csv(out / "summary.csv", summary)
summary.round(2)

# %% [markdown]
# ## Which actions each method takes
#
# Share of steps per action over the paired episodes (`action_histogram.csv`); Q-mix acts greedily on the mixture of
# Q_c and Q_r, so a Q function that ranks the actions badly shows up as one action taken almost always.

# %%
hist = steps.groupby("method", sort=False)["action"].value_counts(normalize=True).rename("share").reset_index()
hist["action_name"] = [ACTION_NAMES[a] for a in hist["action"]]
results.write_csv(out / "action_histogram.csv", hist)
top = hist.sort_values("share", ascending=False).groupby("method", sort=False).head(1).set_index("method")
top[["action_name", "share"]].round(3)

# %%
reward = episodes.set_index(["method", "seed"])["reward"]
pairs = [("COLA", m) for m in METHODS if m != "COLA"] + [("oracle", "meta"), ("switch", "meta"), ("aware", "meta")]
common = {(a, b): [s for s in method_seeds[a] if s in set(method_seeds[b])] for a, b in pairs}
paired = pd.DataFrame([{"comparison": f"{a} - {b}", "episodes": len(common[a, b]),
                        **stats.paired_difference(reward.loc[a].loc[common[a, b]].to_numpy(),
                                                  reward.loc[b].loc[common[a, b]].to_numpy())} for a, b in pairs])
results.write_csv(out / "paired_differences.csv", paired)
fig = plots.fig_compare(summary)
fig_paths = stage.save_figure(fig, "fig_compare")
paired.round(2)

# %% [markdown]
# ## Regret against the oracle

# %%
H = preset.horizon
oracle_seeds = method_seeds["oracle"]  # regret is paired with the oracle's episodes
cum = {m: stats.cumulative_rewards(steps[steps["method"] == m], oracle_seeds, H) for m in METHODS}
reg_rows, rule_rows = [], []
for m in METHODS:
    if m == "oracle":
        continue
    reg, lo, hi = stats.regret(cum["oracle"], cum[m])
    reg_rows.append(pd.DataFrame({"method": m, "T": np.arange(1, H + 1), "regret": reg, "ci_lo": lo, "ci_hi": hi}))
    rule_rows.append({"method": m, **stats.regret_slope_change(cum["oracle"], cum[m])})
regret = pd.concat(reg_rows, ignore_index=True)
regret_rule = pd.DataFrame(rule_rows)
results.write_csv(out / "regret.csv", regret)
results.write_csv(out / "regret_rule.csv", regret_rule)
fig = plots.fig_regret(regret, dict(zip(regret_rule["method"], regret_rule["mean"])))
fig_paths += stage.save_figure(fig, "fig_regret")
display(Markdown("The regret rule (`stats.regret_slope_change`): the least-squares slope of Reg(T) over the second "
                 "half of the horizon minus that over the first half, every T included; below 0 = sub-linear. "
                 "95 % paired-bootstrap CIs over episodes."))
regret_rule.round(4)

# %%
# %%compute
outputs = [*fig_paths, out / "episodes.csv", out / "steps.parquet", out / "summary.csv", out / "paired_differences.csv",
           out / "regret.csv", out / "regret_rule.csv", out / "step_choice.csv", out / selection.CHOICE_FILE,
           out / "action_histogram.csv"]
stage.finish({
    "cola": vars(cfg), "step_choice": {"candidates": [list(c) for c in preset.cola_steps], "chosen": cfg.label(),
                                       "validation_seeds": val_seeds},
    "store_mb": fast.nbytes() / 1e6, "precompute_s": t_pre, "precompute_from_cache": fast.from_cache,
    "seconds": seconds, "episodes": {m: len(method_seeds[m]) for m in METHODS}, "fewer_arms": list(FEWER),
    "oracle": {"rollouts": preset.oracle_rollouts, "replan": preset.oracle_replan}},
    seeds, outputs)

# %%
# NBVAL_CHECK_OUTPUT
for row in summary.itertuples():
    print(row.method, "reward", round(row.mean, 1), "speed", round(row.mean_speed, 2))

# %%
# NBVAL_CHECK_OUTPUT
for row in paired.itertuples():
    print(row.comparison, round(row.mean, 1), [round(row.ci_lo, 1), round(row.ci_hi, 1)])
print("most frequent action", {m: (r.action_name, round(r.share, 3)) for m, r in top.iterrows()})
for row in regret_rule.itertuples():
    print("regret slope change", row.method, round(row.mean, 4), [round(row.ci_lo, 4), round(row.ci_hi, 4)])
for row in step_table.itertuples():
    print("validation", row.label, round(row.mean_return, 1), "chosen" if row.chosen else "")
