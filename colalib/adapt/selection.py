"""COLA's step rule and size, chosen on validation seeds (never on the paired evaluation seeds).

The paper reports that a fixed step alpha A^-1 g works; the trust-region step of eq. (opa) is the other rule it
states. Neither size is given, so stage 03 evaluates every candidate of ``preset.cola_steps`` on
``seeding.cola_validation_seeds`` (dynamic weather, spawn-key 13, disjoint from the evaluation stream 8) with the
same classifier, filter and precomputed fast path, and keeps the best mean validation return (ties: the earlier
candidate). Step 0 (theta_meta itself) is not a candidate: COLA adapts; stage 05 shows it beside the candidates on
the evaluation seeds. The table and the choice go to stage 03's results and manifest; stages 04 to 07 read the
choice with ``chosen_config``.
"""

from __future__ import annotations

import copy
import dataclasses
import json

import pandas as pd

from colalib.adapt.cola import COLAConfig

CHOICE_FILE = "step_choice.json"
"""Stage 03's record of the chosen step rule (the config of COLA that stages 04-07 use)."""


def candidate_config(base: COLAConfig, rule: str, size: float) -> COLAConfig:
    """``base`` with the step rule ``rule`` of size ``size`` (alpha for ``fixed``, delta for ``trust_region``)."""
    if rule == "fixed":
        return dataclasses.replace(base, step_rule="fixed", step_size=float(size))
    if rule == "trust_region":
        return dataclasses.replace(base, step_rule="trust_region", max_kl=float(size))
    raise ValueError(f"unknown step rule {rule!r}; use 'fixed' or 'trust_region'")


def choose_step(preset, fast, make_agent, seeds: list[int], progress: bool = True) -> tuple[COLAConfig, pd.DataFrame]:
    """Evaluate every candidate of ``preset.cola_steps`` on the validation ``seeds``; return the chosen config and
    the table (one row per candidate: rule, size, mean return, crash rate, speed, the mean over episodes of the
    per-step KL(pi(.|s_t; theta_t) || pi(.|s_t; theta)) (how far the rule moves theta_meta's policy), chosen).

    ``fast``: the precomputed ``FastCOLA`` (each candidate is a shallow copy with its own step fields; the
    precomputed arrays do not depend on them); ``make_agent(fast)``: the COLA agent around it (classifier and
    filter)."""
    from colalib.sim.rollout import evaluate

    base, rows = fast.cfg, []
    for rule, size in preset.cola_steps:
        candidate = copy.copy(fast)  # shares the precomputed arrays
        candidate.cfg = candidate_config(base, rule, size)
        ep, st = evaluate(preset, "dynamic", make_agent(candidate), seeds, progress=progress, keep_steps=True,
                          desc=f"COLA {candidate.cfg.label()} (validation)")
        rows.append({"step_rule": rule, "size": float(size), "label": candidate.cfg.label(),
                     "mean_return": float(ep["reward"].mean()), "crash_rate": float(ep["collided"].mean()),
                     "mean_speed": float(ep["mean_speed"].mean()),
                     "mean_kl": float(st.groupby("seed")["kl"].mean().mean()), "episodes": len(ep)})
    table = pd.DataFrame(rows)
    best = int(table["mean_return"].to_numpy().argmax())  # the first maximum: ties keep the earlier candidate
    table["chosen"] = table.index == best
    return candidate_config(base, table.loc[best, "step_rule"], table.loc[best, "size"]), table


def config_record(cfg: COLAConfig, seeds: list[int]) -> dict:
    """What ``CHOICE_FILE`` holds: the chosen config and the validation seeds it was chosen on."""
    return {"config": dataclasses.asdict(cfg), "validation_seeds": [int(s) for s in seeds]}


def chosen_config(preset, **overrides) -> COLAConfig:
    """The COLA config stage 03 chose (``CHOICE_FILE``), with ``overrides`` (e.g. another K)."""
    from colalib.pipeline import results

    path = results.require(getattr(preset, "name", preset), "03_cola_vs_baselines", CHOICE_FILE)
    return dataclasses.replace(COLAConfig(**json.loads(path.read_text())["config"]), **overrides)
