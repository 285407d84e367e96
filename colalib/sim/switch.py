"""The privileged expert switch: one scripted driver while the true label of z(t) is cloudy, another while it is
rainy (``colalib.sim.weather.label``). What perfect knowledge of the paper's mode label buys a privileged driver in
dynamic weather, beside the mode-aware expert, which reads the road's grip itself (``colalib.sim.experts``)."""

from __future__ import annotations

from colalib.sim.agent import BaseAgent


class LabelSwitch(BaseAgent):
    """``drivers[label]`` acts at each step (``info["label"]``: 0 cloudy, 1 rainy); both are reset with the episode,
    so each dithering driver draws from its own generator seeded by the episode seed."""

    def __init__(self, cloudy, rainy):
        self.drivers = (cloudy, rainy)

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        for d in self.drivers:
            d.reset(seed, env)

    def act(self, obs, info=None) -> int:
        if info is None or "label" not in info:
            raise ValueError("LabelSwitch reads the true label: call act(obs, info) with the env's info")
        return self.drivers[int(info["label"])].act(obs, info)
