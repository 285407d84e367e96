# %% [markdown]
# # 01 — Policies: DAgger warm start, actor-critic, meta training (Algorithm 1), MAML, D_z, Q functions
#
# Every trained model of the paper (see `colalib.learn.models` for the order and the warm starts): theta_c and theta_r
# (specialists of Fig. poor), theta_base (dynamic weather), theta (Algorithm 1 over {z_c, z_r}), theta_MAML, the
# meta-training data D_z that COLA adapts from, and Q_c, Q_r for the Q-mix baseline; beyond the paper, theta_aware
# (a camera policy from the mode-aware expert). Each RL run starts from a warm start: a privileged mode expert of
# stage 00 (`colalib.sim.experts`) distilled into the camera actor by DAgger (`colalib.learn.dagger`) and gated
# against its teacher on validation seeds. theta_c starts from the cloudy expert, theta_r from the rain expert,
# theta_aware from the mode-aware expert, and the meta family (theta, theta_base, theta_MAML) from the best
# mode-agnostic rule. The RL stage trains each model with the synchronous actor-critic (`colalib.learn.a2c`) on the
# aligned training objective (`colalib.learn.objective`), and each model is the snapshot with the best validation
# return. The competence table compares every policy with its own mode's expert or the reference policies on the
# paired evaluation seeds, and the headroom table says how much knowing the mode buys over theta_meta.

# %% tags=["parameters"]
PRESET = "default"  # smoke | default | paper: the sizes are in colalib.config
RECOMPUTE = None  # None: load this stage's results when they are valid, else compute; True: compute

# %%
import json
import time

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from colalib.adapt.baselines import SwitchAgent
from colalib.learn import choice, dz, models, qmodels, starts
from colalib.learn.agents import PolicyAgent
from colalib.learn.lockstep import evaluate_policy
from colalib.pipeline import notebook, results
from colalib.pipeline.config import SEED_SUFFIX
from colalib.pipeline.seeding import spawn_seeds
from colalib.report import competence, headroom, plots, stats
from colalib.sim import ACTION_NAMES, N_ACTIONS, ConstantAgent, RandomAgent
from colalib.sim.experts import driver
from colalib.sim.rollout import evaluate
from colalib.sim.weather import MODES

stage = notebook.open_stage(PRESET, "01_meta_training", RECOMPUTE)
preset, out, REUSE = stage.preset, stage.out, stage.reuse
seeds = spawn_seeds(preset.seed, preset.eval_episodes, 7)
gate_seeds = models.validation_seeds(preset, preset.gate_episodes)
# The objective ablation (four more RL runs, ~25 min each at default) runs in the preset's own run; the seed study's
# runs (PRESET-seed1, -seed2; stage 08) skip it: it explains the training objective, the study tests the claims.
ABLATION = SEED_SUFFIX.match(preset.name) is None

# %% [markdown]
# ## Warm starts: DAgger from each privileged mode expert, and their gates
#
# Each expert's teacher (`dagger.expert_teacher`: the expert's target speed and curve limit with label rules two camera
# frames can show) is distilled in its weathers (`models.role_weathers`: a specialist's in its mode's region). Round 0
# clones the teacher's own episodes; in each later round the student drives and the teacher labels every state it
# visits. The gate compares student and teacher on the same validation seeds in each weather the student is meant for
# (`models.role_modes`): the student's crash rate within 5 points of the teacher's and its mean return at least 0.9x the
# teacher's, with sampled actions. The warm start is the fitted student with its logits divided by the temperature
# chosen on the temperature seeds (`colalib.learn.temperature.sharpen`), disjoint from the gate's.

