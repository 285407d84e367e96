"""The training objective: what the trainers maximise, as a function of the env's reward terms.

The evaluation return of an episode is the paper's ``sum_t F_SMR(V_t) + F_CP + F_DTS`` (``colalib.sim.env``).
Three per-step training rewards are available (``OBJECTIVES``):

``aligned`` (the default of this artifact, a deviation from the paper)
    ``r_t = SCALE * (F_SMR(V_t) + 1 - 0.1 [out of lane at t] - 100 [crash at t] + F_DTS [t = end])``. Summed over
    an episode this is ``SCALE * (evaluation return + H)``: F_CP's ``-100 + (t_end - H) + 100 [t_end = H]
    - 0.1 N_out`` spread over the steps (each step survived earns 1, the episode's length), so maximising the
    training return maximises the evaluation return, with every step's share where it is earned. ``SCALE = 0.01``
    puts a crash at -1 and a step at about 0.01-0.015, the scale at which the critic and Adam's defaults work.
``clip``
    ``clip(r_t, -1, 1)`` of the env reward, what this artifact trained with before. Per-step F_SMR is at most about
    0.44 at the speeds reached, so the clip only changes the crash step: a crash costs -1 instead of about -1000,
    and under gamma = 0.99 a fast policy that crashes in 70 % of episodes is worth more than a safe one (13.7 vs
    9.3, measured on the shipped policies): it learns the wrong goal.
``sign``
    ``sign(r_t)``: the paper's wording ("rewards clipped to -1 or +1", the authors' A3C code). Every step pays +1
    whatever the speed, so crawling is as good as driving.

The objective ablation of stage 01 trains the specialists under each and reports the evaluation return, crash rate
and speed.
"""

from __future__ import annotations

import numpy as np

OBJECTIVES = ("aligned", "clip", "sign")
SCALE = 0.01
"""The aligned objective's one fixed constant."""
CRASH = -100.0
"""The aligned objective's crash term (F_CP's -100; its (t_end - H) is the survival bonus not earned)."""


def training_reward(objective: str, reward: float, info: dict) -> float:
    """The training reward of one env step from its evaluation ``reward`` and ``info`` (the env's step info, which
    holds the step's reward terms: ``f_smr`` at every step, ``f_cp`` and ``f_dts`` at the terminal one)."""
    if objective == "aligned":
        r = info["f_smr"] + 1.0 - 0.1 * float(info["out_of_lane"])
        if "f_cp" in info:  # the terminal step
            r += (CRASH if info["collided"] else 0.0) + info["f_dts"]
        return SCALE * r
    if objective == "clip":
        return float(np.clip(reward, -1.0, 1.0))
    if objective == "sign":
        return float(np.sign(reward))
    raise ValueError(f"unknown training objective {objective!r}; use one of {OBJECTIVES}")


def training_rewards(objective: str, rewards: np.ndarray, out_of_lane: np.ndarray, terminal: dict) -> np.ndarray:
    """The training rewards (T,) of a recorded episode (``colalib.sim.rollout``'s trajectory: env ``rewards``,
    per-step ``out_of_lane`` flags, and the ``terminal`` step's reward terms), ``training_reward`` at every step.
    A step before the last earns the env reward F_SMR(V_t) only; the last step's info is ``terminal``."""
    rewards, out_of_lane = np.asarray(rewards, np.float64), np.asarray(out_of_lane, bool)
    if rewards.shape != out_of_lane.shape:
        raise ValueError(f"rewards {rewards.shape} and out_of_lane {out_of_lane.shape} must have one entry per step")
    infos = [{"f_smr": r, "out_of_lane": bool(o)} for r, o in zip(rewards, out_of_lane)]
    if infos:
        infos[-1] = {**terminal, "out_of_lane": infos[-1]["out_of_lane"]}
    return np.array([training_reward(objective, r, i) for r, i in zip(rewards, infos)], np.float32)
