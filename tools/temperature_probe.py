"""Do the trained RL policies crash less when their logits are sharpened? A probe on validation-stream seeds.

    python tools/temperature_probe.py [--runs default default-seed1 default-seed2] [--models theta_c theta_r]
                                      [--temperatures 1 0.5 0.25] [--seeds 60] [--jobs 2]
    python tools/temperature_probe.py --summary-only

Why: a specialist's competence bar (mean return >= 0.9x the best privileged driver over 20 evaluation episodes) is
decided by its rare crashes, since one crash at H = 1200 costs about 860 of return (seed 1's theta_c: 19 episodes
at ~152 and one at -716, 0.73x; without it 1.03x). Stage 01 already sharpens the warm start by a temperature chosen
on its own seeds (``colalib.learn.temperature``); this probe measures whether the RL models' sampled actions cause
their crashes, i.e. whether ``sharpen(actor, T)`` for T < 1 crashes less at the same speed.

Each shipped model of each run (``results/<run>/models/<model>.pt``) is evaluated at every temperature in its own
weather (sampled actions, in lockstep, as stage 01's evaluation acts) on ``--seeds`` seeds of the validation stream
(``models.validation_seeds``, spawn key 12) *after* the first ``preset.val_episodes`` of it, which stage 01 used for
its gate and snapshot choice: disjoint from those and from every evaluation stream. Nothing here reads an
evaluation seed. Episodes go to ``results/probes/temperature_episodes.csv`` as each (run, model, temperature)
finishes (a rerun skips what is there); ``results/probes/temperature.json`` holds per cell the mean return, crash
rate, mean speed and the paired difference against T = 1 with its 95 % bootstrap CI (10,000 resamples), with
provenance.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBED = ("theta_base", "theta_c", "theta_maml", "theta_r")
"""The RL models judged in one weather (``models.RL_MODELS``), which this probe can sharpen and evaluate."""


def probe_seeds(preset, n: int) -> list[int]:
    """``n`` seeds of the validation stream after the ``preset.val_episodes`` that stage 01 chose on."""
    from colalib.learn import models

    return models.validation_seeds(preset, preset.val_episodes + n)[preset.val_episodes:]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", nargs="+", default=["default", "default-seed1", "default-seed2"])
    p.add_argument("--models", nargs="+", default=["theta_c", "theta_r"], choices=PROBED)
    p.add_argument("--temperatures", nargs="+", type=float, default=[1.0, 0.5, 0.25])
    p.add_argument("--seeds", type=int, default=60)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    p.add_argument("--summary-only", action="store_true")
    args = p.parse_args(argv)
    if 1.0 not in args.temperatures:
        args.temperatures = [1.0, *args.temperatures]
    if any(t <= 0 for t in args.temperatures):
        raise SystemExit(f"--temperatures must be positive, got {args.temperatures}")

    import pandas as pd
    import torch

    from colalib.learn import models
    from colalib.learn.lockstep import evaluate_policy
    from colalib.learn.temperature import sharpen
    from colalib.pipeline import results
    from colalib.pipeline.config import get_preset
    from colalib.report import stats

    torch.set_num_threads(1)
    path = args.out / "temperature_episodes.csv"
    done = pd.read_csv(path) if path.exists() else pd.DataFrame(columns=["run", "model", "temperature", "seed"])
    t_start = time.perf_counter()
    cells = [(r, m, t) for r in args.runs for m in args.models for t in args.temperatures]
    for run, model, t in [] if args.summary_only else cells:
        preset = get_preset(run)
        seeds = probe_seeds(preset, args.seeds)
        have = done[(done["run"] == run) & (done["model"] == model) & (done["temperature"] == t)]
        if set(have["seed"]) >= set(seeds):
            continue
        actor, _, _ = models.load_actor_critic(preset, model)
        mode = models.RL_MODELS[model]  # the stationary mode its competence bar is in
        t0 = time.perf_counter()
        ep = evaluate_policy(preset, mode, sharpen(actor, t), seeds, n_jobs=args.jobs, desc=f"{run} {model} T={t:g}")
        ep = ep.assign(run=run, model=model, temperature=t, mode=mode)
        keep = ~((done["run"] == run) & (done["model"] == model) & (done["temperature"] == t))
        done = pd.concat([done[keep], ep], ignore_index=True)
        results.write_csv(path, done)
        print(f"{run} {model} T={t:g}: return {ep['reward'].mean():.1f}, crashes {int(ep['collided'].sum())}"
              f"/{len(ep)}, V {ep['mean_speed'].mean():.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)

    if not path.exists():
        raise SystemExit(f"{path}: no episodes yet; run the probe without --summary-only first")
    done = pd.read_csv(path)
    rows = []
    for (run, model), g in done.groupby(["run", "model"], sort=False):
        seeds = probe_seeds(get_preset(run), args.seeds)
        by = {t: h.set_index("seed") for t, h in g.groupby("temperature") if set(h["seed"]) >= set(seeds)}
        if 1.0 not in by:
            continue
        for t in sorted(by, reverse=True):
            h = by[t].loc[seeds]
            row = {"run": run, "model": model, "temperature": t, "episodes": len(h),
                   "mean_return": float(h["reward"].mean()), "crashes": int(h["collided"].sum()),
                   "crash_rate": float(h["collided"].mean()), "mean_speed": float(h["mean_speed"].mean())}
            if t != 1.0:
                d = stats.paired_difference(h["reward"].to_numpy(), by[1.0].loc[seeds]["reward"].to_numpy())
                row.update(minus_t1=d["mean"], minus_t1_ci_lo=d["ci_lo"], minus_t1_ci_hi=d["ci_hi"])
            rows.append(row)
    params = {**vars(args), "out": str(args.out)}
    results.write_json(args.out / "temperature.json",
                       {"cells": rows, "seeds_per_cell": args.seeds,
                        "seed_stream": "validation (spawn key 12) after the first preset.val_episodes",
                        "provenance": results.provenance(get_preset(args.runs[0]), params, [],
                                                         time.perf_counter() - t_start)})
    print(pd.DataFrame(rows).round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