# %%
# %%compute
t0 = time.perf_counter()
experts = models.experts(preset)
roles = list(dict.fromkeys(models.warm_role(preset, n, experts) for n in models.RL_MODELS))
warm = {role: models.train_warmstart(preset, role) for role in roles}
rounds, temperatures, gates, gate_eps = [], [], [], []
for role, (actor, _, info) in warm.items():
    rounds += [{"role": role, "round": r["round"], "samples": r["samples"], "epochs": len(r["curve"]),
                **min(r["curve"], key=lambda c: c["val_loss"]),
                "driving_crash_rate": np.mean([e["collided"] for e in r["episodes"]]),
                "driving_return": np.mean([e["return"] for e in r["episodes"]])} for r in info["rounds"]]
    temperatures += [{"role": role, **r, "chosen": r["temperature"] == info["temperature"]}
                     for r in info["temperature_rows"]]
    # The gate's and the standing-car episodes are kept beside the models (keyed by the student's weights, the
    # teacher, the seeds and the code), so that this stage restarted in a later session does not drive them again.
    eps, gate = competence.warm_start_gate(preset, actor, gate_seeds, models.dagger_config(preset, role),
                                           cache_dir=models.model_dir(preset), modes=models.role_modes(preset, role))
    gates.append(gate.assign(role=role, teacher=experts[role]["name"]))
    gate_eps.append(eps.assign(role=role))
results.write_csv(out / "warm_start_rounds.csv", pd.DataFrame(rounds).drop(columns=["epoch"]))
results.write_csv(out / "warm_start_temperature.csv", pd.DataFrame(temperatures))
gate = pd.concat(gates, ignore_index=True)
results.write_csv(out / "warm_start_gate.csv", gate)
results.write_csv(out / "warm_start_gate_episodes.csv", pd.concat(gate_eps, ignore_index=True))
# The event behind the students' crashes, made certain for the mode-agnostic student: one car stands ahead in each
# episode (a record, not a gate).
standing_seeds = models.standing_car_seeds(preset)
standing_episodes, standing = competence.standing_car_table(preset, warm["agnostic"][0], standing_seeds,
                                                            models.dagger_config(preset), steps=preset.dagger_steps,
                                                            cache_dir=models.model_dir(preset))
results.write_csv(out / "warm_start_standing_car.csv", standing)
results.write_csv(out / "warm_start_standing_car_episodes.csv", standing_episodes)
t_gate = time.perf_counter() - t0
for role, (_, _, info) in warm.items():
    print(f"{role:9s} {experts[role]['name']}: {info['samples']} labelled states, {info['seconds']:.0f} s; "
          f"temperature {info['temperature']:g}")

# %%
display(pd.read_csv(out / "warm_start_rounds.csv").round(3))
display(pd.read_csv(out / "warm_start_temperature.csv").round(3))
display(pd.read_csv(out / "warm_start_standing_car.csv").round(3))
pd.read_csv(out / "warm_start_gate.csv").round(3)

# %% [markdown]
# ## RL: Algorithm 1 (theta), the specialists, the base policy, MAML and the mode-aware policy
#
# Every model trains on the aligned objective from its warm start; with more than one objective in
# `preset.specialist_objectives` the specialists train under each, and the one whose chosen snapshot returns most on
# the validation seeds is the specialist (`colalib.learn.choice`: the choice, its measured reason and the deviation).
# Each specialist starts from its own mode expert's warm start or the mode-agnostic one, whichever returns more in
# its training weathers on the validation seeds (`colalib.learn.starts`: the choice and its measured reason).

# %%
# %%compute
start_of, start_rows = {}, []
for name in choice.SPECIALISTS:
    start_of[name], rows = starts.choose_start(preset, name, warm)
    start_rows += rows
results.write_csv(out / "warm_start_choice.csv", pd.DataFrame(start_rows, columns=starts.COLUMNS))
# Independent runs from the warm starts' files: one after the other here, Ray tasks when RAY_ADDRESS is set.
runs = [(name, "aligned") for name in models.RL_MODELS if name not in choice.SPECIALISTS]
runs += [(name, obj) for obj in preset.specialist_objectives for name in choice.SPECIALISTS]
candidates = starts.train_models(preset, runs, start_of, warm)
trained, choice_rows, specialist_objective = {}, [], {}
for name in models.RL_MODELS:
    if name in choice.SPECIALISTS:
        specialist_objective[name], rows = choice.choose_objective(
            name, {obj: candidates[models.model_file(name, obj)][2] for obj in preset.specialist_objectives})
        choice_rows += rows
        trained[name] = candidates[models.model_file(name, specialist_objective[name])]
    else:
        trained[name] = candidates[name]
