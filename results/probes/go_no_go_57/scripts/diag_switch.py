"""Probe (validation seeds only): when does the switch arm (theta_c under the cloudy label, theta_r under rain)
crash in dynamic weather, relative to the label's changes?"""
import json, sys
import numpy as np
sys.path.insert(0, "/work/scratch47/tools")
from temperature_probe import probe_seeds
from colalib.pipeline.config import get_preset
from colalib.learn import models
from colalib.adapt.baselines import SwitchAgent
from colalib.sim.rollout import evaluate

p = get_preset("default"); seeds = probe_seeds(p, 30)
c = models.load_actor_critic(p, "theta_c")[0]; r = models.load_actor_critic(p, "theta_r_orig")[0]
eps, steps = evaluate(p, "dynamic", SwitchAgent(c, r), seeds, n_jobs=1, keep_steps=True, desc="switch")
rows = []
for seed, g in steps.groupby("seed"):
    g = g.sort_values("t"); lab = g["label"].to_numpy(); sp = g["speed"].to_numpy()
    changes = np.flatnonzero(np.diff(lab) != 0) + 1
    row = {"seed": int(seed), "steps": len(g), "collided": bool(g["collided"].any()), "changes": len(changes),
           "c2r": int(((lab[changes - 1] == 0) & (lab[changes] == 1)).sum()) if len(changes) else 0}
    if row["collided"]:
        t = int(np.flatnonzero(g["collided"].to_numpy())[0]); prev = changes[changes <= t]
        row.update(t_crash=t, label_at_crash=int(lab[t]), since_change=int(t - prev[-1]) if len(prev) else None,
                   speed_at_change=float(sp[prev[-1] - 1]) if len(prev) else None, speed_at_crash=float(sp[t]),
                   out_of_lane=bool(g["out_of_lane"].to_numpy()[:t + 1].any()))
    rows.append(row); print(row, flush=True)
json.dump(rows, open("/work/probes/diag_switch.json", "w"))
