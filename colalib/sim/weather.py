"""The hidden mode z(t): the paper's dynamic-weather schedule and what weather does to a camera frame.

Schedule (paper, Appendix "Experiment Setup"). Simulated time ``t`` is in seconds and the episode is cut into
intervals ``[k dT, (k+1) dT)``. On the first interval ``W(t) = W(0)``; for ``k >= 1``

    W(t) = 25/12 * | Mod(1.3 k dT + W(0), 250) - 125 | - 150,

with ``W(0) ~ U[-150, 100]``. The paper prints "k > 1", which leaves k = 1 undefined; we read it as k >= 1.
The mode is ``z(t) = [Clouds, Rain, Puddles]`` with

    Clouds = clip(W + 40, 0, 90),  Rain = clip(W, 0, 80),  Puddles = clip(W + d, 0, 75),

and ``d = -10`` on an interval where W rises (``W((k+1) dT) >= W(k dT)``), ``d = 90`` otherwise.

Stationary modes are CARLA 0.9.4's presets CloudyNoon ``Z_CLOUDY = (80, 0, 0)`` and MidRainyNoon
``Z_RAINY = (80, 30, 50)``. An image is labelled rainy (1) iff its z is strictly closer to ``Z_RAINY`` than
to ``Z_CLOUDY`` in Euclidean distance (Appendix "Image Classifier").

Visual effects (ours; CARLA renders weather, highway-env does not). ``apply_weather`` is a continuous,
deterministic function of z applied to a rendered RGB frame:

- clouds darken the scene, grey the sky and add haze that grows with distance;
- rain adds fog (shorter visibility), lowers contrast (washing out lane markings), blurs and adds streaks;
- puddles are dark, sky-reflecting patches fixed on the road surface that cover the markings.

At ``Z_RAINY`` the lane markings are hard to see (the paper's Fig. 2); see ``notebooks/00_environment``.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

Z_CLOUDY = np.array([80.0, 0.0, 0.0])
"""CARLA 0.9.4 CloudyNoon (cloudiness, precipitation, puddles)."""
Z_RAINY = np.array([80.0, 30.0, 50.0])
"""CARLA 0.9.4 MidRainyNoon (cloudiness, precipitation, puddles)."""
MODES = ("cloudy", "rainy")
"""Z_hat = {z_c, z_r}, the modes the policies are trained in and the belief ranges over (index 0 = z_c, 1 = z_r,
as ``label``). Defined once: D_z, the belief, Algorithm 1 and the figures read it."""
WEATHERS = (*MODES, "dynamic")
"""The env's ``mode`` choices: one stationary mode, or z(t) following W(t) (and the ``REGIONS``)."""
REGIONS = {"cloudy_region": 0, "rainy_region": 1}
"""A mode's region (beyond the paper), an env ``mode`` with its label: per episode a stationary z, with probability
``REGION_MODE_SHARE`` the mode itself, else drawn from the weathers W(t) visits under the mode's label
(``region_z``). The specialists' training weather (``colalib.learn.roles``): trained on z_c and z_r alone, they met
under W(t) weathers of their label they had never seen (``tools/mode_region_probe.py``)."""
REGION_MODE_SHARE = 0.5
"""Share of a region's episodes in the mode's own stationary z."""
ENV_MODES = (*WEATHERS, *REGIONS)
"""Every named weather ``mode`` of the env (it also takes a fixed z)."""

W0_RANGE = (-150.0, 100.0)
"""W(0) is drawn uniformly from this interval (paper)."""
W_MAX = 25.0 / 12.0 * 125.0 - 150.0
"""The largest W(t) of the schedule (k >= 1): 110.4."""
Z_MAX = np.array([90.0, 80.0, 75.0])
"""Upper clips of clouds, rain and puddles."""


def _check_delta_t(delta_t: float) -> None:
    if not np.isfinite(delta_t) or delta_t <= 0:
        raise ValueError(f"delta_t must be a positive number of seconds, got {delta_t!r}")


def sample_w0(rng: np.random.Generator) -> float:
    """Draw W(0) ~ U[-150, 100] from a seeded generator."""
    return float(rng.uniform(*W0_RANGE))


def _w_at_interval(k: np.ndarray, w0: float, delta_t: float) -> np.ndarray:
    """W on interval k (k >= 0 integer array)."""
    k = np.asarray(k)
    w = 25.0 / 12.0 * np.abs(np.mod(1.3 * k * delta_t + w0, 250.0) - 125.0) - 150.0
    return np.where(k == 0, float(w0), w)


def W(t, w0: float, delta_t: float) -> np.ndarray:
    """The weather driver W(t), vectorized over ``t`` (seconds, t >= 0). Returns float64 like ``t``."""
    _check_delta_t(delta_t)
    t = np.asarray(t, dtype=np.float64)
    if np.any(t < 0):
        raise ValueError("t must be >= 0 seconds")
    k = np.floor(t / delta_t + 1e-9).astype(np.int64)
    return _w_at_interval(k, w0, delta_t)