for name, (_, _, info) in trained.items():
    steps = info["curve"][-1]["steps"] if info["curve"] else 0
    print(f"{name:11s} {info['config']['objective']:8s} {len(info['curve']):4d} episodes, {steps:7d} steps, snapshot "
          f"at {info.get('snapshot_steps')} steps, {info['seconds']:6.0f} s")
results.write_csv(out / "objective_choice.csv", pd.DataFrame(choice_rows))
curves = pd.DataFrame([{"model": n, "objective": i["config"]["objective"], **c}
                       for n, (_, _, i) in trained.items() for c in i["curve"]])
results.write_csv(out / "learning_curves.csv", curves.drop(columns=["seconds", "wall_s"], errors="ignore"))
results.write_csv(out / "snapshot_validation.csv",
                  pd.DataFrame([r for _, _, i in candidates.values() for r in i.get("validation", [])]))

# %%
curves = pd.read_csv(out / "learning_curves.csv")
fig = plots.fig_learning_curves(curves)
stage.save_png(fig, out / "learning_curves.png")
display(pd.read_csv(out / "warm_start_choice.csv").round(3))
display(pd.read_csv(out / "objective_choice.csv").round(3))
pd.read_csv(out / "snapshot_validation.csv").round(3)

# %% [markdown]
# ## Evaluation on paired seeds: Fig. poor, the competence table and the headroom table
#
# Each policy in the weathers it is judged in, the privileged mode experts of stage 00, the switch arm (theta_c while
# the true label is cloudy, theta_r while rainy) and two reference policies (uniformly random, constant "Forward"),
# on the same episode seeds (horizon H). The specialists' own-mode rollouts are kept: they are the data of Q_c and
# Q_r.

# %%
# %%compute
# The RL policies' episodes run in lockstep (one batched forward per step, the same episodes as PolicyAgent's:
# colalib.learn.lockstep), except the specialists' own-mode rollouts, whose trajectories are kept.
agents = {name: PolicyAgent(trained[name][0]) for name in models.RL_MODELS}
agents.update({f"expert_{role}": driver(setting) for role, setting in experts.items()})
agents.update({"switch": SwitchAgent(trained["theta_c"][0], trained["theta_r"][0]),
               "random": RandomAgent(N_ACTIONS), "forward": ConstantAgent(ACTION_NAMES.index("Forward"))})
cells = [(p, m) for p in ("theta_c", "theta_r", "theta_meta", "expert_cloudy", "expert_rainy", "random", "forward")
         for m in MODES]
cells += [(p, "dynamic") for p in ("theta_meta", "theta_base", "theta_maml", "theta_aware", "switch",
                                   "expert_aware", "expert_agnostic", "random", "forward")]
rows, rollouts = [], {}
t0 = time.perf_counter()
for name, mode in cells:
    keep = (name, mode) in (("theta_c", "cloudy"), ("theta_r", "rainy"))
    if name in models.RL_MODELS and not keep:
        df, trajs = evaluate_policy(preset, mode, trained[name][0], seeds, desc=f"{name} {mode}"), None
    else:
        df, trajs = evaluate(preset, mode, agents[name], seeds, keep_trajectories=keep, desc=f"{name} {mode}")
    rows.append(df.assign(policy=name, mode=mode))
    if keep:
        rollouts[name] = trajs
t_eval = time.perf_counter() - t0
results.write_csv(out / "evaluation_episodes.csv", pd.concat(rows, ignore_index=True))

# %%
episodes = pd.read_csv(out / "evaluation_episodes.csv")
summary = pd.DataFrame([{"policy": p, "mode": m, **stats.summarize(g["reward"]), "mean_speed": g["mean_speed"].mean(),
                         "crash_rate": g["collided"].mean()}
                        for (p, m), g in episodes.groupby(["policy", "mode"], sort=False)])
