"""Stage 01: every trained model of the paper, cached under ``results/<preset>/models/``.

Order and warm starts (each documented in the module that trains it):

1. the warm starts: each privileged mode expert of ``colalib.sim.experts`` (chosen on its validation seeds, the
   choice shared with stage 00) distilled into the camera actor by DAgger (``colalib.learn.dagger``) in the weathers
   it is chosen in (``ROLE_WEATHERS``), and gated against its teacher on validation seeds by stage 01's notebook:
   ``warmstart`` (the best mode-agnostic rule), ``warmstart_cloudy``, ``warmstart_rainy``, ``warmstart_aware``;
2. ``theta_meta``  Algorithm 1 over {z_c, z_r} (``a2c`` mode ``meta``), from the mode-agnostic warm start;
3. ``theta_c``, ``theta_r``  actor-critic in the stationary cloudy / rainy mode (the specialists of Fig. poor), each
   from its own mode's expert (``WARM_STARTS``), trained under every objective of ``preset.specialist_objectives``
   (files ``<name>_<objective>.pt`` beyond the first); stage 01 keeps the one chosen on the validation seeds
   (``colalib.learn.choice``, which this module does not import);
4. ``theta_base``  actor-critic under dynamic weather (the paper's base policy), from the mode-agnostic warm start;
5. ``theta_maml``  first-order MAML over {z_c, z_r} (``a2c`` mode ``maml``), from the mode-agnostic warm start;
6. ``theta_aware`` (beyond the paper) actor-critic under dynamic weather from the mode-aware expert's warm start: a
   camera policy that may learn to see the rain, the reference arm of stage 03;
7. ``D_z``         trajectories of theta_meta under z_c and z_r (``colalib.learn.dz.record``);
8. ``Q_c``, ``Q_r``  Q functions of theta_c / theta_r on their own rollouts (``colalib.learn.qlearning``, cached by
   ``colalib.learn.qmodels``).

Why each specialist starts from its own mode's expert: from one mode-agnostic teacher, RL with the KL term kept
every policy near it (in the shipped runs before 2026-12-24 theta_c, theta_r and theta_meta drove within 0.02 of
each other's speed in both weathers), so there was nothing for adaptation to recover. The meta family keeps the
mode-agnostic start (the rule that is safe everywhere, not the best in either mode): the start the paper's meta
learning assumes. ``Preset.teachers = "one"`` starts every model from the mode-agnostic warm start instead.

RL runs 2 to 5 use the synchronous trainer (``colalib.learn.a2c``, ``preset.trainer = "a2c"``) on the aligned
training objective (``colalib.learn.objective``), each from a copy of the warm start: first the critic alone learns
the warm start's returns (``critic_warmup_steps``), then actor and critic learn with a constant KL term toward the
warm start (kickstarting). Each run keeps ``preset.snapshots`` snapshots; the one with the best mean return
on validation seeds (``validation_seeds``, disjoint from every evaluation stream) in the model's own mode(s) is the
model (``choose_snapshot``), and the choice is recorded in the model's info. ``preset.trainer = "a3c"`` trains with
the paper's asynchronous A3C (``colalib.learn.a3c``) from the same warm start instead (no snapshots).

What RL adds to the warm start, measured (the specialists' bars are not met yet): in the third full default run
(7602ef1) theta_c's six snapshots returned 92.5-97.0 on the validation seeds (V 0.80-0.83, the warm start's) and
theta_r's flipped between 16-17 and 99-100 (one crash in 10 or none). Probes, default preset, 20 validation seeds
(``validation_seeds(preset, 20)``; the fast scripted driver returns 124.8 there, 0.9x of it is 112.3), snapshots
by env steps: entropy weight 0.001: 87.2 / 94.4 / 95.6 at 50k / 100k / 150k; KL weight 0.02: 32.2 / 51.5 / 98.2
(15 / 10 / 0 % crashes); from the dithered warm start (``dagger.TEACHER_DITHER``; 100k / 200k / 300k): cloudy 99.1 /
101.7 / 101.4, rain -14.0 / -27.9 / -49.7 (15 / 20 / 25 % crashes); the same with 64-step returns: cloudy 96.8 /
32.9 / 11.3 (0 / 10 / 15 %), rain -19.8 / -15.9 / -18.5 (15 % each); from the dithered fit unsharpened (T = 1;
50k / 100k / 150k): cloudy 52.9 / 50.0 / 67.0 (10 / 10 / 5 %), rain -37.0 / -61.7 / -10.8 (20 / 25 / 15 %); with the
asymmetric critic (``CRITIC_INPUT = "privileged"``): cloudy 57.7 / 101.2 / 87.0 (10 / 0 / 5 %), rain -28.7 / -73.9
/ -11.8 (20 / 25 / 15 %). Those rain crashes are mostly two scenes: the 6th and 17th of the 20 seeds crashed every
rain snapshot above, and they crash the warm start too (the gate of the fourth full run, same teacher and DAgger
sizes: sampled, its student crashed on them and on the 20th of the 30 gate seeds), so RL inherits them. On 40 seeds
of an unused stream (``spawn_seeds(seed, 40, 99)``: the fast driver returns 129.2 in cloudy there, bar 116.3; the
slow one 81.0 in rain, bar 72.9) the warm start returned 102.1 / 104.2 (cloudy / rain, no crash) and the dithered
runs' snapshots, camera critic: cloudy 110.6 (200k), 109.5
(300k), rain 101.9 (300k, 1 crash, 113.8 without it); privileged critic: cloudy 112.3 (300k), rain 113.6 (100k),
114.7 (300k), no crash. So RL does improve the warm start (faster, V 0.85 -> 0.89-0.91) and the 20 validation seeds
held scenes both fail in; theta_r passes its bar on those 40 seeds and theta_c is at 0.85-0.87x of the fast
driver. Over the 60 seeds the two critics differ within the noise (camera: 106.8 / 51.4 with 0 / 6 crashes;
privileged: 103.9 / 72.5 with 1 / 3), so the paper's camera critic stays the default. PPO's clipped update
(``A2CConfig.update = "ppo"``, 64-step rollouts, 4 epochs of 4 minibatches, clip 0.2, GAE 0.95; privileged critic;
cloudy; 3322 s of training for 300k steps beside another probe, 2.6x the A2C probe's): validation 5.3 / 35.8 / 84.3
at 100k / 200k / 300k (15 / 5 / 10 % crashes), on the 40 other seeds 96.8 (100k) and 107.0 (300k), no crash: slower
than A2C (V 0.82-0.88), so it stays an option.

Every number in the paragraph above was measured before ``ce3f88e``, whose fix of the gap to the car ahead
(``colalib.sim.road.LoopRoad.front_gap``: a car past an arc's end came out behind the ego, and every scripted
driver braked for it) changed the teacher's labels and raised the stage-00 drivers' returns on the evaluation seeds
from 130.7 / 80.6 to 135.5 / 86.2 (fast in cloudy / slow), so the specialists' bars rose to 122.0 and 77.6.

A model file is reused only when its key (code of the modules it depends on, its configuration and its parents'
keys) matches, so editing the code or the preset retrains exactly what changed. Model files store the weights in
float16 (half the bytes, so a preset's models fit in git) and every use of a model reads its file, so every number
comes from the rounded weights; snapshots are rounded the same way before they are validated.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import torch

from colalib.learn import a2c, a3c, dagger
from colalib.learn import temperature as sharpening
from colalib.learn.modelfile import MODEL_CODE_EXCLUDE, half, load, make_key, model_key, rounded, save  # noqa: F401
from colalib.learn.nets import Actor, Critic
from colalib.pipeline import results

RL_MODELS = {"theta_meta": "meta", "theta_c": "cloudy", "theta_r": "rainy", "theta_base": "dynamic",
             "theta_maml": "maml", "theta_aware": "dynamic"}
WARM_STARTS = {"theta_meta": "agnostic", "theta_c": "cloudy", "theta_r": "rainy", "theta_base": "agnostic",
               "theta_maml": "agnostic", "theta_aware": "aware"}
"""The expert (``colalib.sim.experts.ROLES``) whose warm start each RL model starts from (``Preset.teachers =
"experts"``)."""
ROLE_WEATHERS = {"cloudy": ("cloudy",), "rainy": ("rainy",), "aware": ("dynamic",),
                 "agnostic": ("cloudy", "rainy", "dynamic")}
"""The weathers each expert's DAgger data is recorded in: the one it is chosen in; the mode-agnostic rule, which
every model of the meta family starts from, in all three."""
ROLE_MODES = {"cloudy": ("cloudy",), "rainy": ("rainy",), "aware": ("dynamic",), "agnostic": ("cloudy", "rainy")}
"""The weathers each warm start's temperature is chosen and its gate is run in."""
FINE_TUNE_LR = (1e-5, 1e-6)
"""The legacy A3C option's learning rates (the paper's schedule from its second stage)."""