def d_offset(t, w0: float, delta_t: float) -> np.ndarray:
    """The puddle lag d(t): -10 while W rises over the current interval, 90 otherwise."""
    _check_delta_t(delta_t)
    t = np.asarray(t, dtype=np.float64)
    k = np.floor(t / delta_t + 1e-9).astype(np.int64)
    rising = _w_at_interval(k + 1, w0, delta_t) >= _w_at_interval(k, w0, delta_t)
    return np.where(rising, -10.0, 90.0)


def z_of(w, d) -> np.ndarray:
    """The schedule's z = [clouds, rain, puddles] for weather-driver values ``w`` and puddle lags ``d`` (broadcast);
    shape ``broadcast(w, d).shape + (3,)``."""
    w, d = np.broadcast_arrays(np.asarray(w, dtype=np.float64), np.asarray(d, dtype=np.float64))
    return np.stack([np.clip(w + 40.0, 0.0, 90.0), np.clip(w, 0.0, 80.0), np.clip(w + d, 0.0, 75.0)], axis=-1)


def mode_at(t, w0: float, delta_t: float) -> np.ndarray:
    """z(t) = [clouds, rain, puddles]; shape ``t.shape + (3,)``."""
    return z_of(W(t, w0, delta_t), d_offset(t, w0, delta_t))


def region_z(region: str, rng: np.random.Generator) -> np.ndarray:
    """One episode's z of a mode's region (``REGIONS``): the mode's z with probability ``REGION_MODE_SHARE``, else
    z(W, d) of the schedule with W ~ U[-150, W_MAX] (W(t) sweeps that range at a constant rate) and d = -10 or 90
    with equal odds (W rises half the time), redrawn until its label is the region's."""
    if region not in REGIONS:
        raise ValueError(f"unknown region {region!r}; use one of {tuple(REGIONS)}")
    want = REGIONS[region]
    if rng.random() < REGION_MODE_SHARE:
        return (Z_RAINY if want else Z_CLOUDY).copy()
    while True:
        w, d = rng.uniform(W0_RANGE[0], W_MAX), (-10.0, 90.0)[int(rng.integers(2))]
        z = z_of(w, d)
        if label(z) == want:
            return z


def label(z) -> np.ndarray | int:
    """1 (rainy) iff z is strictly closer to Z_RAINY than to Z_CLOUDY, else 0. z: (..., 3)."""
    z = np.asarray(z, dtype=np.float64)
    if z.shape[-1] != 3:
        raise ValueError(f"z must end in 3 entries [clouds, rain, puddles], got shape {z.shape}")
    out = (np.linalg.norm(z - Z_RAINY, axis=-1) < np.linalg.norm(z - Z_CLOUDY, axis=-1)).astype(np.int64)
    return int(out) if out.ndim == 0 else out


# ----------------------------------------------------------------------------------------------------------
# Visual effects
# ----------------------------------------------------------------------------------------------------------


def intensities(z) -> tuple[float, float, float]:
    """Effect strengths in [0, 1] for clouds, rain, puddles.

    Rain saturates early (1 - exp(-rain / 15): 0.86 at CARLA's MidRainy rain = 30), because the paper's
    stationary rainy preset already hides the lane markings.
    """
    c, r, p = (float(v) for v in np.asarray(z, dtype=np.float64))
    return (
        float(np.clip(c / 90.0, 0.0, 1.0)),
        float(1.0 - np.exp(-max(r, 0.0) / 15.0)),
        float(np.clip(p / 75.0, 0.0, 1.0)),
    )


def mode_coordinate(z) -> np.ndarray | float:
    """Where z lies along the segment from z_c (0) to z_r (1): its projection ``(z - z_c) . (z_r - z_c) / |z_r -
    z_c|^2`` (``(30 rain + 50 puddles) / 3400``; the modes share their clouds). ``label`` is 1 exactly where it
    exceeds 1/2: the label boundary is the plane half way between the modes. z: (..., 3)."""
    z = np.asarray(z, dtype=np.float64)
    if z.shape[-1] != 3:
        raise ValueError(f"z must end in 3 entries [clouds, rain, puddles], got shape {z.shape}")
    axis = Z_RAINY - Z_CLOUDY
    out = (z - Z_CLOUDY) @ axis / float(axis @ axis)
    return float(out) if out.ndim == 0 else out


WETNESS_MODELS = ("rain", "mode")
"""How the road's wetness follows z (``wetness``; a world's ``World.wetness``)."""


def wetness(z, model: str = "rain") -> float:
    """Road wetness in [0, 1] (drives the grip model of the env): 0 at z_c, 1 at z_r and beyond, by ``model``:

    - ``rain``: ``0.6 rain / 30 + 0.4 puddles / 50``, clipped (the worlds of the runs until 2026-12-24). It weighs
      rain where the label weighs puddles, so cloudy-labelled weathers of W(t) reach wetness 0.69;
    - ``mode``: ``2 c - 1``, clipped, with c the ``mode_coordinate``: the road is dry wherever the label is cloudy and
      wets linearly from the label boundary to z_r, so grip follows the side of the boundary z is on.
    """
    if model == "rain":
        _, r, p = (float(v) for v in np.asarray(z, dtype=np.float64))
        return float(np.clip(0.6 * r / 30.0 + 0.4 * p / 50.0, 0.0, 1.0))
    if model == "mode":
        return float(np.clip(2.0 * mode_coordinate(z) - 1.0, 0.0, 1.0))
    raise ValueError(f"unknown wetness model {model!r}; use one of {WETNESS_MODELS}")