results.write_csv(out / "evaluation_summary.csv", summary)
table = competence.competence_table(episodes, seeds)
results.write_csv(out / "competence.csv", table)
room = headroom.headroom_table(episodes, seeds)
results.write_csv(out / "headroom.csv", room)
display(summary.round(2))
display(room.round(2))
table.round(3)

# %%
fig = plots.fig_poor(summary[summary["policy"].isin(["theta_c", "theta_r"])])
fig_paths = stage.save_figure(fig, "fig_poor")
def paired(col, a, b):
    """Paired difference a - b of an episode column over the shared seeds: (policy, mode) tuples."""
    x = episodes.set_index(["policy", "mode", "seed"]).sort_index()[col]
    return stats.paired_difference(x.loc[a].loc[seeds].to_numpy(), x.loc[b].loc[seeds].to_numpy())

diffs = {
    "theta_c drops from cloudy to rainy": paired("reward", ("theta_c", "rainy"), ("theta_c", "cloudy")),
    "theta_r drops from rainy to cloudy": paired("reward", ("theta_r", "cloudy"), ("theta_r", "rainy")),
    "theta_r is slower than theta_c in rain": paired("mean_speed", ("theta_r", "rainy"), ("theta_c", "rainy")),
}
transfer = {k: bool(d["ci_hi"] < 0) for k, d in diffs.items()}  # the whole paired CI below zero
lines = [f"- {r.policy} in {r.mode}: crash rate {r.crash_rate:.2f} (bar <= {r.crash_limit:.2f}), mean reward "
         f"{r.mean_reward:.1f} vs {r.reference} {r.reference_reward:.1f}: {'passes' if r.passed else '**below bar**'}"
         for r in table.itertuples()]
lines += [f"- {k}: {'yes' if transfer[k] else '**no** (the paper effect does not appear at this preset)'}; paired "
          f"difference {d['mean']:.3g} [95 % CI {d['ci_lo']:.3g}, {d['ci_hi']:.3g}]" for k, d in diffs.items()]
title = "Are the policies competent, and do the specialists transfer? (95 % bootstrap CIs, paired seeds)"
display(Markdown("\n".join([title, *lines])))

# %% [markdown]
# ## Objective ablation: the specialists under each training objective, on the evaluation seeds
#
# theta_c in cloudy and theta_r in rain trained under each objective, the aligned return, the [-1, 1] clip of the env
# reward (what this artifact trained with before) and sign() (the paper's wording), from the same warm start with the
# same seeds, budget and snapshot rule, evaluated on the same paired seeds as the models above. The specialist is the
# one the validation seeds chose (`objective_choice.csv`); its episodes are those of the evaluation above. (Not in the
# seed study's runs: ``ABLATION``.)

# %%
# %%compute
t0 = time.perf_counter()
from colalib.learn.objective import OBJECTIVES

runs = [(name, objective) for objective in OBJECTIVES for name in choice.SPECIALISTS] if ABLATION else []
ablation, ablation_info = [], {}
ablated = starts.train_models(preset, runs, start_of, warm) if runs else {}
for (name, objective), (actor, _, info) in zip(runs, ablated.values()):
    mode = models.RL_MODELS[name]
    ablation_info[models.model_file(name, objective)] = {"key": info["key"], "seconds": info["seconds"],
                                                         "snapshot_steps": info.get("snapshot_steps")}
    if objective == specialist_objective[name]:  # the specialist itself: its episodes above
        df = episodes[(episodes["policy"] == name) & (episodes["mode"] == mode)].drop(columns=["policy", "mode"])
    else:
        df = evaluate_policy(preset, mode, actor, seeds, desc=f"{name} ({objective}) {mode}")
    ablation.append(df.assign(policy=name, mode=mode, objective=objective,
                              chosen=objective == specialist_objective[name]))
