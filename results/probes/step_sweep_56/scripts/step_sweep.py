"""Does any COLA step move theta_meta's speed? An early probe on stage 03's validation stream (not evaluation seeds).

Run from a checkout holding a trained default theta_meta, classifier and the code it was trained with:
    PYTHONPATH=<checkout> <checkout>/.venv/bin/python step_sweep.py OUT.json [n_seeds]
Per step (step 0 = theta_meta itself): mean return, crash rate, mean speed, the mean per-step KL(adapted || meta),
and the paired speed and return difference to step 0 with 95 % bootstrap CIs (stats.paired_difference).
"""
import json
import sys
import time
import copy

import numpy as np

from colalib.adapt import selection
from colalib.adapt.baselines import COLAAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import COLAConfig, FastCOLA
from colalib.learn import dz, models
from colalib.learn.classifier import load_model
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_validation_seeds
from colalib.report import stats
from colalib.sim.rollout import evaluate

out_path, n = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 16
preset = get_preset("default")
t0 = time.time()
theta_meta = models.load_actor_critic(preset, "theta_meta")
meta, critic, _ = theta_meta
classifier = load_model(models.model_dir(preset) / "classifier.pt")
fast = FastCOLA(meta, dz.store(preset, theta_meta), COLAConfig(K=preset.cola_K), critic)
fast.precompute(preset.horizon, cache_dir=models.model_dir(preset) / "cola_fast")
seeds = cola_validation_seeds(preset, n)
# the largest steps first (the question is whether any step moves the speed), then the rest of stage 03's candidates
steps = [("fixed", 0.0), ("fixed", 10.0), ("trust_region", 0.05), ("fixed", 100.0), ("trust_region", 0.2),
         ("fixed", 1000.0), ("trust_region", 1.0)]
steps += [c for c in preset.cola_steps if c not in steps]
runs, rows = {}, []
for rule, size in steps:
    cand = copy.copy(fast)
    cand.cfg = selection.candidate_config(fast.cfg, rule, size)
    ep, st = evaluate(preset, "dynamic", COLAAgent(cand, classifier, BayesFilter()), seeds, keep_steps=True,
                      desc=cand.cfg.label())
    ep = ep.sort_values("seed")
    runs[(rule, size)] = ep
    kl = st.groupby("seed")["kl"].mean()
    row = {"rule": rule, "size": size, "label": cand.cfg.label(), "episodes": len(ep),
           "mean_return": float(ep["reward"].mean()), "crash_rate": float(ep["collided"].mean()),
           "mean_speed": float(ep["mean_speed"].mean()), "mean_kl": float(kl.mean()),
           "max_episode_kl": float(kl.max())}
    ref = runs[("fixed", 0.0)]
    for col, name in (("mean_speed", "speed"), ("reward", "return")):
        d = stats.paired_difference(ep[col].to_numpy(), ref[col].to_numpy())
        row[f"{name}_minus_step0"] = [float(d["mean"]), float(d["ci_lo"]), float(d["ci_hi"])]
    rows.append(row)
    print(json.dumps(row), flush=True)
results.write_json(out_path, {"rows": rows, "seeds": [int(s) for s in seeds], "stream": "cola_validation_seeds",
                              "preset": "default", "seconds": time.time() - t0})
