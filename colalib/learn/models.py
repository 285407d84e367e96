"""Stage 01: every trained model of the paper, cached under ``results/<preset>/models/``.

Order and warm starts (each documented in the module that trains it):

1. ``warmstart``   behaviour cloning of the mode-agnostic scripted teacher (``colalib.learn.imitation``);
2. ``theta_meta``  Algorithm 1 over {z_c, z_r} (``a3c``, mode ``meta``), from the warm start;
3. ``theta_c``, ``theta_r``  A3C in the stationary cloudy / rainy mode (the specialists of Fig. poor);
4. ``theta_base``  A3C under dynamic weather (the paper's base policy);
5. ``theta_maml``  first-order MAML over {z_c, z_r} (``a3c``, mode ``maml``);
6. ``D_z``         trajectories of theta_meta under z_c and z_r (``colalib.learn.trajectories``);
7. ``Q_c``, ``Q_r``  n-step TD evaluation of theta_c / theta_r on their own rollouts (``colalib.learn.qlearning``).

RL runs 2 to 5 all start from the warm start and use the paper's learning-rate schedule from its second
stage (1e-5, then 1e-6): the warm start stands in for the 1e-4 stage, and at 1e-4 Adam erased the warm
start within a few updates (measured; see the issue note). A model file is reused only when its key (code
of the modules it depends on, its configuration and its parents' keys) matches, so editing the code or the
preset retrains exactly what changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import torch

from colalib.learn import a3c, imitation
from colalib.learn.nets import Actor, Critic, QNetwork
from colalib.pipeline import results
from colalib.pipeline.fingerprint import code_hash

RL_MODELS = {"theta_meta": "meta", "theta_c": "cloudy", "theta_r": "rainy", "theta_base": "dynamic",
             "theta_maml": "maml"}
FINE_TUNE_LR = (1e-5, 1e-6)


def make_key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def model_dir(preset) -> Path:
    return results.results_dir(preset.name, "models")


def save(path: Path, key: str, info: dict, **nets) -> Path:
    """Weights and a plain-data record (numbers, strings, lists, dicts: ``info`` goes through JSON), so that ``load``
    reads the file with ``weights_only=True``, never unpickling code."""
    plain = json.loads(json.dumps(info, default=results._jsonable))
    with results.atomic_path(path) as tmp:
        torch.save({"key": key, "info": plain, **{k: v.state_dict() for k, v in nets.items()}}, tmp)
    return path


def load(path: Path, key: str | None = None) -> dict | None:
    """The saved payload, or None if missing or (with ``key``) stale."""
    path = Path(path)
    if not path.exists():
        return None
    state = torch.load(path, weights_only=True)
    if key is not None and state.get("key") != key:
        return None
    return state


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


def imitation_config(preset) -> imitation.ImitationConfig:
    return imitation.ImitationConfig(episodes_per_mode=preset.imit_episodes, steps=preset.imit_steps,
                                     epochs=preset.imit_epochs, seed=preset.seed)


def a3c_config(preset, name: str) -> a3c.A3CConfig:
    steps = preset.meta_steps if name in ("theta_meta", "theta_maml") else preset.rl_steps
    from colalib.pipeline.seeding import spawn_seeds

    seed = spawn_seeds(preset.seed, len(RL_MODELS), 5)[list(RL_MODELS).index(name)]
    return a3c.A3CConfig(mode=RL_MODELS[name], max_steps=steps, max_episodes=preset.rl_max_episodes,
                         workers=preset.a3c_workers, horizon=preset.horizon, delta_t=preset.delta_t,
                         n_npc=preset.n_npc, seed=seed, lr_schedule=FINE_TUNE_LR)


def train_warmstart(preset, progress: bool = True) -> tuple[Actor, Critic, dict]:
    cfg = imitation_config(preset)
    key = make_key("warmstart", code_hash(imitation.__name__), dataclasses.asdict(cfg), preset.horizon, preset.n_npc)
    path = model_dir(preset) / "warmstart.pt"
    state = load(path, key)
    if state is None:
        t0 = time.perf_counter()
        data = imitation.record_teacher(preset, cfg)
        t_data = time.perf_counter() - t0
        actor, critic, curve = imitation.fit(data, cfg, progress)
        info = {"key": key, "curve": curve, "samples": int(len(data["label"])), "seconds_data": t_data,
                "seconds": time.perf_counter() - t0, "config": dataclasses.asdict(cfg)}
        save(path, key, info, actor=actor, critic=critic)
    actor, critic, info = load_actor_critic(preset, "warmstart")
    return actor, critic, info


def train_rl(preset, name: str, init: tuple[Actor, Critic, dict], progress: bool = True):
    """Train (or load) one RL model from ``init``. Returns (actor, critic, info with the learning curve)."""
    if name not in RL_MODELS:
        raise ValueError(f"unknown RL model {name!r}; one of {sorted(RL_MODELS)}")
    cfg = a3c_config(preset, name)
    key = make_key(name, code_hash(a3c.__name__), dataclasses.asdict(cfg), init[2]["key"])
    path = model_dir(preset) / f"{name}.pt"
    if load(path, key) is None:
        t0 = time.perf_counter()
        ckpt = model_dir(preset) / f"{name}.ckpt"
        actor, critic, curve = a3c.train(cfg, checkpoint=ckpt, init=(init[0], init[1]), progress=progress)
        info = {"key": key, "curve": curve, "seconds": time.perf_counter() - t0, "config": dataclasses.asdict(cfg)}
        save(path, key, info, actor=actor, critic=critic)
        ckpt.unlink(missing_ok=True)
    return load_actor_critic(preset, name)


def _q_config(preset):
    from colalib.learn.qlearning import QConfig

    return QConfig(epochs=preset.q_epochs, seed=preset.seed)


def _q_key(preset, name: str, trajectories: list[dict], parent_key: str) -> str:
    return make_key(name, code_hash("colalib.learn.qlearning"), dataclasses.asdict(_q_config(preset)), parent_key,
                    len(trajectories))


def _fit_q_timed(trajectories, critic, cfg, progress):
    from colalib.learn.qlearning import fit_q

    torch.set_num_threads(1)  # also in a worker process
    t0 = time.perf_counter()
    q, curve = fit_q(trajectories, critic, cfg, progress)
    return q, curve, time.perf_counter() - t0


def fit_q_models(preset, jobs: dict, n_jobs: int = 2, progress: bool = True) -> dict:
    """Fit (or load) Q networks on specialists' rollouts: Q_c on theta_c's, Q_r on theta_r's.

    ``jobs``: name -> (trajectories, critic, parent_key). The fits are independent and each runs on one core, so
    up to ``n_jobs`` run at once, one process each (a fit seeds itself: the numbers are those of fitting them one
    after the other, tested). A fit whose model file matches its key is loaded instead.
    Returns name -> (QNetwork, info).
    """
    from joblib import Parallel, delayed

    if int(n_jobs) < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs!r}")
    cfg = _q_config(preset)
    keys = {name: _q_key(preset, name, trajs, parent) for name, (trajs, _, parent) in jobs.items()}
    paths = {name: model_dir(preset) / f"{name}.pt" for name in jobs}
    todo = [name for name in jobs if load(paths[name], keys[name]) is None]
    if int(n_jobs) == 1 or len(todo) <= 1:
        fitted = [_fit_q_timed(jobs[name][0], jobs[name][1], cfg, progress) for name in todo]
    else:  # each worker gets its specialist's rollouts (joblib memory-maps the frame arrays)
        fitted = Parallel(n_jobs=min(int(n_jobs), len(todo)))(
            delayed(_fit_q_timed)(jobs[name][0], jobs[name][1], cfg, False) for name in todo)
    for name, (q, curve, seconds) in zip(todo, fitted):
        info = {"key": keys[name], "curve": curve, "seconds": seconds,
                "samples": int(sum(len(t["actions"]) for t in jobs[name][0]))}
        save(paths[name], keys[name], info, q=q)
    out = {}
    for name in jobs:
        state = load(paths[name])
        q = QNetwork()
        q.load_state_dict(state["q"])
        out[name] = (q.eval(), state["info"])
    return out


def fit_q_model(preset, name: str, trajectories: list[dict], critic: Critic, parent_key: str, progress=True):
    """Fit (or load) one Q network (``fit_q_models`` with one job). Returns (QNetwork, info)."""
    return fit_q_models(preset, {name: (trajectories, critic, parent_key)}, 1, progress)[name]


def load_q(preset, name: str) -> QNetwork:
    state = load(model_dir(preset) / f"{name}.pt")
    if state is None:
        raise FileNotFoundError(f"no {name} for preset {preset.name!r}; run `make figures PRESET={preset.name}` "
                                "(stage 01_meta_training) first")
    q = QNetwork()
    q.load_state_dict(state["q"])
    return q.eval()


def record_dz(preset, actor: Actor, parent_key: str) -> Path:
    """D_z: ``preset.dz_episodes`` trajectories of theta_meta (horizon H) under z_c and z_r."""
    from colalib.learn.agents import PolicyAgent
    from colalib.learn.trajectories import write_episode, write_index
    from colalib.pipeline.seeding import spawn_seeds
    from colalib.sim.rollout import evaluate
    from colalib.sim.weather import MODES

    root = model_dir(preset) / "D_z"
    key = make_key("D_z", code_hash("colalib.learn.trajectories", "colalib.learn.agents"), parent_key,
                   preset.dz_episodes, preset.horizon)
    marker = root / "key.json"
    if marker.exists() and json.loads(marker.read_text()).get("key") == key and (root / "index.json").exists():
        return root
    for old in root.glob("*/episode_*.npz"):
        old.unlink()
    for m, mode in enumerate(MODES):
        seeds = spawn_seeds(preset.seed, preset.dz_episodes, 6, m)
        _, trajs = evaluate(preset, mode, PolicyAgent(actor), seeds, keep_trajectories=True)
        for i, tr in enumerate(trajs):
            write_episode(root, mode, i, tr["frames"], tr["actions"], tr["rewards"], tr["z"])
    write_index(root)
    results.write_json(marker, {"key": key})
    return root
