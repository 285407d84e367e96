"""Do the specialists from their modes' experts differ, and is there headroom over theta_meta? A probe on validation
seeds.

    python tools/headroom_probe.py [--preset default] [--seeds 30] [--models theta_c theta_r theta_meta]
                                   [--start theta_r=warmstart] [--reuse theta_meta]

Trains (or loads: the same files and keys as stage 01, under ``results/<preset>/models/``) the named RL models from
their warm starts (``colalib.learn.models.WARM_STARTS``), then drives them, the switch arm (theta_c while the true
label is cloudy, theta_r while rainy) and the privileged mode experts on ``--seeds`` seeds of the validation stream
after those stage 01 chooses snapshots on (``temperature_probe.probe_seeds``: disjoint from every evaluation stream),
and states the headroom issue's bars there: theta_c in cloudy and theta_r in rain against their own experts
(``competence.competence_table``), theta_c against theta_r in rain (crash rate and speed), and, with theta_meta,
the headroom table (``headroom.headroom_table``: switch - meta in dynamic weather). The results are written after
the specialists and again after theta_meta, so a probe stopped in between keeps its first half.

``--start NAME=FILE`` starts NAME's RL run from the model file ``FILE.pt`` of the models folder (e.g. a warm start
made by an earlier commit whose configuration is the same) instead of its own warm start; ``--reuse NAME`` drives
NAME's file as it is, untrained (e.g. a model whose training the probed change does not touch). Both are recorded in
the output's parameters.

Writes ``results/probes/headroom_<preset>.json`` (per cell the mean return, crash rate and speed, the competence
rows, the headroom rows, the RL models' snapshot choice and seconds, with provenance).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--models", nargs="+", default=["theta_c", "theta_r", "theta_meta"])
    p.add_argument("--start", nargs="*", default=[], metavar="NAME=FILE",
                   help="start NAME's RL from models/FILE.pt instead of its own warm start")
    p.add_argument("--reuse", nargs="*", default=[], metavar="NAME", help="drive models/NAME.pt untrained")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    args = p.parse_args(argv)

    import pandas as pd

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from temperature_probe import probe_seeds

    from colalib.adapt.baselines import SwitchAgent
    from colalib.learn import models
    from colalib.learn.lockstep import evaluate_policy
    from colalib.learn.modelfile import load
    from colalib.pipeline import results
    from colalib.pipeline.config import get_preset
    from colalib.report import competence, headroom, stats
    from colalib.sim.experts import driver
    from colalib.sim.rollout import evaluate

    starts = dict(s.split("=", 1) for s in args.start)
    if bad := [n for n in [*starts, *args.reuse] if n not in args.models]:
        raise SystemExit(f"--start / --reuse name models not probed: {bad}; add them to --models {args.models}")
    t0 = time.perf_counter()
    preset = get_preset(args.preset)
    seeds = probe_seeds(preset, args.seeds)
    experts = models.experts(preset)
    episodes, trained, record = [], {}, {}
    path = args.out / f"headroom_{preset.name}.json"

    def drive(name, mode, agent=None):
        if agent is None:
            df = evaluate_policy(preset, mode, trained[name][0], seeds, n_jobs=args.jobs, desc=f"{name} {mode}")
        else:  # the experts read the simulator, not the camera
            df = evaluate(preset, mode, agent, seeds, n_jobs=args.jobs, observe=not name.startswith("expert_"),
                          desc=f"{name} {mode}")[0]
        episodes.append(df.assign(policy=name, mode=mode))

    def write():
        ep = pd.concat(episodes, ignore_index=True)
        cells = [{"policy": pol, "mode": m, "episodes": len(g), "mean_return": float(g["reward"].mean()),
                  "crash_rate": float(g["collided"].mean()), "mean_speed": float(g["mean_speed"].mean())}
                 for (pol, m), g in ep.groupby(["policy", "mode"], sort=False)]
        comp, room = competence.competence_table(ep, seeds), headroom.headroom_table(ep, seeds)
        rain = ep[ep["mode"] == "rainy"].set_index(["policy", "seed"]).sort_index()
        extra = {}
        if {"theta_c", "theta_r"} <= set(rain.index.get_level_values(0)):
            for col in ("collided", "mean_speed"):
                d = stats.paired_difference(rain.loc["theta_c"].loc[seeds, col].to_numpy(dtype=float),
                                            rain.loc["theta_r"].loc[seeds, col].to_numpy(dtype=float))
                extra[f"rain: theta_c - theta_r, {col}"] = d
        out = {"experts": experts, "cells": cells, "competence": comp.to_dict("records"),
               "headroom": room.to_dict("records"), "rain_differences": extra, "models": record,
               "probe_seeds": seeds}
        args.out.mkdir(parents=True, exist_ok=True)
        params = {**vars(args), "out": str(args.out)}
        results.write_json(path, {**out, "provenance": results.provenance(preset, params, seeds,
                                                                          time.perf_counter() - t0)})
        print(pd.DataFrame(cells).round(3).to_string(index=False))
        if len(comp):
            print(comp[["policy", "mode", "crash_rate", "mean_reward", "reference", "ratio", "passed"]].round(3)
                  .to_string(index=False))
        if len(room):
            print(room.round(2).to_string(index=False))
        for k, d in extra.items():
            print(k, round(d["mean"], 3), [round(d["ci_lo"], 3), round(d["ci_hi"], 3)])

    for role in ("cloudy", "rainy"):
        for mode in ("cloudy", "rainy"):
            drive(f"expert_{role}", mode, driver(experts[role]))
    for phase in (["theta_c", "theta_r"], ["theta_meta"]):
        names = [n for n in phase if n in args.models]
        if not names:
            continue
        for n in names:
            if n in args.reuse:
                trained[n] = models.load_actor_critic(preset, n)
            elif n in starts:
                actor, critic, info = models.load_actor_critic(preset, starts[n])
                key = load(models.model_dir(preset) / f"{starts[n]}.pt")["key"]
                start = (actor, critic, {**info, "key": key})
                trained.update(models.train_models(preset, [(n, "aligned")], init=start))
        trained.update(models.train_models(preset, [(n, "aligned") for n in names if n not in trained]))
        for n in names:
            info = trained[n][2]
            record[n] = {k: info.get(k) for k in ("key", "seconds", "snapshot", "snapshot_steps")}
            for mode in ({"theta_meta": ("cloudy", "rainy", "dynamic")}.get(n, ("cloudy", "rainy"))):
                drive(n, mode)
        if "theta_meta" in names and {"theta_c", "theta_r"} <= set(trained):
            drive("switch", "dynamic", SwitchAgent(trained["theta_c"][0], trained["theta_r"][0]))
            for role in ("aware", "agnostic"):
                drive(f"expert_{role}", "dynamic", driver(experts[role]))
        write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