# The synchronous trainer's settings for every RL model (sizes come from the preset).
LR_ACTOR = 1e-4
"""Actor learning rate (half the trainer's default: the warm start is worth keeping)."""
LR_CRITIC = 3e-4
KL_COEF = 0.1
"""Kickstarting weight toward the warm start; with ``KL_ANNEAL`` > 0 it falls linearly to 0 over that share of the
run. Chosen on the snapshot-validation seeds (theta_c in cloudy from the d10 DAgger student at T = 0.25, 150k
steps, 5 snapshots on 10 validation seeds): at 0.5 the sharpened warm start did not move (validation return
66.2 / 65.9 / 65.8 / 65.7 / 65.1, the same one crash in 10 at every snapshot), at 0.1 it did (65.4 / 63.9 / 65.2 /
66.9 / 94.9, the last without a crash; training episodes reached V 0.91-0.97 in the last 30k steps). (From the
unsharpened students of earlier probes, 0.5 was what kept RL from collapsing: ``KL_ANNEAL``.) Re-probed on the fixed env
(0fc39dc; session 15, theta_c in cloudy from the shipped warm start, 140k of 300k steps, training episodes): with
the term off and the trainer's default actor rate 2e-4, training episodes sped up from V 0.89-0.93 to V 0.99-1.02
within 60k steps and crashed in 74 / 63 / 48 % of them per 30k steps (returns -419 / -302 / -144), where with 0.1 the
same run's training episodes stayed at V 0.87-0.96, returns 107-125, no crash after 60k steps; so the term stays.
At 0.03 (same run, 300k steps): validation 114.7 / 113.3 / 110.5 / 105.9 (1 crash in 30) / 115.9 / 113.9, V 0.89-0.91,
vs 110.5-114.1 at 0.1: the weight is not what holds theta_c at the warm start's speed; 0.1 stays."""
KL_ANNEAL = 0.0
"""0: constant. Chosen on validation seeds (theta_c in cloudy from the same warm start, 150k steps, 5 snapshots on 10
validation seeds): annealed over 0.75 of the run, the runs collapsed once the term was gone (last snapshot -302,
70 % crashes; theta_r in rain: -10 at V 0.02); constant, the last snapshot held 71 with no crash, the best one was
the same (79.9 annealed, 78.7 constant)."""
GAMMA = 0.99
"""Discount of the RL runs (the paper's A3C value)."""
TEACHER_COEF = 0.0
"""Weight of the privileged teacher's cross-entropy on car-following states during RL (``A2CConfig.teacher_coef``).
Probed once (``tools/teacher_ce_probe.py``, ``results/probes/teacher_ce_default-seed1_theta_c_0.5.json``): seed 1's
theta_c, whose shipped model misses its bar by a rear-end crash, trained as here but with 0.5. No crash in any of its
240 training episodes, its six snapshots' 180 validation episodes or 60 probe episodes (the shipped run: 3 of 60 on
the same probe seeds, and crashes at three of its six snapshots), but slower (V 0.91 against 0.95), so its return on
the probe seeds sits just above the bar's 0.9x of the 14 m/s driver. Seed 0's theta_c, the same probe
(``teacher_ce_default_theta_c_0.5.json``): no crash in 60 (nor the shipped model), but slower at every snapshot (V
0.81-0.91 on the validation seeds against the shipped run's 0.93-0.96) and on the probe seeds 129.0 against the
shipped 141.4 (-12.4 [-17.7, -6.9]) and the driver's 147.2: 0.88x, below the bar (margin -3.5 [-9.2, +1.6]). The
car-following term trades speed for safety, and at 0.5 costs seed 0's theta_c its bar. The one-sided variant
(``teacher_states = "braking"``: only the following states whose label brakes) at seed 1, 0.5
(``teacher_ce_default-seed1_theta_c_0.5_braking.json``): again no crash in 60 (shipped 3), again slower (V 0.88;
115.7 against the driver's 131.2 on the probe seeds, 0.88x, margin -2.3 [-10.0, +4.4]). Of three probes two fall
below the speed bar and one sits just above it: it stays 0, and the retrain relies on its warm starts (more DAgger
data per round) for safety."""
CRITIC_INPUT = "camera"
"""What the RL runs' critic sees (``A2CConfig.critic_input``): ``camera`` (the paper's) or ``privileged`` (an
asymmetric critic on the simulator state; the model file then holds a camera critic fitted afterwards on the chosen
snapshot's returns for ``CAMERA_CRITIC_FIT`` x ``preset.critic_warmup_steps`` env steps, ``a2c.fit_camera_critic``)."""
CAMERA_CRITIC_FIT = 3
"""Camera-critic fit after a privileged-critic run, in units of the preset's critic warm-up."""


