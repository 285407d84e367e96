# %% [markdown]
# # 06 — Knowledge transfer through the off-policy gradients (Fig. rain-speed, cloudy-speed)
#
# Sec. "Knowledge transfer": solving eq. (opa) with g_hat_r only gives conservative (slow) driving and with g_hat_c only
# aggressive (fast) driving, whatever the weather. Here the meta policy is adapted by COLA (fast path, K from the
# preset, the step rule stage 03 chose) under a fixed belief b = [1, 0] (g_hat_c only) or [0, 1] (g_hat_r only), or
# not adapted, in cloudy, rainy and dynamic weather, on the same paired seeds (Table speed, COLA's mean speed in each
# weather, is made by notebook 05 from its K = 10 runs). Last: Fig. off-tra, one online episode beside the
# time-aligned D_z segments COLA reads at one step.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import time

import numpy as np
import pandas as pd

from colalib.adapt import selection
from colalib.adapt.baselines import COLAAgent
from colalib.adapt.belief import BayesFilter, FixedBelief
from colalib.adapt.cola import FastCOLA
from colalib.learn import dz, models
from colalib.learn.agents import PolicyAgent
from colalib.learn.classifier import load_model
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds
from colalib.report import plots, stats
from colalib.sim.rollout import evaluate
from colalib.sim.weather import MODES as DZ_MODES
from colalib.sim.weather import WEATHERS as MODES

