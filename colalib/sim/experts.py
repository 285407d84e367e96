"""The privileged mode experts, and the premise they measure: the hidden mode changes how best to drive.

A privileged driver may know what the camera shows only roughly: the lane geometry, the car ahead and the road's
true grip mu(z(t)) (``DynamicWeatherDriving.grip``). Every expert is a ``LaneFollower`` of one small family,
``TARGETS_MPS`` x ``GRIP_SHARES`` (a target speed, and a curve limit at that share of a grip), and each role keeps the
setting with the best mean return on validation seeds (``EXPERT_VALIDATION_STREAM``, disjoint from every evaluation
stream):

- ``cloudy``: a fixed rule for the dry road (curve limit ``share x MU_DRY g``), chosen in cloudy weather;
- ``rainy``: a fixed rule for the wet road (``share x mu_wet g``), chosen in rain;
- ``aware``: the mode-aware expert, whose curve limit follows the true grip (``share x mu(z(t)) g``), chosen in
  dynamic weather;
- ``agnostic``: the best mode-agnostic driver, one fixed rule (for either road) in every weather, chosen in dynamic
  weather, as a single rule like the DAgger teacher is.

``premise`` drives the four on the premise seeds (``PREMISE_SEED_STREAM``) in each weather, paired
(``colalib.report.premise`` tabulates them and states the world issue's bars). The drivers read the simulator, not
the camera, so their episodes run without rendering it (``evaluate(observe=False)``: the same dynamics).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from colalib.pipeline.config import WORLDS
from colalib.pipeline.seeding import spawn_seeds
from colalib.sim.drivers import LaneFollower
from colalib.sim.env import PRESET_FIELDS
from colalib.sim.rollout import evaluate
from colalib.sim.vehicles import MU_DRY, G
from colalib.sim.weather import WEATHERS

TARGETS_MPS = (14.0, 17.0, 20.0)
"""The family's target speeds (m/s); the bends cap a driver below the highest (a 30 m arc at 0.9 g: 16.3 m/s)."""
GRIP_SHARES = (0.8, 0.9)
"""The family's curve limits, as shares of a grip (a share of the road's real grip keeps a margin for the lateral
error of the lane follower)."""
ROLES = {"cloudy": ("cloudy", ("dry",)), "rainy": ("rainy", ("wet",)), "aware": ("dynamic", ("true",)),
         "agnostic": ("dynamic", ("dry", "wet"))}
"""Each expert: the weather it is chosen in and the grips its curve limit may use (``dry``: MU_DRY, ``wet``: the
world's ``mu_wet``, ``true``: the road's grip at each step)."""
EXPERT_VALIDATION_STREAM = 17
"""Spawn-key of the validation seeds on which each role's setting is chosen."""
PREMISE_SEED_STREAM = 16
"""Spawn-key of the paired seeds of stage 00's premise table."""


def family(role: str, world: str) -> list[dict]:
    """The settings a role chooses from: ``LaneFollower`` keyword arguments, with a ``name`` for the tables."""
    if role not in ROLES:
        raise ValueError(f"unknown expert role {role!r}; use one of {list(ROLES)}")
    grips = {"dry": MU_DRY, "wet": WORLDS[world].mu_wet}
    out = []
    for grip in ROLES[role][1]:
        for target in TARGETS_MPS:
            for share in GRIP_SHARES:
                kw = ({"curve_grip": share} if grip == "true" else
                      {"curve_accel": round(share * grips[grip] * G, 4)})
                out.append({"name": f"{target:g} m/s, curves at {share:g} x {grip} grip", "target_speed": target,
                            **kw})
    return out


def driver(setting: dict) -> LaneFollower:
    """The ``LaneFollower`` of a setting (``family``'s dict, its ``name`` left out)."""
    return LaneFollower(**{k: v for k, v in setting.items() if k != "name"})


def validation_seeds(preset, n: int | None = None) -> list[int]:
    return spawn_seeds(preset.seed, preset.expert_val_episodes if n is None else n, EXPERT_VALIDATION_STREAM)


