# %% [markdown]
# # 08 — The claims across training seeds
#
# The whole pipeline at root seeds 0, 1 and 2 (`PRESET`, `PRESET-seed1`, `PRESET-seed2`: each its own results folder,
# every seed derived from its root; `colalib.pipeline.stages.STUDY_SEEDS`; smoke runs its one seed). For every claim:
# each run's own verdict and CI (its stage 07), the verdict on the pooled paired episodes of all runs, and how many
# runs agree; and the paper's tables with the mean over the runs and their spread (`colalib.report.seed_study`).
# `paper_figures/claims.md` is this stage's.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import pandas as pd
from IPython.display import Markdown, display

from colalib.pipeline import notebook, results
from colalib.pipeline.config import get_preset
from colalib.report import seed_study, tables

stage = notebook.open_stage(PRESET, "08_seed_study", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
presets = seed_study.study_presets(PRESET)
print("runs:", ", ".join(f"{p} (root seed {get_preset(p).seed})" for p in presets))

# %% [markdown]
# ## Claims per training seed and pooled

# %%
# %%compute
by_seed = seed_study.claims_by_seed(presets)
results.write_csv(out / "claims_by_seed.csv", by_seed)
claims_md = results.figure_dir(PRESET) / "claims.md"
results.write_bytes(claims_md, seed_study.to_markdown(by_seed, presets).encode())
tab_paths = []
for stem, table in seed_study.seed_tables(presets).items():
    results.write_csv(out / f"{stem}_seeds.csv", table)
    tab_paths += tables.save_table(table, f"{stem}_seeds", PRESET)

# %%
by_seed = pd.read_csv(out / "claims_by_seed.csv")
display(Markdown(tables.to_markdown(by_seed)))
for stem in ("tab_episodic", "tab_k_tradeoff", "tab_speed"):
    display(Markdown(f"**{stem}** (mean over the runs ± sd over the runs)\n\n"
                     + tables.to_markdown(pd.read_csv(out / f"{stem}_seeds.csv"))))

# %%
# %%compute
outputs = [out / "claims_by_seed.csv", claims_md, *tab_paths,
           *(out / f"{s}_seeds.csv" for s in ("tab_episodic", "tab_k_tradeoff", "tab_speed"))]
stage.finish({"runs": presets, "root_seeds": [get_preset(p).seed for p in presets]},
             [get_preset(p).seed for p in presets], outputs)

# %%
# NBVAL_CHECK_OUTPUT
for _, row in by_seed.iterrows():
    print(row["claim"], "->", row["pooled verdict"], "|", row["agree"], "runs agree")
