"""A warm start that drives: the privileged scripted teacher distilled into the camera-only actor by DAgger.

The field's standard for a camera policy with a privileged teacher ("Learning by Cheating", Chen et al., CoRL 2019;
DAgger, Ross et al. 2011): behaviour cloning on the teacher's own episodes, then rounds in which the *student*
drives and the teacher labels every state the student visits, so the data covers the states the student's own
mistakes lead to (closing fast on a car, drifting out of the lane), which the teacher's episodes never contain.

Design choices, each from what a throw-away prototype measured (see the policy issue):

- **Teachers that cruise on their feed-forward throttle** (``TEACHER_CRUISE_GAIN = 0``; measured with the first
  teacher, ``TEACHER_MPS``: one target speed in every weather): the labels are then a function of what the camera
  shows. With stage 00's speed feedback (0.5 per m/s of speed error) most free-road throttle labels said "a little faster
  or slower than 10 m/s", which two 84 x 84 frames show poorly (in fog hardly at all): a student trained on them
  (30 validation seeds) drove at 0.79 / 0.20 of full speed vs the teacher's 0.85 in cloudy / rainy weather, its
  expected throttle 0.09 where the teacher's labels averaged 0.61. The feed-forward throttle alone settles at the
  target speed by the car's dynamics, in every weather. A target speed drawn per episode is invisible in the image,
  and its brake labels ("faster than this episode's hidden target") taught the student to brake at random. Every
  teacher now is a mode expert with these label rules (``expert_teacher``; which model learns from which:
  ``colalib.learn.models.WARM_STARTS``): from one mode-agnostic teacher RL never separated theta_c from theta_r.
  ``default_teacher`` drives at 13 m/s (not 11), speeds up after a slowdown (``TEACHER_UP_GAIN``) and slows for arcs below the wet grip (``TEACHER_CURVE_ACCEL``).
- **Throttle labels that leave RL something to explore** (``TEACHER_DITHER``, ``LaneFollower.dither``). With
  nearest rounding, the 10 m/s teacher's free-road command (feed-forward throttle 0.5) is always Bear Forward, and
  no label ever has a throttle above 0.5 on a free road, so the student gives the faster actions no mass: over a
  validation episode (cloudy, the warm start of the second full default run) the sharpened warm start's mean
  P(Forward) was 0.0016 and P(Accelerate Forward) below 1e-5 (the fit at T = 1: 0.0022 / 0.0008). RL from it cannot
  discover driving faster, which is what theta_c must learn to reach its bar (0.9 x the fast scripted driver):
  theta_c's validation return stayed at 92-97 (V 0.80-0.83) over 300k steps; neither a tenth of the entropy
  weight nor a fifth of the KL weight moved its speed in 150k-step probes (V 0.75-0.83). A dithered teacher rounds
  its throttle stochastically between the two levels that bracket it, so the expected throttle is the command and,
  at an off-grid target speed, the labels mix the levels in a proportion the student can learn (at 11 m/s: 0.2
  Accelerate Forward on a straight).
  Measured on 30 validation seeds (``validation_seeds(preset, 30)``), the dithered teacher (cruise gain 0):
  11 m/s 100.7 / 101.0 at V 0.82 / 0.83, 12 m/s 105.2 / 105.7 at V 0.84 / 0.84, no crash (cloudy / rainy).
  A default-preset probe with the 11 m/s dithered teacher (otherwise this module's defaults; 1441 s of DAgger,
  139,115 labelled states; T = 0.6 chosen on the temperature seeds: 97.5 / 102.6, no crash) gave the faster
  actions mass (P(Accelerate Forward) 0.048 on average over the same episode, 0.088 at T = 1), but RL from it
  (``models``' settings, 300k steps, snapshots at 100k / 200k / 300k on 20 validation seeds) still fell short:
  theta_c in cloudy 99.1 / 101.7 / 101.4 at V 0.82-0.84, no crash (the fast scripted driver: 124.8 on the same
  seeds, so the bar there is 112.3); theta_r in rain got faster and crashed more, 15 / 20 / 25 % (return -14.0 /
  -27.9 / -49.7). The crashes were mostly two scenes, the same two of the 20 seeds in every rain snapshot (they crash
  the warm start too), and on 40 seeds of another stream (spawn key 99) the same runs' last snapshots returned 109.5
  (cloudy) and 101.9 (rain, one crash) against the warm start's 102.1 / 104.2 (``colalib.learn.models``); the
  dither is on (``TEACHER_DITHER``).
- **Standing cars in the data** (``hazard``, ``colalib.sim.hazards``). Every crash of the first full default run's
  student (4 of 30 rain gate episodes, 1 of 30 cloudy) was a rear-end collision with a standing or crawling car
  that the teacher braked for at 19-20 m and the student (greedy and sampled alike) at about 8 m; on the wet road
  (0.45 g) a stop from 9 m/s needs 9.2 m. The car is visible in those frames (a blob at 20-25 m through the fog),
  but such events are rare in recorded driving. A teacher that slows by the gap alone (``TEACHER_GAP_RULE``
  option ``clear_distance``: the time-gap rule's target depends on the car ahead's speed, which two frames 50 ms
  apart do not show) taught its student car following better (held-out agreement on car-following states 22-29 %
  vs 5-13 %) but not this: on the same 30 gate seeds it crashed in 2 / 4 (cloudy / rainy), on the same standing
  cars, braking at 6.6 m, and it crashed in 4 of 100 further rain episodes (``spawn_seeds(123, 100, 97)``) where
  the time-gap student crashed in none, so the teacher keeps the time gap. ``hazard`` is the share of recorded
  episodes in which a traffic car out of sight is made to stand in the travel lane 60-120 m ahead until the ego
  has waited ``hazard_hold`` steps behind it. Measured on hazard episodes (600 steps, one such car, 30 seeds per
  weather, ``spawn_seeds(123, 30, 94)``, sampled actions; cloudy / rainy crashes): teacher 0 / 0; the student
  without hazards 8 / 11; with ``hazard = 0.5, hazard_hold = 100`` 1 / 5, but it drove slowly everywhere (T = 0.25,
  temperature seeds: 64.4 / 72.7 at V 0.58 / 0.64 against 105.7 / 107.0 at 0.87 / 0.88 without hazards; its rounds'
  held-out accuracy 0.67-0.72 against 0.76-0.78): 5 s of waiting behind each standing car taught it to brake for
  any car ahead, which two frames cannot tell from a moving one. With the default hold of 20 steps (1 s): 2 / 11,
  at 92.5 / 99.9 and V 0.81 / 0.85 (T = 0.25): the speed comes back, the rain benefit does not (an open trade-off).
- **Car-following states weighted, labels not**: each state's cross-entropy counts ``follow_weight`` times when
  the car ahead limits the teacher's speed (``LaneFollower.following``, privileged, known at labelling time; ~9 %
  of the teacher's states), else once. A weight that depends on the state only leaves the minimiser of the loss,
  the teacher's action distribution in each state, unchanged, so the student's *sampled* actions (what evaluation
  executes) keep the teacher's mix. Class weights over the actions (``balance`` > 0, kept as an option) do not:
  the weighted loss is minimised by ``w_a p(a|s)`` renormalised, and a prototype trained with ``balance = 0.5``
  drove at 0.69x / 0.62x of the teacher's speed (return 0.48x / 0.64x in cloudy / rainy, 30 seeds each) because it
  braked at random; folding ``-log w_a`` back into its logits made it crash in 50-62 % of episodes instead: the
  up-weighted brakes had hidden that it did not brake where it must. With the perturbed segments below, the data
  has car-following states enough: ``FOLLOW_WEIGHT = 1`` (no weighting) drove faster than 4 at the same crash rates
  (return ratio 0.81 / 0.61 vs 0.77 / 0.59, V 0.75 / 0.80 vs 0.73 / 0.68, cloudy / rainy), so 1 is the default.
- **Each fit converges**: Adam until the held-out cross-entropy (split by episode) stalls for ``patience`` epochs,
  keeping the best epoch; each round starts from the previous round's weights.
- **Rounds mix** ``beta_r = beta0^r``: round r executes the teacher's action w.p. beta_r, else the student's sample.
  Round 0: the teacher drives, with ``epsilon`` random actions for recovery states.
- **Perturbed segments** (``perturb``; the noise injection of DART, Laskey et al. 2017, in the form of a driver):
  each segment of ``perturb_steps`` steps is driven, with probability ``perturb``, by a reckless lane follower
  (``reckless_mps`` m/s, time gap ``reckless_gap``) that closes on the car ahead, while the teacher still labels
  every state. The teacher keeps a 21 m gap, so its student never sees a car a few metres ahead: the first DAgger
  students drove into slower cars at throttle 0.5, P(brake) ~ 0, at gaps of 2-5 m (every crash in three replays of
  each crashing gate seed). With
  ``perturb = 0.3`` (30 gate seeds per weather) the sampled student's crash rate fell from 6.7 % / 3.3 % to 0 % /
  3.3 % (cloudy / rainy), its return ratio rose from 0.40 / 0.47 to 0.77 / 0.59; ``perturb = 0.15``: 10 % / 13 %.
- **Data per round**: each fit stops after its first epoch on the aggregate data, so the fits are data-limited.
  16 instead of 8 episodes per weather per round: 0 % / 0 % crashes, return ratio 0.82 / 0.86 (cloudy / rainy)
  instead of 0 % / 3.3 % and 0.81 / 0.61, for 1833 s of training instead of ~1000. At 16 the full runs at
  ``3f46ca1`` failed the gate in rain at seed 2 (0.78x, one crash in 30); 24 (this preset's ``dagger_episodes``;
  a clone of ``edf703b`` with only this size changed, 207,439 states, 4580 s beside two probes) passed there:
  1.02x / 0.96x, no crash, T = 0.6 chosen (``results/probes/dagger_episodes_24_default-seed2.json``).
- **No image augmentation by default** (``augment``, DrQ's random shift, an option): a shift moves the lane
  markings the steering labels follow; with ``augment = 4`` the student drove at V 0.35 / 0.45, not 0.73 / 0.68.
- **A sharper policy than the fit**: the warm start is the fitted student at a temperature chosen on validation
  seeds (``colalib.learn.temperature``), gated seed by seed (``colalib.report.competence.warm_start_gate``).

Every number above was measured before ``ce3f88e`` fixed the gap to the car ahead (``drivers.gap_ahead``; a car
past an arc's end came out behind the ego, and the teacher braked for it) and before ``0fc39dc``
fixed traffic IDM's gap (``colalib.sim.vehicles.TrafficVehicle.GAP``), whose frozen cars at arcs' ends were the
standing cars of the students' crashes. With both fixes and the 11 m/s feed-forward teacher (this module's
default until session 19; default preset, 134,379 labelled states, T = 1 chosen on the temperature seeds), the gate
on 30 seeds per weather passed in both: student 110.1 vs teacher 112.9 in cloudy, 112.3 vs 112.9 in rain, no crash,
sampled or greedy (``warm_start_gate.csv`` at ``3f3875b``); at 13 m/s without a curve limit it failed in rain."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn.nets import Actor, sample_action
from colalib.sim.actions import N_ACTIONS
from colalib.sim.hazards import Hazard, hazard_rng

if TYPE_CHECKING:
    from colalib.sim.drivers import LaneFollower

TEACHER_MPS = 13.0
"""The teacher's target speed in m/s, the same in every weather, with the one-sided feedback ``TEACHER_UP_GAIN`` and the
curve limit ``TEACHER_CURVE_ACCEL``. Chosen by what its students reach on the 30 snapshot-validation seeds
(``models.validation_seeds``, H = 1200, default preset); stage 00's fast driver (14 m/s) 135.8 / -535.3. **11 m/s (gain
0):** the student matched it (gate 110.1 vs 112.9 cloudy, 112.3 vs 112.9 rain, no crash) and RL never moved its speed:
theta_c's validation returns stayed 110-114, below its bar there (0.9 x 135.8 = 122.2), 126.3 vs 143.4 on the evaluation
seeds (``competence.csv`` at ``3f3875b``); both specialists drove the same in both weathers. **13 m/s with the feedback,
no curve limit (session 19):** DAgger 2225 s, 132,209 states; gate cloudy student 135.8 vs teacher 127.3, no crash; rain
-128.6 vs 49.7, 9 vs 3 crashes in 30 (greedy 22): the gate failed in rain. theta_c's snapshots 103.4 / 135.5 / **139.2**
/ 98.0 / 135.3 / 131.9 cloudy, theta_r's -5.5 / 107.8 / -57.8 / 35.9 / **115.1** / 82.1 rain (crashes 8/1/9/5/1/2 of
30): both cleared their bars there, but theta_meta from that student crashed in 33-77 % of the rain validation episodes
at its six snapshots (session 20's first retrain), so the teacher now also slows for arcs (``TEACHER_CURVE_ACCEL``)."""
TEACHER_CRUISE_GAIN = 0.0
"""The teacher cruises on its feed-forward throttle (``LaneFollower.cruise_gain``; module docstring)."""
TEACHER_UP_GAIN = 0.5
"""One-sided free-road speed feedback (``LaneFollower.up_gain``, band 1 m/s). Alone on the 30 validation seeds, no
curve limit (cloudy / rain, rain crashes of 30): 13 m/s 127.3 / 49.7 (3); 13.5 m/s 130.0 / -19.3 (5), up_gain 0.25
129.2 / 37.0 (4); 14 m/s 132.3 / -66.5 (7)."""
TEACHER_CURVE_ACCEL = 4.0
"""The teacher's curve limit (``LaneFollower.curve_accel``, m/s^2, 0.9 of the wet grip; 0 = off). Why: the 13 m/s
teacher's three rain crashes without it (30 validation seeds) came as it drifted 0.8-2.9 m out of its lane at 12.5-13
m/s (one on a wet arc of radius 26 m, where 12.5 m/s needs 6.0 m/s^2 of the 4.4 the grip gives); a longer time gap
(2.0 / 2.5 s) left them (48.4 / 47.2 rain). Alone on the same seeds, a first form (the sharpest arc within the whole
preview capped the speed at once) returned 104.7 / 112.0 / 117.8 at 3.0 / 3.5 / 4.0 m/s^2, the same in both weathers,
no crash, but its student (session 20, default preset) braked for arcs it saw far ahead: gate (30 seeds) cloudy 90.7
vs 117.8 (V 0.79 vs 0.92, greedy 57.0), rain 107.8 vs 117.7, no crash in either (the 13 m/s student without a limit
crashed in 9 of 30 in rain). The braking profile (now) returned 122.0 / 121.8 at 4.0 m/s^2 (b = 3: 122.3 cloudy),
no crash, and brakes only in the last metres before an arc, which the camera shows in fog too."""
TEACHER_GAP_RULE = "time_gap"
"""The teacher keeps stage 00's time gap to the car ahead (``LaneFollower.gap_rule``; module docstring)."""
TEACHER_DITHER = True
"""Whether the teacher's throttle is stochastically rounded (``LaneFollower.dither``; module docstring). On since
the RL runs from the dithered warm start were measured on 40 more seeds (``colalib.learn.models``' docstring)."""
FOLLOW_WEIGHT = 1.0
"""Weight of a car-following state's cross-entropy (other states: 1; module docstring)."""
PERTURB = 0.3
"""Share of the segments driven by the reckless driver (module docstring)."""
HAZARD = 0.5
"""Share of the recorded episodes in which a car is made to stand ahead (``colalib.sim.hazards``; module
docstring)."""


def default_teacher() -> LaneFollower:
    """The DAgger teacher, one for every weather: the lane follower with the ``TEACHER_*`` settings above (also the
    teacher of the A2C trainer's cross-entropy term, ``colalib.learn.a2c``)."""
    from colalib.sim.drivers import LaneFollower

    return LaneFollower(TEACHER_MPS, cruise_gain=TEACHER_CRUISE_GAIN, gap_rule=TEACHER_GAP_RULE,
                        dither=TEACHER_DITHER, up_gain=TEACHER_UP_GAIN, curve_accel=TEACHER_CURVE_ACCEL)


def expert_teacher(setting: dict) -> LaneFollower:
    """The DAgger teacher of a mode expert (``colalib.sim.experts``: a target speed and a curve limit): the expert's
    setting with the label rules of ``default_teacher`` (feed-forward cruise, dithered throttle, one-sided speed
    feedback, time gap), whose labels two camera frames can show (module docstring)."""
    kw = {k: v for k, v in setting.items() if k != "name"}
    return replace(default_teacher(), **{"curve_accel": 0.0, **kw})


@dataclass
class DaggerConfig:
    episodes_per_mode: int = 8
    """Episodes per round in each weather of ``weathers``."""
    weathers: tuple[str, ...] = ("cloudy", "rainy", "dynamic")
    """The weathers the data is recorded in (the mode-agnostic teacher's: all three; a mode expert's: its own)."""
    steps: int = 400
    """Steps per recorded episode (an episode also ends at a crash)."""
    rounds: int = 3
    """DAgger rounds after the behaviour-cloning round 0."""
    beta0: float = 0.5
    """Round r executes the teacher's action with probability beta0 ** r (round 0: always)."""
    epsilon: float = 0.2
    """Round 0's probability of a random executed action (the label stays the teacher's)."""
    val_fraction: float = 0.15
    """Share of each round's episodes held out for the stopping rule."""
    max_epochs: int = 30
    patience: int = 2
    """Epochs without a better held-out loss before a fit stops (the setting every probe of the docstring used)."""
    batch_size: int = 128
    lr: float = 3e-4
    teacher: LaneFollower = field(default_factory=default_teacher)
    """The privileged scripted teacher's settings (``default_teacher``: the ``TEACHER_*`` constants above)."""
    follow_weight: float = FOLLOW_WEIGHT
    """Weight of the states in which the car ahead limits the teacher's speed (module docstring)."""
    balance: float = 0.0
    """Exponent of optional class weights ``(count / mean count) ^ -balance`` (0: none; biases sampled actions)."""
    perturb: float = PERTURB
    """Probability that a segment of ``perturb_steps`` steps is driven by the reckless driver (module docstring)."""
    perturb_steps: int = 40
    reckless_mps: float = 13.0
    """The reckless driver's target speed (m/s) ..."""
    reckless_gap: float = 0.0
    """... and time gap (s): it closes on the car ahead until 6 m."""
    hazard: float = HAZARD
    """Probability per recorded episode of a standing-car event (``colalib.sim.hazards.Hazard``)."""
    hazard_hold: int = 20
    """Steps the standing car waits once the ego is near it before it drives on (module docstring)."""
    augment: int = 0
    """Random shift of each training image by up to this many pixels (the same for both frames; 0: none)."""
    seed: int = 0

    def __post_init__(self):
        from colalib.sim.weather import WEATHERS

        if not self.weathers or any(w not in WEATHERS for w in self.weathers):
            raise ValueError(f"weathers={self.weathers!r}: use a non-empty tuple of {WEATHERS}")


DATA_KEYS = ("obs", "label", "following", "val")
"""The arrays of a round's (and the aggregate) data, one entry per state."""


def teacher(cfg: DaggerConfig) -> LaneFollower:
    """A fresh instance of ``cfg``'s teacher (its dither generator unseeded)."""
    return replace(cfg.teacher)


def reckless(cfg: DaggerConfig):
    """The driver of the perturbed segments: a lane follower that closes on the car ahead (``cfg.reckless_*``)."""
    from colalib.sim.drivers import LaneFollower

    return LaneFollower(target_speed=cfg.reckless_mps, time_gap=cfg.reckless_gap)


def _episode(preset, mode: str, seed: int, steps: int, student: Actor | None, beta: float, epsilon: float,
             driver, perturb: tuple[float, int, object] | None = None, hazard=None) -> dict:
    """One episode: the executed action is the teacher's with probability ``beta`` (else the student's sampled
    one, or a random one with probability ``epsilon`` when there is no student); every state gets the teacher's
    label (``driver``: the teacher, a ``LaneFollower``). ``perturb = (probability, steps, driver)``: each segment of
    ``steps`` steps is driven by ``driver`` with that probability (labels stay the teacher's); ``hazard`` (a
    ``colalib.sim.hazards.Hazard``, drawn from its own generator of the seed) stops the car ahead once. Returns obs
    (T, 6, 84, 84) uint8, label (T,), following
    (T,) bool (the car ahead limits the teacher's speed), and the episode's return, length and crash flag."""
    from colalib.sim.env import make_env

    torch.set_num_threads(1)
    env = make_env(preset, mode, horizon=steps)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(seed))
    obs, _ = env.reset(seed=seed)
    driver.reset(seed, env)  # seeds a dithering teacher's draws with the episode seed
    if hazard is not None:
        hazard.reset(hazard_rng(seed))
    xs, labels, follow, total, done, info, perturbed = [], [], [], 0.0, False, {}, False
    while not done:
        if hazard is not None:
            hazard.update(env, len(labels))
        label, following = driver.label(env)
        follow.append(following)
        if perturb is not None and len(labels) % perturb[1] == 0:
            perturbed = rng.random() < perturb[0]
        if perturbed:
            action = perturb[2].action(env)
        elif rng.random() < beta:
            action = int(rng.integers(N_ACTIONS)) if student is None and rng.random() < epsilon else label
        else:
            action = sample_action(student, obs, gen)
        xs.append(obs)
        labels.append(label)
        obs, r, done, _, info = env.step(action)
        total += r
    return {"obs": np.stack(xs), "label": np.array(labels), "following": np.array(follow, bool),
            "return": total, "length": len(labels),
            "collided": bool(info["collided"])}


