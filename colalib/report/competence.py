"""Competence of the trained policies, measured against the privileged scripted drivers on paired seeds.

``warm_start_gate``: the DAgger student (``colalib.learn.dagger``) against its teacher in each mode of Z, seed by
seed: the student passes in a weather when its crash rate is within ``crash_margin`` of the teacher's and its mean
return is at least ``return_ratio`` x the teacher's (sampled actions, as evaluation acts; greedy is reported).
"""

from __future__ import annotations

import numpy as np

from colalib.learn.dagger import TEACHER_MPS
from colalib.learn.nets import Actor
from colalib.report import stats


def warm_start_gate(preset, student: Actor, seeds: list[int], teacher_mps: float = TEACHER_MPS,
                    crash_margin: float = 0.05, return_ratio: float = 0.9, n_jobs: int = 2):
    """The warm-start gate: the student (sampled actions, and greedy for the record) and the teacher on the same
    ``seeds`` in cloudy and in rainy weather (horizon H). Returns (episodes DataFrame, one row per weather with the
    crash rates, mean returns, the paired return difference student - teacher with its 95 % CI, and ``passed``:
    crash rate within ``crash_margin`` of the teacher's and mean return >= ``return_ratio`` x the teacher's)."""
    import pandas as pd

    from colalib.learn.agents import GreedyAgent, PolicyAgent
    from colalib.sim.drivers import LaneFollower
    from colalib.sim.rollout import evaluate
    from colalib.sim.weather import MODES

    agents = {"teacher": LaneFollower(teacher_mps), "student": PolicyAgent(student),
              "student (greedy)": GreedyAgent(student)}
    eps = pd.concat([evaluate(preset, mode, agent, seeds, n_jobs=n_jobs, desc=f"gate {name} {mode}")[0]
                     .assign(agent=name, mode=mode) for mode in MODES for name, agent in agents.items()],
                    ignore_index=True)
    rows = []
    for mode in MODES:
        by = {a: g.set_index("seed").loc[seeds] for a, g in eps[eps["mode"] == mode].groupby("agent")}
        t, s = by["teacher"], by["student"]
        diff = stats.paired_difference(s["reward"].to_numpy(), t["reward"].to_numpy())
        crash_t, crash_s = float(t["collided"].mean()), float(s["collided"].mean())
        ret_t, ret_s = float(t["reward"].mean()), float(s["reward"].mean())
        ok_return = ret_s >= return_ratio * ret_t if ret_t > 0 else ret_s >= ret_t
        rows.append({"mode": mode, "episodes": len(seeds), "teacher_return": ret_t, "student_return": ret_s,
                     "greedy_return": float(by["student (greedy)"]["reward"].mean()),
                     "teacher_crash_rate": crash_t, "student_crash_rate": crash_s,
                     "greedy_crash_rate": float(by["student (greedy)"]["collided"].mean()),
                     "return_ratio": ret_s / ret_t if ret_t else np.nan, "difference": diff["mean"],
                     "difference_ci_lo": diff["ci_lo"], "difference_ci_hi": diff["ci_hi"],
                     "passed": bool(crash_s <= crash_t + crash_margin and ok_return)})
    return eps, pd.DataFrame(rows)
