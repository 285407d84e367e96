"""Q_c and Q_r as stage-01 models (the Q-mix baseline's): fitted by ``colalib.learn.qlearning`` on the
specialists' rollouts, cached under ``results/<preset>/models/`` by a key of their code, configuration, parent
model and data (``colalib.learn.models``' cache), fitted in parallel processes with the numbers of one after the
other."""

from __future__ import annotations

import dataclasses
import time

import torch

from colalib.learn.models import load, model_dir, model_key, save
from colalib.learn.nets import Actor, Critic, QNetwork


def q_config(preset):
    """The ``QConfig`` Q_c and Q_r are fitted with (Q-mix acts with its ``support_threshold``)."""
    from colalib.learn.qlearning import QConfig

    return QConfig(iterations=preset.q_iterations, seed=preset.seed)


def _q_key(preset, name: str, trajectories: list[dict], parent_key: str) -> str:
    return model_key(preset, name, ("colalib.learn.qlearning", __name__), dataclasses.asdict(q_config(preset)),
                     parent_key, len(trajectories))


def _fit_q_timed(trajectories, actor, critic, cfg, progress):
    from colalib.learn.qlearning import fit_q

    torch.set_num_threads(1)  # also in a worker process
    t0 = time.perf_counter()
    q, curve, support = fit_q(trajectories, critic, cfg, progress, actor=actor)
    return q, curve, support, time.perf_counter() - t0


def fit_q_models(preset, jobs: dict, n_jobs: int = 2, progress: bool = True) -> dict:
    """Fit (or load) Q networks on specialists' rollouts: Q_c on theta_c's, Q_r on theta_r's.

    ``jobs``: name -> (trajectories, actor, critic, parent_key): the specialist's rollouts, the specialist (its
    probabilities give BCQ's supported actions, ``colalib.learn.qlearning``; stored in Q's file for Q-mix), its
    critic (Q's initial trunk and values) and its model key. The fits are independent and each runs on one core, so
    up to ``n_jobs`` run at once, one process each (a fit seeds itself: the numbers are those of fitting them one
    after the other, tested). A fit whose model file matches its key is loaded instead.
    Returns name -> (QNetwork, info).
    """
    from joblib import Parallel, delayed

    if int(n_jobs) < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs!r}")
    cfg = q_config(preset)
    keys = {name: _q_key(preset, name, trajs, parent) for name, (trajs, _, _, parent) in jobs.items()}
    paths = {name: model_dir(preset) / f"{name}.pt" for name in jobs}
    todo = [name for name in jobs if load(paths[name], keys[name]) is None]
    if int(n_jobs) == 1 or len(todo) <= 1:
        fitted = [_fit_q_timed(*jobs[name][:3], cfg, progress) for name in todo]
    else:  # each worker gets its specialist's rollouts (joblib memory-maps the frame arrays)
        fitted = Parallel(n_jobs=min(int(n_jobs), len(todo)))(
            delayed(_fit_q_timed)(*jobs[name][:3], cfg, False) for name in todo)
    for name, (q, curve, support, seconds) in zip(todo, fitted):
        info = {"key": keys[name], "curve": curve, "support": support, "seconds": seconds,
                "samples": int(sum(len(t["actions"]) for t in jobs[name][0])),
                "support_threshold": cfg.support_threshold}
        save(paths[name], keys[name], info, q=q, behaviour=jobs[name][1])  # pi_z: Q-mix's supported actions
    out = {}
    for name in jobs:
        state = load(paths[name])
        q = QNetwork()
        q.load_state_dict(state["q"])
        out[name] = (q.eval(), state["info"])
    return out


def fit_q_model(preset, name: str, trajectories: list[dict], actor: Actor, critic: Critic, parent_key: str,
                progress=True):
    """Fit (or load) one Q network (``fit_q_models`` with one job). Returns (QNetwork, info)."""
    return fit_q_models(preset, {name: (trajectories, actor, critic, parent_key)}, 1, progress)[name]


def load_q(preset, name: str) -> tuple[QNetwork, Actor]:
    """Q_z and the behaviour policy of its replay (the specialist pi_z, whose probabilities give the actions
    Q-mix's argmax may take; ``colalib.learn.qlearning``)."""
    state = load(model_dir(preset) / f"{name}.pt")
    if state is None or "behaviour" not in state:
        raise FileNotFoundError(f"no {name} (with its behaviour policy) for preset {preset.name!r}; run "
                                f"`make figures PRESET={preset.name}` (stage 01_meta_training) first")
    q, actor = QNetwork(), Actor()
    q.load_state_dict(state["q"])
    actor.load_state_dict(state["behaviour"])
    return q.eval(), actor.eval()