def record_round(preset, cfg: DaggerConfig, round_index: int, student: Actor | None, n_jobs: int = 2) -> dict:
    """One round's data from ``episodes_per_mode`` episodes in each weather of ``cfg.weathers`` (joblib processes; a
    weather's seeds are the same whichever others are recorded beside it)."""
    from joblib import Parallel, delayed

    from colalib.pipeline.seeding import spawn_seeds
    from colalib.sim.weather import WEATHERS

    beta = 1.0 if student is None else cfg.beta0 ** round_index
    jobs = [(mode, seed) for m, mode in enumerate(WEATHERS) if mode in cfg.weathers
            for seed in spawn_seeds(cfg.seed, cfg.episodes_per_mode, 11, round_index, m)]
    perturb = (cfg.perturb, cfg.perturb_steps, reckless(cfg)) if cfg.perturb > 0 else None
    hazard = Hazard(cfg.hazard, cfg.steps, cfg.hazard_hold) if cfg.hazard > 0 else None
    eps = Parallel(n_jobs=n_jobs)(delayed(_episode)(preset, mode, seed, cfg.steps, student, beta, cfg.epsilon,
                                                    teacher(cfg), perturb, hazard) for mode, seed in jobs)
    n_val = max(1, int(round(cfg.val_fraction * len(eps)))) if len(eps) > 1 else 0
    val = set(np.random.default_rng([cfg.seed, round_index]).permutation(len(eps))[:n_val].tolist())
    return {**{k: np.concatenate([e[k] for e in eps]) for k in DATA_KEYS[:-1]},
            "val": np.concatenate([np.full(e["length"], i in val) for i, e in enumerate(eps)]),
            "episodes": [{"mode": mode, "seed": seed, "return": e["return"], "length": e["length"],
                          "collided": e["collided"], "round": round_index} for (mode, seed), e in zip(jobs, eps)]}


