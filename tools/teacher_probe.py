"""Does each mode expert's DAgger teacher drive like the expert? A probe with privileged scripted drivers only.

    python tools/teacher_probe.py [--preset default] [--jobs 2]

The experts of ``colalib.sim.experts`` (chosen on their validation seeds, as stage 00 does) drive with stage 00's
speed feedback; their DAgger teachers (``colalib.learn.dagger.expert_teacher``) drive the same target speed and curve
limit with the label rules two camera frames can show. Both run in every weather on the experts' validation seeds
(no evaluation stream). Writes ``results/probes/teachers_<preset>.json`` (per role and weather the mean return, crash
rate and speed of expert and teacher, the paired difference teacher - expert with its CI, with provenance).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import pandas as pd

    from colalib.learn import dagger, models
    from colalib.pipeline import results
    from colalib.pipeline.config import get_preset
    from colalib.report import stats
    from colalib.sim import experts
    from colalib.sim.rollout import evaluate
    from colalib.sim.weather import WEATHERS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    preset = get_preset(args.preset)
    chosen, _ = experts.chosen_experts(preset, models.model_dir(preset), n_jobs=args.jobs)
    seeds = experts.validation_seeds(preset)
    rows = []
    for role, setting in chosen.items():
        for weather in WEATHERS:
            ep = {name: evaluate(preset, weather, agent, seeds, n_jobs=args.jobs, observe=False,
                                 desc=f"{role} {name} {weather}")[0]
                  for name, agent in (("expert", experts.driver(setting)),
                                      ("teacher", dagger.expert_teacher(setting)))}
            d = stats.paired_difference(ep["teacher"]["reward"].to_numpy(), ep["expert"]["reward"].to_numpy())
            rows.append({"role": role, "setting": setting["name"], "weather": weather, "episodes": len(seeds),
                         **{f"{n}_{k}": float(e[c].mean()) for n, e in ep.items()
                            for k, c in (("return", "reward"), ("crash_rate", "collided"), ("speed", "mean_speed"))},
                         "difference": d["mean"], "difference_ci_lo": d["ci_lo"], "difference_ci_hi": d["ci_hi"]})
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    params = {**vars(args), "out": str(args.out)}
    results.write_json(args.out / f"teachers_{preset.name}.json",
                       {"experts": chosen, "rows": table.to_dict("records"), "seeds": seeds,
                        "provenance": results.provenance(preset, params, seeds, time.perf_counter() - t0)})
    print(table.round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
