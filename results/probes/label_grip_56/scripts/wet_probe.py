"""Ad-hoc probe (session 49): privileged drivers in a world whose grip follows the label side (World.wetness="mode")
against the current world ("rain"); probe seeds of the validation stream (temperature_probe.probe_seeds)."""
import dataclasses, json, sys, time
from pathlib import Path
import numpy as np

if __name__ == "__main__":
    root = Path(sys.argv[1]); world = sys.argv[2]; out = Path(sys.argv[3]); cells_kind = sys.argv[4]
    sys.path.insert(0, str(root / "tools"))
    from temperature_probe import probe_seeds
    from colalib.learn import models
    from colalib.pipeline.config import get_preset
    from colalib.sim import weather
    from colalib.sim.experts import driver
    from colalib.sim.rollout import evaluate
    from colalib.sim.switch import LabelSwitch
    from colalib.pipeline.config import WORLDS
    base = get_preset("default")
    experts = json.loads(Path("/work/scratch48b/results/default/models/experts.json").read_text())["experts"]
    preset = dataclasses.replace(base, world=world)
    seeds = probe_seeds(base, 30)
    fast = {"target_speed": 20.0, "curve_accel": experts["cloudy"]["curve_accel"]}
    drivers = {"cloudy": driver(experts["cloudy"]), "rainy": driver(experts["rainy"]),
               "aware": driver(experts["aware"]), "agnostic": driver(experts["agnostic"]),
               "cloudy_fast20": driver(fast)}
    rows = json.loads(out.read_text()) if out.exists() else []
    done = {(r["policy"], str(r["z"])) for r in rows}
    t0 = time.time()
    def rec(name, z, W, d, df):
        r = {"world": world, "policy": name, "z": z, "W": W, "d": d,
             "label": None if z == "dynamic" else int(weather.label(z)),
             "wetness": None if z == "dynamic" else weather.wetness(z, WORLDS[world].wetness),
             "episodes": len(df), "mean_return": float(df["reward"].mean()), "crash_rate": float(df["collided"].mean()),
             "mean_speed": float(df["mean_speed"].mean()), "returns": df["reward"].round(4).tolist(),
             "seeds": df["seed"].tolist() if "seed" in df else None}
        rows.append(r); out.write_text(json.dumps(rows))
        print({k: v for k, v in r.items() if k not in ("returns", "seeds")}, flush=True)
    if cells_kind == "full":
        dyn = {"switch": LabelSwitch(driver(experts["cloudy"]), driver(experts["rainy"])), **drivers}
        for name, ag in dyn.items():
            if (name, "dynamic") in done: continue
            rec(name, "dynamic", None, None, evaluate(preset, "dynamic", ag, seeds, n_jobs=2, observe=False, desc=name)[0])
        grid = [(w, -10.0) for w in (20, 24, 27, 30, 35, 40, 45)] + [(w, 90.0) for w in (-62, -57, -50, -40)]
        names = ("cloudy", "rainy")
    else:
        grid = [(w, -10.0) for w in (24, 27)] + [(-57, 90.0)]
        names = ("cloudy",)
    for w, d in grid:
        z = tuple(float(v) for v in np.array([np.clip(w + 40, 0, 90), np.clip(w, 0, 80), np.clip(w + d, 0, 75)]))
        for name in names:
            if (name, str(list(z))) in done: continue
            rec(name, list(z), w, d, evaluate(preset, z, drivers[name], seeds, n_jobs=2, observe=False, desc=f"{name} {z}")[0])
    print("wall", time.time() - t0)