def model_dir(preset) -> Path:
    return results.results_dir(preset.name, "models")


def load_actor_critic(preset, name: str) -> tuple[Actor, Critic, dict]:
    """Load a trained policy by name; a missing file names the make target that produces it."""
    state = load(model_dir(preset) / f"{name}.pt")
    if state is None:
        raise FileNotFoundError(f"no model {name!r} for preset {preset.name!r}; run "
                                f"`make figures PRESET={preset.name}` (stage 01_meta_training) first")
    actor, critic = Actor(), Critic()
    actor.load_state_dict(state["actor"])
    critic.load_state_dict(state["critic"])
    return actor.eval(), critic.eval(), state["info"]


def experts(preset) -> dict[str, dict]:
    """The mode experts' settings (``colalib.sim.experts.chosen_experts``, shared with stage 00 through this
    folder)."""
    from colalib.sim.experts import chosen_experts

    return chosen_experts(preset, model_dir(preset))[0]


def warm_role(preset, name: str) -> str:
    """The expert whose warm start the RL model ``name`` starts from."""
    _check_name(name)
    return WARM_STARTS[name] if preset.teachers == "experts" else "agnostic"


def _check_role(role: str) -> None:
    if role not in ROLE_WEATHERS:
        raise ValueError(f"unknown expert role {role!r}; one of {sorted(ROLE_WEATHERS)}")