def class_weights(labels: np.ndarray, balance: float) -> torch.Tensor:
    """(count_a / mean count) ** -balance for every action seen, 0 for an action never seen."""
    counts = np.bincount(labels, minlength=N_ACTIONS).astype(np.float64)
    seen = counts > 0
    w = np.zeros(N_ACTIONS)
    w[seen] = (counts[seen] / counts[seen].mean()) ** -balance
    return torch.as_tensor(w, dtype=torch.float32)


def sample_weights(data: dict, cfg: DaggerConfig, idx: np.ndarray) -> torch.Tensor:
    """Each sample's loss weight: ``follow_weight`` for a car-following state, else 1."""
    return torch.as_tensor(np.where(data["following"][idx], cfg.follow_weight, 1.0), dtype=torch.float32)


def shift(obs: torch.Tensor, pad: int, gen: torch.Generator) -> torch.Tensor:
    """Each image of the batch ``obs`` (B, C, H, W) shifted by a random integer offset in [-pad, pad] per axis, edges
    replicated (the random-shift augmentation of DrQ, Kostrikov et al. 2021); all channels of an image (both frames)
    move together. ``pad = 0`` returns ``obs``."""
    if pad == 0:
        return obs
    b, _, h, w = obs.shape
    padded = F.pad(obs.float(), (pad, pad, pad, pad), mode="replicate")
    dy, dx = torch.randint(0, 2 * pad + 1, (2, b), generator=gen)
    rows = (dy[:, None] + torch.arange(h))[:, None, :, None]
    cols = (dx[:, None] + torch.arange(w))[:, None, None, :]
    out = padded[torch.arange(b)[:, None, None, None], torch.arange(obs.shape[1])[None, :, None, None], rows, cols]
    return out.to(obs.dtype)


