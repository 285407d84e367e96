"""A forward-looking pinhole camera over the track raster: the env's camera-like image observation.

The camera sits ``height_m`` above the ego's centre, looks along its heading and is pitched down by
``pitch_deg``. The ground is rendered by one ``cv2.warpPerspective`` of the track raster through the
ground-plane homography; traffic vehicles are drawn as shaded boxes (1.5 m tall) in painter's order; the
sky fills the rows above the horizon. Each pixel's viewing distance (ground or vehicle) is kept for the
weather's distance fog.

Ego frame: X forward, Y to the right (highway-env's lateral convention), Z up.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from colalib.sim.track import GRASS, Track

VEHICLE_HEIGHT = 1.5
SKY_DISTANCE = 150.0
"""Haze distance given to sky pixels (metres): clear skies stay blue, fog hides them."""


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics for a ``size x size`` image; ``focal`` is in pixels at ``size = 80``."""

    size: int = 80
    focal80: float = 60.0
    height_m: float = 3.0
    pitch_deg: float = 20.0
    max_range_m: float = 90.0

    @cached_property
    def focal(self) -> float:
        return self.focal80 * self.size / 80.0

    @cached_property
    def center(self) -> float:
        return (self.size - 1) / 2.0

    @cached_property
    def pitch(self) -> float:
        return np.deg2rad(self.pitch_deg)

    @cached_property
    def ground_to_image(self) -> np.ndarray:
        """3x3 homography: ego ground point (X, Y, 1) -> image (u, v, 1) up to scale."""
        f, c, h, p = self.focal, self.center, self.height_m, self.pitch
        zc = np.array([np.cos(p), 0.0, h * np.sin(p)])
        yc = np.array([-np.sin(p), 0.0, h * np.cos(p)])
        xc = np.array([0.0, 1.0, 0.0])
        return np.stack([f * xc + c * zc, f * yc + c * zc, zc])

    @cached_property
    def row_distance(self) -> np.ndarray:
        """(size, 1) float32 slant range in metres to the ground seen by each row; inf above the horizon."""
        v = np.arange(self.size, dtype=np.float64)
        depression = self.pitch + np.arctan((v - self.center) / self.focal)
        with np.errstate(divide="ignore"):
            dist = np.where(depression > 1e-3, self.height_m / np.sin(np.maximum(depression, 1e-3)), np.inf)
        dist = np.where(dist > self.max_range_m * 4, np.inf, dist)
        return dist.astype(np.float32)[:, None]

    @cached_property
    def sky_rows(self) -> int:
        """Number of top rows that show sky (ground there is beyond 4x the max range)."""
        return int(np.sum(~np.isfinite(self.row_distance[:, 0])))

    @cached_property
    def hood(self) -> np.ndarray:
        """Polygon of the ego's bonnet at the bottom of the image (int32 pixel coordinates)."""
        s = self.size
        return np.array(
            [[int(0.18 * s), s], [int(0.30 * s), int(0.93 * s)], [int(0.70 * s), int(0.93 * s)], [int(0.82 * s), s]],
            np.int32,
        )

    def project(self, pts_ego: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ego-frame 3-D points (N, 3) to pixels (N, 2); also returns depth along the optical axis."""
        p, h = self.pitch, self.height_m
        X, Y, Z = pts_ego[:, 0], pts_ego[:, 1], pts_ego[:, 2] - h
        zc = X * np.cos(p) - Z * np.sin(p)
        yc = -X * np.sin(p) - Z * np.cos(p)
        zc_safe = np.maximum(zc, 1e-3)
        u = self.center + self.focal * Y / zc_safe
        v = self.center + self.focal * yc / zc_safe
        return np.stack([u, v], axis=1), zc


def world_to_ego(position: np.ndarray, heading: float) -> np.ndarray:
    """3x3 matrix mapping world (x, y, 1) to ego ground (X forward, Y right, 1)."""
    c, s = np.cos(heading), np.sin(heading)
    fwd, lat = np.array([c, s]), np.array([-s, c])
    return np.array([[c, s, -fwd @ position], [-s, c, -lat @ position], [0.0, 0.0, 1.0]])


def _box_corners(position: np.ndarray, heading: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    fwd, lat = np.array([c, s]), np.array([-s, c])
    return np.array(
        [position + a * fwd * length / 2 + b * lat * width / 2 for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
    )


def render(
    camera: Camera,
    track: Track,
    ego_position: np.ndarray,
    ego_heading: float,
    others: list[tuple[np.ndarray, float, float, float, tuple[int, int, int]]],
    sky_rgb: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render one clear-weather frame.

    Args:
        others: traffic as (position, heading, length, width, rgb colour).
        sky_rgb: sky colour (3,).

    Returns:
        rgb (size, size, 3) uint8, puddle noise (size, size) uint8, distance (size, size) float32 metres.
    """
    n = camera.size
    T = world_to_ego(ego_position, ego_heading)
    M = camera.ground_to_image @ T @ track.map_to_world()
    warped = cv2.warpPerspective(
        track.map, M, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
        borderValue=(*GRASS, 0),
    )
    rgb = np.ascontiguousarray(warped[..., :3])
    puddle = np.ascontiguousarray(warped[..., 3])
    distance = np.repeat(camera.row_distance, n, axis=1)
    k = camera.sky_rows
    distance[:k] = SKY_DISTANCE
    rgb[:k] = sky_rgb.astype(np.uint8)
    puddle[:k] = 0

    # Traffic, far to near.
    items = []
    for pos, heading, length, width, color in others:
        rel = T @ np.array([pos[0], pos[1], 1.0])
        if rel[0] < -length or rel[0] > camera.max_range_m or abs(rel[1]) > rel[0] + 3 * length:
            continue
        items.append((float(np.hypot(rel[0], rel[1])), pos, heading, length, width, color))
    items.sort(key=lambda it: -it[0])
    for dist, pos, heading, length, width, color in items:
        corners = _box_corners(pos, heading, length, width)
        ego2 = (T[:2, :2] @ corners.T).T + T[:2, 2]
        pts3 = np.concatenate(
            [np.c_[ego2, np.zeros(4)], np.c_[ego2, np.full(4, VEHICLE_HEIGHT)]], axis=0
        )
        uv, depth = camera.project(pts3)
        if np.any(depth < 0.5):
            continue
        hull = cv2.convexHull(np.round(uv * 8).astype(np.int32))
        side = tuple(int(0.55 * c) for c in color)
        cv2.fillConvexPoly(rgb, hull, side, cv2.LINE_AA, 3)
        cv2.fillConvexPoly(puddle, hull, 0, cv2.LINE_8, 3)
        cv2.fillConvexPoly(distance, hull, dist, cv2.LINE_8, 3)
        top = np.round(uv[4:] * 8).astype(np.int32)
        cv2.fillConvexPoly(rgb, top, tuple(int(c) for c in color), cv2.LINE_AA, 3)
    cv2.fillConvexPoly(rgb, camera.hood, (30, 32, 38))
    cv2.fillConvexPoly(puddle, camera.hood, 0)
    cv2.fillConvexPoly(distance, camera.hood, 1.0)
    return rgb, puddle, distance