t_ablation = time.perf_counter() - t0
if ABLATION:
    results.write_csv(out / "objective_ablation_episodes.csv", pd.concat(ablation, ignore_index=True))

# %%
abl = pd.read_csv(out / "objective_ablation_episodes.csv") if ABLATION else pd.DataFrame(
    columns=["policy", "mode", "objective", "chosen", "seed", "reward"])
ref = abl[abl["objective"] == "aligned"].set_index(["policy", "seed"])["reward"]
ablation_table = pd.DataFrame([
    {"policy": p, "mode": m, "objective": o, "chosen": bool(g["chosen"].iloc[0]), **stats.summarize(g["reward"]),
     "crash_rate": g["collided"].mean(), "mean_speed": g["mean_speed"].mean(),
     **{f"minus_aligned_{k}": v for k, v in stats.paired_difference(
         g.set_index("seed").loc[seeds, "reward"].to_numpy(), ref.loc[p].loc[seeds].to_numpy()).items()
        if k in ("mean", "ci_lo", "ci_hi")}}
    for (p, m, o), g in abl.groupby(["policy", "mode", "objective"], sort=False)])
if ABLATION:
    results.write_csv(out / "objective_ablation.csv", ablation_table)
ablation_table.round(3)

# %% [markdown]
# ## D_z: trajectories of the meta policy theta under z_c and z_r

# %%
# %%compute
t0 = time.perf_counter()
dz_root = dz.record(preset, trained["theta_meta"][0], trained["theta_meta"][2]["key"])
from colalib.learn.trajectories import DzStore

store = DzStore(dz_root)
t_dz = time.perf_counter() - t0
dz_info = {m: store.lengths(m) for m in store.modes}
size_mb = sum(p.stat().st_size for p in dz_root.glob("*/*.npz")) / 1e6
print({m: (len(v), int(np.mean(v))) for m, v in dz_info.items()}, f"{size_mb:.1f} MB, {t_dz:.0f} s")

# %% [markdown]
# ## Q_c and Q_r: fitted Q iteration (max-over-actions targets, over the actions the specialist supports: BCQ) on
# the specialists' own rollouts

# %%
# %%compute
t0 = time.perf_counter()
# Q_c and Q_r are independent fits: one process each.
q_models = qmodels.fit_q_models(preset, {qname: (rollouts[pname], *trained[pname][:2], trained[pname][2]["key"])
                                        for qname, pname in (("Q_c", "theta_c"), ("Q_r", "theta_r"))})
for qname, (_, info) in q_models.items():
    print(qname, "held-out TD error per iteration", [round(c["val_td_error"], 4) for c in info["curve"]],
          f"{info['seconds']:.0f} s")
    print("   BCQ's support:", info["support"])
t_q = time.perf_counter() - t0

# %%
# %%compute
outputs = [*fig_paths, out / "learning_curves.csv", out / "learning_curves.png", out / "evaluation_episodes.csv",
           out / "evaluation_summary.csv", out / "competence.csv", out / "headroom.csv", out / "warm_start_rounds.csv",
           out / "warm_start_temperature.csv",
           out / "warm_start_gate.csv", out / "warm_start_gate_episodes.csv", out / "warm_start_standing_car.csv",
           out / "warm_start_standing_car_episodes.csv", out / "snapshot_validation.csv", out / "objective_choice.csv",
           out / "warm_start_choice.csv",
           *([out / "objective_ablation_episodes.csv", out / "objective_ablation.csv"] if ABLATION else [])]
warmstarts = {role: {"key": i["key"], "seconds": i["seconds"], "samples": i["samples"], "config": i["config"],
                      "temperature": i["temperature"], "expert": experts[role]["name"],
                      "gate_passed": {r.mode: bool(r.passed) for r in gate[gate["role"] == role].itertuples()}}
              for role, (_, _, i) in warm.items()}
