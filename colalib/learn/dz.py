"""D_z for the adaptation stages (03-07): the stored trajectories of theta_meta, recorded again from it when absent.

Stage 01 records D_z (``colalib.learn.models.record_dz``: ``preset.dz_episodes`` episodes of theta_meta in each mode
of Z, from fixed seeds, each episode's actions drawn from a generator seeded with its seed). Its camera frames are
most of a preset's model bytes, so the shipped results need not hold it: ``store(preset)`` opens D_z, and when the
folder is missing, or was recorded from other code or another theta_meta (its key), records it again from the
shipped theta_meta first. On one machine that gives the same frames, actions and rewards as stage 01's (tested); on
another CPU kind the policy's last-bit float differences can change a sampled action, as with any rerun.
"""

from __future__ import annotations

from colalib.learn import models
from colalib.learn.trajectories import DzStore


def store(preset, theta_meta: tuple | None = None, cache_episodes: int = 4) -> DzStore:
    """D_z of ``preset``'s theta_meta (recorded first if missing or stale), opened with ``cache_episodes``.
    ``theta_meta``: what ``models.load_actor_critic(preset, "theta_meta")`` returned, if the caller has it (else
    it is loaded here)."""
    actor, _, info = theta_meta or models.load_actor_critic(preset, "theta_meta")
    return DzStore(models.record_dz(preset, actor, info["key"]), cache_episodes=cache_episodes)
