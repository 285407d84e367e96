"""Probe (validation seeds only): the mode-agnostic and the rain expert's warm starts of a run, each against the rain
expert's teacher in the rain region on stage 01's gate seeds (``colalib.report.competence.warm_start_gate``).

    .venv/bin/python tools/start_probe.py [PRESET] [OUT.json]

Run in a checkout whose ``results/<PRESET>/models/`` holds both warm starts (a rerun's clone): it loads them, trains
nothing, and keeps no episodes. The measurement behind ``colalib.learn.starts``
(``results/probes/start_choice_57/rain_start_default.json``: seed 0 of issue 57's rerun, clone of ``c731911``).
"""

import json
import sys
import time

import torch

from colalib.learn import models
from colalib.pipeline.config import get_preset
from colalib.report import competence


def main(preset_name: str = "default", out: str = "rain_start.json") -> dict:
    torch.set_num_threads(1)
    preset = get_preset(preset_name)
    gate_seeds = models.validation_seeds(preset, preset.gate_episodes)
    rows = {}
    for role in ("agnostic", "rainy"):
        t0 = time.perf_counter()
        actor, _, info = models.train_warmstart(preset, role, progress=False)
        _, gate = competence.warm_start_gate(preset, actor, gate_seeds, models.dagger_config(preset, "rainy"),
                                             n_jobs=1, modes=models.role_modes(preset, "rainy"))
        rows[role] = {**gate.iloc[0].to_dict(), "temperature": info["temperature"],
                      "seconds": time.perf_counter() - t0}
        print(role, json.dumps(rows[role], default=float), flush=True)
    with open(out, "w") as f:
        json.dump(rows, f, indent=2, default=float)
    return rows


if __name__ == "__main__":
    main(*sys.argv[1:3])
