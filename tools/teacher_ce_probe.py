"""Does the privileged teacher's cross-entropy during RL remove a specialist's crashes? A probe on validation seeds.

    python tools/teacher_ce_probe.py [--preset default-seed1] [--model theta_c] [--coef 0.5] [--states following]
                                     [--seeds 60]

Stage 01 trains every RL model with ``models.TEACHER_COEF`` (0: off). This probe trains one model as stage 01 does
(``models.a2c_config``: the same seeds, budget and kickstarting, from the preset's shipped warm start) but with
``teacher_coef = --coef``: the scripted teacher labels every visited state and the actor's loss adds the
cross-entropy to its label on the states ``--states`` selects (``colalib.learn.kickstart.TEACHER_STATES``: the
car-following states, those of them in which the teacher brakes, or all; ``teacher_term``). Its snapshot is
chosen as stage 01 chooses (``models.choose_snapshot``, the validation seeds), then the kept policy, the shipped
model and the best privileged driver of the model's weather (stage 01's reference: 14 m/s in cloudy, 8 m/s in rain)
are evaluated on ``--seeds`` seeds of the validation stream after those (``temperature_probe.probe_seeds``, disjoint
from every evaluation stream). The training checkpoint (``--checkpoint``, default under ``results/probes/``, not
committed) lets a stopped probe resume, and a finished one re-summarise, without training again.

Writes ``results/probes/teacher_ce_<preset>_<model>_<coef>.json``: the snapshot validation rows, per policy the mean
return, crashes and mean speed on the probe seeds, the paired differences probe model - shipped model and probe
model - 0.9 x driver (the competence bar's margin, ``competence.DRIVER_RATIO``) with 95 % bootstrap CIs (10,000
resamples), and provenance.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default-seed1")
    p.add_argument("--model", default="theta_c", choices=["theta_c", "theta_r"])
    p.add_argument("--coef", type=float, default=0.5)
    p.add_argument("--states", default="following", help="A2CConfig.teacher_states: following, braking or all")
    p.add_argument("--seeds", type=int, default=60)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--checkpoint", type=Path, default=None)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    args = p.parse_args(argv)
    if not args.coef > 0:
        raise SystemExit(f"--coef must be > 0 (0 is stage 01's own model), got {args.coef}")

    import numpy as np
    import torch

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from temperature_probe import probe_seeds

    from colalib.learn import a2c, models
    from colalib.learn.lockstep import evaluate_policy
    from colalib.learn.nets import Actor
    from colalib.pipeline import results
    from colalib.pipeline.config import get_preset
    from colalib.report import stats
    from colalib.report.competence import EXPERT_RATIO as DRIVER_RATIO
    from colalib.sim.drivers import FAST_MPS, SLOW_MPS, LaneFollower
    from colalib.sim.rollout import evaluate

    torch.set_num_threads(1)
    preset, mode = get_preset(args.preset), models.RL_MODELS[args.model]  # its competence bar's weather
    where = "" if args.states == "following" else f"_{args.states}"  # the first probes' names stay
    stem = f"teacher_ce_{preset.name}_{args.model}_{args.coef:g}{where}"
    ckpt = args.checkpoint or args.out / f"{stem}.ckpt"
    t0 = time.perf_counter()
    cfg = dataclasses.replace(models.a2c_config(preset, args.model), teacher_coef=args.coef,
                              teacher_states=args.states)
    warm_actor, warm_critic, _ = models.load_actor_critic(preset, "warmstart")
    run = a2c.train(cfg, checkpoint=ckpt, init=(warm_actor, warm_critic), progress=True)
    snaps = models.rounded_snapshots(run)
    best, rows = models.choose_snapshot(preset, args.model, snaps, n_jobs=args.jobs, progress=True)
    probe = Actor()
    probe.load_state_dict(snaps[best]["actor"])
    shipped, _, _ = models.load_actor_critic(preset, args.model)
    seeds = probe_seeds(preset, args.seeds)
    driver_mps = FAST_MPS if mode == "cloudy" else SLOW_MPS
    driver = LaneFollower(driver_mps)
    eps = {"probe": evaluate_policy(preset, mode, probe.eval(), seeds, n_jobs=args.jobs, desc="probe model"),
           "shipped": evaluate_policy(preset, mode, shipped, seeds, n_jobs=args.jobs, desc="shipped model"),
           "driver": evaluate(preset, mode, driver, seeds, n_jobs=args.jobs, desc="driver")[0]}
    reward = {k: df["reward"].to_numpy(np.float64) for k, df in eps.items()}
    out = {"preset": preset.name, "model": args.model, "mode": mode, "teacher_coef": args.coef,
           "teacher_states": args.states, "snapshot": best,
           "snapshot_steps": snaps[best]["steps"], "train_seconds": run.seconds, "validation": rows,
           "probe_seeds": seeds, "driver_mps": driver_mps,
           "policies": {k: {"mean_return": float(df["reward"].mean()), "crashes": int(df["collided"].sum()),
                            "mean_speed": float(df["mean_speed"].mean()), "episodes": len(df)}
                        for k, df in eps.items()},
           "probe_minus_shipped": stats.paired_difference(reward["probe"], reward["shipped"]),
           "probe_minus_bar": stats.paired_difference(reward["probe"], DRIVER_RATIO * reward["driver"]),
           "shipped_minus_bar": stats.paired_difference(reward["shipped"], DRIVER_RATIO * reward["driver"])}
    params = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    results.write_json(args.out / f"{stem}.json",
                       {**out, "provenance": results.provenance(preset, params, seeds, time.perf_counter() - t0)})
    print(out["policies"], flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
