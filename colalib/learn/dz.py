"""D_z for the adaptation stages (03-07): the stored trajectories of theta_meta, recorded again from it when absent.

Stage 01 records D_z (``record``: ``preset.dz_episodes`` episodes of theta_meta in each mode
of Z, from fixed seeds, each episode's actions drawn from a generator seeded with its seed). Its camera frames are
most of a preset's model bytes, so the shipped results need not hold it: ``store(preset)`` opens D_z, and when the
folder is missing, or was recorded from other code or another theta_meta (its key), records it again from the
shipped theta_meta first. On one machine that gives the same frames, actions and rewards as stage 01's (tested); on
another CPU kind the policy's last-bit float differences can change a sampled action, as with any rerun.
"""

from __future__ import annotations

import json
from pathlib import Path

from colalib.learn import models
from colalib.learn.trajectories import DzStore
from colalib.pipeline import results


def store(preset, theta_meta: tuple | None = None, cache_episodes: int = 4) -> DzStore:
    """D_z of ``preset``'s theta_meta (recorded first if missing or stale), opened with ``cache_episodes``.
    ``theta_meta``: what ``models.load_actor_critic(preset, "theta_meta")`` returned, if the caller has it (else
    it is loaded here)."""
    actor, _, info = theta_meta or models.load_actor_critic(preset, "theta_meta")
    return DzStore(record(preset, actor, info["key"]), cache_episodes=cache_episodes)


def record(preset, actor, parent_key: str, objective: str = "aligned") -> Path:
    """D_z: ``preset.dz_episodes`` trajectories of theta_meta (horizon H) under z_c and z_r, with the training
    rewards of ``objective`` (theta_meta's, which its critic estimates)."""
    from colalib.learn import objective as objectives
    from colalib.learn.agents import PolicyAgent
    from colalib.learn.trajectories import write_episode, write_index
    from colalib.pipeline.seeding import spawn_seeds
    from colalib.sim.rollout import evaluate
    from colalib.sim.weather import MODES

    root = models.model_dir(preset) / "D_z"
    key = models.model_key(preset, "D_z", (__name__, "colalib.learn.trajectories", "colalib.learn.agents",
                                           objectives.__name__), parent_key, objective)
    marker = root / "key.json"
    if marker.exists() and json.loads(marker.read_text()).get("key") == key and (root / "index.json").exists():
        return root
    for old in root.glob("*/episode_*.npz"):
        old.unlink()
    for m, mode in enumerate(MODES):
        seeds = spawn_seeds(preset.seed, preset.dz_episodes, 6, m)
        _, trajs = evaluate(preset, mode, PolicyAgent(actor), seeds, keep_trajectories=True)
        for i, tr in enumerate(trajs):
            train = objectives.training_rewards(objective, tr["rewards"], tr["out_of_lane"], tr["terminal"])
            write_episode(root, mode, i, tr["frames"], tr["actions"], tr["rewards"], tr["z"], train)
    write_index(root)
    results.write_json(marker, {"key": key})
    return root
