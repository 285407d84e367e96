"""Competence of the trained policies, measured against the privileged mode experts on paired seeds.

``warm_start_gate``: a DAgger student (``colalib.learn.dagger``) against its teacher in each weather it is gated in
(its expert's: ``colalib.learn.models.ROLE_MODES``), seed by seed: the student passes in a weather when its crash
rate is within ``crash_margin`` of the teacher's and its mean return is at least
``return_ratio`` x the teacher's (sampled actions, as evaluation acts; greedy is reported).

``standing_car_table``: the same two on episodes in which one traffic car stands in the travel lane ahead
(``colalib.sim.hazards.HazardAgent``), the event behind every crash of the students in the gate: a record, not a
gate.

``competence_table``: the trained policies against their bars (``BARS``) on the paired evaluation seeds of stage 01:
each specialist against its own mode's expert (``colalib.sim.experts``), the others against the reference policies.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from colalib.learn import dagger
from colalib.learn.nets import Actor
from colalib.pipeline.fingerprint import net_digest
from colalib.report import stats
from colalib.sim.weather import MODES


def at_least(ret: float, ref: float, ratio: float) -> bool:
    """``ret >= ratio x ref`` for a positive reference return; for a reference <= 0 (where a ratio would reward
    doing worse), ``ret >= ref``."""
    return ret >= ratio * ref if ref > 0 else ret >= ref


def warm_start_gate(preset, student: Actor, seeds: list[int], teacher_cfg: dagger.DaggerConfig | None = None,
                    crash_margin: float = 0.05, return_ratio: float = 0.9, n_jobs: int = 2, cache_dir=None,
                    modes: tuple[str, ...] = MODES):
    """The warm-start gate: the student (sampled actions, and greedy for the record) and the teacher on the same
    ``seeds`` in each weather of ``modes`` (horizon H). Returns (episodes DataFrame, one row per weather with the
    crash rates, mean returns, the paired return difference student - teacher with its 95 % CI, and ``passed``:
    crash rate within ``crash_margin`` of the teacher's and mean return >= ``return_ratio`` x the teacher's).
    With ``cache_dir`` the episodes are kept there (``_episodes``)."""
    import pandas as pd

    from colalib.learn.agents import GreedyAgent, PolicyAgent

    teacher_cfg = teacher_cfg or dagger.DaggerConfig()
    agents = {"teacher": dagger.teacher(teacher_cfg), "student": PolicyAgent(student),
              "student (greedy)": GreedyAgent(student)}
    eps = _episodes(preset, agents, seeds, n_jobs, "gate", cache_dir=cache_dir, modes=modes,
                    key={"student": net_digest(student), "teacher": dataclasses.asdict(teacher_cfg)})
    rows = []
    for mode in modes:
        by = {a: g.set_index("seed").loc[seeds] for a, g in eps[eps["mode"] == mode].groupby("agent")}
        t, s = by["teacher"], by["student"]
        diff = stats.paired_difference(s["reward"].to_numpy(), t["reward"].to_numpy())
        crash_t, crash_s = float(t["collided"].mean()), float(s["collided"].mean())
        ret_t, ret_s = float(t["reward"].mean()), float(s["reward"].mean())
        ok_return = at_least(ret_s, ret_t, return_ratio)
        rows.append({"mode": mode, "episodes": len(seeds), "teacher_return": ret_t, "student_return": ret_s,
                     "greedy_return": float(by["student (greedy)"]["reward"].mean()),
                     "teacher_crash_rate": crash_t, "student_crash_rate": crash_s,
                     "greedy_crash_rate": float(by["student (greedy)"]["collided"].mean()),
                     "return_ratio": ret_s / ret_t if ret_t else np.nan, "difference": diff["mean"],
                     "difference_ci_lo": diff["ci_lo"], "difference_ci_hi": diff["ci_hi"],
                     "passed": bool(crash_s <= crash_t + crash_margin and ok_return)})
    return eps, pd.DataFrame(rows)


def _episodes(preset, agents: dict, seeds: list[int], n_jobs: int, desc: str, horizon: int | None = None,
              cache_dir=None, key: dict | None = None, modes: tuple[str, ...] = MODES):
    """Every agent on ``seeds`` in each weather of ``modes``: one DataFrame with columns ``agent`` and ``mode`` added.

    With ``cache_dir`` and ``key`` (what the agents are: the student's ``net_digest``, the teacher's config, the
    hazard's timing), the episodes are written there as JSON (floats exact) under a hash of the key, this module's
    code (``fingerprint.code_hash``: the simulator, agents and rollout it imports), the preset, ``desc``, the seeds and
    the horizon, and a later call with the same inputs reads them back instead of driving them again (evaluation is
    deterministic per seed, whatever ``n_jobs``). For stage 01 restarted in a later session: its gate and
    standing-car episodes took ~12 min at default. A file that does not load is recomputed."""
    import pandas as pd

    from colalib.pipeline import results
    from colalib.pipeline.fingerprint import code_hash, digest
    from colalib.sim.rollout import evaluate

    path = None
    if cache_dir is not None and key is not None:
        parts = [code_hash(__name__), dataclasses.asdict(preset), desc, list(map(int, seeds)), horizon, key,
                 list(agents), list(modes)]
        path = Path(cache_dir) / "evaluations" / f"{desc.replace(' ', '_')}.{digest(*parts)}.json"
        if path.exists():
            try:
                kept = json.loads(path.read_text())
                return pd.DataFrame({c: kept["episodes"][c] for c in kept["columns"]})
            except (OSError, ValueError, KeyError):
                pass
    eps = pd.concat([evaluate(preset, mode, agent, seeds, n_jobs=n_jobs, horizon=horizon,
                              desc=f"{desc} {name} {mode}")[0].assign(agent=name, mode=mode)
                     for mode in modes for name, agent in agents.items()], ignore_index=True)
    if path is not None:
        results.write_json(path, {"key": parts, "columns": list(eps.columns), "episodes": eps.to_dict("list")})
    return eps


def standing_car_table(preset, student: Actor, seeds: list[int], teacher_cfg: dagger.DaggerConfig | None = None,
                       steps: int = 600, hold: int = 100, n_jobs: int = 2, cache_dir=None):
    """Teacher and student (sampled actions) on ``seeds`` x the modes of Z, ``steps``-step episodes in each of
    which one car stands ahead until the ego has waited ``hold`` steps behind it (``HazardAgent``). Returns
    (episodes, one row per mode: crash rates, mean returns and speeds, and the paired return difference student -
    teacher with its 95 % CI). With ``cache_dir`` the episodes are kept there (``_episodes``)."""
    import pandas as pd

    from colalib.learn.agents import PolicyAgent
    from colalib.sim.hazards import HazardAgent

    teacher_cfg = teacher_cfg or dagger.DaggerConfig()
    agents = {"teacher": HazardAgent(dagger.teacher(teacher_cfg), steps, hold),
              "student": HazardAgent(PolicyAgent(student), steps, hold)}
    eps = _episodes(preset, agents, seeds, n_jobs, "standing car", horizon=steps, cache_dir=cache_dir,
                    key={"student": net_digest(student), "teacher": dataclasses.asdict(teacher_cfg), "hold": hold})
    rows = []
    for mode in MODES:
        by = {a: g.set_index("seed").loc[seeds] for a, g in eps[eps["mode"] == mode].groupby("agent")}
        t, s = by["teacher"], by["student"]
        diff = stats.paired_difference(s["reward"].to_numpy(), t["reward"].to_numpy())
        rows.append({"mode": mode, "episodes": len(seeds), "steps": steps, "hold": hold,
                     "teacher_crash_rate": float(t["collided"].mean()),
                     "student_crash_rate": float(s["collided"].mean()),
                     "teacher_return": float(t["reward"].mean()), "student_return": float(s["reward"].mean()),
                     "teacher_speed": float(t["mean_speed"].mean()), "student_speed": float(s["mean_speed"].mean()),
                     "difference": diff["mean"], "difference_ci_lo": diff["ci_lo"], "difference_ci_hi": diff["ci_hi"]})
    return eps, pd.DataFrame(rows)


BARS = (
    # policy, weather, crash-rate limit, return rule
    ("theta_c", "cloudy", 0.10, "expert_cloudy"),
    ("theta_r", "rainy", 0.10, "expert_rainy"),
    ("theta_meta", "cloudy", 0.15, "references"),
    ("theta_meta", "rainy", 0.15, "references"),
    ("theta_base", "dynamic", 0.15, "references"),
    ("theta_maml", "dynamic", 0.15, "references"),
    ("theta_aware", "dynamic", 0.15, "references"),
)
"""The competence bars: a specialist's mean return >= ``EXPERT_RATIO`` x its own mode's privileged expert's
(``expert_<role>``, evaluated on the same seeds); the others' paired return difference to the uniformly random
policy and to constant Forward has its whole 95 % CI above 0 (``references``)."""
EXPERT_RATIO = 0.9
REFERENCES = ("random", "forward")


def competence_table(episodes, seeds: list[int]):
    """One row per bar of ``BARS`` from the paired evaluation episodes (columns policy, mode, seed, reward,
    collided): crash rate, mean return, the bar's comparison (best driver's return and the ratio, or the paired
    differences to the references with their CIs) and ``passed``. A bar whose policy or references were not
    evaluated is left out."""
    import pandas as pd

    ep = episodes.set_index(["policy", "mode", "seed"]).sort_index()
    present = set(zip(episodes["policy"], episodes["mode"]))
    rows = []
    for policy, mode, crash_limit, rule in BARS:
        refs = REFERENCES if rule == "references" else (rule,)
        if (policy, mode) not in present or not all((r, mode) in present for r in refs):
            continue
        x = ep.loc[(policy, mode)].loc[seeds]
        crash, ret = float(x["collided"].mean()), float(x["reward"].mean())
        row = {"policy": policy, "mode": mode, "episodes": len(seeds), "crash_rate": crash, "crash_limit": crash_limit,
               "mean_reward": ret, "mean_speed": float(x["mean_speed"].mean()), "rule": rule}
        ref_rewards = {r: ep.loc[(r, mode)].loc[seeds, "reward"].to_numpy() for r in refs}
        diffs = {r: stats.paired_difference(x["reward"].to_numpy(), v) for r, v in ref_rewards.items()}
        if rule != "references":
            ref = float(ref_rewards[rule].mean())
            ok = at_least(ret, ref, EXPERT_RATIO)
            shown, ratio = rule, ret / ref if ref else np.nan
        else:
            shown, ratio = min(refs, key=lambda r: diffs[r]["ci_lo"]), np.nan
            ok = all(d["ci_lo"] > 0 for d in diffs.values())
        d = diffs[shown]
        row.update(reference=shown, reference_reward=float(ref_rewards[shown].mean()), ratio=ratio,
                   difference=d["mean"], difference_ci_lo=d["ci_lo"], difference_ci_hi=d["ci_hi"])
        row["passed"] = bool(crash <= crash_limit and ok)
        rows.append(row)
    return pd.DataFrame(rows)
