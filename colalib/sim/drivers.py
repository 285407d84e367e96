"""Scripted drivers with privileged state (lane geometry, speed, the car ahead).

They are not agents of the paper: they show that the hidden mode matters for control (a driver that keeps
its cloudy-weather speed in the rain does worse than one that slows down), drive the classifier's dataset,
teach the behaviour-cloning warm start, and serve as sanity baselines. Each picks, among the paper's 18 discrete
actions, the one nearest to a continuous [throttle/brake, steer] command.

``action(env)`` is the driver's choice in the env's current state (what a teacher labels a state with); as an
agent of ``colalib.sim.agent`` it reads the env it was ``reset`` with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import CircularLane

from colalib.sim.actions import ACTIONS, nearest_action
from colalib.sim.agent import BaseAgent
from colalib.sim.env import DT, DynamicWeatherDriving
from colalib.sim.track import TRAVEL_LANE
from colalib.sim.vehicles import A_MAX, DELTA_MAX, DRAG, G
from colalib.sim.weather import MODES

FOLLOW_GAIN = 0.5
"""Throttle per m/s of speed error behind a car that limits the speed."""
STANDSTILL_M = 4.0
"""The gap (m) the ``clear_distance`` rule stops at behind a standing car."""
GAP_RULES = ("time_gap", "clear_distance")


def gap_ahead(env) -> tuple[object | None, float]:
    """The traffic car ahead of the ego in its segment's travel lane or the lanes after it, and the gap to it in m
    (bumper to bumper: the distance along the lanes, ``LoopRoad.front_gap``, minus a car length); ``(None, inf)``
    when there is none."""
    ego = env.unwrapped.ego
    front, ahead = env.unwrapped.road.front_gap(ego, (ego.lane_index[0], ego.lane_index[1], TRAVEL_LANE))
    return (None, np.inf) if front is None else (front, ahead - ego.LENGTH)


def lane_frame(env) -> tuple[float, float, float]:
    """The ego in its segment's travel lane: ``(lateral offset in m, heading error in rad, curvature in 1/m)``,
    what both the scripted drivers and ``privileged_state`` read off the track."""
    env = env.unwrapped
    ego, track = env.ego, env.track
    lane = track.lane(track.segment_of(ego.lane_index), TRAVEL_LANE)
    s, lat = lane.local_coordinates(ego.position)
    heading_err = (ego.heading - lane.heading_at(s) + np.pi) % (2 * np.pi) - np.pi
    curvature = lane.direction / lane.radius if isinstance(lane, CircularLane) else 0.0
    return lat, heading_err, curvature


PRIVILEGED_FEATURES = ("speed", "gap", "front_speed", "has_front", "closing_speed", "stop_margin", "lateral",
                       "heading_error", "curvature", "wetness", "clouds", "rain", "puddles", "time", "out_share",
                       "slow_share", "sliding")
"""The simulator state an asymmetric critic sees (``privileged_state``), in order."""
SENSING_M = 60.0
"""Beyond this gap (m) the car ahead counts as absent in ``privileged_state``."""


def privileged_state(env) -> np.ndarray:
    """What the simulator knows and the camera shows only roughly, as float32 features of order 1
    (``PRIVILEGED_FEATURES``): the ego's speed (/10 m/s); the gap to the car ahead in the travel lane (/SENSING_M, 1
    when there is none within SENSING_M), its speed (/10), a flag, the closing speed (/10) and the stop margin (the
    ego's speed minus the speed from which a stop at 3 m/s^2 ends 4 m behind it, /10, clipped to [-3, 3]); the lateral
    offset (/lane width), heading error (rad) and curvature (x 10 /m) of the travel lane; the road's wetness and the
    mode z_t (/ its upper clips); the share of the horizon gone, and of it spent out of lane and standing still (the
    terminal terms' counters); whether the ego slides. The training-time critic of ``colalib.learn.a2c``
    (``critic_input = "privileged"``) reads it; no policy does."""
    from colalib.sim import weather
    from colalib.sim.track import LANE_WIDTH

    env = env.unwrapped
    ego = env.ego
    lat, heading_err, curvature = lane_frame(env)
    front, gap = gap_ahead(env)
    v = float(ego.speed)
    seen = front is not None and gap < SENSING_M
    vf = float(front.speed) if seen else 0.0
    stop_speed = np.sqrt(2.0 * 3.0 * max(gap - STANDSTILL_M, 0.0)) if seen else np.inf
    margin = float(np.clip((v - stop_speed) / 10.0, -3.0, 3.0)) if seen else -3.0
    z = env.z_at(env.t) / weather.Z_MAX
    h = float(env.horizon)
    return np.array([v / 10.0, min(gap, SENSING_M) / SENSING_M if seen else 1.0, vf / 10.0, float(seen),
                     (v - vf) / 10.0 if seen else 0.0, margin, lat / LANE_WIDTH, heading_err, 10.0 * curvature,
                     env.wetness(), *z, env.t / h, env.n_out / h, env.n_slow / h,
                     float(ego.sliding)], dtype=np.float32)


@dataclass
class LaneFollower(BaseAgent):
    """Follows the travel lane at ``target_speed`` m/s, keeping a time gap to the car ahead.

    Throttle: the drag-balancing feed-forward ``DRAG * target / A_MAX`` plus ``cruise_gain`` x the speed error; behind
    a car that limits the speed the gain is always ``FOLLOW_GAIN``. ``cruise_gain = 0`` cruises on the feed-forward
    alone, which settles at the target speed by the car's dynamics (acceleration ``A_MAX u - DRAG v``): the DAgger
    teacher's setting, whose free-road action then does not depend on the exact speed, which two camera frames show
    only roughly."""

    target_speed: float = 9.0
    k_lat: float = 0.35
    k_heading: float = 1.6
    time_gap: float = 1.5
    cruise_gain: float = 0.5
    """Throttle per m/s of speed error on a free road."""
    gap_rule: str = "time_gap"
    """How the car ahead limits the speed: ``time_gap`` (stage 00's drivers: keep ``6 m + time_gap x speed``,
    slowing in proportion to the car ahead's speed) or ``clear_distance`` (never faster than a stop within the gap
    allows, ``sqrt(2 clear_decel (gap - STANDSTILL_M))``, whatever the car ahead's speed: a rule whose decision
    needs only what a camera shows, the DAgger teacher's; ``colalib.learn.dagger``)."""
    clear_decel: float = 3.0
    """The deceleration (m/s^2) the ``clear_distance`` rule plans with (below the wet road's grip, 0.45 g)."""
    dither: bool = False
    """Round a non-negative throttle command stochastically between the two throttle levels of the action set
    (at the nearest action's steer) that bracket it, so the *expected* throttle is the command: at 11 m/s the
    feed-forward 0.55 on a straight is Bear Forward (0.5) 4 times in 5 and Accelerate Forward (0.75) once, where
    nearest rounding always gives 0.5 and caps the cruise at 10 m/s. The draws come from a generator seeded
    with the episode seed (``reset``). Brake commands are never dithered."""
    up_gain: float = 0.0
    """One-sided speed feedback on a free road: throttle per m/s added only while slower than ``target_speed -
    up_band`` (after a slowdown behind a car it returns to the target faster than the feed-forward alone, and it
    never brakes on a free road, so its free-road action is still the same at every speed near the target). 0: off
    (stage 00's drivers and, unless ``colalib.learn.dagger.TEACHER_UP_GAIN`` says otherwise, the DAgger teacher)."""
    up_band: float = 1.0
    """m/s below the target speed where ``up_gain`` starts acting."""
    curve_accel: float = 0.0
    """A curve speed limit, the speed profile of a brake at ``curve_brake`` into each arc ahead: never faster than
    ``sqrt(curve_accel x R + 2 curve_brake x max(d - 0.5 s x v, 0))`` for an arc of travel-lane radius R starting d
    metres ahead (d = 0 on it), over the arcs within ``v^2 / (2 curve_brake) + 0.5 s x v``; the limit is treated
    like a car ahead's (``FOLLOW_GAIN``). Below the wet road's grip (``World.mu_wet`` g) it keeps a wet arc's
    lateral acceleration under the grip: the same rule in every weather, from what the camera shows (the road
    bending ahead, and how far). 0: off (stage 00's drivers; ``colalib.learn.dagger.TEACHER_CURVE_ACCEL``)."""
    curve_brake: float = 2.0
    """The deceleration (m/s^2) of the curve limit's braking profile."""
    curve_grip: float = 0.0
    """A curve limit that follows the road's true grip (privileged: the mode-aware experts of
    ``colalib.sim.experts``): when > 0 the limit's lateral acceleration is ``curve_grip x mu(z(t)) x g``
    (``DynamicWeatherDriving.grip``) instead of ``curve_accel``."""
    _dither_rng: np.random.Generator | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.gap_rule not in GAP_RULES:
            raise ValueError(f"gap_rule={self.gap_rule!r}: use one of {GAP_RULES}")
        if not self.clear_decel > 0:
            raise ValueError(f"clear_decel={self.clear_decel!r}: must be > 0 (m/s^2)")
        if not (self.up_gain >= 0 and self.up_band >= 0):
            raise ValueError(f"up_gain={self.up_gain!r}, up_band={self.up_band!r}: both must be >= 0 "
                             "(throttle per m/s, and m/s below the target)")
        if not 0 <= self.curve_grip <= 1:
            raise ValueError(f"curve_grip={self.curve_grip!r}: a share of the road's grip in [0, 1] (0 = off)")
        if not (self.curve_accel >= 0 and self.curve_brake > 0):
            raise ValueError(f"curve_accel={self.curve_accel!r}, curve_brake={self.curve_brake!r}: use curve_accel "
                             ">= 0 (m/s^2, 0 = no curve limit) and curve_brake > 0 (m/s^2)")

    def command(self, env: DynamicWeatherDriving) -> tuple[float, float]:
        """The continuous [throttle/brake, steer] command in the env's current state."""
        return self._plan(env)[:2]

    def _plan(self, env: DynamicWeatherDriving) -> tuple[float, float, bool]:
        """(throttle, steer, following): the command and whether the car ahead limits the speed, from one look at
        the lane and the traffic."""
        env = env.unwrapped
        ego = env.ego
        lat, heading_err, curvature = lane_frame(env)
        v = max(ego.speed, 1.0)
        yaw_rate = v * curvature - self.k_lat * lat - self.k_heading * heading_err
        # Small-angle kinematic bicycle: yaw_rate = v * delta / LENGTH.
        steer = float(np.clip(yaw_rate * ego.LENGTH / v / DELTA_MAX, -1.0, 1.0))

        gap_speed = self._gap_speed(env)
        target = min(self.target_speed, gap_speed, self._curve_speed(env))
        following = gap_speed < self.target_speed
        limited = target < self.target_speed  # by the car ahead or by a curve
        gain = FOLLOW_GAIN if limited else self.cruise_gain
        throttle = DRAG * target / A_MAX + gain * (target - ego.speed)
        if not limited and self.up_gain > 0:
            throttle += self.up_gain * max(0.0, self.target_speed - self.up_band - ego.speed)
        return float(np.clip(throttle, -1.0, 1.0)), steer, bool(following)

    def _curve_speed(self, env) -> float:
        """The speed the arcs ahead allow (``curve_accel``'s braking profile; inf when off or none in the preview)."""
        accel = self.curve_grip * env.grip() * G if self.curve_grip > 0 else self.curve_accel
        if accel <= 0:
            return np.inf
        ego, track = env.ego, env.track
        v, b = ego.speed, self.curve_brake
        s = track.travel_coordinates(ego.position, ego.lane_index)[0]
        allowed = [np.sqrt(accel * radius + 2.0 * b * max(d - 0.5 * v, 0.0))
                   for d, radius in track.arcs_ahead(s, v * v / (2.0 * b) + 0.5 * v)]
        return float(min(allowed, default=np.inf))

    def _gap_speed(self, env) -> float:
        """The speed the gap to the car ahead allows: ``time_gap``: inf when the gap is at least 6 m + time_gap x
        speed, else the car ahead's speed x gap / that distance; ``clear_distance``: the speed from which a stop at
        ``clear_decel`` ends ``STANDSTILL_M`` behind it (``gap_rule``)."""
        ego = env.ego
        front, gap = gap_ahead(env)
        if front is None:
            return np.inf
        if self.gap_rule == "clear_distance":
            return float(np.sqrt(2.0 * self.clear_decel * max(gap - STANDSTILL_M, 0.0)))
        safe = 6.0 + self.time_gap * ego.speed
        return front.speed * gap / safe if gap < safe else np.inf

    def following(self, env: DynamicWeatherDriving) -> bool:
        """Whether the car ahead limits the driver's speed now (a car-following state)."""
        return self._plan(env)[2]

    def action(self, env: DynamicWeatherDriving) -> int:
        """The discrete action for ``command(env)``: the nearest one (``dither``: stochastically rounded)."""
        return self._discrete(*self.command(env))

    def label(self, env: DynamicWeatherDriving) -> tuple[int, bool]:
        """What a teacher labels a state with: ``(action(env), following(env))`` from one ``_plan``."""
        throttle, steer, following = self._plan(env)
        return self._discrete(throttle, steer), following

    def _discrete(self, throttle: float, steer: float) -> int:
        a = nearest_action(throttle, steer)
        if not self.dither or throttle < 0:
            return a
        column = np.flatnonzero((ACTIONS[:, 1] == ACTIONS[a, 1]) & (ACTIONS[:, 0] >= 0))
        levels = ACTIONS[column, 0]
        below, above = levels <= throttle, levels > throttle
        if not below.any() or not above.any():
            return a
        lo, hi = column[below][np.argmax(levels[below])], column[above][np.argmin(levels[above])]
        p_hi = (throttle - ACTIONS[lo, 0]) / (ACTIONS[hi, 0] - ACTIONS[lo, 0])
        return int(hi if self._rng().random() < p_hi else lo)

    def _rng(self) -> np.random.Generator:
        if self._dither_rng is None:
            raise RuntimeError("a dithering LaneFollower draws from a generator seeded by reset(seed, env); call "
                               "reset first (or seed_dither(seed))")
        return self._dither_rng

    def seed_dither(self, seed) -> None:
        """Seed the dither's generator with an int or a tuple of ints (``reset`` does it with the episode seed)."""
        seed = (seed,) if np.isscalar(seed) else tuple(seed)
        self._dither_rng = np.random.default_rng([*(int(x) for x in seed), 0xD17])

    def reset(self, seed: int, env=None) -> None:
        if env is None:
            raise ValueError("a scripted driver reads the live env: reset(seed, env)")
        super().reset(seed, env)
        self.env = env
        self.seed_dither(seed)

    def act(self, obs, info=None) -> int:
        return self.action(self.env)


def run_episode(env, driver, seed: int, max_steps: int | None = None) -> dict:
    """Drive one episode (the driver ``reset`` with the episode seed); returns total reward, steps, mean speed (paper
    units) and whether it crashed."""
    obs, info = env.reset(seed=seed)
    driver.reset(seed, env)
    total, steps, speeds = 0.0, 0, []
    terminated = False
    while not terminated and (max_steps is None or steps < max_steps):
        obs, r, terminated, _, info = env.step(driver.action(env))
        total += r
        steps += 1
        speeds.append(info["speed"])
    return {"reward": total, "steps": steps, "mean_speed": float(np.mean(speeds)), "collided": info["collided"],
            "n_out": info["n_out"]}


def find_switching_seed(env: DynamicWeatherDriving, root_seed: int, max_tries: int = 200) -> int:
    """First seed (of a spawned stream) whose dynamic-weather label changes within the horizon.

    The change must come after the second interval: W jumps from W(0) to the periodic formula at t = dT
    (as the paper defines it), and a figure of that jump alone would not show weather evolving.
    """
    from colalib.pipeline.seeding import spawn_seeds
    from colalib.sim import weather

    times = np.arange(env.unwrapped.horizon + 1) * DT
    for seed in spawn_seeds(root_seed, max_tries, 0):
        _, info = env.reset(seed=seed)
        labels = weather.label(weather.mode_at(times, info["w0"], env.unwrapped.delta_t))
        late = labels[times >= 2 * env.unwrapped.delta_t]
        if late.size and late.min() != late.max():
            return seed
    raise RuntimeError(f"no label change in {max_tries} episodes; is delta_t={env.unwrapped.delta_t} too long?")


def record_episode(env, driver, seed: int, steps: int, render: bool = False) -> tuple[list, list, list]:
    """Drive up to ``steps`` steps from ``reset(seed)``.

    Returns (info dicts, 80x80 camera frames, views); views are ``render()`` images when ``render`` (the env
    then needs ``render_mode='rgb_array'``), else empty.
    """
    _, info = env.reset(seed=seed)
    infos, frames, views = [info], [env.unwrapped.last_frame], [env.render()] if render else []
    for _ in range(steps):
        _, _, terminated, _, info = env.step(driver.action(env))
        infos.append(info)
        frames.append(env.unwrapped.last_frame)
        if render:
            views.append(env.render())
        if terminated:
            break
    return infos, frames, views


def _mode_check_cell(preset, mode: str, speed: float, seeds: list[int]) -> list[dict]:
    from colalib.sim.env import make_env

    env = make_env(preset, mode, horizon=preset.check_horizon)
    rows = []
    for seed in seeds:
        out = run_episode(env, LaneFollower(speed), seed)
        rows.append({"mode": mode, "driver_speed_mps": speed, "seed": seed, **out})
    return rows


FAST_MPS, SLOW_MPS = 14.0, 8.0
"""The fast driver keeps a good cloudy-weather speed; the slow one is safe on a wet road."""


def mode_check(preset, n_jobs: int = 2):
    """Fast vs slow scripted drivers in cloudy and rainy weather, on the same episode seeds.

    Returns a pandas DataFrame with one row per episode.
    """
    import pandas as pd
    from joblib import Parallel, delayed

    from colalib.pipeline.parallel import split_tasks
    from colalib.pipeline.seeding import spawn_seeds

    seeds = spawn_seeds(preset.seed, preset.check_episodes, 1)
    # Tasks of a few episodes each, so a worker that drew short (crashing) episodes takes the next task.
    cells = [(m, v, chunk) for m in MODES for v in (FAST_MPS, SLOW_MPS)
             for chunk in split_tasks(seeds, n_jobs, 2)]
    chunks = Parallel(n_jobs=n_jobs)(delayed(_mode_check_cell)(preset, m, v, s) for m, v, s in cells)
    return pd.DataFrame([row for chunk in chunks for row in chunk])
