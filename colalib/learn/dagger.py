"""A warm start that drives: the privileged scripted teacher distilled into the camera-only actor by DAgger.

The field's standard for a camera policy with a privileged teacher ("Learning by Cheating", Chen et al., CoRL 2019;
DAgger, Ross et al. 2011): behaviour cloning on the teacher's own episodes, then rounds in which the *student*
drives and the teacher labels every state the student visits, so the data covers the states the student's own
mistakes lead to (closing fast on a car, drifting out of the lane), which the teacher's episodes never contain.

Design choices, each from what a throw-away prototype measured (see the policy issue):

- **Teachers that cruise on their feed-forward throttle** (``TEACHER_CRUISE_GAIN = 0``): the labels are then a
  function of what the camera shows; labels from speed feedback ("a little faster or slower than 10 m/s", which two
  frames show poorly) gave a student at 0.79 / 0.20 of full speed against the teacher's 0.85 (docs/history.md, "The
  DAgger module's design probes"). Every teacher is a mode expert with these label rules (``expert_teacher``; who
  learns from whom: ``colalib.learn.models.WARM_STARTS``). ``default_teacher`` drives at 13 m/s, speeds up after a
  slowdown (``TEACHER_UP_GAIN``) and slows for arcs below the wet grip (``TEACHER_CURVE_ACCEL``).
- **Throttle labels that leave RL something to explore** (``TEACHER_DITHER``, ``LaneFollower.dither``): with
  nearest rounding no free-road label ever had a throttle above 0.5, so the student gave the faster actions no mass
  and RL could not discover driving faster; a dithered teacher rounds its throttle stochastically between the two
  levels that bracket it (probes: docs/history.md, "The warm start").
- **Standing cars in the data** (``hazard``, ``colalib.sim.hazards``): every crash of the first full default run's
  student was a rear-end collision with a standing car the teacher braked for at 19-20 m and the student at ~8 m; in
  ``hazard`` of the episodes a car stands in the lane until the ego has waited ``hazard_hold`` steps behind it.
- **Car-following states weighted, labels not**: a state's cross-entropy counts ``follow_weight`` times when the
  car ahead limits the teacher's speed; a weight on states keeps the loss's minimiser (the teacher's action mix),
  where class weights (``balance``, an option) bias the sampled actions; 1 (no weighting) measured best.
- **Each fit converges**: Adam until the held-out cross-entropy (split by episode) stalls for ``patience`` epochs,
  keeping the best epoch; each round starts from the previous round's weights.
- **Rounds mix** ``beta_r = beta0^r``: round r executes the teacher's action w.p. beta_r, else the student's sample.
  Round 0: the teacher drives, with ``epsilon`` random actions for recovery states.
- **Perturbed segments** (``perturb``; the noise injection of DART, Laskey et al. 2017, in the form of a driver):
  each segment of ``perturb_steps`` steps is driven, with probability ``perturb``, by a reckless lane follower that
  closes on the car ahead while the teacher still labels every state, so the student sees a car a few metres ahead.
- **Data per round** (``episodes_per_mode``; the preset's ``dagger_episodes`` = 24): 16 failed the gate in rain at
  one seed where 24 passed (``results/probes/dagger_episodes_24_default-seed2.json``; docs/history.md).
- **No image augmentation by default** (``augment``, DrQ's random shift, an option): a shift moves the lane
  markings the steering labels follow; with ``augment = 4`` the student drove at V 0.35 / 0.45, not 0.73 / 0.68.
- **A sharper policy than the fit**: the warm start is the fitted student at a temperature chosen on validation
  seeds (``colalib.learn.temperature``), gated seed by seed (``colalib.report.competence.warm_start_gate``).
What the teacher and its student did after the env's later fixes: docs/history.md, "The warm start"."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn import dagger_rounds
from colalib.learn.framepairs import FramePairs
from colalib.learn.nets import Actor, learn_threads, sample_action
from colalib.sim.actions import N_ACTIONS
from colalib.sim.hazards import Hazard, hazard_rng
from colalib.sim.weather import ENV_MODES, WEATHERS

if TYPE_CHECKING:
    from colalib.sim.drivers import LaneFollower

TEACHER_MPS = 13.0
"""The first teacher's target speed in m/s (``default_teacher``, every weather), chosen by what its students reached
on the 30 snapshot-validation seeds (11 and 13 m/s, with and without feedback and curve limit: docs/history.md)."""
TEACHER_CRUISE_GAIN = 0.0
"""The teacher cruises on its feed-forward throttle (``LaneFollower.cruise_gain``; module docstring)."""
TEACHER_UP_GAIN = 0.5
"""One-sided free-road speed feedback (``LaneFollower.up_gain``, band 1 m/s; probes: docs/history.md)."""
TEACHER_CURVE_ACCEL = 4.0
"""The teacher's curve limit (``LaneFollower.curve_accel``, m/s^2, 0.9 of the wet grip; 0 = off)."""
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
    weathers: tuple[str, ...] = WEATHERS
    """The weathers the data is recorded in (the mode-agnostic teacher's: all three; a mode expert's: its own, or its
    mode's region, ``colalib.sim.weather.REGIONS``)."""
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
    fit_threads: int = 2
    """torch threads of the fits (the recording workers idle meanwhile): 1.08 ms per sample-epoch against 1.65 ms on
    one (``benchmarks/cost_table.py``'s fit). Results depend on it (float reduction order), bits on the value."""
    seed: int = 0

    def __post_init__(self):
        if not self.weathers or any(w not in ENV_MODES for w in self.weathers):
            raise ValueError(f"weathers={self.weathers!r}: use a non-empty tuple of {ENV_MODES}")
        if self.fit_threads < 1:
            raise ValueError(f"fit_threads must be >= 1, got {self.fit_threads}")


