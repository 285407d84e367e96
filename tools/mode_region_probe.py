"""Does knowing the mode label tell a driver how to drive in every weather W(t) visits? A probe on validation seeds.

    python tools/mode_region_probe.py [--preset default] [--seeds 30] [--learned theta_c theta_r] [--switch]

The label of z (``colalib.sim.weather.label``: the nearer of z_c, z_r) splits the weathers of W(t) into two regions,
and the grip (``DynamicWeatherDriving.grip``, from ``weather.wetness``) varies inside each. This probe drives, on
``--seeds`` seeds of the validation stream after those stage 01 chooses snapshots on
(``temperature_probe.probe_seeds``), in each stationary weather z(W, d) on a grid of the schedule's W and both
puddle lags d (exactly the weathers W(t) visits):

- the privileged cloudy and rain experts (``colalib.sim.experts``, stage 00's choice; they read the simulator);
- with ``--learned``, the named camera policies of ``results/<preset>/models/`` (e.g. theta_c, theta_r);

and in dynamic weather the *expert switch* (the cloudy expert under the cloudy label, the rain expert under the
rainy label: what perfect label knowledge buys with privileged drivers) beside the aware and mode-agnostic experts;
with ``--switch`` also the learned switch arm (theta_c / theta_r by label) with, per crash, the weather z at the
crash, its label and its distance from its own mode, and the steps since the last label change.

Writes ``results/probes/mode_region_<preset>.json`` (per cell the mean return, crash rate and speed; the crash
records; provenance) after each weather; a probe run again with the same preset, seeds and models goes on from it
(``resumed``), so a stopped probe keeps what it measured.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
W_GRID = (-150.0, -90.0, -70.0, -60.0, -50.0, -30.0, 0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 100.0)
"""W values of the stationary grid: the clear end, both sides of the label boundary for either lag, the rain end."""


def grid(world: str) -> list[dict]:
    """The distinct weathers of the grid, with label and wetness (the ``world``'s model)."""
    from colalib.pipeline.config import WORLDS
    from colalib.sim import weather

    out, seen = [], set()
    for d in (-10.0, 90.0):
        for w in W_GRID:
            z = weather.z_of(w, d)
            if tuple(z) in seen:
                continue
            seen.add(tuple(z))
            out.append({"W": w, "d": d, "z": z.tolist(), "label": int(weather.label(z)),
                        "wetness": float(weather.wetness(z, WORLDS[world].wetness))})
    return out


def crash_records(steps, world: str) -> list[dict]:
    """Per crashed episode of a ``keep_steps`` table: when, in what weather (wetness by the ``world``'s model) and
    under which label it crashed."""
    from colalib.pipeline.config import WORLDS
    from colalib.sim import weather

    rows = []
    for seed, g in steps.groupby("seed"):
        g = g.sort_values("t")
        hit = np.flatnonzero(g["collided"].to_numpy())
        if not len(hit):
            continue
        t, lab = int(hit[0]), g["label"].to_numpy()
        z = g[["clouds", "rain", "puddles"]].to_numpy(dtype=float)[t]
        changes = np.flatnonzero(np.diff(lab) != 0) + 1
        prev = changes[changes <= t]
        mode = weather.Z_RAINY if lab[t] else weather.Z_CLOUDY
        rows.append({"seed": int(seed), "t": t, "label": int(lab[t]), "z": z.tolist(),
                     "wetness": float(weather.wetness(z, WORLDS[world].wetness)),
                     "distance_to_own_mode": float(np.linalg.norm(z - mode)),
                     "steps_since_label_change": int(t - prev[-1]) if len(prev) else None,
                     "speed": float(g["speed"].to_numpy()[t])})
    return rows


def resumed(path: Path, preset, args) -> tuple[list[dict], dict]:
    """The cells and crash records of an earlier run of the same probe (preset, seeds and learned models) at
    ``path``, which this run goes on from; empty when there is none."""
    if not path.exists():
        return [], {}
    kept = json.loads(path.read_text())
    same = {k: kept["provenance"]["params"].get(k) for k in ("preset", "seeds", "learned")}
    if same != {"preset": preset.name, "seeds": args.seeds, "learned": list(args.learned)}:
        raise SystemExit(f"{path} holds another probe ({same}); pass another --out or remove it")
    return kept["cells"], kept["crashes"]


def write(path: Path, preset, args, out: dict, t0: float) -> None:
    from colalib.pipeline import results

    params = {**vars(args), "out": str(args.out)}
    path.parent.mkdir(parents=True, exist_ok=True)
    results.write_json(path, {**out, "provenance": results.provenance(preset, params, out["probe_seeds"],
                                                                      time.perf_counter() - t0)})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--learned", nargs="*", default=[])
    p.add_argument("--switch", action="store_true", help="also the learned switch arm (theta_c / theta_r by label)")
    p.add_argument("--grid", action=argparse.BooleanOptionalAction, default=True,
                   help="the stationary weathers of W(t)'s path (--no-grid: dynamic weather only)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    args = p.parse_args(argv)

    import pandas as pd

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from temperature_probe import probe_seeds

    from colalib.adapt.baselines import SwitchAgent
    from colalib.learn import models
    from colalib.learn.lockstep import evaluate_policy
    from colalib.pipeline.config import get_preset
    from colalib.sim.experts import driver
    from colalib.sim.rollout import evaluate
    from colalib.sim.switch import LabelSwitch

    t0 = time.perf_counter()
    preset = get_preset(args.preset)
    seeds = probe_seeds(preset, args.seeds)
    experts = models.experts(preset)
    learned = {n: models.load_actor_critic(preset, n)[0] for n in args.learned}
    path = args.out / f"mode_region_{preset.name}.json"
    cells, crashes = resumed(path, preset, args)
    done = {(c["policy"], json.dumps(c["z"])) for c in cells}

    def todo(name, row) -> bool:
        return (name, json.dumps(row["z"])) not in done

    def record(name, weather_row, df):
        cells.append({"policy": name, **weather_row, "episodes": len(df), "mean_return": float(df["reward"].mean()),
                      "crash_rate": float(df["collided"].mean()), "mean_speed": float(df["mean_speed"].mean())})
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in cells[-1].items()}, flush=True)

    dynamic = {"W": None, "d": None, "z": "dynamic", "label": None, "wetness": None}
    switch = LabelSwitch(driver(experts["cloudy"]), driver(experts["rainy"]))
    for name, agent in (("expert_switch", switch), ("expert_aware", driver(experts["aware"])),
                        ("expert_agnostic", driver(experts["agnostic"]))):
        if not todo(name, dynamic):
            continue
        eps, steps = evaluate(preset, "dynamic", agent, seeds, n_jobs=args.jobs, observe=False, keep_steps=True,
                              desc=name)
        record(name, dynamic, eps)
        crashes[name] = crash_records(steps, preset.world)
    if args.switch and todo("switch", dynamic):
        agent = SwitchAgent(learned["theta_c"], learned["theta_r"])
        eps, steps = evaluate(preset, "dynamic", agent, seeds, n_jobs=args.jobs, keep_steps=True, desc="switch")
        record("switch", dynamic, eps)
        crashes["switch"] = crash_records(steps, preset.world)
    for row in grid(preset.world) if args.grid else []:
        z = tuple(float(v) for v in row["z"])  # hashable: the workers cache their env by (preset, mode, ...)
        for role in ("cloudy", "rainy"):
            if todo(f"expert_{role}", row):
                record(f"expert_{role}", row, evaluate(preset, z, driver(experts[role]), seeds, n_jobs=args.jobs,
                                                       observe=False, desc=f"expert_{role} {row['z']}")[0])
        for name, actor in learned.items():
            if todo(name, row):
                record(name, row, evaluate_policy(preset, z, actor, seeds, n_jobs=args.jobs, desc=f"{name} {row['z']}"))
        write(path, preset, args, {"experts": experts, "cells": cells, "crashes": crashes, "probe_seeds": seeds}, t0)
    write(path, preset, args, {"experts": experts, "cells": cells, "crashes": crashes, "probe_seeds": seeds}, t0)
    print(pd.DataFrame(cells).drop(columns=["d"]).round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
