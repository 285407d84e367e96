"""Which warm start each specialist's RL starts from: its own mode expert's student or the mode-agnostic one.

``choose_start``: of ``CANDIDATES``, the warm start with the best mean return in the specialist's training weathers
on the validation seeds (``models.choose_snapshot``'s seeds, evaluation and rule, the candidates in the place of
snapshots; ties to the own expert's). ``train_models``: ``models.train_models`` with each specialist from its chosen
start. A deviation from issue 56's rule (each specialist from its own mode's expert), with a measured reason: in
rain the rain and mode-agnostic experts drive alike (stage 00, seed 0: 164.06 and 164.09, both 0.9 x wet grip in the
bends), but the rain student, distilled on a third of the mode-agnostic one's states, reached 0.846 x the rain
expert in the rain region on the gate seeds (the mode-agnostic student 0.970 x), and theta_r from it 0.886 x, below
its competence bar (docs/history.md). ``CANDIDATES`` with only the own role restores issue 56's rule.
"""

from __future__ import annotations

from colalib.learn import models

CANDIDATES = {"theta_c": ("agnostic", "cloudy"), "theta_r": ("agnostic", "rainy")}
"""The warm starts (``colalib.sim.experts.ROLES``) each specialist may start from, its own mode's last."""
COLUMNS = ["model", "candidate", "candidate_key", "mode", "episodes", "mean_reward", "crash_rate", "mean_speed",
           "chosen"]
"""The columns of ``choose_start``'s rows (stage 01's ``warm_start_choice.csv``)."""


def choose_start(preset, name: str, warm: dict, progress: bool = True) -> tuple[str, list[dict]]:
    """The role whose warm start (``warm``: role -> (actor, critic, info)) model ``name`` starts from, and one row
    per candidate and weather (``COLUMNS``: ``models.choose_snapshot``'s numbers). A model without
    candidates, or with one warm start built (``warm_role``: the same driver for both roles), gets
    ``models.warm_role``'s and no rows."""
    default = models.warm_role(preset, name, models.experts(preset))
    roles = [r for r in CANDIDATES.get(name, ()) if r in warm]
    if len(roles) < 2:
        return default, []
    best, rows = models.choose_snapshot(preset, name, [{"actor": warm[r][0].state_dict(), "steps": 0} for r in roles],
                                        progress=progress)
    rows = [{**row, "candidate": roles[row["snapshot"]], "candidate_key": warm[roles[row["snapshot"]]][2]["key"],
             "chosen": row["snapshot"] == best} for row in rows]
    return roles[best], [{k: row[k] for k in COLUMNS} for row in rows]


def train_models(preset, runs: list[tuple[str, str]], starts: dict[str, str], warm: dict,
                 progress: bool = True) -> dict:
    """``models.train_models`` of ``runs`` ((name, objective) pairs), each model named in ``starts`` from that role's
    warm start (``warm``: role -> (actor, critic, info)), the others from ``models.warm_role``'s. Returns file stem
    -> (actor, critic, info) in the order of ``runs``."""
    experts = models.experts(preset)
    groups: dict[str | None, list] = {}
    for name, objective in runs:
        role = starts.get(name)
        groups.setdefault(None if role in (None, models.warm_role(preset, name, experts)) else role, []).append(
            (name, objective))
    trained = {}
    for role, group in groups.items():
        trained.update(models.train_models(preset, group, init=None if role is None else warm[role],
                                           progress=progress))
    return {models.model_file(*run): trained[models.model_file(*run)] for run in runs}
