"""Experiment presets: the one place where sizes live (notebooks and the Makefile only name a preset).

``smoke`` runs the whole pipeline in minutes (CI, nbval); ``default`` is what ``make figures`` runs on a
2-core laptop; ``paper`` records the paper's scale (H = 1200, 500 episodes, 10 seeds) for a cluster.
Later stages add their fields here, documented the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    """Sizes of every stage for one scale."""

    name: str
    # -- environment (all stages) --
    horizon: int
    """H: steps per episode at 20 Hz (paper: 1200 = 60 s)."""
    delta_t: float
    """Weather update interval dT in seconds for dynamic weather (the paper leaves it unstated; 1 s here)."""
    n_npc: int
    """Number of IDM traffic cars on the 578 m loop."""
    # -- stage 00: environment figures and the "mode matters" check --
    fig_frames: int
    """Frames in the Fig. 2 strip."""
    video_steps: int
    """Steps in the episode GIF (every 2nd frame is kept)."""
    check_episodes: int
    """Episodes per (scripted driver, weather) cell of the fast-vs-slow check."""
    check_horizon: int
    """Horizon of the fast-vs-slow check episodes."""
    # -- stage 02: weather classifier and beliefs --
    cls_episodes_stationary: int
    """Dataset episodes in each stationary mode (cloudy, rainy); 15 % each go to validation and test."""
    cls_episodes_dynamic: int
    """Dataset episodes under dynamic weather (W(0) drawn per episode)."""
    cls_steps: int
    """Steps per dataset episode."""
    cls_frame_every: int
    """Keep every n-th frame of a dataset episode."""
    cls_epochs: int
    """Classifier training epochs (one OneCycleLR cycle over all of them)."""
    belief_episodes: int
    """Dynamic-weather episodes (horizon H) on which the beliefs' transient accuracy is measured."""
    seed: int = 0
    """Root seed; every other seed derives from it through ``colalib.seeding``."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke", horizon=200, delta_t=1.0, n_npc=6,
        fig_frames=6, video_steps=40, check_episodes=4, check_horizon=600,
        cls_episodes_stationary=3, cls_episodes_dynamic=6, cls_steps=120, cls_frame_every=3, cls_epochs=1,
        belief_episodes=3,
    ),
    "default": Preset(
        name="default", horizon=1200, delta_t=1.0, n_npc=6,
        fig_frames=8, video_steps=400, check_episodes=20, check_horizon=1200,
        cls_episodes_stationary=16, cls_episodes_dynamic=48, cls_steps=600, cls_frame_every=2, cls_epochs=6,
        belief_episodes=40,
    ),
    "paper": Preset(
        name="paper", horizon=1200, delta_t=1.0, n_npc=6,
        fig_frames=8, video_steps=1200, check_episodes=100, check_horizon=1200,
        cls_episodes_stationary=100, cls_episodes_dynamic=300, cls_steps=1200, cls_frame_every=2, cls_epochs=20,
        belief_episodes=500,
    ),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``; an unknown name raises with the valid choices."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown preset {name!r}; choose one of {sorted(PRESETS)} (e.g. `make figures PRESET=smoke`)"
        ) from None