def premise_seeds(preset, n: int) -> list[int]:
    """``n`` paired seeds of stage 00's premise table (``Preset.premise_episodes`` there)."""
    return spawn_seeds(preset.seed, n, PREMISE_SEED_STREAM)


def _drive(preset, weather: str, agent, seeds, n_jobs: int, progress: bool, name: str) -> pd.DataFrame:
    episodes, _ = evaluate(preset, weather, agent, seeds, n_jobs=n_jobs, observe=False, progress=progress,
                           desc=f"{name} {weather}")
    return episodes


def choose_experts(preset, n_jobs: int = 2, progress: bool = True) -> tuple[dict[str, dict], pd.DataFrame]:
    """Each role's setting (the best mean return of its family on the validation seeds, ties to the first) and the
    validation table (one row per role and setting)."""
    seeds, rows, chosen = validation_seeds(preset), [], {}
    for role, (weather, _) in ROLES.items():
        settings = family(role, preset.world)
        scores = []
        for setting in settings:
            ep = _drive(preset, weather, driver(setting), seeds, n_jobs, progress, setting["name"])
            scores.append(float(ep["reward"].mean()))
            rows.append({"role": role, "weather": weather, "setting": setting["name"], "episodes": len(ep),
                         "mean_return": scores[-1], "crash_rate": float(ep["collided"].mean()),
                         "mean_speed": float(ep["mean_speed"].mean())})
        chosen[role] = settings[int(np.argmax(scores))]
        for row in rows[-len(scores):]:
            row["chosen"] = row["setting"] == chosen[role]["name"]
    return chosen, pd.DataFrame(rows)


CHOICE_FIELDS = (*PRESET_FIELDS, "expert_val_episodes", "seed")
"""The preset fields the experts' choice reads (its env's and its validation seeds')."""


def chosen_experts(preset, cache_dir, n_jobs: int = 2, progress: bool = True) -> tuple[dict[str, dict], pd.DataFrame]:
    """``choose_experts``, kept in ``cache_dir/experts.json`` under a key of this module's code (and what it imports,
    but the preset module), ``CHOICE_FIELDS`` and the world's settings: stage 00 tabulates the choice and stage 01
    distils the chosen experts, from one computation (~4 min at default). A file whose key differs, or that does not
    load, is recomputed."""
    import dataclasses
    import json
    from pathlib import Path

    from colalib.pipeline import results
    from colalib.pipeline.fingerprint import code_hash, digest

    key = digest(code_hash(__name__, exclude=("colalib.pipeline.config",)),
                 {f: getattr(preset, f) for f in CHOICE_FIELDS}, dataclasses.asdict(WORLDS[preset.world]))
    path = Path(cache_dir) / "experts.json"
    try:
        kept = json.loads(path.read_text())
        if kept["key"] == key:
            return kept["experts"], pd.DataFrame(kept["validation"], columns=kept["columns"])
    except (OSError, ValueError, KeyError):
        pass
    chosen, table = choose_experts(preset, n_jobs, progress)
    results.write_json(path, {"key": key, "experts": chosen, "validation": table.to_dict("records"),
                              "columns": list(table.columns)})
    return chosen, table


def premise(preset, experts: dict[str, dict], seeds: list[int], n_jobs: int = 2,
            progress: bool = True) -> pd.DataFrame:
    """Every expert in every weather on the same ``seeds`` (stage 00: ``premise_seeds``), and in dynamic weather the
    ``switch`` of the cloudy and the rain expert by the true label (``colalib.sim.switch.LabelSwitch``: what perfect
    knowledge of the paper's mode label buys privileged drivers): one row per (expert, weather, episode)."""
    from colalib.sim.switch import LabelSwitch

    parts = [_drive(preset, weather, driver(setting), seeds, n_jobs, progress, setting["name"]).assign(
        expert=role, weather=weather) for role, setting in experts.items() for weather in WEATHERS]
    switch = LabelSwitch(driver(experts["cloudy"]), driver(experts["rainy"]))
    parts.append(_drive(preset, "dynamic", switch, seeds, n_jobs, progress, "switch by label").assign(
        expert="switch", weather="dynamic"))
    return pd.concat(parts, ignore_index=True)
