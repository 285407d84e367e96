# %% [markdown]
# # 01 — Policies: warm start, A3C, meta training (Algorithm 1), MAML, D_z, Q functions
#
# Every trained model of the paper (see `colalib.models` for the order and the warm starts): theta_c and theta_r
# (specialists of Fig. poor), theta_base (dynamic weather), theta (Algorithm 1 over {z_c, z_r}), theta_MAML, the
# meta-training data D_z that COLA adapts from, and Q_c, Q_r for the Q-mix baseline. All RL runs start from one
# mode-agnostic behaviour-cloning warm start (`colalib.imitation`), because A3C from scratch did not learn lane keeping
# from pixels within our CPU budget; the RL stage then trains each model as the paper does.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import json
import time

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from colalib.learn import models
from colalib.learn.agents import PolicyAgent
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import spawn_seeds
from colalib.report import plots, stats
from colalib.sim import ACTION_NAMES, N_ACTIONS, ConstantAgent, RandomAgent
from colalib.sim.rollout import evaluate
from colalib.sim.weather import MODES

stage = notebook.open_stage(PRESET, "01_meta_training", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = spawn_seeds(preset.seed, preset.eval_episodes, 7)

# %% [markdown]
# ## Warm start: behaviour cloning of the mode-agnostic scripted teacher

# %%
# %%compute
warm = models.train_warmstart(preset)
print(f"{warm[2]['samples']} teacher samples, {warm[2]['seconds']:.0f} s")
pd.DataFrame(warm[2]["curve"]).round(3)

# %% [markdown]
# ## RL: Algorithm 1 (theta), the specialists, the base policy and MAML

# %%
# %%compute
trained = {}
for name in models.RL_MODELS:
    # Each run starts from its own fresh copy of the warm start, read from its file.
    trained[name] = models.train_rl(preset, name, models.train_warmstart(preset))
    info = trained[name][2]
    steps = info["curve"][-1]["steps"] if info["curve"] else 0
    print(f"{name:11s} {len(info['curve']):4d} episodes, {steps:7d} steps, "
          f"{info['seconds']:6.0f} s")
# The episodes' wall times stay in the model files: a result file holds only what a rerun reproduces.
curves = pd.DataFrame([{"model": n, **c} for n, (_, _, i) in trained.items() for c in i["curve"]])
results.write_csv(out / "learning_curves.csv", curves.drop(columns=["seconds", "wall_s"]))

# %%
curves = pd.read_csv(out / "learning_curves.csv")
fig = plots.fig_learning_curves(curves)
stage.save_png(fig, out / "learning_curves.png")

# %% [markdown]
# ## Evaluation on paired seeds: Fig. poor and evidence that the policies learned
#
# Each specialist in each stationary mode, and two reference policies (uniformly random, constant "Forward"), on the
# same episode seeds (horizon H). The specialists' own-mode rollouts are kept: they are the data of Q_c and Q_r.

# %%
# %%compute
agents = {"theta_c": PolicyAgent(trained["theta_c"][0]), "theta_r": PolicyAgent(trained["theta_r"][0]),
          "theta_meta": PolicyAgent(trained["theta_meta"][0]), "random": RandomAgent(N_ACTIONS),
          "forward": ConstantAgent(ACTION_NAMES.index("Forward"))}
rows, rollouts = [], {}
t0 = time.perf_counter()
for name, agent in agents.items():
    for mode in MODES:
        keep = (name, mode) in (("theta_c", "cloudy"), ("theta_r", "rainy"))
        df, trajs = evaluate(preset, mode, agent, seeds, keep_trajectories=keep, desc=f"{name} {mode}")
        rows.append(df.assign(policy=name, mode=mode))
        if keep:
            rollouts[name] = trajs
t_eval = time.perf_counter() - t0
results.write_csv(out / "evaluation_episodes.csv", pd.concat(rows, ignore_index=True))

# %%
episodes = pd.read_csv(out / "evaluation_episodes.csv")
summary = pd.DataFrame([{"policy": p, "mode": m, **stats.summarize(g["reward"]), "mean_speed": g["mean_speed"].mean(),
                         "crash_rate": g["collided"].mean()}
                        for (p, m), g in episodes.groupby(["policy", "mode"], sort=False)])
results.write_csv(out / "evaluation_summary.csv", summary)
summary.round(2)

# %%
fig = plots.fig_poor(summary[summary["policy"].isin(["theta_c", "theta_r"])])
fig_paths = stage.save_figure(fig, "fig_poor")
s = summary.set_index(["policy", "mode"])
def beats(p, mode, ref):
    return s.loc[(p, mode), "ci_lo"] > s.loc[(ref, mode), "ci_hi"]
learned = {f"{p} in {m}": all(beats(p, m, ref) for ref in ("random", "forward"))
           for p, m in (("theta_c", "cloudy"), ("theta_r", "rainy"))}
def paired(col, a, b):
    """Paired difference a - b of an episode column over the shared seeds: (policy, mode) tuples."""
    x = episodes.set_index(["policy", "mode", "seed"])[col]
    return stats.paired_difference(x.loc[a].loc[seeds].to_numpy(), x.loc[b].loc[seeds].to_numpy())

diffs = {
    "theta_c drops from cloudy to rainy": paired("reward", ("theta_c", "rainy"), ("theta_c", "cloudy")),
    "theta_r drops from rainy to cloudy": paired("reward", ("theta_r", "cloudy"), ("theta_r", "rainy")),
    "theta_r is slower than theta_c in rain": paired("mean_speed", ("theta_r", "rainy"), ("theta_c", "rainy")),
}
transfer = {k: bool(d["ci_hi"] < 0) for k, d in diffs.items()}  # the whole paired CI below zero
lines = [f"- {k} learned (own-mode reward CI above random's and Forward's): {'yes' if v else '**no**'}"
         for k, v in learned.items()]
lines += [f"- {k}: {'yes' if transfer[k] else '**no** (the paper effect does not appear at this preset)'}; paired "
          f"difference {d['mean']:.3g} [95 % CI {d['ci_lo']:.3g}, {d['ci_hi']:.3g}]" for k, d in diffs.items()]
title = "Did the specialists learn, and do they transfer? (95 % bootstrap CIs, paired seeds)"
display(Markdown("\n".join([title, *lines])))

# %% [markdown]
# ## D_z: trajectories of the meta policy theta under z_c and z_r

# %%
# %%compute
t0 = time.perf_counter()
dz_root = models.record_dz(preset, trained["theta_meta"][0], trained["theta_meta"][2]["key"])
from colalib.learn.trajectories import DzStore

store = DzStore(dz_root)
t_dz = time.perf_counter() - t0
dz_info = {m: store.lengths(m) for m in store.modes}
size_mb = sum(p.stat().st_size for p in dz_root.glob("*/*.npz")) / 1e6
print({m: (len(v), int(np.mean(v))) for m, v in dz_info.items()}, f"{size_mb:.1f} MB, {t_dz:.0f} s")

# %% [markdown]
# ## Q_c and Q_r: n-step TD evaluation of the specialists on their own rollouts

# %%
# %%compute
t0 = time.perf_counter()
# Q_c and Q_r are independent fits: one process each.
q_models = models.fit_q_models(preset, {qname: (rollouts[pname], trained[pname][1], trained[pname][2]["key"])
                                        for qname, pname in (("Q_c", "theta_c"), ("Q_r", "theta_r"))})
for qname, (_, info) in q_models.items():
    print(qname, [round(c["td_loss"], 4) for c in info["curve"]], f"{info['seconds']:.0f} s")
t_q = time.perf_counter() - t0

# %%
# %%compute
outputs = [*fig_paths, out / "learning_curves.csv", out / "learning_curves.png", out / "evaluation_episodes.csv",
           out / "evaluation_summary.csv"]
stage.finish({
    "models": {n: {"key": i["key"], "episodes": len(i["curve"]), "seconds": i["seconds"], "config": i["config"]}
               for n, (_, _, i) in trained.items()},
    "warmstart": {"key": warm[2]["key"], "seconds": warm[2]["seconds"], "samples": warm[2]["samples"]},
    "dz": {"episodes": dz_info, "megabytes": size_mb},
    "q": {n: {"seconds": i["seconds"], "samples": i["samples"]} for n, (_, i) in q_models.items()},
    "seconds": {"evaluation": t_eval, "dz": t_dz, "q": t_q}, "learned": learned, "transfer": transfer,
    "transfer_differences": diffs},
    seeds, outputs)

# %%
# NBVAL_CHECK_OUTPUT
manifest = json.loads((out / "manifest.json").read_text())
for row in summary.itertuples():
    print(row.policy, row.mode, "reward", round(row.mean, 1), "speed", round(row.mean_speed, 2))
print("D_z episodes", {m: len(v) for m, v in manifest["params"]["dz"]["episodes"].items()})

# %%
# NBVAL_CHECK_OUTPUT
print("learned", learned)
for k, d in diffs.items():
    print("transfer", k, round(d["mean"], 1), [round(d["ci_lo"], 1), round(d["ci_hi"], 1)])