def weighted_loss(logits: torch.Tensor, labels: torch.Tensor, sample_w: torch.Tensor, class_w: torch.Tensor,
                  reduction: str = "mean") -> torch.Tensor:
    """Cross-entropy of each sample x its sample weight x its label's class weight; ``mean``: the weighted mean
    (sum of weighted losses / sum of weights), ``sum``: the weighted sum."""
    w = sample_w * class_w[labels]
    total = (F.cross_entropy(logits, labels, reduction="none") * w).sum()
    return total if reduction == "sum" else total / w.sum().clamp_min(1e-12)


def fit(actor: Actor, data: dict, cfg: DaggerConfig, seed: int, progress: bool = True) -> tuple[Actor, list[dict]]:
    """Fit ``actor`` (a copy) by weighted cross-entropy (``weighted_loss``) until the held-out loss stops improving;
    returns the best epoch's weights and the per-epoch curve (train and held-out loss and accuracy)."""
    from tqdm import tqdm

    actor = copy.deepcopy(actor).train()
    opt = torch.optim.Adam(actor.parameters(), lr=cfg.lr)
    tr, va = np.flatnonzero(~data["val"]), np.flatnonzero(data["val"])
    weights = class_weights(data["label"][tr], cfg.balance)
    best, best_state, since, curve = np.inf, copy.deepcopy(actor.state_dict()), 0, []
    gen = torch.Generator().manual_seed(int(seed))
    for epoch in range(cfg.max_epochs):
        order = tr[np.random.default_rng([seed, epoch]).permutation(len(tr))]
        losses = []
        for b in tqdm(range(0, len(order), cfg.batch_size), desc=f"dagger epoch {epoch + 1}", leave=False,
                      disable=not progress):
            idx = np.sort(order[b:b + cfg.batch_size])
            x = shift(torch.from_numpy(data["obs"][idx]), cfg.augment, gen)
            loss = weighted_loss(actor(x), torch.from_numpy(data["label"][idx]),
                                 sample_weights(data, cfg, idx), weights)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        val = evaluate_fit(actor, data, va, weights, cfg)
        curve.append({"epoch": epoch + 1, "train_loss": float(np.mean(losses)), **val})
        if val["val_loss"] < best - 1e-4:
            best, best_state, since = val["val_loss"], copy.deepcopy(actor.state_dict()), 0
        else:
            since += 1
            if since >= cfg.patience:
                break
    actor.load_state_dict(best_state)
    return actor.eval(), curve


