"""Stage 01: every trained model of the paper, cached under ``results/<preset>/models/``.

Order and warm starts (each documented in the module that trains it):

1. the warm starts: each privileged mode expert of ``colalib.sim.experts`` (chosen on its validation seeds, the
   choice shared with stage 00) distilled into the camera actor by DAgger (``colalib.learn.dagger``) in its weathers
   (``colalib.learn.roles.role_weathers``), and gated against its teacher on validation seeds by stage 01's notebook:
   ``warmstart`` (the best mode-agnostic rule), ``warmstart_cloudy``, ``warmstart_rainy``, ``warmstart_aware``;
2. ``theta_meta``  Algorithm 1 over {z_c, z_r} (``a2c`` mode ``meta``), from the mode-agnostic warm start;
3. ``theta_c``, ``theta_r``  actor-critic in the cloudy / rainy mode's region (the specialists of Fig. poor; the paper's
   stationary modes with ``Preset.specialist_weathers = "stationary"``; ``colalib.learn.roles``), each from its own
   mode's expert (``WARM_STARTS``; theta_r from the mode-agnostic one when it is the same driver) or, where stage 01
   chooses so on the validation seeds, the mode-agnostic one (``colalib.learn.starts``), trained under every
   objective of ``preset.specialist_objectives`` (files ``<name>_<objective>.pt`` but for the aligned one); stage 01
   keeps the one chosen on the validation seeds (``colalib.learn.choice``, which this module does not import);
4. ``theta_base``  actor-critic under dynamic weather (the paper's base policy), from the mode-agnostic warm start;
5. ``theta_maml``  first-order MAML over {z_c, z_r} (``a2c`` mode ``maml``), from the mode-agnostic warm start;
6. ``theta_aware`` (beyond the paper) actor-critic under dynamic weather from the mode-aware expert's warm start: a
   camera policy that may learn to see the rain, the reference arm of stage 03;
7. ``D_z`` (theta_meta's trajectories under z_c and z_r, ``colalib.learn.dz.record``); 8. ``Q_c``, ``Q_r`` (Q
   functions of theta_c / theta_r on their own rollouts, ``colalib.learn.qlearning``, cached by ``qmodels``).

Why each specialist starts from its own mode's expert: from one mode-agnostic teacher, RL with the KL term kept every
policy near it (docs/history.md). The meta family keeps the mode-agnostic start (safe everywhere, best in neither
mode), the start the paper's meta learning assumes. ``Preset.teachers = "one"``: every model from it.

RL runs 2 to 6 use the synchronous trainer (``colalib.learn.a2c``; ``preset.trainer = "a3c"``: the paper's A3C, no
snapshots) on the aligned objective (``colalib.learn.objective``), each from a copy of its warm start: the critic
alone learns the warm start's returns first (``critic_warmup_steps``), then both learn with a KL term toward the warm
start (kickstarting), for ``rl_budget``'s steps. Of its snapshots, the best mean return on validation seeds
(``validation_seeds``, disjoint from every evaluation stream) in the model's own mode(s) is the model
(``choose_snapshot``, recorded in its info).

A model file is reused only when its key (code of the modules it depends on, its configuration and its parents'
keys) matches. Model files store the weights in float16 (half the bytes, so a preset's models fit in git) and every
use of a model reads its file, so every number comes from the rounded weights (snapshots too, before validation).
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from pathlib import Path

import torch

from colalib.learn import a2c, a3c, dagger
from colalib.learn import temperature as sharpening
from colalib.learn.modelfile import MODEL_CODE_EXCLUDE, half, load, make_key, model_key, rounded, save  # noqa: F401
from colalib.learn.nets import Actor, Critic
from colalib.learn.roles import (  # noqa: F401
    RL_MODELS,
    ROLE_MODES,
    ROLE_WEATHERS,
    WARM_STARTS,
    check_name,
    check_role,
    model_modes,
    rl_mode,
    role_modes,
    role_weathers,
    warm_role,
)
from colalib.pipeline import results

FINE_TUNE_LR = (1e-5, 1e-6)
"""The legacy A3C option's learning rates (the paper's schedule from its second stage)."""

# The synchronous trainer's settings for every RL model (sizes come from the preset).
LR_ACTOR = 1e-4
"""Actor learning rate (half the trainer's default: the warm start is worth keeping)."""
LR_CRITIC = 3e-4
KL_COEF = 0.1
"""Kickstarting weight toward the warm start, constant (``KL_ANNEAL`` > 0: falling linearly to 0 over that share of
the run). Chosen on the snapshot-validation seeds: at 0.5 the warm start did not move, without it training episodes
crashed in 48-74 %; annealed, the runs collapsed once the term was gone (docs/history.md)."""
KL_ANNEAL = 0.0
GAMMA = 0.99
"""Discount of the RL runs (the paper's A3C value)."""
TEACHER_COEF = 0.0
"""Weight of the privileged teacher's cross-entropy on car-following states during RL (``A2CConfig.teacher_coef``):
at 0.5 it removed the crashes but slowed the specialist below the speed bar in two of three probes
(``tools/teacher_ce_probe.py``; docs/history.md)."""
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


def warm_file(role: str, kind: str = "warmstart") -> str:
    """The file stem of a role's warm start (``kind = "warmstart"``) or fitted student (``"dagger_student"``): the
    mode-agnostic one's without a suffix."""
    check_role(role)
    return kind if role == "agnostic" else f"{kind}_{role}"


def dagger_config(preset, role: str = "agnostic") -> dagger.DaggerConfig:
    """DAgger from the ``role`` expert's teacher (``dagger.expert_teacher``) in its weathers (``role_weathers``)."""
    check_role(role)
    return dagger.DaggerConfig(episodes_per_mode=preset.dagger_episodes, steps=preset.dagger_steps,
                               rounds=preset.dagger_rounds, max_epochs=preset.dagger_max_epochs, seed=preset.seed,
                               weathers=role_weathers(preset, role),
                               teacher=dagger.expert_teacher(experts(preset)[role]))


def validation_seeds(preset, n: int | None = None) -> list[int]:
    """Seeds for every choice made on data (warm-start gate, snapshot choice): spawn key 12, disjoint from the
    evaluation streams (``colalib.pipeline.seeding``)."""
    from colalib.pipeline.seeding import spawn_seeds

    return spawn_seeds(preset.seed, preset.val_episodes if n is None else n, 12)


def _rl_seed(preset, name: str) -> int:
    from colalib.pipeline.seeding import spawn_seeds

    return spawn_seeds(preset.seed, len(RL_MODELS), 5)[list(RL_MODELS).index(name)]


def rl_budget(preset, name: str) -> tuple[int, int]:
    """(env steps, snapshots) of a model's RL run: ``meta_steps`` (Algorithm 1, MAML); ``expert_rl_steps`` from its
    own mode's expert, its snapshots as far apart as a full run's; else ``rl_steps``."""
    if RL_MODELS[name] in a2c.BATCHED or warm_role(preset, name) == "agnostic":
        return (preset.meta_steps if RL_MODELS[name] in a2c.BATCHED else preset.rl_steps), preset.snapshots
    return preset.expert_rl_steps, max(1, round(preset.snapshots * preset.expert_rl_steps / preset.rl_steps))


def a2c_config(preset, name: str) -> a2c.A2CConfig:
    steps, snapshots = rl_budget(preset, name)
    return a2c.A2CConfig(mode=rl_mode(preset, name), max_steps=steps, n_envs=preset.a2c_envs,
                         workers=preset.a2c_workers,
                         gamma=GAMMA, lr_actor=LR_ACTOR, lr_critic=LR_CRITIC, kl_coef=KL_COEF,
                         teacher_coef=TEACHER_COEF, critic_input=CRITIC_INPUT,
                         kl_anneal_steps=int(KL_ANNEAL * steps), critic_warmup_steps=preset.critic_warmup_steps,
                         horizon=preset.horizon, delta_t=preset.delta_t, n_npc=preset.n_npc, world=preset.world,
                         seed=_rl_seed(preset, name), snapshots=snapshots)


def a3c_config(preset, name: str) -> a3c.A3CConfig:
    steps, _ = rl_budget(preset, name)
    return a3c.A3CConfig(mode=rl_mode(preset, name), max_steps=steps, max_episodes=preset.rl_max_episodes,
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
    samples, seconds, config, key; ``rerecorded``: rounds a resume recorded again, ``dagger_rounds``)."""
    key, path = student_key(preset, role), model_dir(preset) / f"{warm_file(role, 'dagger_student')}.pt"
    state = load(path, key)
    if state is None:
        cfg = dagger_config(preset, role)
        ckpt = path.with_name(f"{path.stem}.{key}.ckpt")  # a folder of rounds; never resumes another key's run
        actor, record = dagger.train(preset, cfg, progress=progress, checkpoint=ckpt)
        info = {"key": key, "role": role, "rounds": record["rounds"], "samples": record["rounds"][-1]["samples"],
                "seconds": sum(r["seconds"] for r in record["rounds"]), "config": dataclasses.asdict(cfg),
                "rerecorded": record.get("rerecorded", [])}
        save(path, key, info, actor=actor)
        shutil.rmtree(ckpt, ignore_errors=True)
        state = load(path, key)
    actor = Actor()
    actor.load_state_dict(state["actor"])
    return actor.eval(), state["info"]


def warmstart_key(preset, role: str = "agnostic") -> str:
    """The key of a role's warm start (its student's key, the candidate temperatures and their seeds), computed
    without loading or training anything."""
    return model_key(preset, warm_file(role), (dagger.__name__, sharpening.__name__), student_key(preset, role),
                     list(preset.warm_temperatures), temperature_seeds(preset), list(role_modes(preset, role)))


def train_warmstart(preset, role: str = "agnostic", progress: bool = True) -> tuple[Actor, Critic, dict]:
    """A role's warm start: its DAgger student (``train_student``) sharpened by the temperature chosen on the
    temperature seeds in ``role_modes(preset, role)`` (``sharpening.choose_temperature`` over
    ``preset.warm_temperatures``). The critic in the file is an untrained one of the run's seed: each RL run fits its
    own critic first. Its info adds ``temperature`` and ``temperature_rows`` (every candidate's validation numbers) to
    the student's. A current warm-start file is used as it is: the student is neither loaded nor trained
    (``student_key``)."""
    seeds, key = temperature_seeds(preset), warmstart_key(preset, role)
    path = model_dir(preset) / f"{warm_file(role)}.pt"
    if load(path, key) is None:
        student, sinfo = train_student(preset, role, progress)
        t0 = time.perf_counter()
        temperature, rows = sharpening.choose_temperature(preset, student, preset.warm_temperatures, seeds,
                                                          modes=role_modes(preset, role), progress=progress)
        torch.manual_seed(preset.seed)
        info = {**sinfo, "key": key, "student_key": sinfo["key"], "temperature": temperature,
                "temperature_rows": rows, "temperature_seeds": seeds,
                "seconds_temperature": time.perf_counter() - t0}
        save(path, key, info, actor=sharpening.sharpen(student, temperature), critic=Critic())
    return load_actor_critic(preset, warm_file(role))


def choose_snapshot(preset, name: str, snapshots: list[dict], n_jobs: int = 2,
                    progress: bool = True) -> tuple[int, list[dict]]:
    """The snapshot with the best mean return over ``model_modes(preset, name)`` on the validation seeds (sampled
    actions, as evaluation acts; episodes in lockstep, ``colalib.learn.lockstep``). Returns (its index, one row per
    snapshot and mode: steps, mean return, crash rate)."""
    from colalib.learn.lockstep import evaluate_policy

    seeds, rows, score = validation_seeds(preset), [], []
    for i, snap in enumerate(snapshots):
        actor = Actor()
        actor.load_state_dict(snap["actor"])
        per_mode = []
        for mode in model_modes(preset, name):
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


def _rl_plan(preset, name: str, objective: str, init_key: str):
    """(config, cache key, file stem) of one RL model."""
    check_name(name)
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
        check_name(name)
    backend = backend or default_backend()
    chosen = experts(preset) if init is None and preset.teachers == "experts" else None

    def role(name):
        return None if init is not None else warm_role(preset, name, chosen)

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
