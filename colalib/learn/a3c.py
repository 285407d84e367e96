"""A3C (paper Appendix "Training Details"): the workers of ``colalib.learn.actor_critic`` run and checkpointed.

Global actor and critic live in shared memory; each worker process owns its environment(s), copies the global
weights at the start of an n-step segment, computes the gradient of the segment's loss locally and applies it to
the global weights through a shared Adam. ``A3CConfig.mode`` picks the algorithm: a weather (plain A3C), ``meta``
(Algorithm 1, ``colalib.learn.meta``) or ``maml`` (``colalib.learn.maml``).

Determinism and resume: with one worker, training runs in the calling process and is deterministic (same
seed, identical weights). Checkpoints hold tensors and plain numbers only (loaded with ``weights_only=True``):
the weights, the optimizers, counters, the learning curve, the sampling generator and each env's running episode
as its seed and actions, replayed on resume, so a killed one-worker run resumes exactly where the checkpoint was
taken. With several workers the interleaving of updates is up to the OS (as in any A3C); a resumed run
continues with fresh episodes but is not bit-identical.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict
from pathlib import Path

import torch

from colalib.learn.actor_critic import A3CConfig, LrPlateau, SharedAdam, Worker
from colalib.learn.meta import BATCH_MODES
from colalib.learn.nets import Actor, Critic
from colalib.pipeline import results
from colalib.sim.weather import ENV_MODES

__all__ = ["A3CConfig", "train"]


def _new_state(cfg: A3CConfig, actor: Actor | None = None, critic: Critic | None = None):
    torch.manual_seed(cfg.seed)
    actor = actor if actor is not None else Actor()
    critic = critic if critic is not None else Critic()
    actor.share_memory()
    critic.share_memory()
    return actor, critic, SharedAdam(actor.parameters(), cfg.lr_schedule[0]), SharedAdam(critic.parameters(),
                                                                                        cfg.lr_schedule[0])


def _save(path: Path, payload: dict) -> None:
    with results.atomic_path(path) as tmp:
        torch.save(payload, tmp)


def _load(path: Path | None, cfg: A3CConfig) -> dict | None:
    """A checkpoint of this configuration (tensors and plain data only), or None."""
    if not path or not Path(path).exists():
        return None
    state = torch.load(path, weights_only=True)
    return state if state.get("cfg") == asdict(cfg) else None  # another configuration's is not resumed


def _done(cfg: A3CConfig, steps: int, episodes: int) -> bool:
    return steps >= cfg.max_steps or (cfg.max_episodes is not None and episodes >= cfg.max_episodes)


def train(cfg: A3CConfig, checkpoint: Path | None = None, init: tuple[Actor, Critic] | None = None,
          progress: bool = True, stop_after_updates: int | None = None, env_factory=None):
    """Train and return (actor, critic, curve). ``curve`` is a list of finished-episode dicts.

    ``init``: warm-start from (actor, critic) copies. ``checkpoint``: resume from / save to this file.
    ``stop_after_updates`` ends this call early (a time slice, or a simulated kill in tests).
    ``env_factory(mode) -> env`` replaces the driving env (one worker only; used by the learning test).
    """
    if cfg.workers < 1:
        raise ValueError(f"workers must be >= 1, got {cfg.workers}")
    if cfg.mode not in ENV_MODES + BATCH_MODES:
        raise ValueError(f"unknown training mode {cfg.mode!r}; use one of {ENV_MODES + BATCH_MODES}")
    if cfg.workers == 1:
        return _train_inline(cfg, checkpoint, init, progress, stop_after_updates, env_factory)
    if env_factory is not None:
        raise ValueError("env_factory needs workers=1")
    return _train_processes(cfg, checkpoint, init, progress)


def _train_inline(cfg, checkpoint, init, progress, stop_after_updates, env_factory):
    from tqdm import tqdm

    state = _load(checkpoint, cfg)
    init = (copy.deepcopy(init[0]), copy.deepcopy(init[1])) if init and state is None else (None, None)
    actor, critic, opt_a, opt_c = _new_state(cfg, *init)
    worker = Worker(cfg, 0, actor, critic, opt_a, opt_c, env_factory)
    curve, plateau, elapsed = [], LrPlateau(cfg.lr_schedule, cfg.plateau_window, cfg.plateau_patience), 0.0
    if state is not None:
        for net, key in ((actor, "actor"), (critic, "critic"), (opt_a, "opt_actor"), (opt_c, "opt_critic")):
            net.load_state_dict(state[key])
        worker.load_state_dict(state["worker"])
        plateau.load_state_dict(state["plateau"])
        curve, elapsed = state["curve"], state["elapsed"]
    t0, last_ckpt, updates = time.perf_counter(), time.perf_counter(), 0
    bar = tqdm(total=cfg.max_steps, initial=worker.steps, desc=f"a3c {cfg.mode}", disable=not progress,
               leave=False, mininterval=2.0)

    def snapshot():
        _save(checkpoint, {"cfg": asdict(cfg), "actor": actor.state_dict(), "critic": critic.state_dict(),
                           "opt_actor": opt_a.state_dict(), "opt_critic": opt_c.state_dict(),
                           "worker": worker.state_dict(), "curve": curve, "plateau": plateau.state_dict(),
                           "elapsed": elapsed + time.perf_counter() - t0})

    while not _done(cfg, worker.steps, len(curve)):
        before = worker.steps
        for ep in worker.update(plateau.lr):
            curve.append({**ep, "episode": len(curve) + 1, "steps": worker.steps, "lr": plateau.lr,
                          "wall_s": elapsed + time.perf_counter() - t0})
            plateau.observe(ep["reward"])
        bar.update(worker.steps - before)
        updates += 1
        if checkpoint and time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
            snapshot()
            last_ckpt = time.perf_counter()
        if stop_after_updates is not None and updates >= stop_after_updates:
            break
    bar.close()
    if checkpoint:
        snapshot()
    return actor, critic, curve


def _worker_main(cfg, worker_id, actor, critic, opt_a, opt_c, counter, episodes, lr, queue, stop):
    torch.set_num_threads(1)
    worker = Worker(cfg, worker_id, actor, critic, opt_a, opt_c)
    while not stop.is_set():
        before = worker.steps
        finished = worker.update(lr.value)
        with counter.get_lock():
            counter.value += worker.steps - before
        for ep in finished:
            with episodes.get_lock():
                episodes.value += 1
            queue.put(ep)
        if _done(cfg, counter.value, episodes.value):
            stop.set()


def _train_processes(cfg, checkpoint, init, progress):
    import torch.multiprocessing as mp
    from tqdm import tqdm

    state = _load(checkpoint, cfg)
    # Copies: the global nets are trained in place, and the caller's warm start must stay what it was.
    init = (copy.deepcopy(init[0]), copy.deepcopy(init[1])) if init and state is None else (None, None)
    actor, critic, opt_a, opt_c = _new_state(cfg, *init)
    plateau = LrPlateau(cfg.lr_schedule, cfg.plateau_window, cfg.plateau_patience)
    curve, steps0, elapsed = [], 0, 0.0
    if state is not None:
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
        opt_a.load_state_dict(state["opt_actor"])
        opt_c.load_state_dict(state["opt_critic"])
        plateau.load_state_dict(state["plateau"])
        curve, steps0, elapsed = state["curve"], state["steps"], state["elapsed"]
        cfg_run = A3CConfig(**{**asdict(cfg), "seed": cfg.seed + 1000 * len(curve)})  # fresh episode seeds
    else:
        cfg_run = cfg
    ctx = mp.get_context("spawn")
    counter, episodes = ctx.Value("l", steps0), ctx.Value("l", len(curve))
    lr, queue, stop = ctx.Value("d", plateau.lr), ctx.Queue(), ctx.Event()
    procs = [ctx.Process(target=_worker_main, args=(cfg_run, w, actor, critic, opt_a, opt_c, counter, episodes, lr,
                                                    queue, stop), daemon=True) for w in range(cfg.workers)]
    for p in procs:
        p.start()
    t0, last_ckpt = time.perf_counter(), time.perf_counter()
    bar = tqdm(total=cfg.max_steps, initial=steps0, desc=f"a3c {cfg.mode} x{cfg.workers}", disable=not progress,
               leave=False, mininterval=2.0)
    seen = steps0

    def snapshot():
        with results.atomic_path(checkpoint) as tmp:
            torch.save({"cfg": asdict(cfg), "actor": actor.state_dict(), "critic": critic.state_dict(),
                        "opt_actor": opt_a.state_dict(), "opt_critic": opt_c.state_dict(),
                        "plateau": plateau.state_dict(), "curve": curve, "steps": counter.value,
                        "elapsed": elapsed + time.perf_counter() - t0}, tmp)

    def record(ep):
        curve.append({**ep, "episode": len(curve) + 1, "steps": counter.value, "lr": plateau.lr,
                      "wall_s": elapsed + time.perf_counter() - t0})
        lr.value = plateau.observe(ep["reward"])

    try:
        while not stop.is_set() or not queue.empty():
            try:
                ep = queue.get(timeout=0.5)
            except Exception:  # queue.Empty
                ep = None
            if ep is not None:
                record(ep)
            bar.update(counter.value - seen)
            seen = counter.value
            if checkpoint and time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
                snapshot()
                last_ckpt = time.perf_counter()
            if not any(p.is_alive() for p in procs) and queue.empty():
                break
    finally:
        stop.set()
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
        # A worker's last episodes can still be in its queue's feeder when it sets stop and the loop above sees an
        # empty queue; a worker that exited has flushed them, so they are collected here (else the curve lost them
        # on a loaded machine).
        while True:
            try:
                record(queue.get(timeout=1.0))
            except Exception:  # queue.Empty
                break
        bar.close()
    if any(p.exitcode not in (0, None) for p in procs):
        raise RuntimeError(f"an A3C worker failed (exit codes {[p.exitcode for p in procs]})")
    if checkpoint:
        snapshot()
    return actor, critic, curve