@torch.no_grad()
def evaluate_fit(actor: Actor, data: dict, idx: np.ndarray, weights: torch.Tensor, cfg: DaggerConfig,
                 batch: int = 256) -> dict:
    """The training loss (``weighted_loss``'s weighted mean) and plain accuracy on the samples ``idx``, and the
    accuracy on its car-following states."""
    if len(idx) == 0:
        return {"val_loss": float("nan"), "val_accuracy": float("nan"), "val_following_accuracy": float("nan")}
    weighted, total_w, hits, follow_hits = 0.0, 0.0, 0, 0
    for b in range(0, len(idx), batch):
        j = idx[b:b + batch]
        logits = actor(torch.from_numpy(data["obs"][j]))
        labels = torch.from_numpy(data["label"][j])
        sw = sample_weights(data, cfg, j)
        weighted += float(weighted_loss(logits, labels, sw, weights, reduction="sum"))
        total_w += float((sw * weights[labels]).sum())
        hit = (logits.argmax(1) == labels).numpy()
        hits += int(hit.sum())
        follow_hits += int(hit[data["following"][j]].sum())
    n_follow = int(data["following"][idx].sum())
    return {"val_loss": weighted / max(total_w, 1e-12), "val_accuracy": hits / len(idx),
            "val_following_accuracy": follow_hits / n_follow if n_follow else float("nan")}


def train(preset, cfg: DaggerConfig, n_jobs: int = 2, progress: bool = True) -> tuple[Actor, dict]:
    """Round 0 (behaviour cloning of the teacher's episodes) and ``cfg.rounds`` DAgger rounds on the aggregate data.
    Returns the student and a record: every round's episodes (the executing policy's returns) and fit curve."""
    torch.manual_seed(cfg.seed)
    student, data, record = Actor(), None, {"rounds": []}
    for r in range(cfg.rounds + 1):
        new = record_round(preset, cfg, r, None if r == 0 else student, n_jobs)
        data = new if data is None else {k: np.concatenate([data[k], new[k]]) for k in DATA_KEYS}
        student, curve = fit(student, data, cfg, seed=cfg.seed * 1000 + r, progress=progress)
        record["rounds"].append({"round": r, "samples": int(len(data["label"])), "episodes": new["episodes"],
                                 "curve": curve})
    return student, record
