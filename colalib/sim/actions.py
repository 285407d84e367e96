"""The paper's action table (Appendix "Experiment Setup"): 18 discrete [throttle/brake, steer] commands.

Throttle/brake u in [-1, 1] (u < 0 brakes), steer s in [-1, 1] (positive = right); ``colalib.sim.vehicles`` says
what they do to the car. Defined once here: the env's action space, the networks' output size and the scripted
drivers' action choice all read it.
"""

from __future__ import annotations

import numpy as np

ACTIONS = np.array(
    [
        [0.0, 0.0], [0.0, -0.5], [0.0, 0.5], [1.0, 0.0], [-0.5, 0.0], [0.5, -0.5], [0.5, 0.5],
        [-0.5, -0.5], [-0.5, 0.5], [0.5, 0.0], [0.75, 1.0], [0.75, -1.0], [-0.5, 1.0], [-0.5, -1.0],
        [0.5, 0.75], [0.5, -0.75], [0.75, 0.0], [-1.0, 0.0],
    ]
)
"""The paper's 18 discrete actions [throttle/brake, steer], in its table's order."""
ACTION_NAMES = (
    "Coast", "Turn Left", "Turn Right", "Forward", "Brake", "Forward Left", "Forward Right", "Brake Left",
    "Brake Right", "Bear Forward", "Sharp Right", "Sharp Left", "Brake Sharp Right", "Brake Sharp Left",
    "Accelerate Forward Inferior Sharp Right", "Accelerate Forward Inferior Sharp Left",
    "Accelerate Forward", "Emergency Brake",
)
N_ACTIONS = len(ACTIONS)


def nearest_action(throttle: float, steer: float, steer_weight: float = 4.0) -> int:
    """Index of the discrete action closest to a continuous command (steering error weighted higher)."""
    d = (ACTIONS[:, 0] - throttle) ** 2 + steer_weight * (ACTIONS[:, 1] - steer) ** 2
    return int(np.argmin(d))
