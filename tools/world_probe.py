"""Does a world have the paper's premise? A calibration probe with privileged scripted drivers only.

    python tools/world_probe.py --world premise [--preset default] [--episodes 16] [--jobs 2]

Chooses the experts of ``colalib.sim.experts`` on their validation seeds, as stage 00 does, in the preset with its
world replaced by ``--world`` (a name of ``colalib.pipeline.config.WORLDS``), then drives every expert in every
weather on calibration seeds (``CALIBRATION_STREAM``: disjoint from the validation seeds, stage 00's premise seeds
and every evaluation stream) and states the premise bars on them (``experts.premise_bars``). A world is chosen on
this probe, never on stage 00's premise table, which then measures the chosen world on its own seeds.
Writes ``results/probes/world_<world>_<preset>.json`` (the experts, the validation table, the premise table and the
bars, with provenance).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CALIBRATION_STREAM = 18
"""Spawn-key of the calibration seeds."""


def main(argv=None) -> int:
    from colalib.pipeline import results
    from colalib.pipeline.config import WORLDS, get_preset
    from colalib.pipeline.seeding import spawn_seeds
    from colalib.report import premise
    from colalib.sim import experts

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", required=True, choices=sorted(WORLDS))
    ap.add_argument("--preset", default="default")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    args = ap.parse_args(argv)
    if args.episodes < 2:
        raise SystemExit(f"--episodes must be >= 2 (a paired CI needs two), got {args.episodes}")
    t0 = time.perf_counter()
    preset = dataclasses.replace(get_preset(args.preset), world=args.world)
    chosen, validation = experts.choose_experts(preset, n_jobs=args.jobs)
    seeds = spawn_seeds(preset.seed, args.episodes, CALIBRATION_STREAM)
    episodes = experts.premise(preset, chosen, seeds, n_jobs=args.jobs)
    table, bars = premise.premise_table(episodes), premise.premise_bars(episodes)
    out = {"world": args.world, "world_fields": dataclasses.asdict(WORLDS[args.world]), "experts": chosen,
           "validation": validation.to_dict("records"), "premise": table.to_dict("records"),
           "bars": bars.to_dict("records"), "calibration_seeds": seeds,
           "validation_seeds": experts.validation_seeds(preset)}
    params = {**vars(args), "out": str(args.out)}
    args.out.mkdir(parents=True, exist_ok=True)
    results.write_json(args.out / f"world_{args.world}_{preset.name}.json",
                       {**out, "provenance": results.provenance(preset, params, seeds, time.perf_counter() - t0)})
    print(validation[validation["chosen"]].to_string(index=False))
    print(table.round(3).to_string(index=False))
    print(bars.round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