stage.finish({
    "models": {n: {"key": i["key"], "trainer": i["trainer"],
                   "warm_start": start_of.get(n, models.warm_role(preset, n, experts)),
                   "objective": i["config"]["objective"],
                   "file": models.model_file(n, i["config"]["objective"]), "episodes": len(i["curve"]),
                   "seconds": i["seconds"], "config": i["config"], "snapshot": i.get("snapshot"),
                   "snapshot_steps": i.get("snapshot_steps")}
               for n, (_, _, i) in trained.items()},
    "objective_choice": {"candidates": list(preset.specialist_objectives), "chosen": specialist_objective,
                         "candidate_models": {
                             f: {k: candidates[f][2].get(k) for k in ("key", "seconds", "snapshot_steps")}
                             for f in (models.model_file(n, o) for n in choice.SPECIALISTS
                                       for o in preset.specialist_objectives)}},
    # "warmstart": the mode-agnostic one (the meta family's); "warmstarts": every role's, with its expert's setting.
    **{"warmstart": warmstarts["agnostic"], "warmstarts": warmstarts, "experts": experts},
    "start_choice": start_rows,
    "validation_seeds": {"warm_start_gate": gate_seeds, "snapshot_choice": models.validation_seeds(preset),
                         "start_choice": models.validation_seeds(preset),
                         "objective_choice": models.validation_seeds(preset),
                         "warm_start_temperature": warm["agnostic"][2]["temperature_seeds"],
                         "warm_start_standing_car": standing_seeds},
    "competence": {f"{r.policy}@{r.mode}": bool(r.passed) for r in table.itertuples()},
    "headroom": {"gate": headroom.GATE, "has_headroom": headroom.has_headroom(room),
                 "rows": room.to_dict("records")},
    "objective_ablation": ablation_info,
    "dz": {"episodes": dz_info, "megabytes": size_mb},
    "q": {n: {"seconds": i["seconds"], "samples": i["samples"]} for n, (_, i) in q_models.items()},
    "seconds": {"warm_start_and_gate": t_gate, "evaluation": t_eval, "objective_ablation": t_ablation, "dz": t_dz,
                "q": t_q}, "transfer": transfer,
    "transfer_differences": diffs},
    seeds, outputs)

# %%
# NBVAL_CHECK_OUTPUT
manifest = json.loads((out / "manifest.json").read_text())
for row in summary.itertuples():
    print(row.policy, row.mode, "reward", round(row.mean, 1), "speed", round(row.mean_speed, 2))
print("D_z episodes", {m: len(v) for m, v in manifest["params"]["dz"]["episodes"].items()})

# %%
# NBVAL_CHECK_OUTPUT
print("objective ablation", {f"{r.policy} {r.objective}": (round(r.mean, 1), round(r.crash_rate, 2))
                             for r in ablation_table.itertuples()})
print("objective choice", {f"{r.policy} {r.objective}": (round(r.validation_mean_reward, 1), r.chosen)
                           for r in pd.read_csv(out / "objective_choice.csv").itertuples()})
print("start choice", {f"{r.model} {r.candidate} {r.mode}": (round(r.mean_reward, 1), r.chosen)
                       for r in pd.read_csv(out / "warm_start_choice.csv").itertuples()})
print("competence", {f"{r.policy}@{r.mode}": (round(r.crash_rate, 2), round(r.mean_reward, 1), r.passed)
                     for r in table.itertuples()})
print("gate", {f"{r.role}@{r.mode}": (round(r.student_return, 1), round(r.teacher_return, 1), r.passed)
               for r in pd.read_csv(out / "warm_start_gate.csv").itertuples()})
print("headroom", {f"{r.policy} - {r.reference}@{r.mode}": (round(r.difference, 1), round(r.ci_lo, 1),
                                                             round(r.ci_hi, 1)) for r in room.itertuples()})
print("standing car", {r.mode: (round(r.student_crash_rate, 2), round(r.teacher_crash_rate, 2))
                       for r in pd.read_csv(out / "warm_start_standing_car.csv").itertuples()})
for k, d in diffs.items():
    print("transfer", k, round(d["mean"], 1), [round(d["ci_lo"], 1), round(d["ci_hi"], 1)])