def visibility_m(z) -> float:
    """Meteorological visibility in metres: 400 m when clear, about 30 m at Z_RAINY."""
    s_c, s_r, _ = intensities(z)
    return _visibility(s_c, s_r)


def _visibility(s_c: float, s_r: float) -> float:
    return float(400.0 * np.exp(-0.6 * s_c - 2.4 * s_r))


# All colours are RGB.
SKY_CLEAR = np.array([140.0, 190.0, 235.0])
SKY_OVERCAST = np.array([158.0, 160.0, 165.0])
FOG_COLOR = np.array([175.0, 178.0, 182.0])
PUDDLE_COLOR = np.array([40.0, 46.0, 56.0])


def sky_color(z) -> np.ndarray:
    """RGB sky colour for z (float, 0..255)."""
    s_c, s_r, _ = intensities(z)
    return _sky(s_c, s_r)


def _sky(s_c: float, s_r: float) -> np.ndarray:
    return ((1 - s_c) * SKY_CLEAR + s_c * SKY_OVERCAST) * (1.0 - 0.3 * s_r)


@lru_cache(maxsize=8)
def _streaks(h: int, w: int) -> np.ndarray:
    """A fixed rain-streak texture in [0, 1], shape (h, w); same for every call (seeded)."""
    rng = np.random.default_rng(12345)
    tex = np.zeros((h, w), np.float32)
    n = max(6, (h * w) // 320)
    length = max(2, h // 10)
    for _ in range(n):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.line(tex, (x, y), (x + max(1, length // 3), y + length), 1.0, 1)
    return cv2.GaussianBlur(tex, (3, 3), 0.6)


def _blend_toward(img: np.ndarray, alpha: np.ndarray, color) -> np.ndarray:
    """img + alpha * (color - img) for a per-pixel alpha (H, W) and an RGB colour (OpenCV scalar ops:
    numpy broadcasting of a (3,) colour costs several times more on an 80x80 frame)."""
    c = tuple(float(v) for v in color) + (0.0,)
    return cv2.subtract(img, cv2.multiply(cv2.subtract(img, c), cv2.merge((alpha, alpha, alpha))))


@lru_cache(maxsize=8)
def _streaks3(h: int, w: int) -> np.ndarray:
    return np.repeat(_streaks(h, w)[..., None], 3, axis=2)


def apply_weather(
    frame: np.ndarray,
    z,
    distance: np.ndarray,
    puddle_noise: np.ndarray | None = None,
) -> np.ndarray:
    """Apply the weather z to a rendered RGB frame.

    Args:
        frame: (H, W, 3) uint8 RGB, the clear-weather rendering.
        z: [clouds, rain, puddles].
        distance: (H, 1) or (H, W) float32 viewing distance of each pixel in metres (finite).
        puddle_noise: (H, W) uint8 road-fixed noise (0 off the road); pixels whose noise exceeds a
            z-dependent threshold become puddles. ``None``: no puddles.

    Returns:
        (H, W, 3) uint8 RGB. A continuous, deterministic function of (frame, z).
    """
    s_c, s_r, s_p = intensities(z)
    h, w = frame.shape[:2]
    img = frame.astype(np.float32)
    if s_p > 0.0 and puddle_noise is not None:
        # Coverage grows with puddles; the noise is rank-normalised so coverage ~ 0.6 * s_p of the road.
        # thr >= 102 > 0, so off-road pixels (noise 0) never become puddles.
        thr = 255.0 * (1.0 - 0.6 * s_p)
        alpha = np.clip((puddle_noise.astype(np.float32) - thr) * (min(1.0, 4.0 * s_p) / 12.0), 0.0, 1.0)
        img = _blend_toward(img, alpha, 0.75 * PUDDLE_COLOR + 0.25 * _sky(s_c, s_r))
    # Clouds darken everything; haze / fog grows with distance: alpha = 1 - exp(-distance / visibility).
    img *= 1.0 - 0.35 * s_c
    fog_alpha = 1.0 - np.exp(-np.broadcast_to(distance, (h, w)) / _visibility(s_c, s_r)).astype(np.float32)
    img = _blend_toward(img, fog_alpha, FOG_COLOR * (1.0 - 0.3 * s_c))
    if s_r > 0.0:
        # Rain: contrast loss toward the frame mean (washes out markings), blur, streaks.
        k = 1.0 - 0.55 * s_r
        mean = cv2.mean(img)  # numpy's axis-0 mean is 10x slower on a frame this small
        img = cv2.add(img * k, tuple((1.0 - k) * m for m in mean))
        img = cv2.addWeighted(img, 1.0 - s_r, cv2.GaussianBlur(img, (5, 5), 1.2), s_r, 0.0)
        img = cv2.scaleAdd(_streaks3(h, w), 70.0 * s_r, img)
    return np.clip(img, 0.0, 255.0).astype(np.uint8)
