"""COLA artifact library: the hidden-mode driving MDP, policies, belief filters and the COLA optimizer."""

import gymnasium as gym

__version__ = "0.1.0"

ENV_ID = "colalib/DynamicWeatherDriving-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="colalib.sim.env:DynamicWeatherDriving")
