"""Standing cars on demand: the hazard that the camera policies fail on, made common where data is recorded.

In the default gate's episodes every crash of the DAgger students was a rear-end collision with a standing or
crawling car, braked for 7-11 m later than the teacher did
(``colalib.learn.dagger``): such events are rare in recorded driving (a few per hundred episodes), so the data
holds few approaches to a standing car. ``Hazard`` makes one: at a step drawn per episode, a traffic car out of the
ego's view (the one farthest from it) stands in the travel lane some way ahead, marked crashed so that it stays
put (highway-env holds a crashed car still), until the ego has waited behind it; then it drives on (IDM again). It
is a data-collection device, and a benchmark (``HazardAgent``: any agent on episodes with one standing car, stage
01's standing-car table); the paired evaluation episodes never use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from colalib.sim.drivers import gap_ahead
from colalib.sim.track import TRAVEL_LANE


def _loop_distance(a: float, b: float, length: float) -> float:
    """|a - b| along a loop of ``length`` (the shorter way round)."""
    return abs((a - b + length / 2) % length - length / 2)


@dataclass
class Hazard:
    """One episode's standing-car event: with probability ``rate``, at a step drawn uniformly from
    ``[first, steps / 2)``, the traffic car farthest from the ego (out of sight) is moved to stand in the travel lane
    ``ahead`` m in front of the ego (drawn uniformly; beyond the rain's visibility), where the ego meets it; it
    stands until the ego has been within ``near`` m of it for ``hold`` steps, then drives on (IDM)."""

    rate: float
    steps: int
    hold: int = 100
    """Steps the car keeps standing once the ego is within ``near`` m."""
    ahead: tuple[float, float] = (60.0, 120.0)
    near: float = 30.0
    first: int = 20

    def __post_init__(self):
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"hazard rate={self.rate!r}: a probability per episode, in [0, 1]")
        if self.hold < 1 or self.near <= 0 or not 0 < self.ahead[0] <= self.ahead[1]:
            raise ValueError(f"hazard hold={self.hold!r}, ahead={self.ahead!r}, near={self.near!r}: need >= 1 "
                             "step and distances > 0 m")
        self.start, self.car, self.since, self.distance = None, None, None, None

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's event (``rng``: the episode's own generator for hazards)."""
        self.car, self.since = None, None
        fire = rng.random() < self.rate
        start = int(rng.integers(self.first, max(self.first + 1, self.steps // 2)))
        self.distance = float(rng.uniform(*self.ahead))
        self.start = start if fire else None

    def _place(self, env) -> bool:
        """Move the car farthest from the ego to stand ``distance`` m ahead in the travel lane (False: that spot
        is taken, try at the next step)."""
        env = env.unwrapped
        track, ego = env.track, env.ego
        length = track.length
        s_ego = track.travel_coordinates(ego.position, ego.lane_index)[0]
        s_car = (s_ego + self.distance) % length
        npcs = [v for v in env.road.vehicles if v is not ego]
        if not npcs:
            return False
        loop = {id(v): track.travel_coordinates(v.position, v.lane_index)[0] for v in npcs}
        far = max(npcs, key=lambda v: _loop_distance(loop[id(v)], s_ego, length))
        for v in npcs:
            if v is not far and v.lane_index[2] == TRAVEL_LANE and _loop_distance(loop[id(v)], s_car, length) < 15.0:
                return False
        pos, heading, lane_index = track.pose_at(s_car, TRAVEL_LANE)
        far.position, far.heading, far.speed = np.array(pos, float), heading, 0.0
        far.lane_index = far.target_lane_index = lane_index
        far.lane = env.road.network.get_lane(lane_index)
        far.crashed = True
        self.car = far
        return True

    def update(self, env, t: int) -> bool:
        """Before step ``t``: start or end the event. Returns whether a car stands for it now."""
        if self.start is None or t < self.start:
            return False
        if self.car is None and not self._place(env):
            return False
        if self.since is None:
            front, gap = gap_ahead(env)
            if front is self.car and gap <= self.near:
                self.since = t
        if self.since is not None and t - self.since >= self.hold:
            self.car.crashed = False
            self.start = None
            return False
        return True


def hazard_rng(seed: int) -> np.random.Generator:
    """The generator of episode ``seed``'s hazard draws (its own stream, apart from the env's and the agent's)."""
    return np.random.default_rng([int(seed), 7])


class HazardAgent:
    """``agent`` driving episodes in which one car stands ahead (``Hazard(1.0, steps, hold)``: every episode has
    the event, drawn from ``hazard_rng(seed)``); the hazard is updated before each action, as in DAgger's recorded
    episodes. An ``colalib.sim.agent.Agent`` itself, so ``colalib.sim.rollout.evaluate`` runs it on paired seeds."""

    def __init__(self, agent, steps: int, hold: int = 100):
        self.agent, self.hazard = agent, Hazard(1.0, steps, hold)
        self.env, self.t = None, 0

    def warm_up(self) -> None:
        self.agent.warm_up()

    def reset(self, seed: int, env) -> None:
        self.agent.reset(seed, env)
        self.hazard.reset(hazard_rng(seed))
        self.env, self.t = env, 0

    def act(self, obs: np.ndarray, info: dict | None = None) -> int:
        self.hazard.update(self.env, self.t)
        self.t += 1
        return self.agent.act(obs, info)

    def observe(self, reward: float) -> None:
        self.agent.observe(reward)

    def diagnostics(self, t: int) -> dict:
        return self.agent.diagnostics(t)
