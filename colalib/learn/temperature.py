"""A sharper policy than the fit: the DAgger student at a temperature chosen on validation seeds.

The fitted student's action distribution matches the teacher's labels in each state only as well as two 84 x 84
frames tell the states apart, so where it is unsure it spreads its mass, and sampling that spread (evaluation
samples actions, as the paper's stochastic policies act) drives slower than what it has learned: the d10 student of
``colalib.learn.dagger``'s probes returned 0.82 / 0.86 of the teacher with sampled actions and 1.09 / 1.09 with
greedy ones (30 gate seeds per weather, no crash either way). The warm start is therefore the fitted actor with its
logits divided by a temperature ``T <= 1`` (the output layer scaled by 1 / T: the same network, pi_T(a|s)
proportional to pi(a|s)^(1/T)), T chosen among ``preset.warm_temperatures`` by the best mean return over cloudy and
rainy on the temperature seeds (``colalib.learn.models.temperature_seeds``, spawn key 14, disjoint from the gate's,
the snapshots' and every evaluation stream). Measured on the d10 student (a probe, 20 seeds per weather disjoint
from the gate's; cloudy / rainy, mean return at mean speed V): T = 1: 81.2 / 87.8 at V 0.75 / 0.78; T = 0.6: 96.4 /
101.2 at 0.83 / 0.85; T = 0.4: 101.5 / 69.9 (two crashes in rain); T = 0.25: 101.9 / 104.3 at 0.85 / 0.86, no crash.
On the 30 gate seeds per weather the d10 student at T = 0.25 returned 107.7 / 108.1 against the teacher's 99.2 /
99.7 (1.09x, V 0.88 vs 0.82, no crash in 60 sampled and 60 greedy episodes): it passes the gate, which the fit
(T = 1) did not (stage 01's ``warm_start_temperature.csv`` and ``warm_start_gate.csv`` have the numbers of the
shipped run). T = 1 (the fit as it is) stays a candidate, so ``warm_temperatures = (1.0,)`` is the plain DAgger
student. A sharper warm start also has less mass on the actions it seldom takes, which RL then rarely explores
(``colalib.learn.dagger``, ``TEACHER_DITHER``).
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from colalib.learn.nets import Actor
from colalib.sim.weather import MODES


def sharpen(actor: Actor, temperature: float) -> Actor:
    """A copy of ``actor`` whose logits are divided by ``temperature`` (its output layer scaled by 1 / T), so
    pi_T(a|s) = softmax(logits(s) / T); T = 1 returns an unchanged copy, T < 1 sharpens, T > 1 flattens."""
    if not np.isfinite(temperature) or temperature <= 0:
        raise ValueError(f"temperature must be a positive number, got {temperature!r} (1.0 keeps the policy)")
    out = copy.deepcopy(actor)
    with torch.no_grad():
        out.head.weight.div_(temperature)
        out.head.bias.div_(temperature)
    return out


def pick_temperature(rows: list[dict]) -> float:
    """The temperature with the best mean return over its rows (one per weather); ties: the larger temperature
    (the smaller change to the fitted policy)."""
    if not rows:
        raise ValueError("pick_temperature needs at least one row (temperature, mode, mean_reward)")
    scores: dict[float, list[float]] = {}
    for r in rows:
        scores.setdefault(float(r["temperature"]), []).append(float(r["mean_reward"]))
    return max(scores, key=lambda t: (float(np.mean(scores[t])), t))


def choose_temperature(preset, student: Actor, temperatures, seeds: list[int], n_jobs: int = 2,
                       progress: bool = True, modes: tuple[str, ...] = MODES) -> tuple[float, list[dict]]:
    """Evaluate ``sharpen(student, T)`` for every T of ``temperatures`` on ``seeds`` in each weather of ``modes``
    (sampled actions, as evaluation acts) and pick one (``pick_temperature``). Returns (T, one row per temperature
    and weather: episodes, mean return, crash rate, mean speed)."""
    from colalib.learn.agents import PolicyAgent
    from colalib.sim.rollout import evaluate

    temperatures = [float(t) for t in temperatures]
    if not temperatures:
        raise ValueError("choose_temperature needs at least one temperature, e.g. (1.0,)")
    rows = []
    for t in temperatures:
        agent = PolicyAgent(sharpen(student, t))
        for mode in modes:
            df, _ = evaluate(preset, mode, agent, seeds, n_jobs=n_jobs, progress=progress,
                             desc=f"warm-start temperature {t:g} {mode}")
            rows.append({"temperature": t, "mode": mode, "episodes": len(seeds),
                         "mean_reward": float(df["reward"].mean()), "crash_rate": float(df["collided"].mean()),
                         "mean_speed": float(df["mean_speed"].mean())})
    return pick_temperature(rows), rows