def warm_file(role: str, kind: str = "warmstart") -> str:
    """The file stem of a role's warm start (``kind = "warmstart"``) or fitted student (``"dagger_student"``): the
    mode-agnostic one's without a suffix."""
    _check_role(role)
    return kind if role == "agnostic" else f"{kind}_{role}"


def dagger_config(preset, role: str = "agnostic") -> dagger.DaggerConfig:
    """DAgger from the ``role`` expert's teacher (``dagger.expert_teacher``) in its ``ROLE_WEATHERS``."""
    _check_role(role)
    return dagger.DaggerConfig(episodes_per_mode=preset.dagger_episodes, steps=preset.dagger_steps,
                               rounds=preset.dagger_rounds, max_epochs=preset.dagger_max_epochs, seed=preset.seed,
                               weathers=ROLE_WEATHERS[role], teacher=dagger.expert_teacher(experts(preset)[role]))


def validation_seeds(preset, n: int | None = None) -> list[int]:
    """Seeds for every choice made on data (warm-start gate, snapshot choice): spawn key 12, disjoint from the
    evaluation streams (``colalib.pipeline.seeding``)."""
    from colalib.pipeline.seeding import spawn_seeds

    return spawn_seeds(preset.seed, preset.val_episodes if n is None else n, 12)


