"""A preset's cold cost, predicted before it runs: each stage's work as phases counted in units, times each unit's
measured seconds.

``phases(preset)`` lists, per stage, what its notebook does as ``Phase(stage, name, unit, count)``: env steps of one
kind of agent (nominal: every episode drives its full horizon, so an arm that crashes early is counted at its upper
bound), trainer env steps, fit sample-epochs, precomputed steps and fixed costs (a stage's kernel, imports and
writes; an ``evaluate`` call's workers and envs). ``predict(preset, rates)`` multiplies by ``rates`` (seconds per
unit; ``UNITS`` names them), measured on this machine by ``benchmarks/cost_table.py`` into
``results/benchmarks/cost_table.json`` (``load_rates``): each unit from the same code at two sizes (the slope is
the rate, the intercept goes to ``call``), so no stage record enters a prediction. ``make plan`` and the
confirmation of ``make figures`` print it (``colalib.report.plan``). Not an input of any stage
(``stages.NOT_INPUTS``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from colalib.pipeline import results
from colalib.pipeline.stages import STUDY_SEEDS

UNITS = {
    "stage": "a stage's fixed cost: its kernel, imports, model loads, tables and figures",
    "call": "an evaluate or record call's fixed cost: its worker processes and envs",
    "script_step": "an env step of a scripted driver, no camera (2 workers)",
    "camera_step": "an env step of a camera policy, episodes in lockstep (2 workers)",
    "cola_step": "an env step of COLA's head-only fast path with the classifier and filter, in lockstep",
    "qmix_step": "an env step of Q-mix (Q_c, Q_r, the behaviours' support, the filter), in lockstep",
    "switch_step": "an env step of the switch arm by belief, in lockstep",
    "maml_step": "an env step of the MAML baseline (all parameters adapted each step; one episode at a time)",
    "oracle_step": "an env step of the oracle (K-step futures from clones of the live env)",
    "exact_step": "an env step of COLA's exact path (online CG; head or all parameters, one at a time)",
    "a2c_step": "an env step of the synchronous trainer in one mode (16 envs, 2 workers, updates included)",
    "meta_step": "an env step of Algorithm 1's trainer (support and query halves)",
    "maml_train_step": "an env step of the MAML trainer",
    "dagger_state": "a recorded DAgger state: the student's (or teacher's) camera rollout and the teacher's label",
    "fit_sample_epoch": "a sample-epoch of a camera actor's supervised fit (DAgger rounds, batch 128)",
    "cls_step": "an env step of the classifier's dataset episodes (a lane follower, frames kept)",
    "cls_fit_sample_epoch": "a frame-epoch of the classifier's training",
    "belief_step": "an env step of the belief episodes (a lane follower, the classifier on every frame)",
    "precompute_step": "a step of the fast path's precompute of d_{z,t} and G_t (one K)",
    "q_iteration": "a fitted-Q iteration on a specialist's replay",
}
FIT_EPOCHS = 4.2
"""Epochs a DAgger round's fit runs before its held-out loss stops improving, weighted by the round's samples (the
default probe's one-weather students: 4.05 and 4.41; ``max_epochs`` bounds it)."""
RATES_FILE = results.ROOT / "results" / "benchmarks" / "cost_table.json"


@dataclass(frozen=True)
class Phase:
    stage: str
    name: str
    unit: str
    count: float


def _steps(episodes: int, horizon: int) -> float:
    return float(episodes * horizon)


def _stage00(p) -> list[tuple]:
    from colalib.sim.experts import ROLES, family

    H, out = p.horizon, []
    out.append(("mode check (fast, slow drivers)", "script_step", _steps(2 * 2 * p.check_episodes, p.check_horizon)))
    n_val = sum(len(family(role, p.world)) for role in ROLES)
    out.append(("experts' choice", "script_step", _steps(n_val * p.expert_val_episodes, H)))
    # every expert in every weather, and the experts' switch by label in dynamic weather
    out.append(("premise table", "script_step", _steps((len(ROLES) * 3 + 1) * p.premise_episodes, H)))
    out.append(("figure episode", "camera_step", float(H)))
    out.append(("calls", "call", float(n_val + len(ROLES) * 3 + 5)))
    return out


def _roles(p) -> list[str]:
    from colalib.learn import models

    return list(dict.fromkeys(models.warm_role(p, n) for n in models.RL_MODELS))  # an upper bound (``warm_role``)


def _stage01(p, ablation: bool) -> list[tuple]:
    from colalib.learn import dagger, models
    from colalib.learn.choice import SPECIALISTS
    from colalib.learn.objective import OBJECTIVES

    H, out, calls = p.horizon, [], 0
    for role in _roles(p):
        weathers, modes = len(models.role_weathers(p, role)), len(models.role_modes(p, role))
        per_round, rounds = p.dagger_episodes * weathers * p.dagger_steps, p.dagger_rounds + 1
        out.append((f"DAgger {role}: recorded states", "dagger_state", float(rounds * per_round)))
        held_out = dagger.DaggerConfig.val_fraction  # round k fits the first k + 1 rounds' states less these
        epochs = min(FIT_EPOCHS, p.dagger_max_epochs) * (1 - held_out)
        out.append((f"DAgger {role}: fits", "fit_sample_epoch", float(per_round * epochs * rounds * (rounds + 1) / 2)))
        out.append((f"temperature {role}", "camera_step",
                    _steps(len(p.warm_temperatures) * p.temperature_episodes * modes, H)))
        out.append((f"gate {role} (student sampled and greedy, teacher)", "camera_step",
                    _steps(3 * p.gate_episodes * modes, H)))
        calls += rounds * weathers + len(p.warm_temperatures) * modes + 3 * modes
    out.append(("standing car (agnostic)", "camera_step", _steps(2 * 2 * p.gate_episodes, p.dagger_steps)))
    runs = [(n, "aligned") for n in models.RL_MODELS if n not in SPECIALISTS]
    runs += [(n, o) for o in p.specialist_objectives for n in SPECIALISTS]
    if ablation:
        runs += [(n, o) for o in OBJECTIVES if o not in p.specialist_objectives for n in SPECIALISTS]
    for name, objective in runs:
        steps, snapshots = models.rl_budget(p, name)
        unit = {"meta": "meta_step", "maml": "maml_train_step"}.get(models.RL_MODELS[name], "a2c_step")
        label = name if objective == "aligned" else f"{name} ({objective})"
        out.append((f"RL {label}", unit, float(steps)))  # the critic's warm-up steps are among them
        out.append((f"snapshot choice {label}", "camera_step",
                    _steps(snapshots * p.val_episodes * len(models.model_modes(p, name)), H)))
        calls += snapshots * len(models.model_modes(p, name))
    n_cells = 7 * 2 + 9
    out.append(("evaluation cells", "camera_step", _steps(n_cells * p.eval_episodes, H)))
    if ablation:
        n_abl = len(SPECIALISTS) * (len(OBJECTIVES) - 1)  # each in its own weather; the chosen one's are above
        out.append(("objective ablation evaluation", "camera_step", _steps(n_abl * p.eval_episodes, H)))
        calls += n_abl
    out.append(("Q_c, Q_r fits (side by side)", "q_iteration", float(p.q_iterations)))
    out.append(("D_z record", "camera_step", _steps(2 * p.dz_episodes, H)))
    out.append(("calls", "call", float(calls + n_cells + 2)))
    return out


def _stage02(p) -> list[tuple]:
    episodes = 2 * p.cls_episodes_stationary + p.cls_episodes_dynamic
    frames = episodes * p.cls_steps / p.cls_frame_every * 0.7  # 70 % of the episodes train
    return [("dataset episodes", "cls_step", _steps(episodes, p.cls_steps)),
            ("classifier fit", "cls_fit_sample_epoch", frames * p.cls_epochs),
            ("weak classifiers' fits", "cls_fit_sample_epoch", frames * p.cls_epochs * 0.35 * len(p.cls_weak_subsets)),
            ("belief episodes", "belief_step", _steps(p.belief_episodes, p.horizon)),
            ("calls", "call", 3.0)]


def _stage03(p) -> list[tuple]:
    H, main, few = p.horizon, p.cola_main_episodes, p.cola_episodes
    return [("precompute K", "precompute_step", float(H)),
            ("step choice (validation)", "cola_step", _steps(len(p.cola_steps) * p.cola_val_episodes, H)),
            ("COLA", "cola_step", _steps(main, H)),
            ("meta, base, aware", "camera_step", _steps(3 * main, H)),
            ("Q-mix", "qmix_step", _steps(main, H)),
            ("switch, switch (belief)", "switch_step", _steps(2 * main, H)),
            ("MAML", "maml_step", _steps(few, H)),
            ("oracle", "oracle_step", _steps(few, H)),
            ("calls", "call", float(len(p.cola_steps) + 9))]


def _stage04(p) -> list[tuple]:
    return [("filters x classifiers (the main one read from stage 03)", "cola_step", _steps(5 * p.cola_episodes,
                                                                                          p.horizon)),
            ("calls", "call", 5.0)]


def _stage05(p) -> list[tuple]:
    H, n, k = p.horizon, p.cola_episodes, len(p.k_values)
    return [("precompute other K", "precompute_step", float(H * (k - 1))),
            ("K x weather", "cola_step", _steps((3 * k - 1) * n, H)),
            ("all vs head parameters", "exact_step", _steps(2 * p.all_params_episodes, p.all_params_horizon)),
            ("all vs head parameters: the fast path", "cola_step", _steps(p.all_params_episodes, p.all_params_horizon)),
            ("step sweep", "cola_step", _steps(len(p.cola_steps) * n, H)),
            ("MAML alphas", "maml_step", _steps(len(p.sens_maml_alpha) * n, H)),
            ("calls", "call", float(3 * k + 3 + len(p.cola_steps) + len(p.sens_maml_alpha)))]


def _stage06(p) -> list[tuple]:
    return [("variants x weather", "cola_step", _steps(9 * p.cola_episodes, p.horizon)),
            ("trajectory episode", "cola_step", float(p.horizon)),
            ("calls", "call", 10.0)]


def phases(preset) -> list[Phase]:
    """Every stage's phases at ``preset`` (one run; ``run_phases`` for the training-seed runs too)."""
    from colalib.pipeline.config import SEED_SUFFIX

    ablation = SEED_SUFFIX.match(preset.name) is None
    table = {"00_environment": _stage00(preset), "01_meta_training": _stage01(preset, ablation),
             "02_classifier": _stage02(preset), "03_cola_vs_baselines": _stage03(preset),
             "04_filter_ablation": _stage04(preset), "05_k_tradeoff": _stage05(preset),
             "06_knowledge_transfer": _stage06(preset), "07_report": [], "08_seed_study": []}
    out = []
    for stage, rows in table.items():
        out.append(Phase(stage, "kernel, loads, tables, figures", "stage", 1.0))
        out += [Phase(stage, name, unit, count) for name, unit, count in rows]
    return out


def run_phases(preset) -> dict[str, list[Phase]]:
    """``phases`` of the preset's own run and of each of its training-seed runs (``STUDY_SEEDS``), by run name;
    stage 08 belongs to the preset's own run."""
    from colalib.pipeline.config import get_preset

    out = {preset.name: phases(preset)}
    for seed in STUDY_SEEDS.get(preset.name, ()):
        name = f"{preset.name}-seed{seed}"
        out[name] = [ph for ph in phases(get_preset(name)) if ph.stage != "08_seed_study"]
    return out


def load_rates(path: Path = RATES_FILE) -> dict[str, float]:
    """Seconds per unit (``benchmarks/cost_table.py``'s ``rates``); raises naming the fix when it was never run."""
    if not Path(path).exists():
        raise FileNotFoundError(f"no cost table at {path}: run `.venv/bin/python benchmarks/cost_table.py` "
                                "(a few minutes on an otherwise idle machine)")
    rates = json.loads(Path(path).read_text())["rates"]
    missing = sorted(set(UNITS) - set(rates))
    if missing:
        raise ValueError(f"{path} has no rate for {missing}: run benchmarks/cost_table.py again")
    return rates


def predict(preset, rates: dict[str, float]):
    """One row per run, stage and phase: unit, count, predicted seconds (count x the unit's rate)."""
    import pandas as pd

    rows = [{"run": run, "stage": ph.stage, "phase": ph.name, "unit": ph.unit, "count": ph.count,
             "seconds": ph.count * rates[ph.unit]} for run, table in run_phases(preset).items() for ph in table]
    return pd.DataFrame(rows)


def run_stage_seconds(preset, rates: dict[str, float]) -> dict[str, float]:
    """Predicted cold seconds of each stage of ``preset``'s own run, by stage name."""
    out: dict[str, float] = {}
    for ph in phases(preset):
        out[ph.stage] = out.get(ph.stage, 0.0) + ph.count * rates[ph.unit]
    return out


def stage_seconds(preset, rates: dict[str, float]) -> dict[str, float]:
    """Predicted seconds per ``<run>/<stage>`` (as ``make plan`` names them)."""
    table = predict(preset, rates)
    return {f"{r}/{s}": float(g["seconds"].sum()) for (r, s), g in table.groupby(["run", "stage"], sort=False)}
