"""Is the oracle an upper bound with more futures, more replanning or another step? A probe on validation seeds.

    python tools/oracle_probe.py [--preset default] [--seeds 8] [--jobs 1] [--variants meta 4/5 16/5 4/1 4/5/tr=0.05]
    python tools/oracle_probe.py --summary-only    # summarise the variants run so far

Stage 03's oracle (``colalib.adapt.baselines.OracleAgent``: eq. CLO solved on K-step futures rolled out from clones of
the live env) runs with ``preset.oracle_rollouts`` futures per solve, re-solved every ``preset.oracle_replan`` steps,
and COLA's chosen step rule (stage 03's ``step_choice.json``). This probe evaluates other settings of the same agent
on the preset's trained theta_meta, in dynamic weather, on stage 03's validation seeds
(``seeding.cola_validation_seeds``, disjoint from the paired evaluation seeds), paired with the unadapted theta_meta.

A variant is ``meta`` (theta_meta, no adaptation) or ``R/P`` (R futures per solve, re-solve every P steps) with an
optional step override ``R/P/tr=DELTA`` (trust region of KL DELTA) or ``R/P/fixed=ALPHA``. Each variant's episodes
go to ``results/probes/oracle_<preset>_episodes.csv`` as soon as it finishes, and a rerun skips the variants already
there (a stopped probe resumes). ``results/probes/oracle_<preset>.json`` holds the summary: per variant the mean
return, crash rate, mean speed, wall seconds per episode (x processes), CPU seconds per episode (``--jobs 1``), and
the paired difference variant - meta with its 95 % bootstrap CI (``stats.paired_difference``, 10,000 resamples),
with provenance. The summary covers the variants with every validation seed in the episodes file and lists the
others as not run (``--summary-only`` writes it from the file without evaluating, e.g. for a probe stopped before its
costliest variants). ``tools/update_readme.py`` renders it in the README's COLA section.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_VARIANTS = ("meta", "4/5", "4/5/tr=0.05", "4/5/tr=0.002", "16/5", "4/1")  # cheapest first


def parse_variant(text: str) -> tuple[int, int, str | None, float | None] | None:
    """``meta`` -> None; ``R/P[/rule=size]`` -> (R, P, rule or None, size or None)."""
    if text == "meta":
        return None
    parts = text.split("/")
    try:
        rollouts, replan = int(parts[0]), int(parts[1])
        rule, size = (None, None)
        if len(parts) == 3:
            name, value = parts[2].split("=")
            rule, size = {"tr": "trust_region", "fixed": "fixed"}[name], float(value)
        elif len(parts) != 2:
            raise ValueError
    except (ValueError, KeyError, IndexError):
        raise SystemExit(f"variant {text!r}: use meta, R/P (e.g. 16/5), R/P/tr=DELTA or R/P/fixed=ALPHA") from None
    if rollouts < 1 or replan < 1:
        raise SystemExit(f"variant {text!r}: R and P must be >= 1")
    return rollouts, replan, rule, size


def make_agent(variant: str, meta, critic, base_cfg):
    from colalib.adapt import selection
    from colalib.adapt.baselines import OracleAgent
    from colalib.adapt.cola import ExactCOLA
    from colalib.learn.agents import PolicyAgent

    parsed = parse_variant(variant)
    if parsed is None:
        return PolicyAgent(meta)
    rollouts, replan, rule, size = parsed
    cfg = base_cfg if rule is None else selection.candidate_config(base_cfg, rule, size)
    return OracleAgent(ExactCOLA(meta, None, cfg, critic), rollouts=rollouts, replan=replan)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--seeds", type=int, default=None, help="validation seeds (default: preset.cola_val_episodes)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes of each evaluation")
    p.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS))
    p.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    p.add_argument("--summary-only", action="store_true", help="summarise the episodes file, evaluate nothing")
    args = p.parse_args(argv)
    for v in args.variants:
        parse_variant(v)
    if "meta" not in args.variants:
        args.variants = ["meta", *args.variants]

    import pandas as pd
    import torch

    from colalib.adapt import selection
    from colalib.learn import models
    from colalib.pipeline import results
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.seeding import cola_validation_seeds
    from colalib.report import stats
    from colalib.sim.rollout import evaluate

    torch.set_num_threads(1)
    preset = get_preset(args.preset)
    seeds = cola_validation_seeds(preset, args.seeds)
    base_cfg = selection.chosen_config(preset)
    episodes_path = args.out / f"oracle_{preset.name}_episodes.csv"
    done = pd.read_csv(episodes_path) if episodes_path.exists() else pd.DataFrame(columns=["variant", "seed"])
    t_start = time.perf_counter()
    meta = critic = None  # loaded when a variant is to be evaluated (never with --summary-only)
    for variant in [] if args.summary_only else args.variants:
        have = done[done["variant"] == variant]
        if set(have["seed"]) >= set(seeds):
            print(f"{variant}: {len(seeds)} episodes already in {episodes_path.name}", flush=True)
            continue
        if meta is None:
            meta, critic, _ = models.load_actor_critic(preset, "theta_meta")
        agent = make_agent(variant, meta, critic, base_cfg)
        t0, c0 = time.perf_counter(), time.process_time()
        ep, _ = evaluate(preset, "dynamic", agent, seeds, n_jobs=args.jobs, desc=f"oracle probe {variant}")
        # CPU seconds of this process (the episodes run in it when --jobs 1): a busy machine or a paused probe
        # does not inflate them, as it does the wall time
        cpu = (time.process_time() - c0) / len(seeds) if args.jobs == 1 else float("nan")
        ep = ep.assign(variant=variant, seconds_per_episode=(time.perf_counter() - t0) * args.jobs / len(seeds),
                       cpu_seconds_per_episode=cpu)
        done = pd.concat([done[done["variant"] != variant], ep], ignore_index=True)
        results.write_csv(episodes_path, done)
        print(f"{variant}: return {ep['reward'].mean():.1f}, crashes {ep['collided'].mean():.2f}, "
              f"V {ep['mean_speed'].mean():.3f}, {ep['seconds_per_episode'].iloc[0]:.0f} s per episode", flush=True)

    if not episodes_path.exists():
        raise SystemExit(f"{episodes_path}: no episodes yet; run the probe without --summary-only first")
    done = pd.read_csv(episodes_path)  # the summary reads the file, so a resumed probe summarises the same numbers
    by = {v: g.set_index("seed").loc[seeds] for v, g in done.groupby("variant")
          if v in args.variants and set(g["seed"]) >= set(seeds)}
    if "meta" not in by:
        raise SystemExit(f"{episodes_path}: unadapted theta_meta has not run on all {len(seeds)} validation seeds; "
                         "run the probe without --summary-only")
    rows, not_run = [], [v for v in args.variants if v not in by]
    for v in (v for v in args.variants if v in by):
        g = by[v]
        row = {"variant": v, "episodes": len(g), "mean_return": float(g["reward"].mean()),
               "crash_rate": float(g["collided"].mean()), "mean_speed": float(g["mean_speed"].mean()),
               "seconds_per_episode": float(g["seconds_per_episode"].iloc[0]),  # wall x processes / episodes
               "cpu_seconds_per_episode": float(g["cpu_seconds_per_episode"].iloc[0])
               if "cpu_seconds_per_episode" in g else float("nan")}  # absent in episodes of an older probe
        if v != "meta":
            d = stats.paired_difference(g["reward"].to_numpy(), by["meta"]["reward"].to_numpy())
            row.update({"minus_meta": d["mean"], "minus_meta_ci_lo": d["ci_lo"], "minus_meta_ci_hi": d["ci_hi"]})
        rows.append(row)
    summary = {"stage03_setting": f"{preset.oracle_rollouts}/{preset.oracle_replan}",
               "step": base_cfg.label(), "validation_seeds": [int(s) for s in seeds], "variants": rows,
               "not_run": not_run}
    params = {**vars(args), "out": str(args.out)}
    results.write_json(args.out / f"oracle_{preset.name}.json",
                       {**summary, "provenance": results.provenance(preset, params, seeds,
                                                                    time.perf_counter() - t_start)})
    print(pd.DataFrame(rows).round(2).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
