"""highway-env's road classes for one closed loop, with the hot paths of an env step made cheap.

``LoopArc`` is ``CircularLane`` with its projections in scalar math; ``LoopNetwork`` tables the lanes a position
can be on; ``LoopRoad`` is ``Road`` with a neighbour search that skips cars outside a lane's bounding box. Each
gives the stock class's answers (tested against highway-env 1.12.1 on recorded traffic, ``tests/test_env.py``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from highway_env.road.lane import CircularLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.objects import Landmark


class LoopArc(CircularLane):
    """highway-env's ``CircularLane`` with ``local_coordinates`` and ``position`` in scalar math: the same numbers
    (the same IEEE operations in the same order; tested against the stock methods), 3-5x faster. Every car
    projects itself onto its lane tens of times per step."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._cx, self._cy = (float(v) for v in self.center)

    def local_coordinates(self, position) -> tuple[float, float]:
        x, y = position.tolist() if isinstance(position, np.ndarray) else position
        dx, dy = x - self._cx, y - self._cy
        phi = math.atan2(dy, dx)
        phi = self.start_phase + ((phi - self.start_phase + np.pi) % (2 * np.pi) - np.pi)  # utils.wrap_to_pi
        r = math.sqrt(dx * dx + dy * dy)
        return self.direction * (phi - self.start_phase) * self.radius, self.direction * (self.radius - r)

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        phi = self.direction * longitudinal / self.radius + self.start_phase
        k = self.radius - lateral * self.direction
        return np.array((self._cx + k * math.cos(phi), self._cy + k * math.sin(phi)))


class LoopNetwork(RoadNetwork):
    """A ``RoadNetwork`` whose closest-lane query looks only at lanes near the position.

    highway-env's ``get_closest_lane_index`` scores every lane of the network for every vehicle at every
    step (it dominated our step time). A 2 m grid lists, per cell, the lanes passing within ``radius``;
    the query scores those, in the network's own order, and falls back to the full search when the best
    candidate is not provably the global best. Results are identical to the base class.
    """

    CELL = 2.0

    def __reduce__(self):
        # The network is static and process-wide: pickles and deep copies refer to it, never copy it.
        from colalib.sim.track import _track_network

        return (_track_network, (self._resolution,))

    def build_index(self, lo: np.ndarray, hi: np.ndarray, resolution: float, radius: float = 8.0) -> None:
        self._resolution = resolution
        self._lo = lo
        self._radius = radius
        cols, rows = (np.ceil((hi - lo) / self.CELL) + 1).astype(int)
        shape = (int(rows), int(cols))
        self._all = [(a, b, i) for a, to in self.graph.items() for b, lanes in to.items() for i in range(len(lanes))]
        masks = []
        for index in self._all:
            lane = self.get_lane(index)
            s = np.linspace(0.0, lane.length, max(2, int(lane.length) + 1))
            pts = np.array([lane.position(v, 0.0) for v in s])
            mask = np.zeros(shape, np.uint8)
            cells = np.round((pts - lo) / self.CELL).astype(np.int32)
            thickness = int(np.ceil(2 * radius / self.CELL)) + 1
            cv2.polylines(mask, [cells], False, 1, thickness)
            masks.append(mask)
        stack = np.stack(masks)  # (n_lanes, rows, cols)
        self._cells = {}
        for r, c in zip(*np.nonzero(stack.any(axis=0))):
            self._cells[(int(r), int(c))] = [self._all[k] for k in np.flatnonzero(stack[:, r, c])]
        self._searched = {index: self._searched_for(index) for index in self._all}

    def searched_lanes(self, lane_index) -> list:
        """(lane, offset, on-lane box) in the order ``Road.neighbour_vehicles`` searches them with connected
        lanes: the lane, the next segments' lanes, the previous segments' lanes (tabled by ``build_index``)."""
        return self._searched[lane_index]

    def _searched_for(self, lane_index) -> list:
        lane = self.get_lane(lane_index)
        _from, _to, _id = lane_index
        found = [(lane, 0)]
        for next_lanes in self.graph.get(_to, {}).values():
            if _id < len(next_lanes):
                found.append((next_lanes[_id], lane.length))
            elif next_lanes:
                found.append((next_lanes[0], lane.length))
        for to_dict in self.graph.values():
            if _from in to_dict:
                prev_lanes = to_dict[_from]
                if _id < len(prev_lanes):
                    prev_lane = prev_lanes[_id]
                elif prev_lanes:
                    prev_lane = prev_lanes[0]
                else:
                    continue
                found.append((prev_lane, -prev_lane.length))
        return [(ln, off, _on_lane_box(ln)) for ln, off in found]

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        cell = np.floor((np.asarray(position) - self._lo) / self.CELL).astype(int)
        candidates = self._cells.get((int(cell[1]), int(cell[0])))
        if candidates:
            distances = [self.get_lane(i).distance_with_heading(position, heading) for i in candidates]
            k = int(np.argmin(distances))
            # Any lane not listed is at least radius - one cell diagonal away (L1 >= Euclidean distance).
            if distances[k] < self._radius - 1.5 * self.CELL:
                return candidates[k]
        return super().get_closest_lane_index(position, heading)