def _rl_seed(preset, name: str) -> int:
    from colalib.pipeline.seeding import spawn_seeds

    return spawn_seeds(preset.seed, len(RL_MODELS), 5)[list(RL_MODELS).index(name)]


def a2c_config(preset, name: str) -> a2c.A2CConfig:
    steps = preset.meta_steps if RL_MODELS[name] in a2c.BATCHED else preset.rl_steps
    return a2c.A2CConfig(mode=RL_MODELS[name], max_steps=steps, n_envs=preset.a2c_envs, workers=preset.a2c_workers,
                         gamma=GAMMA, lr_actor=LR_ACTOR, lr_critic=LR_CRITIC, kl_coef=KL_COEF,
                         teacher_coef=TEACHER_COEF, critic_input=CRITIC_INPUT,
                         kl_anneal_steps=int(KL_ANNEAL * steps), critic_warmup_steps=preset.critic_warmup_steps,
                         horizon=preset.horizon, delta_t=preset.delta_t, n_npc=preset.n_npc, world=preset.world,
                         seed=_rl_seed(preset, name), snapshots=preset.snapshots)


def a3c_config(preset, name: str) -> a3c.A3CConfig:
    steps = preset.meta_steps if RL_MODELS[name] in a2c.BATCHED else preset.rl_steps
    return a3c.A3CConfig(mode=RL_MODELS[name], max_steps=steps, max_episodes=preset.rl_max_episodes,
                         workers=preset.a3c_workers, horizon=preset.horizon, delta_t=preset.delta_t,
                         n_npc=preset.n_npc, world=preset.world, seed=_rl_seed(preset, name),
                         lr_schedule=FINE_TUNE_LR)


def temperature_seeds(preset, n: int | None = None) -> list[int]:
    """Seeds on which the warm start's temperature is chosen (``sharpening.choose_temperature``): spawn key 14, disjoint
    from the gate's and the snapshots' (key 12) and from every evaluation stream."""
    from colalib.pipeline.seeding import spawn_seeds

    return spawn_seeds(preset.seed, preset.temperature_episodes if n is None else n, 14)


def standing_car_seeds(preset, n: int | None = None) -> list[int]:
    """Seeds of the standing-car table (``colalib.report.competence.standing_car_table``; as many as the gate's by
    default): spawn key 15, disjoint from the gate's, the temperature's and every evaluation stream."""
    from colalib.pipeline.seeding import spawn_seeds

    return spawn_seeds(preset.seed, preset.gate_episodes if n is None else n, 15)


def student_key(preset, role: str = "agnostic") -> str:
    """The key of a role's fitted DAgger student: the code of ``dagger`` (and what it imports), its configuration
    (the teacher's settings in it) and the env's preset fields (``dagger`` reads the preset only through
    ``make_env``; the temperature and later choices are not in it). Computed without loading or training anything."""
    from colalib.sim.env import PRESET_FIELDS

    return model_key(preset, warm_file(role, "dagger_student"), (dagger.__name__,),
                     dataclasses.asdict(dagger_config(preset, role)), fields=PRESET_FIELDS)


