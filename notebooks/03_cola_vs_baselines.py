# %% [markdown]
# # 03 — COLA against the baselines under dynamic weather (Fig. compare, Fig. regret)
#
# COLA (Algorithm 2, fast path, K from the preset, Bayesian filter) adapts the meta policy theta at every step from
# D_z; the baselines are theta_base, theta_MAML adapted on the past K steps, Q-mix, and the oracle (eq. CLO on
# K-step futures rolled out from clones of the live env). Every method sees the same episode seeds. Regret is
# against the oracle over the paired episodes.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import time

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent, QMixAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA
from colalib.learn import models
from colalib.learn.agents import PolicyAgent
from colalib.learn.classifier import load_model
from colalib.learn.trajectories import DzStore
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds
from colalib.report import plots, stats
from colalib.sim.rollout import evaluate

stage = notebook.open_stage(PRESET, "03_cola_vs_baselines", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = cola_seeds(preset)
METHODS = ("COLA", "base", "MAML", "Q-mix", "oracle")

# %% [markdown]
# ## COLA's fast path: precompute d_{z,t} and G_t over the horizon

# %%
# %%compute
mdir = models.model_dir(preset)
meta, _, _ = models.load_actor_critic(preset, "theta_meta")
base, _, _ = models.load_actor_critic(preset, "theta_base")
maml, _, maml_info = models.load_actor_critic(preset, "theta_maml")
q_c, q_r = models.load_q(preset, "Q_c"), models.load_q(preset, "Q_r")
classifier = load_model(mdir / "classifier.pt")
store = DzStore(mdir / "D_z")
cfg = COLAConfig(K=preset.cola_K, max_kl=preset.cola_max_kl)
t0 = time.perf_counter()
fast = FastCOLA(meta, store, cfg)
fast.precompute(preset.horizon, cache_dir=mdir / "cola_fast")  # shared with stages 04-06
t_pre = time.perf_counter() - t0
print(f"precomputed {fast.valid.sum()} of {len(fast.valid)} steps in {t_pre:.0f} s"
      f"{' (read from the cache)' if fast.from_cache else ''}; store {fast.nbytes() / 1e6:.1f} MB")

# %% [markdown]
# ## Evaluation on paired dynamic-weather episodes

# %%
# %%compute
agents = {
    "COLA": COLAAgent(fast, classifier, BayesFilter()),
    "base": PolicyAgent(base),
    "MAML": MAMLAgent(maml, K=preset.cola_K, alpha=maml_info["config"]["maml_alpha"]),
    "Q-mix": QMixAgent(q_c, q_r, classifier, BayesFilter()),
    "oracle": OracleAgent(ExactCOLA(meta, None, cfg), rollouts=preset.oracle_rollouts, replan=preset.oracle_replan),
}
episodes, steps, seconds = [], [], {}
for name in METHODS:
    t0 = time.perf_counter()
    ep, st = evaluate(preset, "dynamic", agents[name], seeds, keep_steps=True, desc=name)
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

# %%
by = {m: g.set_index("seed").loc[seeds, "reward"].to_numpy() for m, g in episodes.groupby("method")}
paired = pd.DataFrame([{"comparison": f"COLA - {m}", **stats.paired_difference(by["COLA"], by[m])}
                       for m in METHODS if m != "COLA"])
results.write_csv(out / "paired_differences.csv", paired)
fig = plots.fig_compare(summary)
fig_paths = stage.save_figure(fig, "fig_compare")
paired.round(2)

# %% [markdown]
# ## Regret against the oracle

# %%
H = preset.horizon
cum = {m: stats.cumulative_rewards(steps[steps["method"] == m], seeds, H) for m in METHODS}
reg_rows, exponents = [], {}
for m in METHODS:
    if m == "oracle":
        continue
    reg, lo, hi = stats.regret(cum["oracle"], cum[m])
    exponents[m] = stats.growth_exponent(reg)
    reg_rows.append(pd.DataFrame({"method": m, "T": np.arange(1, H + 1), "regret": reg, "ci_lo": lo, "ci_hi": hi}))
regret = pd.concat(reg_rows, ignore_index=True)
results.write_csv(out / "regret.csv", regret)
fig = plots.fig_regret(regret, exponents)
fig_paths += stage.save_figure(fig, "fig_regret")
display(Markdown("Fitted growth exponents beta of Reg(T) ~ T^beta (beta < 1: sub-linear): " +
                 ", ".join(f"{m} {b:.2f}" for m, b in exponents.items()) + "."))

# %%
# %%compute
outputs = [*fig_paths, out / "episodes.csv", out / "steps.parquet", out / "summary.csv", out / "paired_differences.csv",
           out / "regret.csv"]
stage.finish({
    "cola": vars(cfg), "store_mb": fast.nbytes() / 1e6, "precompute_s": t_pre, "precompute_from_cache": fast.from_cache,
    "seconds": seconds,
    "oracle": {"rollouts": preset.oracle_rollouts, "replan": preset.oracle_replan}, "exponents": exponents},
    seeds, outputs)

# %%
# NBVAL_CHECK_OUTPUT
for row in summary.itertuples():
    print(row.method, "reward", round(row.mean, 1), "speed", round(row.mean_speed, 2))

# %%
# NBVAL_CHECK_OUTPUT
for row in paired.itertuples():
    print(row.comparison, round(row.mean, 1), [round(row.ci_lo, 1), round(row.ci_hi, 1)])
print("growth exponents", {m: round(b, 2) for m, b in exponents.items()})