DATA_KEYS = ("obs", "label", "following", "val")
"""The arrays of a round's (and the aggregate) data, one entry per state (``obs``: a ``FramePairs``)."""


def _concatenate(key: str, parts: list):
    return FramePairs.concatenate(parts) if key == "obs" else np.concatenate(parts)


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
    (T observations as ``FramePairs``), label (T,), following (T,) bool (the car ahead limits the teacher's speed),
    and the episode's return, length and crash flag."""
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
    return {"obs": FramePairs.from_obs(xs), "label": np.array(labels), "following": np.array(follow, bool),
            "return": total, "length": len(labels),
            "collided": bool(info["collided"])}


def record_round(preset, cfg: DaggerConfig, round_index: int, student: Actor | None, n_jobs: int = 2) -> dict:
    """One round's data from ``episodes_per_mode`` episodes in each weather of ``cfg.weathers`` (joblib processes; a
    weather's seeds are the same whichever others are recorded beside it)."""
    from joblib import Parallel, delayed

    from colalib.pipeline.seeding import spawn_seeds
    beta = 1.0 if student is None else cfg.beta0 ** round_index
    jobs = [(mode, seed) for m, mode in enumerate(ENV_MODES) if mode in cfg.weathers
            for seed in spawn_seeds(cfg.seed, cfg.episodes_per_mode, 11, round_index, m)]
    perturb = (cfg.perturb, cfg.perturb_steps, reckless(cfg)) if cfg.perturb > 0 else None
    hazard = Hazard(cfg.hazard, cfg.steps, cfg.hazard_hold) if cfg.hazard > 0 else None
    eps = Parallel(n_jobs=n_jobs)(delayed(_episode)(preset, mode, seed, cfg.steps, student, beta, cfg.epsilon,
                                                    teacher(cfg), perturb, hazard) for mode, seed in jobs)
    n_val = max(1, int(round(cfg.val_fraction * len(eps)))) if len(eps) > 1 else 0
    val = set(np.random.default_rng([cfg.seed, round_index]).permutation(len(eps))[:n_val].tolist())
    return {**{k: _concatenate(k, [e[k] for e in eps]) for k in DATA_KEYS[:-1]},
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
    """Fit ``actor`` (a copy) by weighted cross-entropy (``weighted_loss``) until the held-out loss stops improving,
    on ``cfg.fit_threads`` torch threads; returns the best epoch's weights and the per-epoch curve (train and held-out
    loss and accuracy)."""
    with learn_threads(cfg.fit_threads):
        return _fit(actor, data, cfg, seed, progress)


def _fit(actor: Actor, data: dict, cfg: DaggerConfig, seed: int, progress: bool) -> tuple[Actor, list[dict]]:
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


def train(preset, cfg: DaggerConfig, n_jobs: int = 2, progress: bool = True, checkpoint: Path | None = None,
          stop_after_rounds: int | None = None) -> tuple[Actor, dict]:
    """Round 0 (behaviour cloning of the teacher's episodes) and ``cfg.rounds`` DAgger rounds on the aggregate data.
    Returns the student and a record: every round's episodes (the executing policy's returns), fit curve and wall
    seconds.

    ``checkpoint``: a folder (never another configuration's) each finished round is saved to and a killed run
    resumes from (``dagger_rounds``; a round whose frames are missing is recorded again), with the bits of an
    uninterrupted run on the same machine (tested): a default student can outlast what is left of a session.
    ``stop_after_rounds`` ends this call early (a simulated kill in tests)."""
    torch.manual_seed(cfg.seed)
    student, data, record, first = Actor(), None, {"rounds": []}, 0
    resumed = None if checkpoint is None else dagger_rounds.load(
        Path(checkpoint), lambda r, executing: record_round(preset, cfg, r, executing, n_jobs))
    if resumed is not None:
        last, student, record, parts, torch_rng = resumed
        data = {k: _concatenate(k, [p[k] for p in parts]) for k in DATA_KEYS}
        torch.set_rng_state(torch_rng)
        first = last + 1
    for r in range(first, cfg.rounds + 1):
        if stop_after_rounds is not None and r - first >= stop_after_rounds:
            break
        t0 = time.perf_counter()
        new = record_round(preset, cfg, r, None if r == 0 else student, n_jobs)
        data = new if data is None else {k: _concatenate(k, [data[k], new[k]]) for k in DATA_KEYS}
        student, curve = fit(student, data, cfg, seed=cfg.seed * 1000 + r, progress=progress)
        record["rounds"].append({"round": r, "samples": int(len(data["label"])), "episodes": new["episodes"],
                                 "curve": curve, "seconds": time.perf_counter() - t0})
        if checkpoint is not None:
            dagger_rounds.save(Path(checkpoint), r, new, student, record)
    return student, record