def train_student(preset, role: str = "agnostic", progress: bool = True) -> tuple[Actor, dict]:
    """A role's fitted DAgger student (trained or loaded from ``dagger_student[_<role>].pt``) and its info (rounds,
    samples, seconds, config, key)."""
    key, path = student_key(preset, role), model_dir(preset) / f"{warm_file(role, 'dagger_student')}.pt"
    state = load(path, key)
    if state is None:
        t0 = time.perf_counter()
        cfg = dagger_config(preset, role)
        actor, record = dagger.train(preset, cfg, progress=progress)
        info = {"key": key, "role": role, "rounds": record["rounds"], "samples": record["rounds"][-1]["samples"],
                "seconds": time.perf_counter() - t0, "config": dataclasses.asdict(cfg)}
        save(path, key, info, actor=actor)
        state = load(path, key)
    actor = Actor()
    actor.load_state_dict(state["actor"])
    return actor.eval(), state["info"]


def warmstart_key(preset, role: str = "agnostic") -> str:
    """The key of a role's warm start (its student's key, the candidate temperatures and their seeds), computed
    without loading or training anything."""
    return model_key(preset, warm_file(role), (dagger.__name__, sharpening.__name__), student_key(preset, role),
                     list(preset.warm_temperatures), temperature_seeds(preset), list(ROLE_MODES[role]))


def train_warmstart(preset, role: str = "agnostic", progress: bool = True) -> tuple[Actor, Critic, dict]:
    """A role's warm start: its DAgger student (``train_student``) sharpened by the temperature chosen on the
    temperature seeds in ``ROLE_MODES[role]`` (``sharpening.choose_temperature`` over ``preset.warm_temperatures``).
    The critic in the file is an untrained one of the run's seed: each RL run fits its own critic first. Its info
    adds ``temperature`` and ``temperature_rows`` (every candidate's validation numbers) to the student's. A current
    warm-start file is used as it is: the student is neither loaded nor trained (``student_key``)."""
    seeds, key = temperature_seeds(preset), warmstart_key(preset, role)
    path = model_dir(preset) / f"{warm_file(role)}.pt"
    if load(path, key) is None:
        student, sinfo = train_student(preset, role, progress)
        t0 = time.perf_counter()
        temperature, rows = sharpening.choose_temperature(preset, student, preset.warm_temperatures, seeds,
                                                          modes=ROLE_MODES[role], progress=progress)
        torch.manual_seed(preset.seed)
        info = {**sinfo, "key": key, "student_key": sinfo["key"], "temperature": temperature,
                "temperature_rows": rows, "temperature_seeds": seeds,
                "seconds_temperature": time.perf_counter() - t0}
        save(path, key, info, actor=sharpening.sharpen(student, temperature), critic=Critic())
    return load_actor_critic(preset, warm_file(role))


def model_modes(name: str) -> tuple[str, ...]:
    """The weathers a model is chosen (and gated) in: its own mode; both of Z for theta_meta; dynamic for the
    base policy and for unadapted theta_MAML."""
    from colalib.sim.weather import MODES

    return {"meta": MODES, "maml": ("dynamic",)}.get(RL_MODELS[name], (RL_MODELS[name],))


