"""The road: a closed two-lane circuit built from highway-env lanes, and its top-down raster.

The circuit is a turtle walk of straights and arcs (right and left bends) whose first half turns by 180
degrees; walking the same half again closes the loop exactly (point symmetry). Lane 0 is the left lane,
lane 1 (the ego's travel lane) the right one; lanes are 4 m wide. Road lines: the left edge is solid
yellow (the paper's policies steer by the yellow line), the lane divider dashed white, the right edge
solid white.

The raster (``Track.map``, uint8 ``(rows, cols, 4)``) holds RGB ground colours and, in channel 3, a
road-fixed puddle-noise field (0 off the road) that ``colalib.sim.weather.apply_weather`` thresholds by the
puddle intensity. It is built once per process (``get_track`` caches it) and shared by every env and clone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from highway_env.road.lane import CircularLane, LineType, StraightLane

from colalib.sim.road import LoopArc, LoopNetwork

LANE_WIDTH = 4.0
N_LANES = 2
TRAVEL_LANE = 1
"""Index of the ego's lane (the right lane)."""

# First half of the loop: (kind, length_m) for straights, (kind, angle_deg, radius_m) for arcs.
HALF_LOOP = (
    ("S", 60.0),
    ("R", 90.0, 30.0),
    ("S", 25.0),
    ("R", 45.0, 40.0),
    ("L", 90.0, 35.0),
    ("R", 135.0, 30.0),
)

ASPHALT = (88, 88, 92)
GRASS = (68, 112, 58)
YELLOW = (225, 190, 40)
WHITE = (235, 235, 235)


@dataclass
class Segment:
    """One piece of road between two network nodes; ``lanes[i]`` is lane i (0 = left)."""

    start_node: str
    end_node: str
    lanes: list
    s0: float
    """Arc length of lane 0 at the start of this segment, along the whole loop."""
    length: float


