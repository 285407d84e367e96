"""``colalib/DynamicWeatherDriving-v0``: the paper's hidden-mode MDP (lane keeping with traffic under weather).

Built from highway-env parts: a closed two-lane circuit of ``StraightLane``/``CircularLane``
(``colalib.sim.track``), highway-env ``IDMVehicle`` traffic, and an ego ``Vehicle`` (kinematic bicycle) driven by
[throttle/brake, steer] with a tyre-grip limit. The camera (``colalib.sim.camera``) renders what a hood camera sees
and ``colalib.sim.weather`` applies the hidden mode z to it.

Units and rescaling (CARLA -> highway-env)
-----------------------------------------
Speeds are simulated in m/s. The paper's reward and thresholds take ``V = SPEED_SCALE * speed_mps`` with
``SPEED_SCALE = 0.1``: 1 paper unit = 10 m/s. So the "too slow" threshold V < 0.5 is 5 m/s and a car at
15 m/s has V = 1.5, the range of the paper's Table speed (1.07 to 1.53). ``info["speed"]`` is V.

Dynamics
--------
Throttle u in [0, 1] accelerates at ``A_MAX * u - DRAG * v`` (terminal speed 20 u m/s); brake u < 0
decelerates at ``B_MAX * |u|`` (plus drag), limited by grip. Steer s in [-1, 1] sets the front-wheel angle
``s * DELTA_MAX`` (positive = right). The demanded lateral acceleration ``v * yaw_rate`` is capped at
``mu(z) * g``, with ``mu = MU_DRY - (MU_DRY - mu_wet) * wetness(z)`` (``grip``): on a wet road a car too fast for a
bend under-steers and drifts out of its lane. Leaving the road by more than ``BARRIER_M`` counts as a collision
(a barrier), like hitting a vehicle.

The world (``colalib.pipeline.config.WORLDS``, the preset's ``world``)
---------------------------------------------------------------------
The hidden mode acts on the camera and on the road's grip ``mu``, which caps both the cornering and the braking
deceleration. The road's wetness follows z by the world's model (``World.wetness``, ``weather.wetness``): in
``label_grip`` it is 0 wherever the label is cloudy and grows from the label boundary to 1 at z_r, so each mode's
expert drives every weather of its label on the grip of its own mode. Under ``premise``'s ``rain`` model (the runs
until 2026-12-24), which weighs rain where the label weighs puddles, W(t) reached wetness 0.69 under the cloudy
label, and the specialists' switch crashed there (``docs/history.md``). At full wetness (``World.mu_wet`` = 0.45) a
30 m bend allows sqrt(0.45 g 30) = 11.5 m/s (dry: 17.2) and a full brake from 14 m/s stops in 22.2 m (dry, where the
brake's 8 m/s^2 limits it: 12.3 m; both tested against v^2 / (2 a)). The traffic is 6 IDM cars whose start and
target speeds are drawn from ``World.traffic_mps``; they never change lanes, and the ego keeps its lane. The traffic
of ``premise`` and ``label_grip`` (U(12, 18) m/s) replaced ``capped``'s (U(6, 10)), the world of the runs shipped
until 2026-12-23: there the traffic capped every competent driver near 10 m/s in every weather, so one rain-safe rule
was within 2-10 % of the best privileged driver everywhere and there was nothing to adapt to. Both choices were made
with privileged scripted drivers only (``colalib.sim.experts``; ``tools/world_probe.py`` on calibration seeds, the
wetness on the probe seeds of the validation stream): at U(10, 16) the cloudy expert's mean speed was 1.146x the rain
expert's (bar 1.15), at U(12, 18) it was 1.168x with every other premise bar met (``docs/history.md``); stage 00's
premise table measures it. Drivable from the camera: the rain expert (target 17 m/s) tops out at 13.7 m/s, the bends
capping it (6 validation episodes), and a full brake from 13.7 m/s on the wet road stops in 21.3 m, inside the rain's
visibility (``weather.visibility_m(Z_RAINY)`` = 29.5 m), where a car 21 m ahead is 5.6 x 4.2 px of the 80 px frame at
49 % of its contrast (focal 60 px); in cloudy weather the visibility is 235 m, beyond the camera's 90 m range.

Rewards (paper, Appendix "Experiment Setup")
--------------------------------------------
Per step ``F_SMR(V)``. At termination (collision, or t = H) ``F_CP`` and ``F_DTS`` are added:
``F_CP = -100 + (t_term - H) + 100 [t_term = H] - 0.1 N_out`` and, with ``N_slow`` the steps whose V and the
previous step's V are both below 0.5, ``F_DTS = -0.005 * clip(1e-7 * exp(N_slow), 0, 50)`` (the authors'
code, default) or the printed ``-0.005 * max(50, 1e-7 * N_slow)`` (``dts_formula="printed"``, always -0.25).
"Out of lane" means the ego's centre is outside its travel lane (the right lane).

The episode is a finite-horizon task: it ends (``terminated=True``) at a collision or after H steps; there is
no truncation, and nothing should be bootstrapped past the end.

Observation: the previous and the current 80x80 RGB camera frames stacked channel-first (previous first) and
resized to ``uint8 (6, 84, 84)``. The hidden mode z is not in it. ``info`` carries ``z``, ``label``, ``speed``
(V), ``speed_mps``, ``out_of_lane``, ``collided``, ``t`` (steps), ``time_s`` and the reward terms.
"""

