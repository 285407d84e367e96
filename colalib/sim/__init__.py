"""Simulation: the paper's hidden-mode MDP on highway-env, and the loop that runs agents in it.

weather (z(t), W(t), the image effects) < track, road (the circuit) < camera < actions, reward, vehicles < env
(``DynamicWeatherDriving``) < agent (the agent protocol), drivers (privileged scripted drivers) < rollout
(episodes on paired seeds, in worker processes). Imports only ``colalib.pipeline`` below it.
"""

from colalib.sim.actions import ACTION_NAMES, ACTIONS, N_ACTIONS
from colalib.sim.agent import Agent, BaseAgent, ConstantAgent, RandomAgent
from colalib.sim.env import DT, DynamicWeatherDriving, make_env
from colalib.sim.rollout import evaluate, run_episode
from colalib.sim.weather import MODES, WEATHERS

__all__ = ["ACTIONS", "ACTION_NAMES", "DT", "MODES", "N_ACTIONS", "WEATHERS", "Agent", "BaseAgent", "ConstantAgent",
           "DynamicWeatherDriving", "RandomAgent", "evaluate", "make_env", "run_episode"]