def _on_lane_box(lane, margin: float = 1.0, step: float = 0.1) -> tuple[float, float, float, float]:
    """An axis-aligned box holding every point for which ``lane.on_lane(p, margin=margin)`` can be true.

    on_lane means -VEHICLE_LENGTH <= s < length + VEHICLE_LENGTH and |lat| <= width / 2 + margin: the lane's
    centre line extended by a car length at both ends, widened. The box bounds that region's edges sampled every
    ``step`` metres, padded by 0.25 m (far more than the chord error of a 0.1 m step on any of our arcs).
    """
    half = lane.width_at(0.0) / 2 + margin
    s = np.arange(-lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH + step, step)
    pts = np.array([lane.position(v, lat) for v in s for lat in (-half, half)])
    lo, hi = pts.min(0) - 0.25, pts.max(0) + 0.25
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


class LoopRoad(Road):
    """highway-env's ``Road`` with a faster ``neighbour_vehicles`` on the static loop network.

    The stock search projects every other car onto every searched lane (the lane, the next and the previous
    segment) at every call: most of an IDM car's decision time. Here the searched lanes of each lane index are
    listed once, and a car outside a lane's ``_on_lane_box`` is skipped without the projection, because
    ``on_lane`` is false for it anyway. Same cars, same order, same arithmetic: identical results (tested
    against the stock method on recorded traffic).
    """

    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index or not self.neighbour_vehicles_connected_lanes or not isinstance(self.network, LoopNetwork):
            return super().neighbour_vehicles(vehicle, lane_index)
        v_front, _, v_rear, _, _ = self._neighbours(vehicle, lane_index)
        return v_front, v_rear

    def front_gap(self, vehicle, lane_index) -> tuple[object | None, float]:
        """The car ahead of ``vehicle`` along ``lane_index`` and the lanes after it (``neighbour_vehicles``' front
        car), and how far ahead its centre is along those lanes (m, centre to centre); ``(None, inf)`` when there
        is none. The distance is the search's own: the front car's position on the lane it is found on plus that
        lane's offset. Projecting a car on the next segment onto ``lane_index``'s lane instead (what
        ``drivers.gap_ahead`` did until this method) is wrong past an arc's end, where the angle wraps round the
        arc's circle: on one default rainy episode a car about 26 m ahead on the next segment came out 143 m
        behind for 11 steps, and the teacher braked for it from 9.0 to 6.6 m/s."""
        if not self.neighbour_vehicles_connected_lanes or not isinstance(self.network, LoopNetwork):
            v_front, _ = super().neighbour_vehicles(vehicle, lane_index)
            lane = self.network.get_lane(lane_index)
            return (None, np.inf) if v_front is None else (v_front, float(vehicle.lane_distance_to(v_front, lane)))
        v_front, s_front, _, _, s = self._neighbours(vehicle, lane_index)
        return (None, np.inf) if v_front is None else (v_front, float(s_front - s))

    def _neighbours(self, vehicle, lane_index):
        """(front car, its s, rear car, its s, the vehicle's s) along ``lane_index``, s in that lane's frame
        continued over the searched lanes (``LoopNetwork.searched_lanes``)."""
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        s_front = s_rear = None
        v_front = v_rear = None
        searched = self.network.searched_lanes(lane_index)
        for v in self.vehicles + self.objects:
            if v is vehicle or isinstance(v, Landmark):
                continue
            x, y = v.position[0], v.position[1]
            for search_lane, offset, (x0, y0, x1, y1) in searched:
                if x < x0 or x > x1 or y < y0 or y > y1:
                    continue
                s_v, lat_v = search_lane.local_coordinates(v.position)
                if not search_lane.on_lane(v.position, s_v, lat_v, margin=1):
                    continue
                s_v += offset
                if s <= s_v and (s_front is None or s_v <= s_front):
                    s_front = s_v
                    v_front = v
                if s_v < s and (s_rear is None or s_v > s_rear):
                    s_rear = s_v
                    v_rear = v
                break
        return v_front, s_front, v_rear, s_rear, s