stage = notebook.open_stage(PRESET, "06_knowledge_transfer", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = cola_seeds(preset)
VARIANTS = ("g_c only", "g_r only", "none (meta)")

# %% [markdown]
# ## The meta policy adapted with g_hat_c only, g_hat_r only, or not at all

# %%
# %%compute
mdir = models.model_dir(preset)
theta_meta = models.load_actor_critic(preset, "theta_meta")
meta, meta_critic, _ = theta_meta
classifier = load_model(mdir / "classifier.pt")
store = dz.store(preset, theta_meta)  # recorded again from theta_meta when it is not here (colalib.learn.dz)
cfg = selection.chosen_config(preset)  # stage 03's step rule, chosen on validation seeds
fast = FastCOLA(meta, store, cfg, meta_critic)
fast.precompute(preset.horizon, cache_dir=mdir / "cola_fast")
variants = {"g_c only": COLAAgent(fast, classifier, FixedBelief([1.0, 0.0])),
            "g_r only": COLAAgent(fast, classifier, FixedBelief([0.0, 1.0])),
            "none (meta)": PolicyAgent(meta)}
episodes, steps, seconds = [], [], {}
for mode in MODES:
    for name in VARIANTS:
        t0 = time.perf_counter()
        ep, st = evaluate(preset, mode, variants[name], seeds, keep_steps=True, desc=f"{name} {mode}")
        seconds[f"{name} {mode}"] = time.perf_counter() - t0
        episodes.append(ep.assign(mode=mode, variant=name))
        steps.append(st[["seed", "t", "speed", "reward"]].assign(mode=mode, variant=name))
        print(f"{mode:7s} {name:12s} speed {ep['mean_speed'].mean():.3f}  reward {ep['reward'].mean():8.1f}")
steps = pd.concat(steps, ignore_index=True)
results.write_csv(out / "episodes.csv", pd.concat(episodes, ignore_index=True))
results.write_csv(out / "speed_curves.csv", steps.groupby(["mode", "variant", "t"], sort=False)["speed"]
                  .agg(speed="mean", n="size").reset_index())

# %%
episodes = pd.read_csv(out / "episodes.csv")
curves = pd.read_csv(out / "speed_curves.csv")
summary = pd.DataFrame([{"mode": m, "variant": v, **stats.summarize(g["mean_speed"]),
                         "reward_mean": g["reward"].mean(), "crash_rate": g["collided"].mean()}
                        for (m, v), g in episodes.groupby(["mode", "variant"], sort=False)])
results.write_csv(out / "summary.csv", summary)
summary.round(3)

# %% [markdown]
# ## Fig. cloudy-speed and Fig. rain-speed
#
# Per-step mean speed over the episodes still running at t (episodes end early at a collision). Paired
# differences of the episode mean speeds (same seeds) test "g_c faster, g_r slower, in any weather".

# %%
fig_paths = stage.save_figure(plots.fig_speed(curves, "cloudy"), "fig_cloudy_speed")
fig_paths += stage.save_figure(plots.fig_speed(curves, "rainy"), "fig_rain_speed")
fig = plots.fig_speed(curves, "dynamic")
by = {(m, v): g.set_index("seed").loc[seeds, "mean_speed"].to_numpy()
      for (m, v), g in episodes.groupby(["mode", "variant"])}
pairs = (("g_c only", "g_r only"), ("g_c only", "none (meta)"), ("none (meta)", "g_r only"))
paired = pd.DataFrame([{"mode": m, "comparison": f"{a} - {b}", **stats.paired_difference(by[(m, a)], by[(m, b)])}
                       for m in MODES for a, b in pairs])
results.write_csv(out / "paired_speed_differences.csv", paired)
paired.round(3)

# %% [markdown]
# ## Fig. off-tra: the online episode and the time-aligned D_z segments at step t
#
# One COLA (Bayesian filter) episode on the first paired seed, with its frames kept; t is the latest step before
# any stored trajectory ends (inside the online episode), so as many segments as possible are time-aligned.
# Frames s_t, s_{t+K/2}, s_{t+K-1} of the online episode and of the first two stored trajectories of each mode;
# right: cumulative rewards with the window shaded.

# %%
# %%compute
_, trajs = evaluate(preset, "dynamic", COLAAgent(fast, classifier, BayesFilter()), seeds[:1], n_jobs=1,
                   keep_trajectories=True, desc="off-policy episode")
online = trajs[0]
T_on, K = len(online["actions"]), preset.cola_K
lengths = {m: np.array(store.lengths(m)) for m in DZ_MODES}
candidates = np.arange(max(T_on - K, 1))
alive = np.array([sum(int((lengths[m] > t).sum()) for m in DZ_MODES) for t in candidates])
t_sel = int(candidates[alive == alive.max()].max())  # the latest t before any stored trajectory ends
frame_t = np.array(sorted({t_sel, t_sel + K // 2, t_sel + K - 1}))
frame_t = frame_t[frame_t <= T_on]


def hwc(frames):
    return np.ascontiguousarray(np.asarray(frames).transpose(0, 2, 3, 1))


data = {"t": t_sel, "K": K, "frame_t": frame_t, "online_reward": online["rewards"],
        "online_frames": hwc(online["frames"][frame_t])}
for m in DZ_MODES:
    eps = [e for e in range(len(lengths[m])) if lengths[m][e] > frame_t.max()][:2]
    H = int(lengths[m].max())
    rew = np.full((len(lengths[m]), H), np.nan, np.float32)
    for e in range(len(lengths[m])):
        seg = store.segment(m, e, 0, int(lengths[m][e]))
        rew[e, :len(seg["rewards"])] = seg["rewards"]
    data[f"dz_{m}_reward"] = rew
    data[f"dz_{m}_frames"] = (np.stack([hwc(store.segment(m, e, 0, int(frame_t.max()) + 1)["obs"][frame_t, 3:])
                                        for e in eps]) if eps else np.zeros((0, len(frame_t), 84, 84, 3), np.uint8))
with results.atomic_path(out / "off_policy.npz") as tmp:
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **data)
print(f"t = {t_sel}: {alive.max() if alive.size else 0} stored trajectories running; online episode {T_on} steps")

# %%
with np.load(out / "off_policy.npz") as f:  # the figure is drawn from the result file
    fig = plots.fig_off_policy(dict(f))
fig_paths += stage.save_figure(fig, "fig_off_policy")

# %%
# %%compute
outputs = [*fig_paths, out / "episodes.csv", out / "speed_curves.csv", out / "summary.csv",
           out / "paired_speed_differences.csv", out / "off_policy.npz"]
stage.finish({
    "cola": vars(cfg), "variants": {"g_c only": [1.0, 0.0], "g_r only": [0.0, 1.0], "none (meta)": None},
    "seconds": seconds, "off_policy_t": t_sel}, seeds, outputs)

# %%
# NBVAL_CHECK_OUTPUT
for row in summary.itertuples():
    print(row.mode, row.variant, "speed", round(row.mean, 2))

# %%
# NBVAL_CHECK_OUTPUT
for row in paired.itertuples():
    print(row.mode, row.comparison, round(row.mean, 3), [round(row.ci_lo, 3), round(row.ci_hi, 3)])
