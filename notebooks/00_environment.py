# %% [markdown]
# # 00 — The dynamic-weather driving environment
#
# The paper's hidden-mode MDP (Sec. 2, Appendix "Experiment Setup") in highway-env: lane keeping with traffic on a
# two-lane circuit, a hood camera, and weather z = [clouds, rain, puddles] that follows the paper's W(t) and
# changes what the camera sees. This notebook draws the schedule, the paper's Fig. 2 (`paper_figures/fig_image_input`),
# an episode GIF, checks that the hidden mode matters for control, and measures the premise with privileged experts.
#
# Sizes come from the preset (`colalib.config`); run with `papermill -p PRESET default` or `make figures`.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import json

import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from colalib.pipeline import notebook, results
from colalib.report import plots, stats
from colalib.report.premise import premise_bars, premise_table
from colalib.sim import weather
from colalib.sim.drivers import FAST_MPS, SLOW_MPS, LaneFollower, find_switching_seed, mode_check, record_episode
from colalib.sim.env import DT, make_env
from colalib.sim.experts import chosen_experts, premise, premise_seeds, validation_seeds
from colalib.sim.weather import MODES

stage = notebook.open_stage(PRESET, "00_environment", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
preset

# %% [markdown]
# ## The weather schedule
#
# z(t) from W(t) for four values of W(0) over one horizon (interval dT from the preset). Shaded: the label is rainy
# (z closer to CARLA's MidRainyNoon than to CloudyNoon).

# %%
t = np.arange(preset.horizon + 1) * DT
w0s = (-150.0, -60.0, 30.0, 100.0)
z_by_w0 = {w0: weather.mode_at(t, w0, preset.delta_t) for w0 in w0s}
fig = plots.fig_schedule(t, z_by_w0, {w0: weather.label(z) for w0, z in z_by_w0.items()})

# %% [markdown]
# ## Fig. 2: the camera through one dynamic-weather episode
#
# The first episode seed (of the preset's stream) whose label changes within the horizon, driven by the slow scripted
# lane follower. Frames are the 80x80 images the policies see (one half of the 6x84x84 observation).

# %%
# %%compute
env = make_env(preset, "dynamic", render_mode="rgb_array", render_size=96)
fig_seed = find_switching_seed(env, preset.seed)
infos, frames, views = record_episode(env, LaneFollower(SLOW_MPS), fig_seed, preset.horizon, render=True)
z_all = np.array([i["z"] for i in infos])
t_all = np.array([i["time_s"] for i in infos])
labels = np.array([i["label"] for i in infos])
pick = np.linspace(0, len(frames) - 1, preset.fig_frames).round().astype(int)
fig = plots.fig_image_input([frames[i] for i in pick], z_all[pick], t_all[pick], labels[pick], z_all, t_all)
fig_paths = stage.save_figure(fig, "fig_image_input")
trajectory = pd.DataFrame({
    "t": [i["t"] for i in infos], "time_s": t_all, "clouds": z_all[:, 0], "rain": z_all[:, 1],
    "puddles": z_all[:, 2], "label": labels, "speed": [i["speed"] for i in infos],
    "lateral": [i["lateral"] for i in infos], "out_of_lane": [i["out_of_lane"] for i in infos],
})
results.write_csv(out / "z_trajectory.csv", trajectory)
print(f"seed {fig_seed}: W(0) = {infos[0]['w0']:.1f}, {len(infos) - 1} steps, "
      f"label changes {int(np.abs(np.diff(labels)).sum())} times")

# %%
trajectory = pd.read_csv(out / "z_trajectory.csv")
labels = trajectory["label"].to_numpy()
if REUSE:
    display(Image(filename=str(results.figure_dir(PRESET) / "fig_image_input.png")))

# %% [markdown]
# ## The episode as a GIF (96x96 render of the same camera, every third frame)

# %%
# %%compute
import imageio.v2 as imageio

with results.atomic_path(out / "episode.gif") as tmp:
    imageio.mimsave(tmp, views[: preset.video_steps : 3], format="GIF", duration=0.15, loop=0)

# %%
Image(filename=str(out / "episode.gif"))

# %% [markdown]
# ## Does the hidden mode matter for control?
#
# Two scripted lane followers with privileged state: *fast* keeps a good cloudy-weather speed, *slow* drives at a
# speed that is safe on a wet road. Both see the same episode seeds (same start, same traffic) in each weather.
# In the rain, lower grip (the road is fully wet at MidRainyNoon) makes the fast driver under-steer out of bends.

# %%
# %%compute
episodes = mode_check(preset)
episodes["driver"] = np.where(episodes["driver_speed_mps"] == FAST_MPS, f"fast ({FAST_MPS:.0f} m/s)",
                              f"slow ({SLOW_MPS:.0f} m/s)")
results.write_csv(out / "mode_check.csv", episodes)

# %%
episodes = pd.read_csv(out / "mode_check.csv")
summary = pd.DataFrame([
    {"mode": m, "driver": d, **stats.summarize(g["reward"]), "mean_speed": g["mean_speed"].mean(),
     "crash_rate": g["collided"].mean()}
    for (m, d), g in episodes.groupby(["mode", "driver"], sort=False)
])
results.write_csv(out / "mode_check_summary.csv", summary)
fig = plots.fig_mode_check(summary)
stage.save_png(fig, out / "mode_check.png", dpi=150)
summary.round(2)


# %%
def paired(mode):
    g = episodes[episodes["mode"] == mode].sort_values("seed")
    fast = g[g["driver_speed_mps"] == FAST_MPS]["reward"].to_numpy()
    slow = g[g["driver_speed_mps"] == SLOW_MPS]["reward"].to_numpy()
    return stats.paired_difference(fast, slow)

diff = {m: paired(m) for m in MODES}
rain, cloud = diff["rainy"], diff["cloudy"]
matters = rain["ci_hi"] < 0 and cloud["mean"] > rain["ci_hi"]
display(Markdown(
    f"Paired reward difference fast - slow: cloudy {cloud['mean']:.1f} "
    f"(95 % CI [{cloud['ci_lo']:.1f}, {cloud['ci_hi']:.1f}]), "
    f"rainy {rain['mean']:.1f} (95 % CI [{rain['ci_lo']:.1f}, {rain['ci_hi']:.1f}]), {rain['n']} seeds. "
    + ("**The mode matters:** holding the cloudy-weather speed in the rain is measurably worse than slowing down."
       if matters else "**Not shown at this preset:** the CIs do not separate fast from slow in the rain.")
))

# %% [markdown]
# ## The premise: the hidden mode changes how best to drive
#
# Privileged scripted drivers only (`colalib.sim.experts`): for each weather the best setting of one small family
# (target speed x curve limit) on validation seeds, the mode-aware expert whose curve limit follows the road's true
# grip mu(z(t)), and the best single rule for every weather (mode-agnostic). Then each of them drives in each weather
# on the same premise seeds, and in dynamic weather the switch of the cloudy and the rain expert by the true label.
# The bars are the world issue's: the cloudy expert crashes in rain, the rain expert is slow in cloudy weather, the
# mode-aware expert beats the best single rule in dynamic weather; and the switch by the paper's label beats it too
# (the label is worth knowing, so the specialists' switch of stage 01 has something to gain).

# %%
# %%compute
# The choice is kept beside the models (results/<preset>/models/experts.json): stage 01 distils these experts.
experts, expert_validation = chosen_experts(preset, results.results_dir(preset.name, "models"))
results.write_csv(out / "expert_validation.csv", expert_validation)
p_seeds = premise_seeds(preset, preset.premise_episodes)
premise_episodes = premise(preset, experts, p_seeds)
results.write_csv(out / "premise_episodes.csv", premise_episodes)

# %%
expert_validation = pd.read_csv(out / "expert_validation.csv")
premise_episodes = pd.read_csv(out / "premise_episodes.csv")
table, bars = premise_table(premise_episodes), premise_bars(premise_episodes)
results.write_csv(out / "premise.csv", table)
results.write_csv(out / "premise_bars.csv", bars)
stage.save_png(plots.fig_premise(table), out / "premise.png", dpi=150)
display(expert_validation[expert_validation["chosen"]][["role", "weather", "setting", "mean_return"]])
display(table.round(2))
bars.round(3)

# %%
# %%compute
outputs = [*fig_paths, out / "z_trajectory.csv", out / "episode.gif", out / "mode_check.csv",
           out / "mode_check_summary.csv", out / "mode_check.png", out / "expert_validation.csv",
           out / "premise_episodes.csv", out / "premise.csv", out / "premise_bars.csv", out / "premise.png"]
seeds = [fig_seed, *sorted(set(episodes["seed"])), *p_seeds]
stage.finish({"fig_driver_mps": SLOW_MPS, "fast_mps": FAST_MPS, "slow_mps": SLOW_MPS, "w0s": w0s,
             "fig_seed": fig_seed, "fig_w0": infos[0]["w0"], "world": preset.world, "experts": experts,
             "expert_validation_seeds": validation_seeds(preset), "premise_seeds": p_seeds},
             seeds, outputs)

# %%
# NBVAL_CHECK_OUTPUT
manifest = json.loads((out / "manifest.json").read_text())
print("fig seed", manifest["params"]["fig_seed"], "w0", round(manifest["params"]["fig_w0"], 2),
      "steps", len(trajectory) - 1)
print("label changes", int(np.abs(np.diff(labels)).sum()))
for row in summary.itertuples():
    print(row.mode, row.driver, "reward", round(row.mean, 1), "speed", round(row.mean_speed, 2))
print("mode matters", bool(matters))
for row in bars.itertuples():
    print(row.comparison, round(row.value, 3), "met" if row.met else "not met")
