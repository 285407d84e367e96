"""The cars: the ego vehicle (a kinematic bicycle with a grip limit) and the IDM traffic.

Dynamics of the ego (``colalib.sim.env`` docstring): throttle u in [0, 1] accelerates at ``A_MAX * u - DRAG * v``;
brake u < 0 decelerates at ``B_MAX * |u|`` (plus drag), limited by grip; steer s sets the front-wheel angle
``s * DELTA_MAX``; the lateral acceleration ``v * yaw_rate`` is capped at ``mu * G``, with ``mu`` set by the env
from the road's wetness.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

G = 9.81
"""Gravity, m/s^2."""
A_MAX, DRAG, B_MAX, DELTA_MAX = 4.0, 0.2, 8.0, 0.35
"""Full-throttle acceleration (m/s^2), drag (1/s), full-brake deceleration (m/s^2), full-steer angle (rad)."""
MU_DRY = 1.0
"""Tyre grip on a dry road (a share of g); a wet road's is the world's (``colalib.pipeline.config.World.mu_wet``)."""


class EgoVehicle(Vehicle):
    """highway-env kinematic bicycle driven by [throttle/brake, steer] with a grip (friction) limit."""

    def __init__(self, road, position, heading=0.0, speed=0.0):
        super().__init__(road, position, heading, speed)
        self.control = np.zeros(2)
        self.mu = MU_DRY
        self.sliding = False

    def step(self, dt: float) -> None:
        u, s = float(self.control[0]), float(self.control[1])
        v = max(self.speed, 0.0)
        accel = (A_MAX * u if u >= 0 else B_MAX * u) - DRAG * v
        grip = self.mu * G
        accel = max(accel, -grip)
        beta = np.arctan(0.5 * np.tan(s * DELTA_MAX))
        yaw_rate = v * np.sin(beta) / (self.LENGTH / 2)
        self.sliding = abs(v * yaw_rate) > grip
        if self.sliding:
            yaw_rate = np.sign(yaw_rate) * grip / max(v, 1e-6)
        self.position = self.position + v * np.array([np.cos(self.heading + beta), np.sin(self.heading + beta)]) * dt
        if self.impact is not None:
            self.position = self.position + self.impact
            self.crashed = True
            self.impact = None
        self.heading = float(self.heading + yaw_rate * dt)
        self.speed = max(0.0, v + accel * dt)
        self.on_state_update()


def _clip(x, lo, hi):
    """``np.clip`` of one number: the same value (NaN stays NaN) without numpy's ~5 us call overhead."""
    return min(max(x, lo), hi)


class TrafficVehicle(IDMVehicle):
    """highway-env IDM car that never reverses (stock IDM lets speed go negative when it brakes to a stop) and
    measures the gap to the car ahead along the lanes.

    ``act`` and ``steering_control`` are highway-env 1.12.1's (``IDMVehicle.act``, ``ControlledVehicle.
    steering_control``; no lane changes here) with scalar clips: the same numbers, tested against the stock
    methods on recorded traffic (``tests/test_env.py``); each car calls them every step.

    The gap (``GAP = "along_lanes"``): IDM's distance to the car ahead is the neighbour search's own distance along
    the lanes (``LoopRoad.front_gap``). Stock IDM (``GAP = "stock"``) takes ``lane_distance_to``, the projection onto
    the car's current lane, also for a car ahead found on the next segments; past the end of an arc that projection
    wraps round the arc's circle. Measured on a default rainy gate episode: a car 2 m before an arc's end, its
    target lane already the next segment's, found the car ahead beyond it at a projected 6.6 m that *shrank* as that
    car drove away, braked at IDM's limit and stood at 0 m/s with an empty road ahead for over 100 steps (until the
    ego stopped behind it). In the three rain gate scenes the DAgger students crashed in most often, the teacher's
    car ahead stood below 1 m/s for 101, 92 and 173 steps with the stock gap, for none along the lanes.
    """

    GAP = "along_lanes"
    """How IDM measures the gap to the car ahead: ``along_lanes`` (default) or ``stock`` (highway-env's)."""

    def steering_control(self, target_lane_index) -> float:
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)
        lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
        heading_command = np.arcsin(_clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        heading_ref = lane_future_heading + _clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(_clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return float(_clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))

    def act(self, action=None) -> None:
        if self.crashed:
            return
        if self.enable_lane_change:  # not used by this env: the stock method, lane changes included
            return IDMVehicle.act(self, action)
        action = {}
        self.follow_road()
        action["steering"] = _clip(self.steering_control(self.target_lane_index), -self.MAX_STEERING_ANGLE,
                                   self.MAX_STEERING_ANGLE)
        lanes = [self.lane_index] + ([self.target_lane_index] if self.lane_index != self.target_lane_index else [])
        if self.GAP == "along_lanes":
            action["acceleration"] = min(self.idm_acceleration(*self.road.front_gap(self, lane)) for lane in lanes)
        else:
            action["acceleration"] = min(self.acceleration(self, *self.road.neighbour_vehicles(self, lane))
                                         for lane in lanes)
        action["acceleration"] = _clip(action["acceleration"], -self.ACC_MAX, self.ACC_MAX)
        Vehicle.act(self, action)

    def idm_acceleration(self, front_vehicle, distance: float) -> float:
        """highway-env's ``IDMVehicle.acceleration`` for this car, with the car ahead ``front_vehicle`` (or None)
        ``distance`` m ahead, centre to centre, where the stock method takes ``lane_distance_to``."""
        target_speed = self.target_speed
        if self.lane and self.lane.speed_limit is not None:
            target_speed = np.clip(target_speed, 0, self.lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (
            1 - np.power(max(self.speed, 0) / abs(utils.not_zero(target_speed)), self.DELTA))
        if front_vehicle:
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(self, front_vehicle) / utils.not_zero(distance), 2)
        return acceleration

    def step(self, dt: float) -> None:
        super().step(dt)
        self.speed = max(self.speed, 0.0)