from __future__ import annotations

import copy
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

from colalib.pipeline.config import DEFAULT_WORLD, WORLDS
from colalib.sim import weather
from colalib.sim.actions import ACTIONS
from colalib.sim.camera import Camera, render
from colalib.sim.reward import f_cp, f_dts, f_smr
from colalib.sim.road import LoopRoad
from colalib.sim.track import LANE_WIDTH, N_LANES, TRAVEL_LANE, Track, get_track
from colalib.sim.vehicles import MU_DRY, EgoVehicle, TrafficVehicle
from colalib.sim.weather import ENV_MODES, REGIONS

DT = 0.05
"""Seconds per step (20 Hz, the paper's frame interval)."""
SPEED_SCALE = 0.1
"""Paper speed units per m/s (see module docstring)."""
BARRIER_M = 1.0
NPC_COLORS = ((200, 40, 40), (40, 90, 200), (230, 230, 230), (30, 30, 30), (220, 170, 30), (40, 150, 80))


# ----------------------------------------------------------------------------------------------------------
# Environment
# ----------------------------------------------------------------------------------------------------------


class DynamicWeatherDriving(gym.Env):
    """Lane keeping with traffic under cloudy, rainy or dynamic weather (the paper's HM-MDP)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}

    def __init__(
        self,
        mode: str | Any = "dynamic",
        horizon: int = 1200,
        delta_t: float = 1.0,
        n_npc: int = 6,
        dts_formula: str = "code",
        render_mode: str | None = None,
        render_size: int = 320,
        world: str = DEFAULT_WORLD,
        observe: bool = True,
    ):
        """
        Args:
            mode: "cloudy" (CARLA CloudyNoon), "rainy" (MidRainyNoon), "dynamic" (the paper's W(t)), a mode's
                region ("cloudy_region", "rainy_region": a stationary z per episode, ``weather.region_z``) or a
                fixed z = [clouds, rain, puddles].
            horizon: H, steps per episode (paper: 1200).
            delta_t: weather update interval dT in seconds (dynamic mode).
            n_npc: number of IDM traffic vehicles.
            dts_formula: "code" (default) or "printed" F_DTS, see the module docstring.
            render_mode: None or "rgb_array" (``render()`` returns a ``render_size`` camera view).
            world: the world's setting, a name of ``colalib.pipeline.config.WORLDS`` (traffic, wet grip).
            observe: False skips the camera (observations are black frames; the dynamics, rewards and info are the
                same): for drivers that read the simulator state, not the observation.
        """
        super().__init__()
        if isinstance(mode, str):
            if mode not in ENV_MODES:
                raise ValueError(f"unknown weather mode {mode!r}; use one of {ENV_MODES} or a z = "
                                 "[clouds, rain, puddles]")
            self.mode = mode
            self.fixed_z = {"cloudy": weather.Z_CLOUDY, "rainy": weather.Z_RAINY}.get(mode)
        else:
            z = np.asarray(mode, dtype=np.float64)
            if z.shape != (3,) or not np.all(np.isfinite(z)) or np.any(z < 0):
                raise ValueError(f"a fixed mode must be z = [clouds, rain, puddles] >= 0, got {mode!r}")
            self.mode, self.fixed_z = "fixed", z
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon H must be an integer >= 1, got {horizon!r}")
        if delta_t is None or not np.isfinite(delta_t) or delta_t <= 0:
            raise ValueError(f"delta_t must be a positive number of seconds, got {delta_t!r}")
        if int(n_npc) != n_npc or n_npc < 0:
            raise ValueError(f"n_npc must be an integer >= 0, got {n_npc!r}")
        f_dts(0, dts_formula)  # validates the name
        if world not in WORLDS:
            raise ValueError(f"unknown world {world!r}; use one of {sorted(WORLDS)} (colalib.pipeline.config.WORLDS)")
        self.world, self.observe = world, bool(observe)
        self.traffic_mps, self.mu_wet = WORLDS[world].traffic_mps, WORLDS[world].mu_wet
        self.wetness_model = WORLDS[world].wetness
        if self.wetness_model not in weather.WETNESS_MODELS:
            raise ValueError(f"world {world!r} has wetness model {self.wetness_model!r}; use one of "
                             f"{weather.WETNESS_MODELS} (colalib.sim.weather.wetness)")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.horizon, self.delta_t, self.n_npc = int(horizon), float(delta_t), int(n_npc)
        self.dts_formula, self.render_mode = dts_formula, render_mode
        self.track: Track = get_track()
        self.camera = Camera(size=80)
        self.render_camera = Camera(size=render_size)
        self.action_space = gym.spaces.Discrete(len(ACTIONS))
        self.observation_space = gym.spaces.Box(0, 255, (6, 84, 84), np.uint8)
        self.road: LoopRoad | None = None
        self.ego: EgoVehicle | None = None
        self._done = True

    # -- weather -------------------------------------------------------------------------------------
    def z_at(self, t: int) -> np.ndarray:
        """Hidden mode at step t (simulated time t * DT)."""
        if self.fixed_z is not None:
            return self.fixed_z.copy()
        table = getattr(self, "_z_table", None)
        if table is not None and 0 <= t < len(table):
            return table[t].copy()
        return weather.mode_at(t * DT, self.w0, self.delta_t)

    def wetness(self, t: int | None = None) -> float:
        """The road's wetness at step ``t`` (default: now): ``weather.wetness(z(t))`` by the world's model."""
        return weather.wetness(self.z_at(self.t if t is None else t), self.wetness_model)

    def grip(self, t: int | None = None) -> float:
        """The road's true tyre grip mu(z(t)) at step ``t`` (default: now), a share of g: ``MU_DRY - (MU_DRY -
        mu_wet) * wetness(z(t))``. It limits the next step's cornering and braking; privileged drivers may read it."""
        return MU_DRY - (MU_DRY - self.mu_wet) * self.wetness(t)

    # -- gymnasium API -------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        self.w0 = float(options["w0"]) if "w0" in options else weather.sample_w0(rng)
        if self.mode in REGIONS:  # this episode's stationary z of the region
            self.fixed_z = weather.region_z(self.mode, rng)
        # z_t for the whole episode at once (the same numbers as one t at a time: elementwise IEEE operations).
        self._z_table = (None if self.fixed_z is not None else
                         weather.mode_at(np.arange(self.horizon + 2) * DT, self.w0, self.delta_t))
        # Connected-lane neighbour search: without it IDM cars miss the car ahead across a segment joint.
        self.road = LoopRoad(network=self.track.network, np_random=np.random.RandomState(rng.integers(2**31)),
                         neighbour_vehicles_connected_lanes=True)
        s_ego = float(rng.uniform(0.0, self.track.length))
        pos, heading, _ = self.track.pose_at(s_ego, TRAVEL_LANE)
        self.ego = EgoVehicle(self.road, pos, heading, speed=float(rng.uniform(5.0, 8.0)))
        self.road.vehicles.append(self.ego)
        taken = [(s_ego, TRAVEL_LANE)]
        for _ in range(self.n_npc):
            for _ in range(100):
                s = float(rng.uniform(0.0, self.track.length))
                lane_id = int(rng.integers(N_LANES))
                gaps = [abs((s - s2 + self.track.length / 2) % self.track.length - self.track.length / 2)
                        for s2, l2 in taken if l2 == lane_id]
                ahead = (s - s_ego) % self.track.length
                if all(g > 15.0 for g in gaps) and not (lane_id == TRAVEL_LANE and ahead < 30.0):
                    break
            taken.append((s, lane_id))
            p, h, lane_index = self.track.pose_at(s, lane_id)
            npc = TrafficVehicle(self.road, p, h, speed=float(rng.uniform(*self.traffic_mps)),
                                 target_lane_index=lane_index, target_speed=float(rng.uniform(*self.traffic_mps)),
                                 enable_lane_change=False)
            npc.color = NPC_COLORS[int(rng.integers(len(NPC_COLORS)))]
            self.road.vehicles.append(npc)
        self.t = 0
        self.n_out = 0
        self.n_slow = 0
        self._prev_v = SPEED_SCALE * self.ego.speed
        self._done = False
        frame = self._frame(self.camera, self.z_at(0))
        self._prev_frame = frame
        self.last_frame = frame
        return self._observation(frame, frame), self._info(self.z_at(0), 0.0, {})

    def step(self, action):
        if self.road is None:
            raise RuntimeError("step() called before reset(); call env.reset(seed=...) first")
        if self._done:
            raise RuntimeError("step() called on a finished episode; call env.reset() to start a new one")
        if isinstance(action, (bool, np.bool_)) or not np.issubdtype(np.asarray(action).dtype, np.integer) \
                or np.ndim(action) != 0 or not 0 <= int(action) < len(ACTIONS):
            raise ValueError(f"action must be an integer in 0..{len(ACTIONS) - 1}, got {action!r}")
        self.ego.mu = self.grip()
        self.ego.control = ACTIONS[int(action)]
        self.road.act()
        self.road.step(DT)
        self.t += 1
        z = self.z_at(self.t)

        _, lat, _ = self.track.travel_coordinates(self.ego.position, self.ego.lane_index)
        out_of_lane = abs(lat) > LANE_WIDTH / 2
        road_left = -LANE_WIDTH * (TRAVEL_LANE + 0.5)
        road_right = LANE_WIDTH * (N_LANES - TRAVEL_LANE - 0.5)
        off_road = lat < road_left - BARRIER_M or lat > road_right + BARRIER_M
        collided = bool(self.ego.crashed or off_road)
        v = SPEED_SCALE * self.ego.speed
        self.n_out += int(out_of_lane)
        self.n_slow += int(v < 0.5 and self._prev_v < 0.5)
        self._prev_v = v
        reward = f_smr(v)
        terms = {"f_smr": reward}
        terminated = collided or self.t >= self.horizon
        if terminated:
            terms["f_cp"] = f_cp(self.t, self.horizon, self.n_out)
            terms["f_dts"] = f_dts(self.n_slow, self.dts_formula)
            reward += terms["f_cp"] + terms["f_dts"]
            self._done = True
        frame = self._frame(self.camera, z)
        obs = self._observation(self._prev_frame, frame)
        self._prev_frame = frame
        self.last_frame = frame
        info = self._info(z, lat, terms, out_of_lane=out_of_lane, collided=collided, off_road=off_road)
        return obs, float(reward), bool(terminated), False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.road is None:
            raise RuntimeError("render() called before reset()")
        return self._frame(self.render_camera, self.z_at(self.t))

    # -- helpers -------------------------------------------------------------------------------------
    def _frame(self, camera: Camera, z: np.ndarray) -> np.ndarray:
        if not self.observe and camera is self.camera:
            return np.zeros((camera.size, camera.size, 3), np.uint8)
        others = [(v.position, v.heading, v.LENGTH, v.WIDTH, getattr(v, "color", NPC_COLORS[0]))
                  for v in self.road.vehicles if v is not self.ego]
        rgb, puddle, distance = render(camera, self.track, self.ego.position, self.ego.heading, others,
                                       weather.sky_color(z))
        return weather.apply_weather(rgb, z, distance, puddle)

    @staticmethod
    def _observation(prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
        stacked = cv2.resize(np.concatenate([prev, cur], axis=2), (84, 84), interpolation=cv2.INTER_LINEAR)
        return np.ascontiguousarray(stacked.transpose(2, 0, 1))

    def _info(self, z, lat, terms, out_of_lane=False, collided=False, off_road=False) -> dict:
        return {
            "z": np.asarray(z, dtype=np.float64),
            "label": weather.label(z),
            "speed": SPEED_SCALE * self.ego.speed,
            "speed_mps": float(self.ego.speed),
            "out_of_lane": bool(out_of_lane),
            "collided": bool(collided),
            "off_road": bool(off_road),
            "lateral": float(lat),
            "sliding": bool(self.ego.sliding),
            "t": self.t,
            "time_s": self.t * DT,
            "w0": self.w0,
            "n_out": self.n_out,
            "n_slow": self.n_slow,
            **terms,
        }

    # -- cloning (for the oracle) --------------------------------------------------------------------
    def clone(self) -> DynamicWeatherDriving:
        """An independent copy of the live env (vehicles, weather, RNG state); static road data is shared."""
        memo = {id(self.track): self.track, id(self.track.network): self.track.network}
        if getattr(self, "_z_table", None) is not None:  # read-only during the episode
            memo[id(self._z_table)] = self._z_table
        for lane in self.track.network.lanes_list():
            memo[id(lane)] = lane
        return copy.deepcopy(self, memo)


PRESET_FIELDS = ("horizon", "delta_t", "n_npc", "world")
"""The preset's fields that ``make_env`` reads (and, through it, every episode a preset's env runs)."""


def make_env(preset, mode="dynamic", **kwargs) -> DynamicWeatherDriving:
    """The env at a preset's sizes (``preset``: a ``colalib.pipeline.config.Preset`` or its name)."""
    from colalib.pipeline.config import get_preset

    p = get_preset(preset) if isinstance(preset, str) else preset
    cfg = {name: getattr(p, name) for name in PRESET_FIELDS}
    cfg.update(kwargs)
    return DynamicWeatherDriving(mode=mode, **cfg)
