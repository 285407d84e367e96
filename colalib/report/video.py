"""A dynamic-weather episode as a video: the camera beside COLA's belief, adaptation step size and speed.

``render_frames`` draws each step with OpenCV (fast: no matplotlib per frame): the policy's 84x84 camera frame
scaled up on the left; on the right three strips over the episode so far: b_t(z_r) with the true label, the
trust-region step size of eq. (opa), and the speed V.
"""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd

SCALE = 3
PANEL_W = 330
STRIPS = (("belief", "b_t(rainy)", (40, 110, 230), (0.0, 1.0)),
          ("step_scale", "step size", (40, 150, 40), None),
          ("speed", "speed V", (30, 30, 30), None))


def _strip(canvas, x0, y0, w, h, values, t, color, limits, title, extra=None):
    cv2.rectangle(canvas, (x0, y0), (x0 + w, y0 + h), (200, 200, 200), 1)
    lo, hi = limits
    span = (hi - lo) or 1.0
    n = len(values)
    xs = x0 + (np.arange(n) / max(n - 1, 1) * w).astype(int)
    if extra is not None:  # the true label as a shaded band
        for i in np.flatnonzero(extra[: t + 1]):
            cv2.line(canvas, (int(xs[i]), y0 + 1), (int(xs[i]), y0 + h - 1), (225, 232, 250), 1)
    v = np.clip(np.nan_to_num(values[: t + 1], nan=lo), lo, hi)
    ys = (y0 + h - (v - lo) / span * h).astype(int)
    if t >= 1:
        cv2.polylines(canvas, [np.stack([xs[: t + 1], ys], 1).astype(np.int32)], False, color, 1, cv2.LINE_AA)
    cv2.putText(canvas, f"{title}: {values[t]:.3f}", (x0 + 2, y0 - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, color, 1,
                cv2.LINE_AA)


def _top(values: np.ndarray) -> float:
    """Upper plot limit: 10 % above the largest finite value; 1 when there is none (all NaN, e.g. no step yet)."""
    finite = values[np.isfinite(values)]
    top = float(finite.max()) * 1.1 if finite.size else 0.0
    return top if top > 0 else 1.0


def render_frames(frames: np.ndarray, steps: pd.DataFrame, every: int = 2, max_steps: int | None = None):
    """frames (T+1, 3, 84, 84) uint8 (the current camera half of each observation); ``steps``: one row per t with
    belief, step_scale, speed, label, rain. Returns a list of (H, W, 3) uint8 RGB images, one per ``every`` steps."""
    T = len(steps) if max_steps is None else min(len(steps), max_steps)
    series = {k: steps[k].to_numpy(dtype=float) for k, *_ in STRIPS}
    limits = {k: lim or (0.0, _top(series[k][:T])) for k, _, _, lim in STRIPS}
    label = steps["label"].to_numpy()
    side = 84 * SCALE
    out = []
    for t in range(0, T, every):
        canvas = np.full((side, side + PANEL_W, 3), 255, np.uint8)
        cam = np.ascontiguousarray(frames[t].transpose(1, 2, 0))
        canvas[:, :side] = cv2.resize(cam, (side, side), interpolation=cv2.INTER_NEAREST)
        cv2.putText(canvas, f"t={t} ({t / 20:.1f} s) rain={steps['rain'].iat[t]:.0f}", (4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        h = (side - 30) // len(STRIPS) - 18
        for i, (k, title, color, _) in enumerate(STRIPS):
            _strip(canvas, side + 12, 24 + i * (h + 22), PANEL_W - 24, h, series[k][:T], t, color, limits[k], title,
                   label if k == "belief" else None)
        out.append(canvas)
    return out


def write_gif(images: list[np.ndarray], path, fps: int = 10) -> None:
    """An animated GIF (plays in any browser and in JupyterLab), written atomically."""
    import imageio.v2 as imageio

    from colalib.pipeline import results

    with results.atomic_path(path) as tmp:
        imageio.mimsave(tmp, images, format="GIF", duration=1.0 / fps, loop=0)
