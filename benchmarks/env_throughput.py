"""Env throughput: our DynamicWeatherDriving vs stock highway-env racetrack-v0 (84x84 grayscale), one process.

Both envs step with uniformly random actions and reset on termination; the two are timed in alternating
rounds in the same process and the ratio of their median rates is printed (goal: >= 1.0). Also times our env
with highway-env's stock ``Road.neighbour_vehicles`` in place of ``colalib.sim.track.LoopRoad``'s (same results,
tested) in the same rounds, and the weather effect alone on an 80x80 frame (goal: well under 1 ms). Writes
results/benchmarks/env_throughput.json, which the README's table is generated from (tools/update_readme.py).

    .venv/bin/python benchmarks/env_throughput.py [--steps 600] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import colalib  # noqa: F401  (registers the env)
from colalib.pipeline import results
from colalib.sim import weather
from colalib.sim.env import make_env
from colalib.sim.road import LoopRoad


def racetrack():
    env = gym.make("highway_env:racetrack-v0")
    env.unwrapped.configure({
        "observation": {"type": "GrayscaleObservation", "observation_shape": (84, 84), "stack_size": 4,
                        "weights": [0.2989, 0.5870, 0.1140], "scaling": 1.75},
    })
    env.reset(seed=0)
    return env


def rate(env, steps: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample() if rng is None else
                                                  _sample(env.action_space, rng))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def _sample(space, rng):
    if isinstance(space, gym.spaces.Discrete):
        return int(rng.integers(space.n))
    return rng.uniform(space.low, space.high).astype(space.dtype)


def stock_neighbour_rate(env, steps: int, seed: int) -> float:
    """``rate`` with highway-env's own neighbour search (LoopRoad's override removed for the call)."""
    from highway_env.road.road import Road

    fast = LoopRoad.neighbour_vehicles
    LoopRoad.neighbour_vehicles = Road.neighbour_vehicles
    try:
        return rate(env, steps, seed)
    finally:
        LoopRoad.neighbour_vehicles = fast


def weather_cost_us(reps: int = 2000) -> float:
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (80, 80, 3), dtype=np.uint8)
    noise = rng.integers(0, 255, (80, 80), dtype=np.uint8)
    dist = np.linspace(150, 2, 80, dtype=np.float32)[:, None].repeat(80, axis=1)
    weather.apply_weather(frame, weather.Z_RAINY, dist, noise)
    t0 = time.perf_counter()
    for _ in range(reps):
        weather.apply_weather(frame, weather.Z_RAINY, dist, noise)
    return (time.perf_counter() - t0) / reps * 1e6


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore")
    ours, stock = make_env("default", "dynamic"), racetrack()
    rates = {"ours": [], "racetrack": [], "ours_stock_neighbours": []}
    for r in range(args.rounds):
        rates["ours"].append(rate(ours, args.steps, r))
        rates["racetrack"].append(rate(stock, args.steps, r))
        rates["ours_stock_neighbours"].append(stock_neighbour_rate(ours, args.steps, r))
    med = {k: statistics.median(v) for k, v in rates.items()}
    out = {
        "ours_steps_per_s": round(med["ours"], 1),
        "racetrack_gray84_steps_per_s": round(med["racetrack"], 1),
        "ratio": round(med["ours"] / med["racetrack"], 2),
        "ours_stock_neighbour_search_steps_per_s": round(med["ours_stock_neighbours"], 1),
        "neighbour_search_speedup": round(med["ours"] / med["ours_stock_neighbours"], 2),
        "weather_effect_us_per_80x80_frame": round(weather_cost_us(), 1),
    }
    results.write_benchmark("env_throughput", out, args)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