def choose_snapshot(preset, name: str, snapshots: list[dict], n_jobs: int = 2,
                    progress: bool = True) -> tuple[int, list[dict]]:
    """The snapshot with the best mean return over ``model_modes(name)`` on the validation seeds (sampled actions,
    as evaluation acts; episodes in lockstep, ``colalib.learn.lockstep``). Returns (its index, one row per snapshot
    and mode: steps, mean return, crash rate)."""
    from colalib.learn.lockstep import evaluate_policy

    seeds, rows, score = validation_seeds(preset), [], []
    for i, snap in enumerate(snapshots):
        actor = Actor()
        actor.load_state_dict(snap["actor"])
        per_mode = []
        for mode in model_modes(name):
            df = evaluate_policy(preset, mode, actor.eval(), seeds, n_jobs=n_jobs, progress=progress,
                                 desc=f"validate {name} {i + 1}/{len(snapshots)} {mode}")
            per_mode.append(float(df["reward"].mean()))
            rows.append({"model": name, "snapshot": i, "steps": snap["steps"], "mode": mode,
                         "episodes": len(seeds), "mean_reward": per_mode[-1],
                         "crash_rate": float(df["collided"].mean()), "mean_speed": float(df["mean_speed"].mean())})
        score.append(sum(per_mode) / len(per_mode))
    best = max(range(len(snapshots)), key=lambda i: (score[i], i))  # ties: the later snapshot
    return best, rows


def rounded_snapshots(run) -> list[dict]:
    """An A2C run's snapshots with their actor and critic rounded as a model file stores them (``rounded``): what
    the snapshot choice evaluates is what the chosen model's file gives back."""
    return [{**snap, "actor": rounded(snap["actor"]), "critic": rounded(snap["critic"])} for snap in run.snapshots]


def model_file(name: str, objective: str = "aligned") -> str:
    """A model's file stem: its name, with the training objective appended when it is not the default one."""
    return name if objective == "aligned" else f"{name}_{objective}"


def _check_name(name: str) -> None:
    if name not in RL_MODELS:
        raise ValueError(f"unknown RL model {name!r}; one of {sorted(RL_MODELS)}")


def _rl_plan(preset, name: str, objective: str, init_key: str):
    """(config, cache key, file stem) of one RL model."""
    _check_name(name)
    if objective != "aligned" and preset.trainer != "a2c":
        raise ValueError(f"the objective ablation ({objective!r}) needs trainer 'a2c', the preset has "
                         f"{preset.trainer!r}")
    module = a2c if preset.trainer == "a2c" else a3c
    cfg = (a2c_config if preset.trainer == "a2c" else a3c_config)(preset, name)
    if objective != "aligned":
        cfg = dataclasses.replace(cfg, objective=objective)
    key = model_key(preset, name, (module.__name__, __name__), dataclasses.asdict(cfg), init_key,
                    validation_seeds(preset))
    return cfg, key, model_file(name, objective)


def rl_job(preset, name: str, objective: str, init_actor: dict, init_critic: dict, init_key: str,
           progress: bool = False) -> tuple[dict, dict, dict]:
    """Train one RL model from the warm-start state dicts and choose its snapshot: (actor state, critic state,
    info). A pure function of its arguments (one torch thread for the rollout, as everywhere), so it runs the same
    in this process or as a Ray task (``train_models``)."""
    torch.set_num_threads(1)
    cfg, key, stem = _rl_plan(preset, name, objective, init_key)
    actor, critic = Actor(), Critic()
    actor.load_state_dict(init_actor)
    critic.load_state_dict(init_critic)
    t0 = time.perf_counter()
    ckpt = model_dir(preset) / f"{stem}.{key}.ckpt"  # never resumes another configuration's or parent's run
    info = {"key": key, "trainer": preset.trainer, "config": dataclasses.asdict(cfg)}
    if preset.trainer == "a2c":
        privileged = cfg.critic_input == "privileged"  # its critic starts fresh (seeded); the camera one waits
        run = a2c.train(cfg, checkpoint=ckpt, init=(actor, None if privileged else critic), progress=progress)
        t_train = run.seconds  # every session's share of a resumed run
        t0 = time.perf_counter() - t_train  # so that "seconds" below counts them too
        snaps = rounded_snapshots(run)
        best, rows = choose_snapshot(preset, name, snaps, progress=progress)
        info.update(curve=run.curve, snapshot=best, snapshot_steps=snaps[best]["steps"],
                    validation=[{**r, "model": stem} for r in rows], validation_seeds=validation_seeds(preset),
                    seconds_train=t_train)
        actor_state, critic_state = snaps[best]["actor"], snaps[best]["critic"]
        if privileged:
            actor.load_state_dict(actor_state)
            steps = CAMERA_CRITIC_FIT * preset.critic_warmup_steps
            critic_state = a2c.fit_camera_critic(cfg, actor, critic, steps, ckpt.with_suffix(".camera.ckpt"),
                                                 progress).state_dict()
            ckpt.with_suffix(".camera.ckpt").unlink(missing_ok=True)
            info.update(camera_critic_steps=steps)
    else:
        actor, critic, curve = a3c.train(cfg, checkpoint=ckpt, init=(actor, critic), progress=progress)
        info.update(curve=curve)
        actor_state, critic_state = actor.state_dict(), critic.state_dict()
    info["seconds"] = time.perf_counter() - t0
    ckpt.unlink(missing_ok=True)
    return half(actor_state), half(critic_state), info


