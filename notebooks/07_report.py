# %% [markdown]
# # 07 — Report: Fig. network, an episode video, and the claims table
#
# Three things that read the other stages' outputs: the actor/critic structure traced from `colalib.nets`
# (`paper_figures/fig_network`); one dynamic-weather COLA episode as a video with the belief, the adaptation step
# size and the speed beside the camera; and this run's claims table (`claims.csv`), each of the paper's claims tested
# on the result files of stages 01 to 06 (`colalib.report.claims`); stage 08 puts the runs of the training-seed study
# side by side and pooled in `paper_figures/claims.md`.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%

import pandas as pd
from IPython.display import Image, Markdown, display

from colalib.adapt import selection
from colalib.adapt.baselines import COLAAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import FastCOLA
from colalib.learn import dz, models
from colalib.learn.classifier import load_model
from colalib.learn.nets import Actor
from colalib.pipeline import notebook, results
from colalib.pipeline.seeding import cola_seeds
from colalib.report import claims, video
from colalib.report.diagrams import fig_network, layer_table
from colalib.sim.drivers import find_switching_seed
from colalib.sim.env import make_env
from colalib.sim.rollout import run_episode

stage = notebook.open_stage(PRESET, "07_report", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse

# %% [markdown]
# ## Fig. network

# %%
fig_paths = stage.save_figure(fig_network(), "fig_network")
layer_table(Actor())

# %% [markdown]
# ## A dynamic-weather COLA episode
#
# The first episode seed whose label changes within the video's horizon (`preset.video_steps`; if none does,
# the first evaluation seed); COLA as in
# notebook 03 (fast path, Bayesian filter, K from the preset, the step rule stage 03 chose), its store precomputed
# for that horizon.

# %%
# %%compute
mdir = models.model_dir(preset)
theta_meta = models.load_actor_critic(preset, "theta_meta")
meta, meta_critic, _ = theta_meta
classifier = load_model(mdir / "classifier.pt")
fast = FastCOLA(meta, dz.store(preset, theta_meta), selection.chosen_config(preset), meta_critic)
fast.precompute(preset.video_steps)
env = make_env(preset, "dynamic", horizon=preset.video_steps)
try:
    video_seed = find_switching_seed(env, preset.seed)
except RuntimeError:  # a horizon too short for any label change (smoke): the first evaluation seed
    video_seed = cola_seeds(preset)[0]
summary, traj, records = run_episode(env, COLAAgent(fast, classifier, BayesFilter()), video_seed,
                                     keep_trajectory=True, keep_steps=True)
results.write_csv(out / "video_steps.csv", pd.DataFrame(records))
video.write_gif(video.render_frames(traj["frames"], pd.read_csv(out / "video_steps.csv"), every=2),
                out / "cola_episode.gif")
print(f"seed {video_seed}: {summary['steps']} steps, reward {summary['reward']:.1f}, "
      f"collided {summary['collided']}; {(out / 'cola_episode.gif').stat().st_size / 1e6:.1f} MB")

# %%
Image(filename=str(out / "cola_episode.gif"))

# %% [markdown]
# ## Claims
#
# Each row: the paper's claim and number, ours with a 95 % CI from the result files, the test, and the verdict.

# %%
table = claims.claims(PRESET)
results.write_csv(out / "claims.csv", table)
display(Markdown(claims.to_markdown(table)))

# %%
# %%compute
outputs = [*fig_paths, out / "video_steps.csv", out / "cola_episode.gif", out / "claims.csv"]
stage.finish({
    "video": {"seed": video_seed, "steps": summary["steps"], "every": 2}}, [video_seed], outputs)

# %%
# NBVAL_CHECK_OUTPUT
for row in table.itertuples():
    print(row.claim, "->", row.verdict)