class Track:
    """Road network + static raster. Build with ``get_track()``, which caches one per process."""

    def __init__(self, resolution: float = 0.15, margin: float = 90.0, seed: int = 2022):
        self.resolution = resolution
        self.network = LoopNetwork()
        self.segments: list[Segment] = []
        self._build_network()
        self.network.build_index(*self.map_to_world_bounds(margin), resolution)
        self.length = sum(seg.length for seg in self.segments)
        self._build_raster(margin, seed)
        self._lane_ids = {(seg.start_node, seg.end_node): i for i, seg in enumerate(self.segments)}

    # -- geometry ------------------------------------------------------------------------------------
    def _build_network(self) -> None:
        pos = np.zeros(2)
        heading = 0.0
        pieces = HALF_LOOP + HALF_LOOP
        s0 = 0.0
        offsets = [i * LANE_WIDTH for i in range(N_LANES)]
        n = len(pieces)
        for i, piece in enumerate(pieces):
            a, b = f"n{i}", f"n{(i + 1) % n}"
            lat = np.array([-np.sin(heading), np.cos(heading)])
            fwd = np.array([np.cos(heading), np.sin(heading)])
            lanes = []
            if piece[0] == "S":
                length = piece[1]
                end = pos + length * fwd
                for k, o in enumerate(offsets):
                    lanes.append(
                        StraightLane(pos + o * lat, end + o * lat, width=LANE_WIDTH,
                                     line_types=self._line_types(k), speed_limit=20.0)
                    )
                new_pos, new_heading = end, heading
            else:
                kind, angle, radius = piece
                ang = np.deg2rad(angle)
                right = kind == "R"
                sign = 1.0 if right else -1.0
                center = pos + sign * radius * lat
                phase0 = heading - sign * np.pi / 2
                for k, o in enumerate(offsets):
                    r = radius - sign * o
                    lanes.append(
                        LoopArc(center, r, phase0, phase0 + sign * ang, clockwise=right,
                                     width=LANE_WIDTH, line_types=self._line_types(k), speed_limit=20.0)
                    )
                length = radius * ang
                new_heading = heading + sign * ang
                new_pos = center + radius * np.array(
                    [np.cos(phase0 + sign * ang), np.sin(phase0 + sign * ang)]
                )
            for lane in lanes:
                self.network.add_lane(a, b, lane)
            self.segments.append(Segment(a, b, lanes, s0, length))
            s0 += length
            pos, heading = new_pos, new_heading
        if np.linalg.norm(pos) > 1e-6 or abs(np.mod(heading + np.pi, 2 * np.pi) - np.pi) > 1e-9:
            raise RuntimeError(f"track does not close: end {pos}, heading {heading}")

    @staticmethod
    def _line_types(k: int):
        left = LineType.CONTINUOUS if k == 0 else LineType.STRIPED
        right = LineType.CONTINUOUS if k == N_LANES - 1 else LineType.NONE
        return (left, right)

    def lane(self, segment: int, lane_id: int):
        return self.segments[segment].lanes[lane_id]

    def segment_of(self, lane_index) -> int:
        """Segment number of a highway-env lane index ``(from, to, id)``."""
        return self._lane_ids[(lane_index[0], lane_index[1])]

    def travel_coordinates(self, position: np.ndarray, lane_index) -> tuple[float, float, float]:
        """(arc length along the loop, lateral offset from the travel-lane centre, lane heading).

        Lateral is positive to the right of the direction of travel.
        """
        seg = self.segment_of(lane_index)
        lane = self.segments[seg].lanes[TRAVEL_LANE]
        s, lat = lane.local_coordinates(position)
        s = float(np.clip(s, 0.0, lane.length))
        frac = s / lane.length
        return self.segments[seg].s0 + frac * self.segments[seg].length, float(lat), float(lane.heading_at(s))

    def pose_at(self, s_loop: float, lane_id: int = TRAVEL_LANE) -> tuple[np.ndarray, float, tuple]:
        """Position, heading and highway-env lane index at loop arc length ``s_loop`` on lane ``lane_id``."""
        s_loop = float(np.mod(s_loop, self.length))
        for seg in self.segments:
            if s_loop < seg.s0 + seg.length or seg is self.segments[-1]:
                lane = seg.lanes[lane_id]
                s = (s_loop - seg.s0) / seg.length * lane.length
                return lane.position(s, 0.0), float(lane.heading_at(s)), (seg.start_node, seg.end_node, lane_id)
        raise AssertionError("unreachable")

    def arcs_ahead(self, s_loop: float, lookahead: float) -> list[tuple[float, float]]:
        """(distance in m to its start, 0 when on it; travel-lane radius in m) of each arc that begins within
        ``lookahead`` metres ahead of ``s_loop`` or contains it."""
        out = []
        for seg in self.segments:
            lane = seg.lanes[TRAVEL_LANE]
            for shift in (0.0, self.length):
                a, b = seg.s0 + shift, seg.s0 + seg.length + shift
                if b > s_loop and a < s_loop + lookahead and isinstance(lane, CircularLane):
                    out.append((max(a - s_loop, 0.0), float(lane.radius)))
        return out

    def map_to_world_bounds(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """World bounding box (lo, hi) of the road plus ``margin`` metres."""
        pts = np.array([lane.position(s, 0.0) for seg in self.segments for lane in seg.lanes
                        for s in self._sample(lane, 2.0)])
        return pts.min(axis=0) - margin, pts.max(axis=0) + margin

    # -- raster --------------------------------------------------------------------------------------
    def _sample(self, lane, step: float = 0.25):
        s = np.arange(0.0, lane.length + step, step)
        s[-1] = lane.length
        return s

    def _build_raster(self, margin: float, seed: int) -> None:
        lo, hi = self.map_to_world_bounds(margin)
        res = self.resolution
        cols, rows = (np.ceil((hi - lo) / res)).astype(int)
        self.origin = lo
        self.map_size = (int(rows), int(cols))
        rgb = np.zeros((rows, cols, 3), np.uint8)
        rgb[:] = GRASS
        road_mask = np.zeros((rows, cols), np.uint8)

        def px(p):
            return np.round((np.asarray(p) - lo) / res * 8).astype(np.int32)  # 3 fractional bits

        shift = 3
        first, last = 0, N_LANES - 1
        for seg in self.segments:
            left_lane, right_lane = seg.lanes[first], seg.lanes[last]
            s_l = self._sample(left_lane)
            s_r = self._sample(right_lane)
            left_edge = np.array([left_lane.position(s, -LANE_WIDTH / 2) for s in s_l])
            right_edge = np.array([right_lane.position(s * right_lane.length / left_lane.length, LANE_WIDTH / 2)
                                   for s in s_l])
            poly = np.concatenate([left_edge, right_edge[::-1]])
            cv2.fillPoly(road_mask, [px(poly)], 255, lineType=cv2.LINE_8, shift=shift)
            del s_r
        rgb[road_mask > 0] = ASPHALT
        # Mild low-frequency texture on asphalt and grass, so motion is visible.
        rng = np.random.default_rng(seed)
        coarse = rng.normal(0.0, 1.0, (rows // 20 + 2, cols // 20 + 2)).astype(np.float32)
        tex = cv2.resize(coarse, (cols, rows), interpolation=cv2.INTER_CUBIC)
        rgb = np.clip(rgb.astype(np.float32) + 6.0 * tex[..., None], 0, 255).astype(np.uint8)

        line_w = max(1, int(round(0.3 / res)))
        for seg in self.segments:
            left_lane, right_lane = seg.lanes[first], seg.lanes[last]
            s_l = self._sample(left_lane)
            edge_y = np.array([left_lane.position(s, -LANE_WIDTH / 2 + 0.3) for s in s_l])
            cv2.polylines(rgb, [px(edge_y)], False, YELLOW, line_w, cv2.LINE_AA, shift)
            scale = right_lane.length / left_lane.length
            edge_w = np.array([right_lane.position(s * scale, LANE_WIDTH / 2 - 0.3) for s in s_l])
            cv2.polylines(rgb, [px(edge_w)], False, WHITE, line_w, cv2.LINE_AA, shift)
            # Dashed divider: 3 m painted, 5 m gap, phase continuous along the loop.
            divider = seg.lanes[0]
            s_d = self._sample(divider, 0.25)
            loop_s = seg.s0 + s_d * seg.length / divider.length
            painted = np.mod(loop_s, 8.0) < 3.0
            pts_d = np.array([divider.position(s, LANE_WIDTH / 2) for s in s_d])
            start = None
            for i, on in enumerate(np.append(painted, False)):
                if on and start is None:
                    start = i
                elif not on and start is not None:
                    if i - start >= 2:
                        cv2.polylines(rgb, [px(pts_d[start:i])], False, WHITE, line_w, cv2.LINE_AA, shift)
                    start = None

        # Puddle noise: smooth random field, rank-normalised over road pixels to 1..255, 0 off the road.
        cell = max(2, int(round(2.5 / res)))
        coarse = rng.random((rows // cell + 3, cols // cell + 3)).astype(np.float32)
        noise = cv2.resize(coarse, (cols, rows), interpolation=cv2.INTER_CUBIC)
        noise = cv2.GaussianBlur(noise, (0, 0), cell / 3)
        on_road = road_mask > 0
        vals = noise[on_road]
        ranks = np.empty(vals.size, np.float64)
        ranks[np.argsort(vals, kind="stable")] = np.arange(vals.size)
        puddle = np.zeros((rows, cols), np.uint8)
        puddle[on_road] = (1 + np.floor(254.0 * ranks / max(vals.size - 1, 1))).astype(np.uint8)
        self.map = np.ascontiguousarray(np.dstack([rgb, puddle]))
        self.map.setflags(write=False)
        self.road_mask = road_mask

    def __reduce__(self):
        return (get_track, (self.resolution,))

    def world_to_map(self) -> np.ndarray:
        """3x3 matrix mapping world (x, y, 1) to map pixel (col, row, 1)."""
        res = self.resolution
        return np.array(
            [[1 / res, 0, -self.origin[0] / res], [0, 1 / res, -self.origin[1] / res], [0, 0, 1]]
        )

    def map_to_world(self) -> np.ndarray:
        res = self.resolution
        return np.array([[res, 0, self.origin[0]], [0, res, self.origin[1]], [0, 0, 1]])


def get_track(resolution: float = 0.15) -> Track:
    """The process-wide track (built in about a second, then shared)."""
    return _cached_track(float(resolution))


@lru_cache(maxsize=2)
def _cached_track(resolution: float) -> Track:
    return Track(resolution=resolution)


def _track_network(resolution: float) -> LoopNetwork:
    return get_track(resolution).network