def train_models(preset, runs: list[tuple[str, str]], init: tuple[Actor, Critic, dict] | None = None,
                 progress: bool = True, backend: str | None = None) -> dict:
    """Train (or load) RL models, each ``(name, objective)`` from its warm start (``warm_role``), or every one from
    ``init`` (actor, critic, info with its ``key``: a probe's or a test's start); returns file stem -> (actor,
    critic, info). The runs that are not cached are independent jobs (``pipeline.parallel.run_jobs``): one after the
    other here, or Ray tasks when ``RAY_ADDRESS`` is set (``backend``), with the same weights. A warm start is loaded
    (or trained) only when a run from it is not cached."""
    from colalib.pipeline.parallel import default_backend, run_jobs

    for name, _ in runs:
        _check_name(name)
    backend = backend or default_backend()
    def role(name):
        return None if init is not None else warm_role(preset, name)

    plans = {}  # file stem -> (name, objective, cache key)
    for name, obj in runs:
        _, key, stem = _rl_plan(preset, name, obj, init[2]["key"] if init is not None else
                                warmstart_key(preset, role(name)))
        plans[stem] = (name, obj, key)
    todo = [(stem, name, obj) for stem, (name, obj, key) in plans.items()
            if load(model_dir(preset) / f"{stem}.pt", key) is None]
    inits = {}
    for _, name, _ in todo:
        if role(name) not in inits:
            actor, critic, info = init if init is not None else train_warmstart(preset, role(name), progress)
            inits[role(name)] = (actor.state_dict(), critic.state_dict(), info["key"])

    def keep(i, out):  # each model is saved as soon as it is trained: a run killed later keeps it
        actor_state, critic_state, info = out
        save(model_dir(preset) / f"{todo[i][0]}.pt", info["key"], info, actor=actor_state, critic=critic_state)

    jobs = [(preset, name, obj, *inits[role(name)], progress and backend == "joblib")
            for _, name, obj in todo]
    if backend == "joblib":  # one after the other here, each saved before the next starts
        for i, job in enumerate(jobs):
            keep(i, rl_job(*job))
    else:  # all in flight at once on the cluster
        for i, out in enumerate(run_jobs(rl_job, jobs, backend, cpus_per_job=2)):
            keep(i, out)
    return {stem: load_actor_critic(preset, stem) for stem in plans}


def train_rl(preset, name: str, progress: bool = True, objective: str = "aligned"):
    """Train (or load) one RL model from its warm start. Returns (actor, critic, info with the learning curve).

    ``objective``: the training reward (``colalib.learn.objective``); another than ``aligned`` is the objective
    ablation's run of the same model, seeds and budget, saved as ``<name>_<objective>.pt`` (synchronous trainer
    only)."""
    return train_models(preset, [(name, objective)], progress=progress)[model_file(name, objective)]
